"""Rate-commanded modes (issue 4 items 2, 3, 5, 7): FTS Cartesian control through mink IK, RMS resolved
rates in its frames, loaded limits, singularities, single-joint and contingency drive, fly-to, and the
stale-input hold."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.exceptions import EstopActiveError, ModeUnavailableError, OutOfRangeError, UnknownNameError
from server.sim.rate_modes import FLY_TO_TOLERANCE, RMS_JOINTS


def site_pose(loop: SimLoop, site: str) -> tuple[np.ndarray, np.ndarray]:
    d = loop.world.data
    return d.site(site).xmat.reshape(3, 3).copy(), d.site(site).xpos.copy()


def camera_axes(loop: SimLoop, camera: str) -> np.ndarray:
    """World-from-hand-controller axes of a camera frame: x into the picture, y left, z up."""
    r = loop.world.data.cam(camera).xmat.reshape(3, 3)
    return np.column_stack([-r[:, 2], -r[:, 0], r[:, 1]])


def fly(loop: SimLoop, seconds: float, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), dt: float = 0.02,
        record: str | None = None) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Streams constant deflections every dt; records (t, R, p) of a site if asked."""
    out = []
    for _ in range(int(round(seconds / dt))):
        loop.hand_input("thc", np.asarray(v, float))
        loop.hand_input("rhc", np.asarray(w, float))
        loop.tick(dt)
        if record:
            out.append((loop.sim_time, *site_pose(loop, record)))
    return out


def velocity(trace, start: float, frame=None) -> np.ndarray:
    """Mean velocity of the recorded site after ``start``, optionally in another frame's axes."""
    sel = [s for s in trace if s[0] >= start]
    (t0, _, p0), (t1, _, p1) = sel[0], sel[-1]
    v = (p1 - p0) / (t1 - t0)
    return v if frame is None else frame.T @ v


def rms_q(loop: SimLoop) -> np.ndarray:
    return loop.world.q()[loop.rate_modes.rms_index]


@pytest.mark.parametrize("frame", ["body", "tool", "camera"])
def test_a_cartesian_rate_of_5_cm_s_gives_that_tool_velocity_without_cross_axis_drift(loop: SimLoop,
                                                                                      frame: str) -> None:
    loop.set_mode("fts_left", "cartesian")
    loop.set_hand_controller(frame=frame, camera="fts_head" if frame == "camera" else None)
    assert loop.rate_modes.hc.arm == "fts_left", "entering cartesian makes the arm the hand controllers'"
    if frame == "body":
        axes = site_pose(loop, "fts_body")[0]
    elif frame == "tool":
        axes = site_pose(loop, "fts_left_tool")[0]
    else:
        axes = camera_axes(loop, "fts_head")
    deflection = 0.05 / loop.rate_modes.fts.max_linear  # 5 cm/s at coarse scale
    axis = np.array([0.0, 0.0, 1.0]) if frame == "tool" else np.array([1.0, 0.0, 0.0])
    # The body and camera barely move while the left arm does; the tool frame is held by the IK
    # (no rotation commanded), so the axes at entry are the axes throughout.
    trace = fly(loop, 2.5, v=deflection * axis, record="fts_left_tool")
    v = velocity(trace, 1.0, axes)
    along = float(v @ axis)
    cross = float(np.linalg.norm(v - along * axis))
    assert along == pytest.approx(0.05, rel=0.10)
    assert cross < 0.05 * 0.05, f"cross-axis drift {cross * 1000:.2f} mm/s"


def test_a_rotational_rate_turns_the_tool_about_the_axis_and_keeps_its_point(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")
    loop.set_hand_controller(frame="tool")
    r0, p0 = site_pose(loop, "fts_left_tool")
    wmax = loop.rate_modes.fts.max_angular
    trace = fly(loop, 2.0, w=(0.0, 0.0, 0.4), record="fts_left_tool")
    (t0, ra, _), (t1, rb, p1) = [s for s in trace if s[0] >= 1.0][0], trace[-1]
    rel = ra.T @ rb  # rotation over the window, in tool axes
    vec = np.empty(3)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, rel.reshape(9))
    mujoco.mju_quat2Vel(vec, quat, t1 - t0)
    assert vec[2] == pytest.approx(0.4 * wmax, rel=0.10)
    assert np.linalg.norm(vec[:2]) < 0.05 * 0.4 * wmax
    assert np.linalg.norm(p1 - p0) < 0.005, "a pure rotation turns the tool about its own point"


