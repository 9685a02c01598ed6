"""The phantom robot (seed MS-07: Sheridan's predictive overlay; Bejczy's phantom robot): PhantomSceneView on a
real loopback viser server, VideoOverlay against frames the robot side's own renderer makes, checked against
an independent segmentation of those frames."""

from __future__ import annotations

import copy
import io
import threading
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt
import pytest
import trimesh
import viser
from PIL import Image

import robots
from server.sim.cameras import CameraRenderer, CameraRig, RenderSnapshot
from server.sim.world import World
from workstation_ui.views import phantom as phantom_module
from workstation_ui.views.phantom import (
    OverlayUnavailableError,
    PhantomSceneView,
    VideoOverlay,
    is_robot_body,
    outline,
    ptz_camera_quat,
    tint,
)

W, H = 320, 240
BAY_CAMERA = "bay_aft_port"  # sees the whole RMS and the FTS at home (checked: 3.6 % of its pixels are robot)
YAW = "rms_shoulder_yaw"

Mask = npt.NDArray[np.bool_]

# --- PhantomSceneView ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return robots.load_scene_model()


@pytest.fixture(scope="module")
def home(world: World) -> dict[str, float]:
    """The robot side's actuated joints at the home keyframe, as telemetry names them."""
    return {j.name: float(world.data.qpos[j.qpos_adr]) for j in world.joints}




def fk(model: mujoco.MjModel, q: dict[str, float]) -> mujoco.MjData:
    data = mujoco.MjData(model)
    for name, value in q.items():
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_kinematics(model, data)
    return data


