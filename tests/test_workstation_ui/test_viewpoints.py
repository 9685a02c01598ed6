"""The 3-D view's viewpoints (issue 20 items 2 and 3): the default framing holds both FTS arms and the worksite in a
quarter of the view or more at both page sizes, the presets follow the robot, and a bad viewpoint is refused by
name. Pure: the framing is a pinhole projection of the scene model's geoms at home, no browser."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

import robots
from robots.visuals import is_visual
from server.protocol import messages as msg
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.viewpoints import (
    FOLLOW_RMS_EYE,
    HOME,
    CameraPose,
    Viewpoints,
    coverage,
    projected_box,
    rotate,
)

CANVASES = {"1600x1000": (600, 1000), "1280x800": (480, 800)}
"""The 3-D canvas (width, height in px) the page leaves at each window size (the layout's column beside it)."""


def _corners(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
    local = np.array([centre + half * np.array(s) for s in itertools.product((-1, 1), repeat=3)])
    return local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]


@pytest.fixture(scope="module")
def framed_points() -> np.ndarray:
    """The corners of every drawn geom of both FTS arms and of the worksite (panel, truss, receptacles, ORUs)."""
    model = robots.load_scene_model()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_kinematics(model, data)
    wanted = ("fts_left_", "fts_right_", "worksite", "receptacle", "stow_slot", "oru")
    geoms = [g for g in range(model.ngeom) if is_visual(model, g)
             and model.body(int(model.geom_bodyid[g])).name.startswith(wanted)]
    assert {model.body(int(model.geom_bodyid[g])).name for g in geoms} >= {"fts_left_hand", "fts_right_hand",
                                                                            "worksite", "oru", "oru_spare"}
    return np.concatenate([_corners(model, data, g) for g in geoms])


@pytest.mark.parametrize("size", CANVASES)
def test_the_default_view_frames_both_fts_arms_and_the_worksite(framed_points, size) -> None:
    width, height = CANVASES[size]
    box = projected_box(framed_points, HOME, width / height)
    assert box[4], f"part of the arms or the worksite is out of the default view at {size}: {box}"
    assert coverage(box) >= 0.25, f"the arms and the worksite cover {coverage(box):.2f} of the view at {size}"


def test_the_station_starts_at_the_default_framing() -> None:
    from workstation_ui.views import viewpoints as view

    assert view.HOME is HOME  # app.py sets server.initial_camera from it


def _core(poses: dict[str, tuple[float, ...]]) -> StationCore:
    core = StationCore("afd", sink=None, clock=lambda: 0.0)  # type: ignore[arg-type]
    core.state = msg.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False,
                           poses=poses)  # type: ignore[arg-type]
    core.info = msg.Info(version="t", contract=2, joints=(), cameras=("fts_head", "bay_aft_port"), lights=(),
                         modes={}, verbs=())
    return core


def test_presets_follow_the_robot_and_a_bad_viewpoint_is_refused_by_name() -> None:
    yaw = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # the FTS turned 90 deg about z
    core = _core({"fts_body": (-8.6, 0.0, 0.55, *yaw), "rms_end_effector": (-8.0, 0.0, 0.55, 1.0, 0.0, 0.0, 0.0)})
    cam = CameraPose((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    vp = Viewpoints(core, camera_pose=lambda name: cam if name == "bay_aft_port" else None)
    assert vp.target() is None  # free until chosen
    vp.select("home")
    assert vp.target() == HOME
    vp.select("follow_fts")
    first = vp.target()
    assert first is not None
    # In the FTS body frame the camera sits behind it (body -x): turned 90 deg, that is world -y of the body.
    assert first.position[1] < -1.0 and abs(first.position[0] - -8.6 - 1.5) < 1e-9
    assert np.allclose(rotate(yaw, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0))
    core.state = msg.State(seq=2, sim_time=0.1, wall_time=0.1, joints={}, mode={}, estop=False,
                           poses={"fts_body": (-7.6, 0.0, 1.55, *yaw),
                                  "rms_end_effector": (-7.0, 0.0, 1.55, 1.0, 0.0, 0.0, 0.0)})
    moved = vp.target()
    assert moved is not None and np.allclose(np.subtract(moved.position, first.position), (1.0, 0.0, 1.0))
    vp.select("follow_rms_ee")
    ee = vp.target()
    assert ee is not None and ee.look_at == (-7.0, 0.0, 1.55)
    assert np.allclose(np.subtract(ee.position, ee.look_at), FOLLOW_RMS_EYE)
    vp.select("camera:bay_aft_port")
    assert vp.target() == cam
    before = (vp.mode, vp.revision)
    for bad in ("camera:nope", "sideways", ""):
        with pytest.raises(ValueError, match="viewpoint"):
            vp.select(bad)
    assert (vp.mode, vp.revision) == before
    vp.set_grid(True)
    vp.set_labels(True)
    assert [f.name for f in vp.frame_labels()] == ["bay", "worksite", "fts", "rms_ee"]
    vp.reset()
    assert (vp.mode, vp.grid, vp.labels, vp.target()) == ("home", False, False, HOME)


_CAMERA_MJCF = """<mujoco><worldbody>
  <body name="arm"><joint name="j" axis="0 0 1"/><geom type="box" size="0.1 0.1 0.1"/>
    <camera name="cam" pos="0.5 0.2 0.1" xyaxes="0 1 0 -0.3 0 1" fovy="40"/></body>
</worldbody></mujoco>"""


def test_a_camera_pose_is_where_mujoco_puts_the_camera_as_its_body_moves(server) -> None:
    from workstation_ui.views.scene3d import RobotSceneView

    model = mujoco.MjModel.from_xml_string(_CAMERA_MJCF)
    view = RobotSceneView(server, model, root="/t")
    view.update({"j": 0.7})
    data = mujoco.MjData(model)
    data.qpos[0] = 0.7
    mujoco.mj_forward(model, data)  # cam_xpos, cam_xmat: mj_camlight
    pose = view.camera_pose("cam")
    assert pose is not None and view.camera_pose("nope") is None
    rot = data.cam_xmat[0].reshape(3, 3)
    assert np.allclose(pose.position, data.cam_xpos[0])
    assert np.allclose(np.subtract(pose.look_at, pose.position), -rot[:, 2])  # MuJoCo cameras look down -z
    assert np.allclose(pose.up, rot[:, 1]) and pose.fov == pytest.approx(math.radians(40.0))