def test_cartesian_moves_only_its_arm(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")
    q0 = loop.servos.setpoint.copy()
    fly(loop, 1.0, v=(0.5, 0.2, -0.3), w=(0.1, 0.0, 0.2))
    moved = np.flatnonzero(np.abs(loop.servos.setpoint - q0) > 1e-9)
    names = {loop.world.joints[i].name for i in moved}
    assert names and all(n.startswith("fts_left_") and not n.endswith("gripper") for n in names), names


def test_deadband_and_vernier_scale_the_command(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")
    loop.set_hand_controller(frame="body")
    body = site_pose(loop, "fts_body")[0]
    small = 0.5 * loop.rate_modes.fts.deadband
    _, p0 = site_pose(loop, "fts_left_tool")
    fly(loop, 1.0, v=(small, 0.0, 0.0))
    assert np.linalg.norm(site_pose(loop, "fts_left_tool")[1] - p0) < 2e-4, "inside the deadband: at rest"
    loop.set_hand_controller(scale="vernier")
    trace = fly(loop, 2.0, v=(1.0, 0.0, 0.0), record="fts_left_tool")
    v = velocity(trace, 1.0, body)
    assert v[0] == pytest.approx(loop.rate_modes.fts.max_linear * loop.rate_modes.fts.vernier, rel=0.10)


def test_entering_cartesian_is_bumpless_and_releasing_stops_the_arm(loop: SimLoop) -> None:
    _, p0 = site_pose(loop, "fts_left_tool")
    q0 = loop.servos.setpoint.copy()
    loop.set_mode("fts_left", "cartesian")
    fly(loop, 1.0)
    assert np.max(np.abs(loop.servos.setpoint - q0)) < 1e-4
    assert np.linalg.norm(site_pose(loop, "fts_left_tool")[1] - p0) < 1e-3
    fly(loop, 1.5, v=(0.0, 1.0, 0.0))
    fly(loop, 0.5)  # released: the shaped twist ramps down within ramp_time_s
    assert np.max(np.abs(loop.servos.setpoint_rate)) < 1e-6, "the setpoints have stopped"
    fly(loop, 1.0)  # the overdamped servos close their lag

    def tool_in_base() -> np.ndarray:
        # The FTS holds its tool in its own base frame (its resolver's): the flexible RMS under it sways 1.6 mm
        # in this second from the arm's own reaction, which the FTS neither senses nor commands.
        r_body, p_body = site_pose(loop, "fts_body")
        return r_body.T @ (site_pose(loop, "fts_left_tool")[1] - p_body)

    p_stop = tool_in_base()
    fly(loop, 1.0)
    assert np.linalg.norm(tool_in_base() - p_stop) < 1e-3, "released, it stays stopped"


def test_a_stale_hand_controller_holds_the_arm_and_raises_a_caution(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")
    fly(loop, 1.0, v=(0.0, 0.0, 1.0))
    assert np.max(np.abs(loop.servos.setpoint_rate)) > 0.01
    stale = loop.rate_modes.fts.stale_after_s
    loop.tick(stale + 0.1)  # the stream stops while deflected
    loop.tick(0.5)
    ids = {c.id for c in loop.snapshot().cautions}
    assert {"input_stale/thc", "input_stale/rhc"} <= ids
    assert np.max(np.abs(loop.servos.setpoint_rate)) < 1e-6, "the arm holds"
    fly(loop, 0.1)
    assert not any(c.id.startswith("input_stale/") for c in loop.snapshot().cautions), "a live stream clears it"


def test_a_hand_controller_never_heard_from_is_at_rest_not_stale(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")
    loop.tick(1.0)
    assert not any(c.id.startswith("input_stale/") for c in loop.snapshot().cautions)


def test_the_rms_translates_in_orbiter_axes_and_holds_the_other_arms(loop: SimLoop) -> None:
    loop.set_mode("fts_left", "cartesian")  # resolving, but not flown: holds its tool in the FTS body frame
    loop.set_mode("rms", "orbiter_unloaded")
    assert loop.rate_modes.hc.arm == "rms"
    r_body0, p_body0 = site_pose(loop, "fts_body")
    tool0 = r_body0.T @ (site_pose(loop, "fts_left_tool")[1] - p_body0)
    vmax = loop.rate_modes.rms.max_linear
    trace = fly(loop, 8.0, v=(0.0, 0.0, 0.1 / vmax), record="rms_end_effector")
    v = velocity(trace, 4.0)
    assert v[2] == pytest.approx(0.1, rel=0.10)
    assert np.linalg.norm(v[:2]) < 0.05 * 0.1
    r_body, p_body = site_pose(loop, "fts_body")
    tool = r_body.T @ (site_pose(loop, "fts_left_tool")[1] - p_body)
    assert np.linalg.norm(tool - tool0) < 0.005, "the Cartesian-holding FTS arm rides along with the RMS"


def test_rms_end_effector_mode_resolves_in_end_effector_axes(loop: SimLoop) -> None:
    loop.set_mode("rms", "end_effector")
    r_ee, _ = site_pose(loop, "rms_end_effector")
    vmax = loop.rate_modes.rms.max_linear
    trace = fly(loop, 8.0, v=(0.1 / vmax, 0.0, 0.0), record="rms_end_effector")
    v = velocity(trace, 4.0, r_ee)
    assert v[0] == pytest.approx(0.1, rel=0.10) and np.linalg.norm(v[1:]) < 0.005


def test_loaded_limits_are_below_unloaded_and_enforced(loop: SimLoop) -> None:
    rm = loop.rate_modes
    assert rm.loaded_rates[0] < rm.rms.max_linear and rm.loaded_rates[1] < rm.rms.max_angular
    idx = rm.rms_index
    assert np.all(loop.servos.rate_limit_loaded[idx] < loop.servos.rate_limit_unloaded[idx])
    loop.set_mode("rms", "orbiter_loaded")
    assert np.allclose(loop.servos.rate_limit[idx], loop.servos.rate_limit_loaded[idx])
    peak_joint = 0.0
    trace = []
    for _ in range(8):
        trace += fly(loop, 1.0, v=(1.0, 1.0, 1.0), w=(1.0, 0.0, 0.0), record="rms_end_effector")
        peak_joint = max(peak_joint, float(np.max(np.abs(loop.servos.setpoint_rate[idx])
                                                  / loop.servos.rate_limit_loaded[idx])))
    assert peak_joint <= 1.0 + 1e-9
    speed = np.linalg.norm(velocity(trace, 4.0))
    assert speed <= rm.loaded_rates[0] * 1.05, f"{speed:.3f} m/s over the loaded {rm.loaded_rates[0]:.3f}"
    assert speed > 0.2 * rm.loaded_rates[0], "and it does move"


def test_a_straight_elbow_gives_no_runaway_rates_and_the_arm_backs_out(loop: SimLoop) -> None:
    # Straight out carries the FTS toward structure: the clearance rules would slow it short of the singularity this
    # is about.
    loop.set_clearance_inhibit(True)
    loop.set_mode("rms", "orbiter_unloaded")
    d, m = loop.world.data, loop.world.model
    shoulder = d.xpos[m.body("rms_shoulder_yaw_link").id].copy()
    idx = loop.rate_modes.rms_index
    limit = loop.servos.rate_limit[idx]
    peak = 0.0

    def outward() -> np.ndarray:
        r = d.site("rms_end_effector").xpos - shoulder
        return r / np.linalg.norm(r)

    for _ in range(45 * 5):  # 45 s pushing straight out: the elbow straightens and stays there
        fly(loop, 0.2, v=outward())
        peak = max(peak, float(np.max(np.abs(loop.servos.setpoint_rate[idx]) / limit)))
    assert abs(loop.world.q()[loop.world.joint_index["rms_elbow_pitch"]]) < 0.02, "elbow straight"
    assert peak <= 1.0 + 1e-9 and np.all(np.isfinite(loop.world.q()))
    assert "singularity/rms" in {c.id for c in loop.snapshot().cautions}
    at_singularity = []
    for _ in range(20):
        fly(loop, 0.2, v=outward())
        at_singularity.append(np.max(np.abs(loop.servos.setpoint_rate[idx]) / limit))
    assert max(at_singularity) < 0.05, "at the singularity the push gives no rate chatter"
    reach = np.linalg.norm(d.site("rms_end_effector").xpos - shoulder)
    for _ in range(40):
        fly(loop, 0.2, v=-outward())
    assert np.linalg.norm(d.site("rms_end_effector").xpos - shoulder) < reach - 0.05, "it backs out"


def test_single_joint_moves_only_the_selected_joint(loop: SimLoop) -> None:
    loop.set_mode("rms", "single_joint")
    q0 = loop.world.q()
    elbow = loop.world.joint_index["rms_elbow_pitch"]
    for _ in range(200):
        loop.hand_input("rms_joint", [0.02], joint="rms_elbow_pitch")
        loop.tick(0.02)
    dq = loop.world.q() - q0
    assert dq[elbow] == pytest.approx(0.02 * 4.0, rel=0.25)
    others = [i for i in loop.rate_modes.rms_index if i != elbow]
    assert np.max(np.abs(dq[others])) < 1e-3, "only the selected joint moves"
    assert loop.servos.setpoint_rate[elbow] == pytest.approx(0.02)


def test_single_joint_input_is_checked(loop: SimLoop) -> None:
    for joint, rate, error in (("fts_left_elbow_pitch", 0.1, UnknownNameError), ("rms_elbow", 0.1, UnknownNameError),
                               ("rms_elbow_pitch", math.nan, OutOfRangeError)):
        with pytest.raises(error):
            loop.hand_input("rms_joint", [rate], joint=joint)
    with pytest.raises(OutOfRangeError, match=r"\[-1, 1\]"):
        loop.hand_input("thc", np.array([1.5, 0.0, 0.0]))
    with pytest.raises(UnknownNameError):
        loop.hand_input("joystick", np.zeros(3))
    assert loop.rate_modes.inputs["rms_joint"].value is None, "a refused sample changes nothing"


@pytest.mark.parametrize("mode", ["direct_drive", "backup_drive"])
def test_contingency_drive_runs_one_joint_at_its_fixed_rate(loop: SimLoop, mode: str) -> None:
    loop.set_mode("rms", mode)
    yaw = loop.world.joint_index["rms_shoulder_yaw"]
    fraction = getattr(loop.rate_modes, f"{mode}_fraction")
    loop.hand_input("rms_joint", [-1e-3], joint="rms_shoulder_yaw")
    loop.tick(0.1)
    expected = -fraction * loop.servos.rate_limit_unloaded[yaw]
    assert loop.servos.setpoint_rate[yaw] == pytest.approx(expected), "fixed rate, no acceleration ramp"
    assert f"drive_bypass/{mode}" in {c.id for c in loop.snapshot().cautions}


def test_joint_drive_holds_on_a_stale_stream(loop: SimLoop) -> None:
    loop.set_mode("rms", "single_joint")
    loop.hand_input("rms_joint", [0.02], joint="rms_wrist_roll")
    loop.tick(0.1)
    loop.tick(0.5)
    assert "input_stale/rms_joint" in {c.id for c in loop.snapshot().cautions}
    loop.tick(loop.world.controls["spar_srms"].ramp_time_s)
    assert loop.servos.setpoint_rate[loop.world.joint_index["rms_wrist_roll"]] == 0.0


def test_fly_to_arrives_within_the_rms_tip_accuracy(loop: SimLoop) -> None:
    loop.set_mode("rms", "auto_sequence")
    r0, p0 = site_pose(loop, "rms_end_effector")
    target_p = p0 + np.array([0.8, -0.5, 0.6])
    turn = np.empty(4)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), math.radians(8.0))
    q0 = np.empty(4)
    mujoco.mju_mat2Quat(q0, r0.reshape(9))
    target_q = np.empty(4)
    mujoco.mju_mulQuat(target_q, turn, q0)
    loop.set_fly_to(target_p, target_q)
    idx = loop.rate_modes.rms_index
    for _ in range(60):
        loop.tick(1.0)
        assert np.max(np.abs(loop.servos.setpoint_rate[idx]) / loop.servos.rate_limit[idx]) <= 1.0 + 1e-9
        if loop.snapshot().fly_to["status"] == "arrived":
            break
    assert loop.snapshot().fly_to["status"] == "arrived"
    r, p = site_pose(loop, "rms_end_effector")
    target_r = np.empty(9)
    mujoco.mju_quat2Mat(target_r, target_q)
    err_r = np.empty(3)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target_r.reshape(3, 3) @ r.T).reshape(9))
    mujoco.mju_quat2Vel(err_r, quat, 1.0)
    assert np.linalg.norm(p - target_p) < FLY_TO_TOLERANCE[0]
    assert np.linalg.norm(err_r) < FLY_TO_TOLERANCE[1]


