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
    vp = Viewpoints(core, camera_pose=lambda name, ptz: cam if name == "bay_aft_port" else None)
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


def test_a_camera_pose_follows_its_pan_tilt_and_zoom_as_the_robot_side_reports_them(server) -> None:
    from workstation_ui.views.scene3d import RobotSceneView, ptz_camera_quat

    head = '<camera name="fts_head" pos="0 0 0.3" fovy="50"/>'
    mjcf = _CAMERA_MJCF.replace('<camera name="cam"', head + '<camera name="cam"')
    view = RobotSceneView(server, mujoco.MjModel.from_xml_string(mjcf), root="/p")
    view.update({"j": 0.3})
    model = mujoco.MjModel.from_xml_string(mjcf)  # the robot side's: its rig turns the camera itself
    cam = model.camera("cam").id
    pointed = msg.PtzSample(pan=30.0, tilt=-10.0, fovy=25.0)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.3
    model.cam_quat[cam] = ptz_camera_quat(model.cam_quat[cam], 30.0, -10.0)  # as server/sim/cameras.py writes it
    mujoco.mj_forward(model, data)
    pose = view.camera_pose("cam", pointed)
    assert pose is not None and pose != view.camera_pose("cam")
    rot = data.cam_xmat[cam].reshape(3, 3)
    assert np.allclose(np.subtract(pose.look_at, pose.position), -rot[:, 2])
    assert np.allclose(pose.up, rot[:, 1]) and pose.fov == pytest.approx(math.radians(25.0))
    # A neck camera's pan and tilt are its joints' angles, already in the body's pose: only the zoom applies.
    mounted, head_pointed = view.camera_pose("fts_head"), view.camera_pose("fts_head", pointed)
    assert mounted is not None and head_pointed is not None
    assert head_pointed.look_at == mounted.look_at and head_pointed.fov == pytest.approx(math.radians(25.0))
    # A non-finite report (a client cannot send one, but the view never trusts telemetry) leaves the mounting pose.
    assert view.camera_pose("cam", msg.PtzSample(math.nan, 0.0, 25.0)) == view.camera_pose("cam")


def test_camera_poses_and_frustums_are_pointed_from_telemetry() -> None:
    core = _core({})
    asked: list[tuple[str, msg.PtzSample | None]] = []

    def pose_of(name: str, ptz: msg.PtzSample | None) -> CameraPose | None:
        asked.append((name, ptz))
        pan = ptz.pan if ptz is not None else 0.0
        return CameraPose((float(pan), 0.0, 1.0), (0.0, 0.0, 0.0)) if name == "bay_aft_port" else None

    vp = Viewpoints(core, camera_pose=pose_of)
    assert vp.camera_frustums() == {} and asked == []  # off: nothing asked, nothing drawn
    vp.set_frustums(True)
    assert set(vp.camera_frustums()) == {"bay_aft_port"}  # fts_head: the scene model has no such camera
    assert ("bay_aft_port", None) in asked
    core.state = msg.State(seq=2, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False, poses={},
                           cameras={"bay_aft_port": msg.PtzSample(20.0, 5.0, 30.0)})
    assert vp.camera_frustums()["bay_aft_port"].position == (20.0, 0.0, 1.0)
    vp.select("camera:bay_aft_port")
    target = vp.target()
    assert target is not None and target.position == (20.0, 0.0, 1.0)
    vp.reset()
    assert not vp.frustums and vp.camera_frustums() == {}


def test_the_view_draws_a_frustum_for_each_camera_where_it_points(server) -> None:
    from workstation_ui.views.viewpoints import ViewpointsView, optical_wxyz

    core = _core({})
    poses = {"bay_aft_port": CameraPose((-18.0, 2.0, 1.0), (-10.0, 0.0, 0.0)),
             "fts_head": CameraPose((-9.0, 0.0, 1.2), (-10.0, 0.0, 0.0), fov=math.radians(40.0))}
    vp = Viewpoints(core, camera_pose=lambda name, ptz: poses.get(name))
    view = ViewpointsView(server, vp, post=lambda action: action())
    view.refresh()
    assert view.frustums_shown == ()
    vp.set_frustums(True)
    view.refresh()
    assert set(view.frustums_shown) == {"bay_aft_port", "fts_head"} and "2 camera frustums shown" in view.status.content
    assert view.frustums.value
    frustum = view._frustums["bay_aft_port"][0]
    assert np.allclose(frustum.position, poses["bay_aft_port"].position)
    # viser's camera convention: +z along the line of sight, +y down (against the camera's up).
    rot = vtf_matrix(optical_wxyz(poses["bay_aft_port"]))
    sight = np.subtract(poses["bay_aft_port"].look_at, poses["bay_aft_port"].position)
    assert np.allclose(rot[:, 2], sight / np.linalg.norm(sight)) and rot[2, 1] < 0.0
    poses["bay_aft_port"] = CameraPose((-18.0, 2.0, 1.0), (-10.0, 3.0, 0.0))  # panned
    view.refresh()
    assert np.allclose(vtf_matrix(tuple(frustum.wxyz)), vtf_matrix(optical_wxyz(poses["bay_aft_port"])))
    vp.set_frustums(False)
    view.refresh()
    assert view.frustums_shown == () and not view.frustums.value


def vtf_matrix(wxyz: tuple[float, ...]) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=np.float64))
    return mat.reshape(3, 3)
