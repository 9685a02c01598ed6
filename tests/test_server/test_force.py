"""Force and torque on the real MuJoCo scene (issue 17): the wrist sensors against MuJoCo's own contact forces,
tare, the load limiter, the guarded move and the compliant tool (server/sim/force.py)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.exceptions import OutOfRangeError, UnknownNameError

ARM = "fts_left"
PRESS_XY = (-10.45, -0.3)
"""A bare patch of the worksite panel (its top at z = -0.6), aft of the stow slot, in the left arm's reach once the
RMS has brought the FTS down to the worksite."""
PANEL_TOP_Z = -0.6
DOWN = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
"""Tool pointing straight down (procedures.verbs.tool_down(0))."""


def quat(r: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, r.reshape(9))
    return q


def fly(loop: SimLoop, position: np.ndarray, until_contact: float | None = None, seconds: float = 20.0,
        max_speed: float | None = None) -> str:
    goal = loop.set_tool_goal(ARM, position, quat(DOWN), until_contact=until_contact, max_speed=max_speed)
    for _ in range(round(seconds / 0.05)):
        loop.tick(0.05)
        if goal.status in ("arrived", "contact", "stalled", "blocked"):
            break
    return goal.status


def hand_contact_world(loop: SimLoop, arm: str = ARM) -> np.ndarray:
    """The total force MuJoCo's contacts exert on ``arm``'s hand and fingers (world axes): the reference."""
    m, d = loop.world.model, loop.world.data
    hand = {m.body(f"{arm}_{b}").id for b in ("hand", "finger", "finger_follower")}
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if (b1 in hand) == (b2 in hand):
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        # In the contact frame (normal from geom1 to geom2) the force geom1 exerts on geom2.
        f_world = c.frame.reshape(3, 3).T @ f6[:3]
        total += f_world if b2 in hand else -f_world
    return total


def to_worksite(loop: SimLoop) -> SimLoop:
    """The RMS flies the FTS down to the worksite as procedures/library/rms_to_worksite.toml does, then holds."""
    loop.set_clearance_inhibit(True)  # the hands may touch the worksite; this is about the forces
    loop.set_mode("rms", "auto_sequence")
    ee = loop.snapshot().poses["rms_end_effector"]
    fly_to = loop.set_fly_to(np.array([-8.7, 0.0, 0.15]), np.array(ee[3:]))
    for _ in range(120):
        loop.tick(0.5)
        if fly_to.status == "arrived":
            break
    assert fly_to.status == "arrived"
    loop.set_mode("rms", "hold")
    return loop


@pytest.fixture
def at_worksite(loop: SimLoop) -> SimLoop:
    return to_worksite(loop)


@pytest.fixture
def pressed(at_worksite: SimLoop) -> SimLoop:
    """The left tool pointing down, guarded-moved onto the bare worksite panel until 20 N, holding there."""
    loop = at_worksite
    loop.set_mode(ARM, "auto")
    above = np.array([*PRESS_XY, PANEL_TOP_Z + 0.12])
    assert fly(loop, above) == "arrived"
    loop.tare(ARM)
    status = fly(loop, above - [0.0, 0.0, 0.2], until_contact=10.0, max_speed=0.02)
    assert status == "contact"
    # Then 1.5 cm on into the panel: the press builds through the FTS's servos and the flexible RMS under it (about
    # 2 N/mm together) and stays, the tool short of its goal.
    p = np.array(loop.snapshot().poses[f"{ARM}_tool"][:3])
    loop.set_tool_goal(ARM, p - [0.0, 0.0, 0.015], quat(DOWN), max_speed=0.01)
    loop.tick(4.0)
    return loop


def test_a_tool_pressed_on_the_worksite_reads_the_contact_force_in_the_tool_frame(pressed: SimLoop) -> None:
    loop = pressed
    contact_world = hand_contact_world(loop)
    assert np.linalg.norm(contact_world) > 15.0, "the fingers press on the panel"
    assert contact_world[2] > 0.0, "the panel pushes the hand up"
    w = loop.force.sensing.wrench(ARM)
    r_tool_world = loop.world.data.site_xmat[loop.world.model.site(f"{ARM}_tool").id].reshape(3, 3)
    contact_tool = r_tool_world.T @ contact_world
    assert np.linalg.norm(w[:3] - contact_tool) <= 0.1 * np.linalg.norm(contact_tool)
    # The tool's z points down into the panel: the push back on it is along minus z.
    assert w[2] < -15.0 and abs(w[2]) > 3.0 * max(abs(w[0]), abs(w[1]))
    # MuJoCo's own sensors read the same at rest (the inertia they also carry is nil when nothing moves).
    assert np.linalg.norm(loop.force.sensing.raw()[loop.force.sensing.names.index(ARM)][:3] - w[:3]) < 2.0
    state = loop.snapshot().wrench[ARM]
    assert state["force"] == pytest.approx(tuple(w[:3]), abs=1e-9) and state["level"] == "clear"


def test_tare_zeroes_a_sensor_and_the_offset_before_it(loop: SimLoop) -> None:
    loop.tick(0.2)
    before = loop.force.sensing.wrench(ARM)
    assert np.linalg.norm(before[:3]) > 0.5, "the power-up offset of control.toml reads until tared"
    bias = loop.tare(ARM)
    assert set(bias) == {ARM} and bias[ARM][:3] == pytest.approx(tuple(before[:3]))
    loop.tick(0.2)
    assert np.linalg.norm(loop.force.sensing.wrench(ARM)) < 1e-6
    assert np.linalg.norm(loop.force.sensing.wrench("fts_right")[:3]) > 0.5, "the other sensor is untouched"
    with pytest.raises(UnknownNameError, match="fts_left, fts_right|sensors"):
        loop.tare("left_wrist")


def test_tare_while_pressed_zeroes_the_preload(pressed: SimLoop) -> None:
    """Tared on the press, the sensor reads only what changes from there (the flexible RMS under the FTS still
    settles a little, so the contact itself drifts)."""
    loop = pressed
    assert np.linalg.norm(loop.force.sensing.wrench(ARM)[:3]) > 15.0
    r_tool_world = loop.world.data.site_xmat[loop.world.model.site(f"{ARM}_tool").id].reshape(3, 3)
    loop.tare(ARM)
    at_tare = hand_contact_world(loop)
    loop.tick(0.5)
    change_tool = r_tool_world.T @ (hand_contact_world(loop) - at_tare)
    assert np.linalg.norm(loop.force.sensing.wrench(ARM)[:3] - change_tool) < 0.5


def test_the_guarded_move_stops_within_its_threshold(at_worksite: SimLoop) -> None:
    loop = at_worksite
    loop.set_mode(ARM, "auto")
    above = np.array([*PRESS_XY, PANEL_TOP_Z + 0.12])
    assert fly(loop, above) == "arrived"
    goal = loop.set_tool_goal(ARM, above - [0.0, 0.0, 0.2], quat(DOWN), until_contact=15.0, max_speed=0.02)
    for _ in range(800):
        loop.tick(0.025)
        if goal.status != "flying" and goal.status != "settling":
            break
    assert goal.status == "contact"
    peak = 0.0
    for _ in range(40):  # a second on: the force the stop leaves, however the flexible RMS under it settles
        peak = max(peak, loop.force.guard_force(ARM, goal.force_ref))
        loop.tick(0.025)
    assert peak <= 15.0 * 1.25, f"pressed on to {peak:.1f} N"
    assert hand_contact_world(loop)[2] > 0.0, "and it is on the panel, not short of it"


def test_load_limiting_stops_the_push_backs_off_and_lights_force_limit(pressed: SimLoop) -> None:
    loop = pressed
    s = loop.force.sensing.sensors[ARM]
    r, p = loop.world.data.site_xmat[loop.world.model.site(f"{ARM}_tool").id], loop.snapshot().poses[f"{ARM}_tool"]
    # A plain move 10 cm into the panel: nothing but the load limit stops it.
    goal = loop.set_tool_goal(ARM, np.array(p[:3]) - [0.0, 0.0, 0.1], quat(DOWN), max_speed=0.02)
    peak = 0.0
    lit = False
    for _ in range(200):
        loop.tick(0.05)
        peak = max(peak, float(np.linalg.norm(loop.force.sensing.wrench(ARM)[:3])))
        lit |= any(c.id == f"force_limit/{ARM}" for c in loop.snapshot().cautions)
    assert r is not None
    assert lit, "FORCE LIMIT lit with the sensor named"
    assert goal.status == "contact", "the limit stopped the move"
    assert s.force_limit_n < peak < s.force_overload_n, f"peak {peak:.1f} N"
    now = float(np.linalg.norm(loop.force.sensing.wrench(ARM)[:3]))
    assert now <= loop.force.config.hold_fraction * s.force_limit_n * 1.05, "backed off to the hold level"
    assert loop.snapshot().wrench[ARM]["limiting"] is True
    held = np.array(loop.snapshot().poses[f"{ARM}_tool"][:3])
    loop.tick(2.0)
    assert np.linalg.norm(np.array(loop.snapshot().poses[f"{ARM}_tool"][:3]) - held) < 0.002, "then holds"
    # Taking the push away (a move up) lets go of the limit.
    loop.set_tool_goal(ARM, held + [0.0, 0.0, 0.1], quat(DOWN))
    loop.tick(3.0)
    assert not loop.force.limiter.limiting(ARM)
    assert not any(c.id.startswith("force_limit/") for c in loop.snapshot().cautions)


def test_the_compliant_tool_deflects_by_force_over_stiffness(loop: SimLoop) -> None:
    """A push on the hand, held: with COMPLY on the tool gives way by force / stiffness more than it does with it
    off. Measured in the FTS body frame and against the same push with compliance off: the arm's own servos and the
    flexible RMS under the FTS give way too, in series with the compliance, and that is not the compliance's."""
    stiffness = (200.0, 400.0, 1000.0, 30.0, 30.0, 30.0)
    loop.set_mode(ARM, "cartesian")
    loop.tick(1.0)
    loop.tare(ARM)
    m, d = loop.world.model, loop.world.data
    tool, hand, body = m.site(f"{ARM}_tool").id, m.body(f"{ARM}_hand").id, m.site("fts_body").id

    def in_body() -> np.ndarray:
        r = d.site_xmat[body].reshape(3, 3)
        return r.T @ (d.site_xpos[tool] - d.site_xpos[body])

    def push(f_world: np.ndarray | None, seconds: float) -> None:
        for _ in range(round(seconds / 0.01)):
            if f_world is None:
                d.xfrc_applied[hand] = 0.0
            else:
                d.xfrc_applied[hand, :3] = f_world
                d.xfrc_applied[hand, 3:] = np.cross(d.site_xpos[tool] - d.xipos[hand], f_world)
            loop.tick(0.01)

    r_tool_body = d.site_xmat[body].reshape(3, 3).T @ d.site_xmat[tool].reshape(3, 3)
    for axis, f in ((0, 10.0), (1, -12.0)):
        given = []
        for on in (False, True):
            loop.set_compliance(ARM, on, stiffness=stiffness)
            push(None, 6.0)
            start = in_body()
            f_world = d.site_xmat[tool].reshape(3, 3)[:, axis] * f
            push(f_world, 6.0)  # about five time constants (damping / stiffness 1.5 s, 0.75 s)
            given.append(r_tool_body.T @ (in_body() - start))
        expected = f / stiffness[axis]
        assert given[1][axis] - given[0][axis] == pytest.approx(expected, rel=0.1), (axis, given)
    push(None, 8.0)
    state = loop.snapshot().compliance[ARM]
    assert state["on"] and state["active"] and state["stiffness"] == stiffness
    assert max(abs(x) for x in state["offset"][:3]) < 0.005, "the push gone, the offset returns"