def test_fly_to_is_refused_outside_auto_sequence_and_for_bad_targets(loop: SimLoop) -> None:
    _, p = site_pose(loop, "rms_end_effector")
    with pytest.raises(ModeUnavailableError, match="auto_sequence"):
        loop.set_fly_to(p, np.array([1.0, 0.0, 0.0, 0.0]))
    loop.set_mode("rms", "auto_sequence")
    for pos, quat, fragment in ((p, [1.0, 0.0, 0.0, math.nan], "finite"), (p, [2.0, 0.0, 0.0, 0.0], "unit"),
                                (p + [0.0, 0.0, 40.0], [1.0, 0.0, 0.0, 0.0], "beyond")):
        with pytest.raises(OutOfRangeError, match=fragment):
            loop.set_fly_to(np.asarray(pos), np.asarray(quat))
    assert loop.snapshot().fly_to is None
    loop.emergency_stop()
    with pytest.raises(EstopActiveError):
        loop.set_fly_to(p, np.array([1.0, 0.0, 0.0, 0.0]))


def test_hand_controller_settings_are_checked_and_reported(loop: SimLoop) -> None:
    for kwargs, error in (({"arm": "left"}, UnknownNameError), ({"frame": "world"}, UnknownNameError),
                          ({"scale": "fine"}, UnknownNameError), ({"frame": "camera"}, OutOfRangeError),
                          ({"frame": "camera", "camera": "nope"}, UnknownNameError)):
        with pytest.raises(error):
            loop.set_hand_controller(**kwargs)
    assert loop.snapshot().hc == {"arm": "rms", "frame": "tool", "camera": None, "scale": "coarse"}
    loop.set_hand_controller(arm="fts_right", frame="camera", camera="rms_elbow", scale="vernier")
    assert loop.snapshot().hc == {"arm": "fts_right", "frame": "camera", "camera": "rms_elbow", "scale": "vernier"}
    loop.set_mode("fts_right", "cartesian")
    r_hc = loop.snapshot().poses["hc_frame"]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, camera_axes(loop, "rms_elbow").reshape(9))
    assert abs(float(np.dot(quat, r_hc[3:]))) == pytest.approx(1.0, abs=1e-6), "hc_frame has the camera's axes"
    np.testing.assert_allclose(r_hc[:3], loop.world.data.site("fts_right_tool").xpos)


