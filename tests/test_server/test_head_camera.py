"""The FTS head camera pointed like a bay camera (issue 20): ``camera_ptz`` on ``fts_head`` drives the neck joints
through their servos, reads them back as its pan and tilt, zooms its fovy; on the sim core's manual clock."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.bridge import SimNode
from server.bridge.mapping import info_message, state_message
from server.bridge.verbs import VerbContext, execute
from server.protocol import Keys, MemoryBus, verbs
from server.protocol.vocabulary import NECK_CAMERAS
from server.sim import EstopActiveError, OutOfRangeError, SimLoop
from tests.test_server.conftest import send
from workstation_ui.predictor import FreeSpaceLoop


def look(loop: SimLoop, camera: str = "fts_head") -> np.ndarray:
    """The camera's viewing direction in the world (MuJoCo cameras look down their -z)."""
    cid = mujoco.mj_name2id(loop.world.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    return -loop.world.data.cam_xmat[cid].reshape(3, 3)[:, 2].copy()


def q(loop: SimLoop, joint: str) -> float:
    return float(loop.world.q()[loop.world.joint_index[joint]])


def settle(loop: SimLoop, seconds: float) -> None:
    for _ in range(int(seconds / 0.05)):
        loop.tick(0.05)


def test_pan_and_tilt_drive_the_neck_and_turn_the_view_as_on_a_bay_camera(loop: SimLoop) -> None:
    assert NECK_CAMERAS == loop.cameras.necks == ("fts_head",)
    loop.tick(0.01)
    pan0, tilt0, fovy0 = loop.snapshot().ptz["fts_head"]
    # Read back from the joints: the home keyframe tilts the head down (fts_head_tilt + looks down).
    assert pan0 == pytest.approx(math.degrees(q(loop, "fts_head_pan")))
    assert tilt0 == pytest.approx(-math.degrees(q(loop, "fts_head_tilt"))) and tilt0 < -10.0 and fovy0 == 50.0
    before = look(loop)
    assert loop.set_camera_ptz("fts_head", pan=20.0, tilt=0.0, fovy=30.0) == pytest.approx((20.0, 0.0, 30.0))
    settle(loop, 4.0)
    assert q(loop, "fts_head_pan") == pytest.approx(math.radians(20.0), abs=2e-3)
    assert q(loop, "fts_head_tilt") == pytest.approx(0.0, abs=2e-3)
    pan, tilt, fovy = loop.snapshot().ptz["fts_head"]
    assert pan == pytest.approx(20.0, abs=0.1) and tilt == pytest.approx(0.0, abs=0.1) and fovy == 30.0
    cid = mujoco.mj_name2id(loop.world.model, mujoco.mjtObj.mjOBJ_CAMERA, "fts_head")
    assert loop.world.model.cam_fovy[cid] == 30.0
    after = look(loop)
    heading = math.degrees(math.atan2(after[1], after[0]) - math.atan2(before[1], before[0]))
    assert (heading + 180.0) % 360.0 - 180.0 == pytest.approx(20.0, abs=0.5)  # + pan turns the view left
    assert math.degrees(math.asin(after[2]) - math.asin(before[2])) == pytest.approx(-tilt0, abs=0.5)  # raised
    loop.set_camera_ptz("fts_head", tilt=10.0)
    settle(loop, 1.5)
    assert math.degrees(math.asin(look(loop)[2]) - math.asin(after[2])) == pytest.approx(10.0, abs=0.3)


def test_limits_come_from_the_joint_ranges_and_bad_values_change_nothing(loop: SimLoop) -> None:
    pc = loop.cameras.controls["fts_head"]
    pan_j, tilt_j = loop.world.joint("fts_head_pan"), loop.world.joint("fts_head_tilt")
    assert pc.pan == pytest.approx((math.degrees(pan_j.lower), math.degrees(pan_j.upper)))
    assert pc.tilt == pytest.approx((-math.degrees(tilt_j.upper), -math.degrees(tilt_j.lower)))
    assert pc.pan_rate == pytest.approx(math.degrees(pan_j.control.rate_limit)) and pc.fovy == (10.0, 60.0)
    servo_target = loop.servos.target.copy()
    rig_target = loop.cameras.target.copy()
    for args, fragment in (({"pan": 171.0}, "pan 171 deg for fts_head is outside"),
                           ({"tilt": 50.0}, "tilt 50 deg for fts_head is outside"),
                           ({"pan": 10.0, "fovy": 70.0}, "fovy 70 deg"), ({"tilt": math.inf}, "finite")):
        with pytest.raises(OutOfRangeError, match=fragment):
            loop.set_camera_ptz("fts_head", **args)
    assert np.array_equal(loop.servos.target, servo_target) and np.array_equal(loop.cameras.target, rig_target)
    # At the joint's own limit: accepted, and the servo target is the joint limit exactly.
    loop.set_camera_ptz("fts_head", pan=pc.pan[1])
    assert loop.servos.target[loop.world.joint_index["fts_head_pan"]] == pytest.approx(pan_j.upper)


def test_an_emergency_stop_refuses_the_neck_but_not_the_zoom(loop: SimLoop) -> None:
    loop.emergency_stop()
    target = loop.servos.target.copy()
    with pytest.raises(EstopActiveError, match="fts_head's pan/tilt drive its neck joints"):
        loop.set_camera_ptz("fts_head", pan=10.0, fovy=20.0)
    assert np.array_equal(loop.servos.target, target) and loop.cameras.target_of("fts_head")[2] == 50.0
    assert loop.set_camera_ptz("fts_head", fovy=20.0)[2] == 20.0
    assert loop.set_camera_ptz("bay_aft_port", pan=10.0)[0] == 10.0  # a bay camera moves no joint


def test_the_verb_the_info_the_state_and_the_predictor(world) -> None:
    world.reset()
    node = SimNode(SimLoop(world), MemoryBus(), Keys())
    try:
        reply = send(node, "camera_ptz", {"camera": "fts_head", "pan": -15.0})
        # The whole target: the tilt the neck's servo holds (the home keyframe's), not a recorded 0.
        tilt_home = -math.degrees(node.loop.world.q()[node.loop.world.joint_index["fts_head_tilt"]])
        assert reply["ok"] and reply["pan"] == pytest.approx(-15.0) and reply["fovy"] == 50.0
        assert reply["tilt"] == pytest.approx(tilt_home, abs=0.01)
        for _ in range(150):
            node.step(0.02)
        snap = node.loop.snapshot()
        state = state_message(snap, 1, None)
        assert state.cameras["fts_head"].pan == pytest.approx(-15.0, abs=0.1)
        assert state.joints["fts_head_pan"].q == pytest.approx(math.radians(-15.0), abs=2e-3)
        info = info_message(node.loop, verbs.robot_verbs(), 60.0)
        assert info.ptz["fts_head"].joints == ("fts_head_pan", "fts_head_tilt")
        assert info.ptz["bay_aft_port"].joints == ()
        bad = send(node, "camera_ptz", {"camera": "fts_head", "tilt": "up"})
        assert not bad["ok"] and "tilt" in bad["error"]
    finally:
        node.close()
    # The predictor models it (the neck is a joint it predicts), through the same handler.
    assert verbs.VERBS["camera_ptz"].predicted
    model = FreeSpaceLoop()
    execute(VerbContext(model), "camera_ptz", {"camera": "fts_head", "pan": 30.0})
    settle(model, 2.5)
    assert q(model, "fts_head_pan") == pytest.approx(math.radians(30.0), abs=5e-3)


def test_a_predictor_resync_keeps_the_neck_slewing_toward_its_camera_ptz(loop: SimLoop) -> None:
    from server.protocol import messages as msg
    from workstation_ui.predictor import _Event, _necks, _targets_in_force

    necks = _necks(loop)
    assert necks == {"fts_head": ("fts_head_pan", "fts_head_tilt", -1.0)}
    ptz = _Event(1.0, "cmd", "camera_ptz", {"camera": "fts_head", "pan": 30.0, "tilt": 10.0, "station": "afd"})
    bay = _Event(1.1, "cmd", "camera_ptz", {"camera": "bay_aft_port", "pan": 30.0})
    later = _Event(1.2, "cmd", "joint_target", {"joint": "fts_head_pan", "q": 0.1})

    def state(pan_qd: float, tilt_qd: float) -> msg.State:
        return msg.State(seq=1, sim_time=1.0, wall_time=2.0, estop=False, mode={},
                         joints={"fts_head_pan": msg.JointSample(0.2, pan_qd),
                                 "fts_head_tilt": msg.JointSample(0.3, tilt_qd)})

    # Pan toward +30 deg (0.52 rad) and tilt toward -0.17 rad (a camera's +10 deg): both still moving there.
    assert _targets_in_force([ptz, bay], state(0.5, -0.5), necks) == [ptz]
    assert _targets_in_force([ptz], state(0.0, 0.0), necks) == [], "at rest: telemetry has it"
    assert _targets_in_force([ptz], state(-0.5, 0.5), necks) == [], "moving away: someone else redirected it"
    assert _targets_in_force([ptz, later], state(-0.5, -0.5), necks) == [ptz, later], "replayed in their order"
    assert _targets_in_force([ptz], state(0.5, -0.5)) == [], "without necks: as before"


def test_the_foxglove_frames_do_not_turn_the_neck_camera_twice() -> None:
    from recording.foxglove import FoxgloveDeriver
    from server.protocol import messages as msg

    # Only what _camera_local reads (a whole deriver builds the scene's primitives: seconds, not needed here).
    deriver = object.__new__(FoxgloveDeriver)
    deriver.cameras = ("fts_head", "bay_aft_port")
    deriver._cam_quat = np.array([[1.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.5, 0.5]])
    head, bay = 0, 1
    panned = msg.PtzSample(30.0, 10.0, 40.0)
    # The head's pan/tilt are its joints' angles, already in its body's transform; a bay camera's are its own.
    assert np.allclose(deriver._camera_local(head, panned), deriver._camera_local(head, None))
    assert not np.allclose(deriver._camera_local(bay, panned), deriver._camera_local(bay, None))