def test_compliance_refuses_bad_gains_and_changes_nothing(loop: SimLoop) -> None:
    before = loop.force.compliance.state(ARM)
    for bad in ((1.0,) * 5, (1.0, 1.0, 1.0, 1.0, 1.0, math.nan), (1.0, 1.0, 1.0, 1.0, 1.0, -2.0)):
        with pytest.raises(OutOfRangeError, match="stiffness"):
            loop.set_compliance(ARM, True, stiffness=bad)
    with pytest.raises(UnknownNameError):
        loop.set_compliance("rms", True)
    assert loop.force.compliance.state(ARM) == before


def test_inertia_is_not_a_load(loop: SimLoop) -> None:
    """The RMS starting and stopping with the FTS on it loads its snare's sensor with the FTS's inertia (MuJoCo's
    own sensor reads it); what the limiter judges has it taken off, so motion alone never trips the limit."""
    loop.set_mode("rms", "single_joint")
    i = loop.world.joint_index["rms_shoulder_pitch"]
    limit = float(loop.servos.rate_limit[i])
    raw_peak = 0.0
    k = loop.force.sensing.names.index("rms")
    for step in range(300):
        loop.hand_input("rms_joint", [limit if step < 150 else 0.0], joint="rms_shoulder_pitch")
        loop.tick(0.02)
        raw_peak = max(raw_peak, float(np.linalg.norm(loop.force.sensing.raw()[k][:3])))
        assert np.linalg.norm(loop.force.sensing.wrench("rms")[:3]) < 1.0
    assert raw_peak > 20.0, "the FTS's inertia does load the snare"
    assert not loop.force.limiter.limiting("rms")