def test_stow_drives_the_arm_to_its_stow_pose(loop: SimLoop) -> None:
    stow = loop.world.q()[loop._arm_joints["fts_right"]]
    loop.set_mode("fts_right", "cartesian")
    fly(loop, 2.0, v=(0.0, 1.0, 0.0))
    assert np.max(np.abs(loop.world.q()[loop._arm_joints["fts_right"]] - stow)) > 0.05
    loop.set_mode("fts_right", "stow")
    loop.tick(4.0)
    assert np.max(np.abs(loop.world.q()[loop._arm_joints["fts_right"]] - stow)) < math.radians(0.5)


def test_estop_in_a_rate_mode_holds_everything(loop: SimLoop) -> None:
    loop.set_mode("rms", "orbiter_unloaded")
    fly(loop, 2.0, v=(0.0, 0.0, 1.0))
    loop.emergency_stop()
    assert loop.modes["rms"] == "hold"
    fly(loop, 3.0, v=(0.0, 0.0, 1.0))
    q = loop.world.q()
    fly(loop, 1.0, v=(0.0, 0.0, 1.0))
    assert np.max(np.abs(loop.world.q()[loop.rate_modes.rms_index] - q[loop.rate_modes.rms_index])) < 1e-4
    assert len(RMS_JOINTS) == 6


def test_driving_a_joint_at_its_limit_is_not_a_rate_limit_caution_but_asking_for_more_is(loop: SimLoop) -> None:
    # The elbow folding down carries the FTS toward the bay floor, inside 5 ft of it: the clearance rules would
    # slow it there (ES-04, tests/test_server/test_avoidance.py). This is about the rate limit alone.
    loop.set_clearance_inhibit(True)
    loop.set_mode("rms", "single_joint")
    elbow = loop.world.joint_index["rms_elbow_pitch"]
    limit = float(loop.servos.rate_limit[elbow])
    # 3 s at the limit (past the 2 s acceleration ramp), then 1 s asking for twice it: 3 s more would bring the
    # FTS down onto the bay floor, and the load limiter would take the rate off (tests/test_server/test_force.py).
    for rate, lit, ticks in ((limit, False, 150), (2.0 * limit, True, 50)):
        for _ in range(ticks):
            loop.hand_input("rms_joint", [-rate], joint="rms_elbow_pitch")
            loop.tick(0.02)
        assert loop.servos.setpoint_rate[elbow] == pytest.approx(-limit)
        assert ("rate_limit/rms_elbow_pitch" in {c.id for c in loop.snapshot().cautions}) is lit
