"""FTS ``auto`` E-moves and grasping (foundation of issue 7): tool moves to a pose, the grasp weld, and
the contact stop of a seat move."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.exceptions import ModeUnavailableError, OutOfRangeError, UnknownNameError
from server.sim.grasp import GRASP_RANGE_M
from server.sim.rate_modes import TOOL_TOLERANCE


def quat(r: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r).reshape(9))
    return q


def tool(loop: SimLoop, arm: str = "fts_right") -> tuple[np.ndarray, np.ndarray]:
    d = loop.world.data
    return d.site(f"{arm}_tool").xmat.reshape(3, 3).copy(), d.site(f"{arm}_tool").xpos.copy()


def put_in_hand(loop: SimLoop, arm: str, obj: str) -> None:
    """Places ``obj`` with its handle centre on the tool site (as if the arm had reached it)."""
    m, d = loop.world.model, loop.world.data
    adr = m.jnt_qposadr[m.joint(f"{obj}_free").id]
    offset = d.geom(f"{obj}_handle").xpos - d.xpos[m.body(obj).id]
    d.qpos[adr:adr + 3] = d.site(f"{arm}_tool").xpos - offset
    d.qvel[m.jnt_dofadr[m.joint(f"{obj}_free").id]:][:6] = 0.0
    mujoco.mj_forward(m, d)


def test_move_tool_flies_the_tool_to_the_pose_within_tolerance(loop: SimLoop) -> None:
    loop.set_mode("fts_right", "auto")
    r0, p0 = tool(loop)
    turn = np.empty(4)
    mujoco.mju_axisAngle2Quat(turn, np.array([0.0, 0.0, 1.0]), math.radians(10))
    goal_q = np.empty(4)
    mujoco.mju_mulQuat(goal_q, turn, quat(r0))
    goal_p = p0 + np.array([0.08, -0.06, -0.1])
    loop.set_tool_goal("fts_right", goal_p, goal_q)
    for _ in range(30):
        loop.tick(0.5)
        if loop.snapshot().goals["fts_right"]["status"] == "arrived":
            break
    assert loop.snapshot().goals["fts_right"]["status"] == "arrived"
    r, p = tool(loop)
    goal_r = np.empty(9)
    mujoco.mju_quat2Mat(goal_r, goal_q)
    err = np.empty(3)
    mujoco.mju_quat2Vel(err, quat(goal_r.reshape(3, 3) @ r.T), 1.0)
    assert np.linalg.norm(p - goal_p) < TOOL_TOLERANCE[0] and np.linalg.norm(err) < TOOL_TOLERANCE[1]


def test_move_tool_is_refused_outside_auto_and_for_bad_goals(loop: SimLoop) -> None:
    r, p = tool(loop)
    with pytest.raises(ModeUnavailableError, match="auto"):
        loop.set_tool_goal("fts_right", p, quat(r))
    loop.set_mode("fts_right", "auto")
    with pytest.raises(UnknownNameError):
        loop.set_tool_goal("rms", p, quat(r))
    with pytest.raises(OutOfRangeError, match="beyond"):
        loop.set_tool_goal("fts_right", p + [0.0, 0.0, 5.0], quat(r))
    with pytest.raises(OutOfRangeError, match="positive"):
        loop.set_tool_goal("fts_right", p, quat(r), until_contact=-1.0)
    assert loop.snapshot().goals == {}


def test_a_grasp_needs_the_handle_between_the_fingers_and_then_holds_the_oru(loop: SimLoop) -> None:
    with pytest.raises(OutOfRangeError, match="between the fingers"):
        loop.grasp("fts_right", "oru")
    put_in_hand(loop, "fts_right", "oru")
    assert loop.grasping.handle_distance("fts_right", "oru") < GRASP_RANGE_M
    m, d = loop.world.model, loop.world.data
    start = d.xpos[m.body("oru").id].copy()
    loop.grasp("fts_right", "oru")
    loop.tick(0.5)
    assert np.linalg.norm(d.xpos[m.body("oru").id] - start) < 1e-3, "the weld takes it where it is: no jump"
    assert loop.snapshot().grasped == {"fts_left": None, "fts_right": "oru"}
    with pytest.raises(OutOfRangeError, match="already holds"):
        loop.grasp("fts_right", "oru_spare")
    with pytest.raises(UnknownNameError):
        loop.grasp("fts_left", "wrench")
    loop.set_mode("fts_right", "auto")
    _, p = tool(loop)
    r, _ = tool(loop)
    loop.set_tool_goal("fts_right", p + [0.0, 0.0, 0.08], quat(r))
    loop.tick(4.0)
    moved = d.xpos[m.body("oru").id] - start
    assert moved[2] == pytest.approx(0.08, abs=0.005), "the ORU goes where the hand goes"
    assert loop.release("fts_right") == "oru"
    loop.tick(1.5)  # the fingers open off the handle
    held = d.xpos[m.body("oru").id].copy()
    loop.set_tool_goal("fts_right", p + [0.0, 0.0, 0.16], quat(r))
    loop.tick(4.0)
    assert tool(loop)[1][2] > p[2] + 0.15
    # Released, it no longer follows the hand up its further 8 cm: it floats where it was let go, brushed by the
    # fingers as they pass (it may drift off the fingers it was placed into). Half the hand's rise, not 2 cm: on
    # the flexible RMS the hand sways +-4 mm on its base as it passes, and the fingers push the ORU up to 3 cm.
    assert d.xpos[m.body("oru").id][2] - held[2] < 0.04


def test_the_wrist_sensor_feels_what_the_held_object_touches(loop: SimLoop) -> None:
    """The grasp weld is on the hand, beyond the wrist's F/T sensor: a contact on the held ORU reads at the wrist
    (what the seat move's guard stops on, server/sim/force.py)."""
    put_in_hand(loop, "fts_right", "oru")
    loop.grasp("fts_right", "oru")
    loop.tick(0.5)
    loop.tare("fts_right")
    loop.tick(0.2)
    assert np.linalg.norm(loop.force.sensing.wrench("fts_right")[:3]) < 0.5
    m, d = loop.world.model, loop.world.data
    adr = m.jnt_qposadr[m.joint("oru_spare_free").id]
    d.qpos[adr:adr + 3] = d.xpos[m.body("oru").id] + [0.0, 0.0, -0.199]  # overlapping the held ORU's bottom
    mujoco.mj_forward(m, d)
    loop.tick(0.1)
    assert np.linalg.norm(loop.force.sensing.wrench("fts_right")[:3]) > 1.0


def test_a_seat_move_stops_and_holds_where_contact_builds_up(loop: SimLoop, monkeypatch) -> None:  # noqa: ANN001
    loop.set_mode("fts_right", "auto")
    r, p = tool(loop)
    force = {"n": 0.0}
    # The wrist sensor's reading beyond the move's start, set by the test (tests/test_server/test_force.py presses
    # a real tool on the worksite).
    monkeypatch.setattr(loop.force, "guard_force", lambda arm, reference: force["n"])
    loop.set_tool_goal("fts_right", p + [0.0, 0.0, -0.2], quat(r), until_contact=25.0)
    loop.tick(1.5)
    assert loop.snapshot().goals["fts_right"]["status"] == "flying"
    force["n"] = 30.0
    loop.tick(0.1)
    assert loop.snapshot().goals["fts_right"]["status"] == "contact"
    _, p_stop = tool(loop)
    loop.tick(2.0)
    idx = loop._arm_joints["fts_right"]
    assert np.max(np.abs(loop.servos.setpoint_rate[idx])) < 1e-6, "it holds"
    assert np.linalg.norm(tool(loop)[1] - p_stop) < 0.01


def test_an_unreachable_goal_stalls_and_the_arm_holds(loop: SimLoop) -> None:
    loop.set_mode("fts_right", "auto")
    r, p = tool(loop)
    loop.set_tool_goal("fts_right", p + [0.0, 0.0, -0.6], quat(r))  # further down than the arm reaches
    for _ in range(40):
        loop.tick(0.5)
        if loop.snapshot().goals["fts_right"]["status"] == "stalled":
            break
    assert loop.snapshot().goals["fts_right"]["status"] == "stalled"
    loop.tick(1.0)
    idx = loop._arm_joints["fts_right"]
    assert np.max(np.abs(loop.servos.setpoint_rate[idx])) < 1e-6