def test_load_limiting_holds_a_joint_move_in_hold_mode_and_backs_off(pressed: SimLoop) -> None:
    """The joint path: an elbow target that drives the pressed tool on into the panel (a position profile, hold
    mode) loses its push at the limit and backs off to the hold level."""
    loop = pressed
    s = loop.force.sensing.sensors[ARM]
    loop.set_mode(ARM, "hold")
    m, d = loop.world.model, loop.world.data
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site(f"{ARM}_tool").id)
    joint = f"{ARM}_elbow_pitch"
    i = loop.world.joint_index[joint]
    down = -1.0 if jacp[2, loop.world.dof_adr[i]] > 0 else 1.0  # the elbow's sense that drives the tool down
    target = float(loop.world.q()[i]) + down * 0.4
    z_start = loop.snapshot().poses[f"{ARM}_tool"][2]
    loop.set_joint_target(joint, target)

    def load(over: str = "limit") -> float:
        """The larger of force and torque as a fraction of their limit (or overload) level."""
        w = loop.force.sensing.wrench(ARM)
        f, t = (s.force_limit_n, s.torque_limit_nm) if over == "limit" else (s.force_overload_n, s.torque_overload_nm)
        return max(float(np.linalg.norm(w[:3])) / f, float(np.linalg.norm(w[3:])) / t)

    peak, peak_overload, lit = 0.0, 0.0, False
    for _ in range(120):
        loop.tick(0.05)
        peak, peak_overload = max(peak, load()), max(peak_overload, load("overload"))
        lit |= any(c.id == f"force_limit/{ARM}" for c in loop.snapshot().cautions)
    assert lit and peak > 0.9 and peak_overload < 1.0, f"peak {peak:.2f} of the limit"
    assert load() <= loop.force.config.hold_fraction * 1.05, "backed off to the hold level"
    # What is left of the elbow's motion once the push is taken off moves the tool along the panel, not into it.
    assert loop.snapshot().poses[f"{ARM}_tool"][2] > z_start - 0.003


