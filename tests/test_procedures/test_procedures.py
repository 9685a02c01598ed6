"""Procedures (issue 7): the library validates, every procedure runs to completion against the sim faster
than real time with its end state asserted, and the runner's operator controls work: confirmation points,
pause and resume, abort (every arm holds), refused preconditions, and manual superposition with hand-back."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from procedures import ProcedureError, Runner, load, load_library
from server.protocol.messages import TranslationInput
from tests.test_procedures.harness import ProcedureRobot


def runner(robot: ProcedureRobot, name: str) -> Runner:
    r = Runner(load_library()[name], robot.send, robot.sites, clock=lambda: robot.t)
    r.start(robot.state)
    return r


def auto_confirm(r: Runner):  # noqa: ANN201
    def each() -> None:
        if r.status.state == "confirm":
            r.confirm()
    return each


def test_every_library_procedure_describes_itself() -> None:
    library = load_library()
    assert {"oru_changeout", "camera_survey", "fts_unstow", "fts_stow", "rms_to_worksite"} <= set(library)
    for proc in library.values():
        assert proc.title and len(proc.purpose) > 40 and proc.emoves
        assert all(step.title for _, step in proc.steps)


HEAD = '[procedure]\nname="x"\ntitle="X"\npurpose="p"\n'


@pytest.mark.parametrize(("text", "fragment"), [
    (HEAD + '[[emoves]]\nsteps=[{verb="teleport"}]', "unknown verb 'teleport'"),
    (HEAD + '[[emoves]]\nsteps=[{verb="grasp", arm="fts_left"}]', "missing ['object']"),
    (HEAD + 'preconditions=["moon_up"]\n[[emoves]]\nsteps=[{verb="wait", seconds=1}]', "unknown condition 'moon_up'"),
    (HEAD + '[[emoves]]\nsteps=[{verb="fly_to", position=[1, 2]}]', "3 finite"),
    (HEAD + '[[emoves]]\nsteps=[{verb="fly_to", position=[1, 2, 3], quat=[0, 0, 0, 0]}]', "quat must be 4 finite"),
    ('[procedure]\nname="x"\ntitle="X"\n[[emoves]]\nsteps=[{verb="wait", seconds=1}]', "needs a purpose"),
    (HEAD + '[[emoves]]\nsteps=[{verb="insert", arm="fts_left", target="receptacle_target", stiffness=[1, 2, 3]}]',
     "stiffness must be 6 finite numbers > 0"),
    (HEAD + '[[emoves]]\nsteps=[{verb="insert", arm="fts_left", target="receptacle_target", force=-5}]',
     "force must be a number > 0"),
    (HEAD.replace("[procedure]", "[procedure]\nbay=3") + '[[emoves]]\nsteps=[{verb="wait", seconds=1}]',
     "bay must be a string"),
])
def test_a_bad_procedure_file_is_refused_naming_the_problem(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProcedureError, match="bad.toml") as exc:
        load(path)
    assert fragment in str(exc.value)


def test_the_oru_changeout_seats_the_spare_within_2_mm_and_2_deg(robot: ProcedureRobot, monkeypatch) -> None:  # noqa: ANN001
    grasping = robot.node.loop.grasping
    seated_at_release: dict[str, tuple[float, float]] = {}
    release = grasping.release

    def recording_release(arm: str) -> str | None:
        obj = grasping.held[arm]
        if obj is not None:
            site = "receptacle_target" if obj == "oru_spare" else "stow_target"
            seated_at_release[obj] = grasping.seat_error(obj, site)
        return release(arm)

    monkeypatch.setattr(grasping, "release", recording_release)
    r = runner(robot, "oru_changeout")
    sim_s = robot.run(r, 300.0, each=auto_confirm(r))
    assert r.status.state == "done", r.status.message
    state = robot.state
    assert state.grasped == {"fts_left": None, "fts_right": None}
    assert state.latched == {"oru": "stow_target", "oru_spare": "receptacle_target"}
    for obj, site in (("oru_spare", "receptacle_target"), ("oru", "stow_target")):
        p = np.array(state.poses[obj][:3])
        assert np.linalg.norm(p - robot.sites[site][1]) < 0.002, f"{obj} within 2 mm of {site}"
        q = np.array(state.poses[obj][3:])
        assert math.degrees(2 * math.acos(min(1.0, abs(q[0])))) < 2.0, f"{obj} within 2 deg"
    # The seat move itself put each ORU inside the latch's capture range; the latch drew it in.
    for obj, (dist, angle) in seated_at_release.items():
        assert dist < 0.005 and angle < math.radians(3.0), (obj, dist, angle)
    assert sim_s > 60.0, "a real sequence, run faster than real time"


@pytest.mark.parametrize("name", ["rms_to_worksite", "camera_survey", "fts_unstow", "fts_stow"])
def test_every_other_procedure_runs_to_completion(robot: ProcedureRobot, name: str) -> None:
    r = runner(robot, name)
    robot.run(r, 120.0, each=auto_confirm(r))
    assert r.status.state == "done", r.status.message
    state = robot.state
    if name == "rms_to_worksite":
        assert np.linalg.norm(np.array(state.poses["rms_end_effector"][:3]) - [-8.7, 0.0, 0.15]) < 0.0508
    elif name == "camera_survey":
        assert state.cameras["bay_aft_port"].fovy == pytest.approx(25.0, abs=0.5)
        assert state.lights["fts_worklight_left"] == 1.0
    elif name == "fts_unstow":
        assert state.mode == {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
    else:
        assert all(m == "hold" for m in state.mode.values())


def test_a_confirmation_point_waits_for_the_operator(robot: ProcedureRobot) -> None:
    r = runner(robot, "rms_to_worksite")
    robot.run(r, 5.0)
    assert r.status.state == "confirm" and r.status.step_title == "Fly the FTS down to the worksite"
    ee = robot.state.poses["rms_end_effector"]
    robot.run(r, 3.0)
    assert robot.state.poses["rms_end_effector"][:3] == pytest.approx(ee[:3], abs=1e-3), "nothing moves unconfirmed"
    r.confirm()
    robot.run(r, 60.0)
    assert r.status.state == "done"


def test_pause_resume_and_abort_leaves_every_arm_in_hold(robot: ProcedureRobot) -> None:
    r = runner(robot, "fts_unstow")
    robot.run(r, 3.0)
    assert r.status.state == "running"
    r.pause()
    step = r.status.step
    robot.run(r, 3.0)
    assert r.status.step == step and r.status.state == "paused"
    r.resume()
    robot.run(r, 2.0)
    r.abort()
    robot.run(r, 0.5)
    assert r.status.state == "aborted"
    assert robot.state.mode == {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
    q = robot.node.loop.servos.setpoint.copy()
    for _ in range(50):
        robot.node.step(0.02)
    assert np.max(np.abs(robot.node.loop.servos.setpoint - q)) < 1e-6, "every arm holds"


def test_a_failed_precondition_refuses_with_the_reason(robot: ProcedureRobot) -> None:
    robot.node.loop.set_mode("fts_right", "auto")
    d, m = robot.node.loop.world.data, robot.node.loop.world.model
    adr = m.jnt_qposadr[m.joint("oru_free").id]
    robot.node.loop.grasping._unlatch("oru")
    d.qpos[adr + 2] += 0.05  # someone left the failed ORU half out
    robot.node.step(0.05)
    with pytest.raises(RuntimeError, match=r"precondition 'object_at oru receptacle_target' does not hold: oru is"):
        Runner(load_library()["oru_changeout"], robot.send, robot.sites, clock=lambda: robot.t).start(robot.state)


def test_the_operator_takes_an_arm_over_mid_step_and_hands_it_back(robot: ProcedureRobot) -> None:
    r = runner(robot, "fts_unstow")
    robot.run(r, 2.0)
    assert r.status.step_title == "Left tool to ready" and r.status.state == "running"
    # Take over with the hand controllers: the procedure waits and the operator nudges the tool.
    robot.send("mode", {"arm": "fts_left", "mode": "cartesian"})
    nudged = np.array(robot.state.poses["fts_left_tool"][:3])

    def fly() -> None:
        robot.client.send_input("thc", TranslationInput(v=(0.0, 0.0, 0.5)))
    robot.run(r, 2.0, each=fly)
    assert r.status.state == "manual" and "hand back" in r.status.message
    assert np.linalg.norm(np.array(robot.state.poses["fts_left_tool"][:3]) - nudged) > 0.03, "manual control moved it"
    robot.send("mode", {"arm": "fts_left", "mode": "auto"})  # hand back
    robot.run(r, 60.0)
    assert r.status.state == "done", r.status.message
    assert any("handed back" in line for line in r.status.log)


def test_a_step_is_judged_on_its_own_goal_not_the_previous_ones(world, tmp_path: Path) -> None:  # noqa: ANN001
    """With slow telemetry the first state after a new move still shows the last goal ``arrived``; the
    runner must wait for the goal it commanded."""
    robot = ProcedureRobot(world, state_rate_hz=20.0)
    try:
        tool = np.array(robot.state.poses["fts_right_tool"][:3])
        path = tmp_path / "two_moves.toml"
        first, second = (tool + [0.0, 0.0, -0.05]).tolist(), (tool + [0.0, 0.08, -0.05]).tolist()
        path.write_text(
            '[procedure]\nname = "two_moves"\ntitle = "Two moves"\npurpose = "p"\n[[emoves]]\nsteps = [\n'
            '  { verb = "mode", arm = "fts_right", mode = "auto" },\n'
            f'  {{ verb = "move_tool", arm = "fts_right", position = {first} }},\n'
            f'  {{ verb = "move_tool", arm = "fts_right", position = {second} }},\n]\n')
        r = Runner(load(path), robot.send, robot.sites, clock=lambda: robot.t)
        r.start(robot.state)
        robot.run(r, 60.0)
        assert r.status.state == "done", r.status.message
        reached = np.array(robot.state.poses["fts_right_tool"][:3])
        assert np.linalg.norm(reached - second) < 0.002, "ended at the second goal, not on the first one's status"
    finally:
        robot.close()


def test_the_step_verb_table_in_the_docs_is_the_registry() -> None:
    """docs/procedures.md lists every verb of procedures/verbs.py with its arguments (``name``? optional)."""
    import re

    from procedures.verbs import VERBS

    doc = (Path(__file__).resolve().parents[2] / "docs" / "procedures.md").read_text()
    table = doc[doc.index("## Step verbs"):doc.index("Conditions (")]
    rows = [line.split("|")[1:3] for line in table.splitlines() if line.startswith("| `")]
    documented = {}
    for verb_cell, args_cell in rows:
        (verb,) = re.findall(r"`(\w+)`", verb_cell)
        required = tuple(re.findall(r"`(\w+)`(?!\?)", args_cell))
        optional = tuple(re.findall(r"`(\w+)`\?", args_cell))
        documented[verb] = (set(required), set(optional))
    assert list(documented) == list(VERBS)
    for name, spec in VERBS.items():
        assert documented[name] == (set(spec.required), set(spec.optional)), name


def test_each_verb_declares_its_mode_and_the_arms_it_drives() -> None:
    from procedures.verbs import VERBS

    assert {n: v.mode for n, v in VERBS.items() if v.mode} == {
        "move_tool": "auto", "approach": "auto", "lift": "auto", "place": "auto", "seat": "auto", "insert": "auto",
        "fly_to": "auto_sequence", "rms_offset": "auto_sequence"}
    assert VERBS["fly_to"].arms({"position": [0, 0, 0]}) == ("rms",)
    assert VERBS["grasp"].arms({"arm": "fts_left", "object": "oru"}) == ("fts_left",)
    assert VERBS["mode"].arms({"arm": "fts_left", "mode": "auto"}) == ()
    assert [n for n, v in VERBS.items() if v.waits_for_operator] == ["confirm"]
