"""The sim core: stepping, servos at their primitive periods, joint targets, emergency stop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.sim import EstopActiveError, OutOfRangeError, SimLoop, UnknownNameError
from server.sim.exceptions import ModeUnavailableError

RMS_JOINTS = ("rms_shoulder_yaw", "rms_shoulder_pitch", "rms_elbow_pitch", "rms_wrist_pitch", "rms_wrist_yaw",
              "rms_wrist_roll")


@pytest.fixture(scope="module")
def fresh_loop():
    loop = SimLoop()
    yield lambda: (loop.world.reset(), SimLoop(loop.world))[1]


def q_of(loop: SimLoop, joint: str) -> float:
    return float(loop.world.data.qpos[loop.world.joint(joint).qpos_adr])


def test_starts_in_hold_at_home_with_a_2ms_step(fresh_loop) -> None:
    loop = fresh_loop()
    assert loop.world.dt == pytest.approx(0.002)
    assert loop.modes == {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
    assert not loop.estop
    q0 = loop.world.q()
    loop.tick(1.0)
    assert np.max(np.abs(loop.world.q() - q0)) < math.radians(0.2)  # holds its pose


def test_every_architecture_joint_is_actuated(fresh_loop) -> None:
    names = {j.name for j in fresh_loop().world.joints}
    arm = ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch", "forearm_roll", "wrist_pitch",
           "wrist_yaw")
    expected = set(RMS_JOINTS) | {f"fts_{s}_{j}" for s in ("left", "right") for j in arm}
    expected |= {"fts_left_gripper", "fts_right_gripper", "fts_head_pan", "fts_head_tilt"}
    assert expected <= names


def test_tick_runs_whole_physics_steps_and_carries_the_remainder(fresh_loop) -> None:
    loop = fresh_loop()
    t0 = loop.sim_time
    for _ in range(10):
        loop.tick(0.003)  # 1.5 steps each
    assert loop.sim_time - t0 == pytest.approx(0.030, abs=1e-9)
    with pytest.raises(OutOfRangeError):
        loop.tick(-0.01)
    with pytest.raises(OutOfRangeError):
        loop.tick(math.nan)


def test_rms_setpoints_change_only_every_80ms_and_fts_every_25ms(fresh_loop) -> None:
    loop = fresh_loop()
    w = loop.world
    rms = w.joint("rms_shoulder_yaw")
    fts = w.joint("fts_left_elbow_pitch")
    loop.set_joint_target(rms.name, q_of(loop, rms.name) + 0.2)
    loop.set_joint_target(fts.name, q_of(loop, fts.name) + 0.2 if fts.upper > q_of(loop, fts.name) + 0.2
                          else q_of(loop, fts.name) - 0.2)
    changes: dict[str, list[float]] = {rms.name: [], fts.name: []}
    last = {n: float(w.data.ctrl[w.joint(n).actuator_id]) for n in changes}
    for _ in range(400):  # 0.8 s in 2 ms ticks
        loop.tick(0.002)
        for n, times in changes.items():
            c = float(w.data.ctrl[w.joint(n).actuator_id])
            if c != last[n]:
                times.append(loop.sim_time)
                last[n] = c
    rms_gaps = np.diff(changes[rms.name])
    fts_gaps = np.diff(changes[fts.name])
    assert np.allclose(rms_gaps, 0.080, atol=1e-6)  # seed SS-06
    assert np.mean(fts_gaps) == pytest.approx(0.025, abs=0.001)  # seed JL-11
    assert set(np.round(fts_gaps, 3)) <= {0.024, 0.026}


@pytest.mark.parametrize(("joint", "move"), [("fts_right_elbow_pitch", 0.3), ("rms_shoulder_pitch", 0.1)])
def test_joint_target_slews_at_the_rate_limit_and_arrives(fresh_loop, joint: str, move: float) -> None:
    loop = fresh_loop()
    j = loop.world.joint(joint)
    start = q_of(loop, j.name)
    goal = start + move if start + move < j.upper else start - move
    others = {n.name: q_of(loop, n.name) for n in loop.world.joints if n.name != j.name}
    loop.set_joint_target(j.name, goal)
    seconds = abs(goal - start) / j.control.rate_limit
    ramp = next(rc.ramp_time_s for rc in loop.world.controls.values() if j.control in rc.joints)
    peak_rate, overshoot = 0.0, 0.0
    for _ in range(int((seconds + ramp + 2.0) / 0.01)):
        loop.tick(0.01)
        peak_rate = max(peak_rate, abs(float(loop.world.data.qvel[j.dof_adr])))
        overshoot = max(overshoot, (q_of(loop, j.name) - goal) * np.sign(goal - start))
    assert q_of(loop, j.name) == pytest.approx(goal, abs=math.radians(0.1))
    assert peak_rate <= 1.15 * j.control.rate_limit
    assert overshoot < math.radians(0.1)
    moved = {n: abs(q_of(loop, n) - q) for n, q in others.items()}
    assert max(moved.values()) < math.radians(0.5), max(moved, key=moved.get)


@pytest.mark.parametrize(
    ("joint", "q", "error", "fragment"),
    [
        ("rms_knee", 0.0, UnknownNameError, "unknown joint 'rms_knee'"),
        ("rms_elbow_pitch", math.nan, OutOfRangeError, "finite"),
        ("rms_elbow_pitch", math.inf, OutOfRangeError, "finite"),
        ("rms_elbow_pitch", 10.0, OutOfRangeError, "outside its limits"),
    ],
)
def test_bad_targets_raise_and_change_nothing(fresh_loop, joint: str, q: float, error: type, fragment: str) -> None:
    loop = fresh_loop()
    before = loop.servos.target.copy()
    with pytest.raises(error, match=fragment):
        loop.set_joint_target(joint, q)
    assert np.array_equal(loop.servos.target, before)


def test_emergency_stop_brakes_every_joint_until_reset(fresh_loop) -> None:
    loop = fresh_loop()
    j = loop.world.joint("rms_shoulder_yaw")
    loop.set_joint_target(j.name, q_of(loop, j.name) + 0.3)
    loop.tick(1.0)
    assert abs(float(loop.world.data.qvel[j.dof_adr])) > 0.2 * j.control.rate_limit  # moving
    stopped_at = q_of(loop, j.name)
    loop.emergency_stop()
    assert loop.estop and all(m == "hold" for m in loop.modes.values())
    loop.tick(3.0)  # the RMS carries the 450 kg FTS: braking is torque-limited
    braked_at, setpoint = loop.world.q(), loop.servos.setpoint.copy()
    loop.tick(1.0)
    rms = loop.rate_modes.rms_index
    assert loop.servos.braked[rms].all()
    assert np.max(np.abs(loop.world.qd()[rms])) < 1e-3
    assert np.max(np.abs(loop.world.q()[rms] - braked_at[rms])) < math.radians(0.05)
    # The FTS's joints have no brakes: their setpoints stay latched, and the joints stay within their position
    # servos' give to the ringing RMS under them (its booms ring on the brakes for many seconds; ~0.4 deg at the
    # soft upper-arm roll), instead of walking off with it as setpoints that follow a shaken joint would.
    assert np.array_equal(loop.servos.setpoint, setpoint)
    fts = np.setdiff1d(np.arange(len(setpoint)), rms)
    assert np.max(np.abs(loop.world.q() - setpoint)[fts]) < math.radians(1.0)
    assert abs(braked_at[loop.world.joint_index[j.name]] - stopped_at) < math.radians(2.0)
    with pytest.raises(EstopActiveError, match="reset"):
        loop.set_joint_target(j.name, 0.0)
    assert loop.snapshot().cautions[0].id == "estop"
    loop.reset()
    assert not loop.estop
    loop.set_joint_target(j.name, q_of(loop, j.name) + 0.01)


def test_a_joint_driven_to_its_limit_raises_a_warning(fresh_loop) -> None:
    loop = fresh_loop()
    j = loop.world.joint("fts_left_wrist_pitch")
    loop.set_joint_target(j.name, j.upper)
    loop.tick((j.upper - q_of(loop, j.name)) / j.control.rate_limit + 1.5)
    ids = {c.id: c.level for c in loop.snapshot().cautions}
    assert ids.get(f"joint_at_limit/{j.name}") == "warning"
    assert f"joint_near_limit/{j.name}" not in ids  # one legend per joint, the worse one


def test_loaded_rms_rate_limits_are_lower_and_enforced(fresh_loop) -> None:
    loop = fresh_loop()
    j = loop.world.joint("rms_wrist_roll")
    i = loop.world.joint_index[j.name]
    assert j.control.rate_limit_loaded is not None and j.control.rate_limit_loaded < j.control.rate_limit
    loop.set_mode("rms", "orbiter_loaded")
    loop.set_joint_target(j.name, q_of(loop, j.name) + 0.2)
    peak = 0.0
    for _ in range(400):
        loop.tick(0.01)
        peak = max(peak, abs(float(loop.world.data.qvel[j.dof_adr])))
    assert peak <= 1.15 * j.control.rate_limit_loaded
    assert abs(loop.servos.setpoint_rate[i]) <= j.control.rate_limit_loaded + 1e-12
    loop.set_mode("rms", "orbiter_unloaded")
    assert loop.servos.rate_limit[i] == j.control.rate_limit


def test_a_mode_change_is_bumpless_and_refusals_change_nothing(fresh_loop) -> None:
    loop = fresh_loop()
    j = loop.world.joint("rms_shoulder_yaw")
    i = loop.world.joint_index[j.name]
    loop.set_joint_target(j.name, q_of(loop, j.name) + 0.2)
    loop.tick(3.0)
    loop.set_mode("rms", "orbiter_unloaded")
    assert loop.servos.target[i] == loop.servos.setpoint[i]  # stops where the setpoint is, no jump
    before = (dict(loop.modes), loop.servos.target.copy())
    for arm, mode, error in (("fts_left", "flying", UnknownNameError), ("rms", "teleop", UnknownNameError),
                             ("arm3", "hold", UnknownNameError)):
        with pytest.raises(error):
            loop.set_mode(arm, mode)
    assert loop.modes == before[0] and np.array_equal(loop.servos.target, before[1])
    loop.set_mode("rms", "orbiter_loaded")
    loop.emergency_stop()
    assert loop.modes["rms"] == "hold" and loop.servos.rate_limit[i] == j.control.rate_limit
    with pytest.raises(EstopActiveError):
        loop.set_mode("rms", "orbiter_unloaded")


def test_a_mode_without_a_controller_is_refused_with_the_reason(monkeypatch) -> None:  # noqa: ANN001
    import server.sim.loop as loop_module

    monkeypatch.setitem(loop_module.AVAILABLE, "fts_left", ("hold", "teleop"))
    loop = SimLoop()
    with pytest.raises(ModeUnavailableError, match="not available in this version; available: hold, teleop"):
        loop.set_mode("fts_left", "auto")
    assert loop.modes["fts_left"] == "hold"


def test_restore_mode_enters_a_reported_mode_from_the_setpoints_even_in_estop(fresh_loop) -> None:
    """What a re-synchronising predictor needs: the mode telemetry reports, without set_mode's refusals."""
    loop = fresh_loop()
    idx = loop.world.joint_index["fts_left_elbow_pitch"]
    home = float(loop.world.q()[idx])  # the world starts at the stow pose (the home keyframe)
    loop.servos.setpoint[idx] += 0.2  # the arm is away from stow, as a seeded plant may be
    loop.servos.target[:] = loop.servos.setpoint
    loop.emergency_stop()
    loop.restore_mode("fts_left", "stow")
    assert loop.modes["fts_left"] == "stow"
    assert loop.servos.target[idx] == pytest.approx(home), "stow drives the arm to its stow pose"
    rms = loop.servos.group_index["rms"]
    loop.restore_mode("rms", "orbiter_loaded")
    assert loop.modes["rms"] == "orbiter_loaded"
    assert np.all(loop.servos.rate_limit[rms] == loop.servos.rate_limit_loaded[rms])
    loop.restore_mode("rms", "hold")
    assert np.all(loop.servos.rate_limit[rms] == loop.servos.rate_limit_unloaded[rms])
    loop.restore_mode("fts_right", "teleop")
    assert loop.teleop["fts_right"].frozen, "the first unfrozen master sample re-indexes: no jump"
    with pytest.raises(UnknownNameError, match="no mode"):
        loop.restore_mode("rms", "teleop")
    with pytest.raises(UnknownNameError, match="unknown arm"):
        loop.restore_mode("ssrms", "hold")