def test_direct_drive_only_annunciates(at_worksite: SimLoop) -> None:
    """The RMS in direct drive bypasses the computer (ES-03): driving it down presses the FTS's tool onto the panel
    past the wrist's limit; FORCE LIMIT (or OVERLOAD) lights, and the RMS's own drive is not held back."""
    loop = at_worksite
    loop.set_mode(ARM, "auto")
    above = np.array([*PRESS_XY, PANEL_TOP_Z + 0.04])
    assert fly(loop, above) == "arrived"
    loop.set_mode(ARM, "hold")
    loop.tare("rms")
    loop.set_mode("rms", "direct_drive")
    i = loop.world.joint_index["rms_shoulder_pitch"]
    m, d = loop.world.model, loop.world.data
    jacp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, None, m.site(f"{ARM}_tool").id)
    sign = -1.0 if jacp[2, loop.world.dof_adr[i]] > 0 else 1.0
    seen = set()
    rates = []
    for _ in range(150):
        loop.hand_input("rms_joint", [sign], joint="rms_shoulder_pitch")
        loop.tick(0.02)
        seen |= {c.id for c in loop.snapshot().cautions}
        rates.append(abs(float(loop.servos.setpoint_rate[i])))
    assert f"force_limit/{ARM}" in seen or f"force_overload/{ARM}" in seen
    assert "drive_bypass/rms" in seen or any(c.startswith("drive_bypass") for c in seen)
    assert min(rates[-20:]) > 0.0, "direct drive is not held back by the limiter"