def test_phantom_draws_only_the_robots_moving_bodies_translucent(
    server: viser.ViserServer, model: mujoco.MjModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    added: list[str] = []
    glb: list[str] = []
    original = server.scene.add_mesh_simple

    def record(name: str, *args: Any, **kwargs: Any) -> viser.MeshHandle:
        added.append(name)
        return original(name, *args, **kwargs)

    monkeypatch.setattr(server.scene, "add_mesh_simple", record)
    monkeypatch.setattr(server.scene, "add_mesh_trimesh", lambda name, *a, **k: glb.append(name))
    view = PhantomSceneView(server, model, root="/ph", color=(10, 20, 30), opacity=0.3)

    names = set(view.body_names)
    # 6 RMS links from the shoulder out, 4 more boom segments and the end-effector link (robots/spar_srms: the
    # flex hinges sit between them), and 23 FTS bodies (base, 7 links, the hand on its wrist force/torque sensor
    # and 2 fingers per arm, head pan and head); rms_ee_attach has no geometry, rms_base is welded to the longeron.
    assert len(names) == 34
    assert {"rms_shoulder_yaw_link", "rms_wrist_roll_link", "fts_base", "fts_head_link", "fts_left_hand",
            "fts_left_finger",
            "fts_right_finger_follower"} <= names
    assert names.isdisjoint({"bay", "worksite", "receptacle", "stow_slot", "oru", "oru_spare", "rms_base",
                             "rms_mount", "world"})
    assert all(n.startswith(("rms_", "fts_")) for n in names)
    assert sorted(added) == sorted(f"/ph/{n}" for n in names) and glb == []  # no static node, no GLB
    for handle in view.handles.values():
        assert isinstance(handle, viser.MeshHandle)
        assert handle.opacity == pytest.approx(0.3)
        assert tuple(handle.color) == (10, 20, 30)
        assert handle.cast_shadow is False


def test_phantom_body_meshes_are_the_bodies_visual_geometry(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    view = PhantomSceneView(server, model)
    handle = view.handles["fts_base"]
    assert isinstance(handle, viser.MeshHandle)
    mesh = trimesh.Trimesh(handle.vertices, handle.faces, process=False)
    # The FTS body's visual geoms only, in its own frame: bounded by a couple of metres, not the bay.
    assert 0.3 < float(np.max(mesh.extents)) < 3.0
    assert float(np.abs(mesh.bounds).max()) < 3.0


def test_update_poses_the_phantom_by_forward_kinematics(
    server: viser.ViserServer, model: mujoco.MjModel, home: dict[str, float]
) -> None:
    view = PhantomSceneView(server, model)
    view.update(home)
    at_home = np.array(view.handles["fts_base"].position)
    np.testing.assert_allclose(at_home, fk(model, home).body("fts_base").xpos, atol=1e-6)

    moved = dict(home, rms_shoulder_pitch=home["rms_shoulder_pitch"] - 0.3)
    view.update({"rms_shoulder_pitch": moved["rms_shoulder_pitch"], "no_such_joint": 1.0})
    expected = fk(model, moved)
    for body in ("fts_base", "fts_head_link", "rms_wrist_roll_link"):
        np.testing.assert_allclose(view.handles[body].position, expected.body(body).xpos, atol=1e-6, err_msg=body)
        np.testing.assert_allclose(view.handles[body].wxyz, expected.body(body).xquat, atol=1e-6, err_msg=body)
    assert np.linalg.norm(np.array(view.handles["fts_base"].position) - at_home) > 1.0  # 0.3 rad on a ~10 m arm
    np.testing.assert_allclose(view.handles["rms_shoulder_yaw_link"].position,  # upstream of the pitch joint
                               expected.body("rms_shoulder_yaw_link").xpos, atol=1e-6)


def test_set_visible_toggles_and_a_hidden_phantom_catches_up_when_shown(
    server: viser.ViserServer, model: mujoco.MjModel, home: dict[str, float]
) -> None:
    view = PhantomSceneView(server, model)
    view.update(home)
    view.set_visible(False)
    assert not view.visible and not any(h.visible for h in view.handles.values())

    moved = dict(home, rms_shoulder_yaw=home[YAW] + 0.5)
    view.update(moved)
    np.testing.assert_allclose(view.handles["fts_base"].position, fk(model, home).body("fts_base").xpos, atol=1e-6)

    view.set_visible(True)
    assert view.visible and all(h.visible for h in view.handles.values())
    np.testing.assert_allclose(view.handles["fts_base"].position, fk(model, moved).body("fts_base").xpos, atol=1e-6)


def test_remove_takes_the_phantom_out(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    view = PhantomSceneView(server, model)
    handles = list(view.handles.values())
    view.remove()
    assert view.body_names == () and dict(view.handles) == {}
    assert all(h._impl.removed for h in handles)
    view.update({YAW: 1.0})
    view.set_visible(False)  # nothing left, and no error


# --- VideoOverlay -------------------------------------------------------------------------------------------


class RobotSide:
    """The robot side's frames (CameraRenderer, as server/bridge/video.py uses it) and, independently of the
    overlay, which of their pixels show robot geometry (a segmentation render of the whole scene)."""

    def __init__(self, world: World) -> None:
        self.world = world
        self.camera = CameraRenderer(copy.deepcopy(world.model), W, H)
        self._seg_model = copy.deepcopy(world.model)
        self._seg = mujoco.Renderer(self._seg_model, height=H, width=W)
        self._seg.enable_segmentation_rendering()
        m = world.model
        self._robot_geom = np.array([is_robot_body(m, int(m.geom_bodyid[g])) for g in range(m.ngeom)] + [False])

    def snapshot(self, q: dict[str, float]) -> RenderSnapshot:
        w = self.world
        for name, value in q.items():
            w.data.qpos[w.joint(name).qpos_adr] = value
        mujoco.mj_kinematics(w.model, w.data)
        return RenderSnapshot.of(w.model, w.data)

    def frame(self, snap: RenderSnapshot, camera: str) -> bytes:
        self.camera.load(snap)
        out = io.BytesIO()
        Image.fromarray(self.camera.render(camera)).save(out, format="JPEG", quality=70)
        return out.getvalue()

    def robot_pixels(self, snap: RenderSnapshot, camera: str) -> Mask:
        m, d = self._seg_model, mujoco.MjData(self._seg_model)
        d.qpos[:] = snap.qpos
        m.cam_quat[:] = snap.cam_quat
        m.cam_fovy[:] = snap.cam_fovy
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        self._seg.update_scene(d, camera=camera)
        seg = self._seg.render()
        return self._robot_geom[np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)]

    def close(self) -> None:
        self.camera.close()
        self._seg.close()


@pytest.fixture(scope="module")
def robot_side(world: World, home: dict[str, float]) -> Iterator[RobotSide]:
    side = RobotSide(world)
    yield side
    side.snapshot(home)
    side.close()


@pytest.fixture(scope="module")
def overlay(model: mujoco.MjModel) -> Iterator[VideoOverlay]:
    ov = VideoOverlay(model, W, H)
    yield ov
    ov.close()


def decode(jpeg: bytes) -> npt.NDArray[np.float32]:
    return np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"), dtype=np.float32)


def iou(a: Mask, b: Mask) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def covered(inner: Mask, outer: Mask) -> float:
    """The share of `inner`'s pixels that `outer` also has."""
    return float((inner & outer).sum() / max(1, inner.sum()))


def grow(mask: Mask, px: int) -> Mask:
    out = mask.copy()
    for _ in range(px):
        p = np.pad(out, 1)
        out = p[1:-1, 1:-1] | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]
    return out


def test_at_the_frames_own_pose_the_tint_lies_on_the_robot_in_the_frame(
    overlay: VideoOverlay, robot_side: RobotSide, home: dict[str, float]
) -> None:
    snap = robot_side.snapshot(home)
    jpeg = robot_side.frame(snap, BAY_CAMERA)
    robot = robot_side.robot_pixels(snap, BAY_CAMERA)
    assert robot.mean() > 0.02  # the camera does see the arm

    out = overlay.composite(jpeg, BAY_CAMERA, home, home)
    assert out[:2] == b"\xff\xd8" and Image.open(io.BytesIO(out)).size == (W, H)
    mask = overlay.mask(BAY_CAMERA, home, home)
    # Every robot pixel of the frame is tinted; the phantom is drawn over structure, so it may cover a few
    # more (parts of the arm hidden behind the bay in the frame).
    assert covered(robot, mask) > 0.99 and iou(mask, robot) > 0.9

    before, after = decode(jpeg), decode(out)
    changed = np.abs(after - before).max(axis=2) > 40
    assert changed.sum() > 0.5 * mask.sum()
    assert covered(changed, grow(mask, 2)) > 0.99  # JPEG ringing spreads a pixel or two, no further
    inside = mask & ~grow(~mask, 2)  # clear of the outline and of JPEG blur at the edge
    expected = (1 - overlay.alpha) * before[inside] + overlay.alpha * overlay.color
    assert np.abs(after[inside] - expected).mean() < 8.0
    assert np.abs(after[~grow(mask, 2)] - before[~grow(mask, 2)]).mean() < 1.5  # the rest is the frame


def test_a_moved_phantom_is_tinted_where_the_moved_arm_will_be_not_where_it_was(
    overlay: VideoOverlay, robot_side: RobotSide, home: dict[str, float]
) -> None:
    moved = dict(home, rms_shoulder_yaw=home[YAW] + 0.6)
    snap_home = robot_side.snapshot(home)
    jpeg = robot_side.frame(snap_home, BAY_CAMERA)
    was = robot_side.robot_pixels(snap_home, BAY_CAMERA)
    will_be = robot_side.robot_pixels(robot_side.snapshot(moved), BAY_CAMERA)

    out = overlay.composite(jpeg, BAY_CAMERA, home, moved)
    mask = overlay.mask(BAY_CAMERA, home, moved)
    assert covered(will_be, mask) > 0.99 and iou(mask, will_be) > 0.85
    assert iou(mask, was) < 0.1

    before, after = decode(jpeg), decode(out)
    changed = np.abs(after - before).max(axis=2) > 40
    assert covered(changed, grow(will_be, 3)) > 0.97
    only_was = was & ~grow(will_be, 3)
    assert only_was.sum() > 500  # the arm really left those pixels, and they are left as they were
    assert np.abs(after[only_was] - before[only_was]).mean() < 3.0


def test_the_phantom_is_drawn_over_the_structure_that_hides_part_of_the_arm(
    overlay: VideoOverlay, robot_side: RobotSide, home: dict[str, float]
) -> None:
    # From the forward starboard corner the yawed arm passes behind bay structure (measured: about a quarter
    # of its silhouette hidden); the operator still sees the whole phantom.
    camera, moved = "bay_fwd_stbd", dict(home, rms_shoulder_yaw=home[YAW] + 0.6)
    visible = robot_side.robot_pixels(robot_side.snapshot(moved), camera)
    mask = overlay.mask(camera, moved, moved)
    assert covered(visible, mask) > 0.99
    assert mask.sum() > 1.2 * visible.sum()


def test_tint_blends_inside_and_draws_the_outline_opaque() -> None:
    frame = np.full((6, 7, 3), 100, dtype=np.uint8)
    frame[:, :, 2] = 0
    mask = np.zeros((6, 7), dtype=bool)
    mask[1:5, 0:4] = True  # touches the left edge of the image
    mask[2, 6] = True  # a one-pixel part

    edge = outline(mask)
    expected_edge = mask.copy()
    expected_edge[2:4, 0:3] = False  # interior; the image border does not count as outside
    np.testing.assert_array_equal(edge, expected_edge)

    out = tint(frame, mask, (200, 0, 255), 0.25)
    assert out.dtype == np.uint8 and out.shape == frame.shape
    np.testing.assert_array_equal(out[2, 1], [125, 75, 64])  # 0.75 * (100, 100, 0) + 0.25 * (200, 0, 255)
    np.testing.assert_array_equal(out[edge], np.tile([200, 0, 255], (int(edge.sum()), 1)))
    np.testing.assert_array_equal(out[~mask], frame[~mask])


def test_an_arm_mounted_camera_follows_the_delayed_joints_not_the_phantom(
    overlay: VideoOverlay, robot_side: RobotSide, home: dict[str, float]
) -> None:
    # The head camera rides the RMS and the head pan: the frame was shot from where q_camera put it.
    delayed = dict(home, rms_shoulder_yaw=home[YAW] + 0.3, fts_head_pan=0.5)
    snap = robot_side.snapshot(delayed)
    robot = robot_side.robot_pixels(snap, "fts_head")
    assert robot.mean() > 0.03  # the arms are in view at this head pan

    assert iou(overlay.mask("fts_head", delayed, delayed), robot) > 0.97
    assert iou(overlay.mask("fts_head", home, delayed), robot) < 0.3  # a camera posed from the phantom's q
    out = overlay.composite(robot_side.frame(snap, "fts_head"), "fts_head", delayed, delayed)
    assert Image.open(io.BytesIO(out)).size == (W, H)


def test_pan_tilt_zoom_poses_the_camera_as_the_robot_side_does(
    overlay: VideoOverlay, robot_side: RobotSide, model: mujoco.MjModel, home: dict[str, float]
) -> None:
    rig = CameraRig(robot_side.world)
    try:
        rig.set_target(BAY_CAMERA, pan=15.0, tilt=-8.0, fovy=28.0)
        for _ in range(100):
            rig.step(0.05)
        pan, tilt, fovy = rig.actual_deg()[BAY_CAMERA]
        assert (pan, tilt, fovy) == (15.0, -8.0, 28.0)
        cid = model.camera(BAY_CAMERA).id
        np.testing.assert_allclose(ptz_camera_quat(model.cam_quat[cid], pan, tilt),
                                   robot_side.world.model.cam_quat[cid], atol=1e-12)

        snap = robot_side.snapshot(home)
        robot = robot_side.robot_pixels(snap, BAY_CAMERA)
        assert robot.mean() > 0.005
        ptz = {"pan": pan, "tilt": tilt, "fovy": fovy}
        assert iou(overlay.mask(BAY_CAMERA, home, home, ptz), robot) > 0.85
        assert iou(overlay.mask(BAY_CAMERA, home, home), robot) < 0.1  # the modelled pointing misses it
    finally:
        CameraRig(robot_side.world)  # back to the modelled pointing for the other tests


def test_bad_frames_and_cameras_are_refused(overlay: VideoOverlay, home: dict[str, float]) -> None:
    small = io.BytesIO()
    Image.new("RGB", (W // 2, H // 2)).save(small, format="JPEG")
    with pytest.raises(ValueError, match="160x120"):
        overlay.composite(small.getvalue(), BAY_CAMERA, home, home)
    frame = io.BytesIO()
    Image.new("RGB", (W, H)).save(frame, format="JPEG")
    with pytest.raises(ValueError, match="unknown camera"):
        overlay.composite(frame.getvalue(), "no_such_camera", home, home)


def test_the_overlay_is_bound_to_the_thread_that_first_used_it(overlay: VideoOverlay, home: dict[str, float]) -> None:
    overlay.mask(BAY_CAMERA, home, home)  # binds it here, if no earlier test did
    errors: list[BaseException] = []

    def other() -> None:
        try:
            overlay.mask(BAY_CAMERA, home, home)
        except BaseException as exc:  # handed to the test thread
            errors.append(exc)

    t = threading.Thread(target=other)
    t.start()
    t.join(10)
    assert len(errors) == 1 and isinstance(errors[0], RuntimeError) and "thread" in str(errors[0])
    assert overlay.mask(BAY_CAMERA, home, home).any()  # still works on its own thread


def test_without_an_offscreen_context_the_first_use_fails_clearly_and_stays_failed(
    model: mujoco.MjModel, home: dict[str, float], monkeypatch: pytest.MonkeyPatch
) -> None:
    made: list[int] = []

    def no_gl(*args: Any, **kwargs: Any) -> mujoco.Renderer:
        made.append(1)
        raise RuntimeError("Cannot create an EGL context.")

    monkeypatch.setattr(phantom_module.mujoco, "Renderer", no_gl)
    ov = VideoOverlay(model, W, H)  # no context yet: construction never fails for want of GL
    frame = io.BytesIO()
    Image.new("RGB", (W, H)).save(frame, format="JPEG")
    for _ in range(2):
        with pytest.raises(OverlayUnavailableError, match="offscreen renderer.*EGL context"):
            ov.composite(frame.getvalue(), BAY_CAMERA, home, home)
    assert made == [1]  # not retried every frame
    ov.close()