def test_the_hand_controllers_pushing_on_past_the_limit_lose_the_push(at_worksite: SimLoop) -> None:
    """The resolved-rate path: the THC held forward (tool frame: down onto the panel) presses the tool on until
    the limit, which takes that part of the command off and backs off; pulling back lets go of it."""
    loop = at_worksite
    s = loop.force.sensing.sensors[ARM]
    loop.set_mode(ARM, "auto")
    assert fly(loop, np.array([*PRESS_XY, PANEL_TOP_Z + 0.06])) == "arrived"
    loop.tare(ARM)
    loop.set_mode(ARM, "cartesian")
    loop.set_hand_controller(arm=ARM, frame="tool", scale="vernier")
    peak, lit = 0.0, False
    for _ in range(600):
        loop.hand_input("thc", np.array([0.0, 0.0, 1.0]))
        loop.hand_input("rhc", np.zeros(3))
        loop.tick(0.02)
        w = loop.force.sensing.wrench(ARM)
        peak = max(peak, float(np.linalg.norm(w[:3])) / s.force_limit_n,
                   float(np.linalg.norm(w[3:])) / s.torque_limit_nm)
        lit |= any(c.id == f"force_limit/{ARM}" for c in loop.snapshot().cautions)
    w = loop.force.sensing.wrench(ARM)
    assert lit and 0.9 < peak, f"peak {peak:.2f} of the limit"
    assert float(np.linalg.norm(w[:3])) < s.force_overload_n and float(np.linalg.norm(w[3:])) < s.torque_overload_nm
    assert hand_contact_world(loop)[2] > 0.0 and loop.force.limiter.limiting(ARM)
    # Pulled back: the commanded pose the THC drove into the panel before the limit first comes back up through
    # the servos' stand-off, then the tool leaves the panel.
    for _ in range(500):
        loop.hand_input("thc", np.array([0.0, 0.0, -1.0]))
        loop.hand_input("rhc", np.zeros(3))
        loop.tick(0.02)
    assert not loop.force.limiter.limiting(ARM)
    assert np.linalg.norm(hand_contact_world(loop)) < 1e-6, "off the panel"


def test_a_tool_move_can_be_compliant_for_itself_alone(at_worksite: SimLoop) -> None:
    """``move_tool`` ``comply``: the tool is compliant while that move flies (it gives way to a push) and not
    after; the arm's own COMPLY switch stays off."""
    loop = at_worksite
    loop.set_mode(ARM, "auto")
    m, d = loop.world.model, loop.world.data
    tool, hand = m.site(f"{ARM}_tool").id, m.body(f"{ARM}_hand").id
    p = np.array([*PRESS_XY, PANEL_TOP_Z + 0.15])
    assert fly(loop, p) == "arrived"
    loop.tare(ARM)
    goal = loop.set_tool_goal(ARM, p + [0.0, 0.0, 0.05], quat(DOWN), max_speed=0.005,
                              comply=((100.0, 100.0, 5000.0, 20.0, 20.0, 20.0),
                                      (100.0, 100.0, 2500.0, 10.0, 10.0, 10.0)))
    state = loop.snapshot().compliance[ARM]
    assert state["active"] and not state["on"] and state["stiffness"][0] == 100.0
    push = np.array([0.0, 5.0, 0.0])
    for _ in range(round(4.0 / 0.01)):
        d.xfrc_applied[hand, :3] = push
        d.xfrc_applied[hand, 3:] = np.cross(d.site_xpos[tool] - d.xipos[hand], push)
        loop.tick(0.01)
    offset = loop.snapshot().compliance[ARM]["offset"]
    r_tool = d.site_xmat[tool].reshape(3, 3)
    assert (r_tool @ np.array(offset[:3]))[1] > 0.02, "the push moved the commanded pose (5 N at 100 N/m: 5 cm)"
    d.xfrc_applied[hand] = 0.0
    for _ in range(600):
        loop.tick(0.05)
        if goal.status == "arrived":
            break
    assert goal.status == "arrived"
    state = loop.snapshot().compliance[ARM]
    assert not state["active"] and state["offset"] == (0.0,) * 6
