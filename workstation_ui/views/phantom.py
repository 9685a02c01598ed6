"""The phantom robot: the predicted RMS and FTS drawn translucent in the 3-D bay and over delayed video.

Under time delay the operator flies the arm on a predictor (``workstation_ui/predictor.py``) and needs to
see where it will be, not only where the delayed telemetry says it was (seed MS-07: Sheridan's predictive
display, the predicted manipulator overlaid on the delayed video; Bejczy's phantom robot, a graphic robot
that moves at once on the operator's commands while the real one, seen on video, follows a round trip
later). Two views, fed ``Predictor.joint_q()``:

- :class:`PhantomSceneView`: the robots' moving bodies as translucent, uniformly coloured meshes in the
  viser scene, next to the real-looking ones of :class:`~workstation_ui.views.scene3d.RobotSceneView`;
- :class:`VideoOverlay`: a delayed camera frame with the predicted robot tinted over it, the camera posed
  as it was when the frame was taken (an arm-mounted camera moves with the delayed arm, not the phantom).

And the synthetic view (seed WH-20: the IRIS scene generator's output is an input of the video distribution
unit, routed like a camera): :class:`SyntheticRenderer` draws the station's scene (the robots as telemetry
shows them, the ORUs where telemetry puts them) from a chosen viewpoint with the phantom in it, as a JPEG a
monitor shows like a camera's frame.
"""

from __future__ import annotations

import copy
import io
import math
import os
import threading
from collections.abc import Callable, Mapping, Sequence

import mujoco
import numpy as np
import numpy.typing as npt
import simplejpeg
import trimesh
import viser
from PIL import Image

from robots.visuals import Kinematics
from server.protocol.vocabulary import NECK_CAMERAS
from workstation_ui.model.features.cameras import SyntheticView
from workstation_ui.views.scene3d import RobotSceneView, apply_couplings, joint_couplings, ptz_camera_quat

__all__ = ["ROBOT_PREFIXES", "OverlayUnavailableError", "PhantomSceneView", "SyntheticRenderer", "VideoOverlay",
           "is_robot_body", "outline", "ptz_camera_quat", "tint"]

ROBOT_PREFIXES = ("rms_", "fts_")
"""Body-name prefixes of the two robots (the same rule as ``server/sim/safety.py``'s robot bodies)."""

_HIDDEN_GROUP = 5  # MjvOption's default geomgroup shows 0-2 only, so a geom moved here is not rendered
_VISUAL_GROUPS = frozenset((0, 1, 2))
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # MuJoCo: defer to the material

_FloatArray = npt.NDArray[np.float64]
_BoolImage = npt.NDArray[np.bool_]


def is_robot_body(model: mujoco.MjModel, body_id: int) -> bool:
    """True for a moving body of the RMS or the FTS: not the bay, not the ORUs, not the RMS's fixed base."""
    return (model.body(body_id).name.startswith(ROBOT_PREFIXES) and int(model.body_weldid[body_id]) != 0
            and int(model.body_mocapid[body_id]) < 0)


class PhantomSceneView:
    """The predicted robots in the viser scene: one translucent mesh per moving RMS/FTS body, one colour.

    Posed by the model's own forward kinematics on a private ``MjData`` (the RobotSceneView machinery,
    restricted to the robot bodies), so the phantom and the real-looking scene agree exactly when the
    prediction equals the telemetry. Thread-safe: every method takes one lock.

    Args:
        server: The viser server whose scene gets the nodes.
        model: The scene model (``robots.load_scene_model()``).
        root: Scene path under which the nodes are added (one per body).
        color: RGB of every phantom mesh.
        opacity: 0..1; low enough that the real robot stays visible through the phantom.
        bodies: Which bodies to draw (body id -> bool); the robots' moving bodies by default. The review
            phantom adds the ORUs, which a procedure moves (placed with :meth:`update_free`).
    """

    def __init__(self, server: viser.ViserServer, model: mujoco.MjModel, root: str = "/phantom",
                 color: tuple[int, int, int] = (120, 220, 255), opacity: float = 0.35,
                 bodies: Callable[[int], bool] | None = None) -> None:
        if not 0.0 <= opacity <= 1.0:
            raise ValueError(f"phantom opacity {opacity!r} is outside [0, 1]")
        self._server = server
        self._lock = threading.Lock()
        self._visible = True
        self._pending: dict[str, float] = {}
        self._pending_free: dict[str, tuple[Sequence[float], Sequence[float]]] = {}

        def add_node(name: str, mesh: trimesh.Trimesh, position: _FloatArray,
                     wxyz: _FloatArray) -> viser.SceneNodeHandle:
            # Flat shading keeps box edges readable through the tint; no shadows, or the phantom would
            # darken the real robot it overlaps.
            return server.scene.add_mesh_simple(
                name, np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32),
                color=color, opacity=opacity, flat_shading=True, cast_shadow=False, receive_shadow=False,
                position=tuple(position), wxyz=tuple(wxyz))

        self._view = RobotSceneView(server, model, root,
                                    bodies=bodies if bodies is not None else lambda b: is_robot_body(model, b),
                                    add_body_node=add_node)

    @property
    def body_names(self) -> tuple[str, ...]:
        """The phantom bodies, in node order."""
        return self._view.body_names

    @property
    def handles(self) -> Mapping[str, viser.SceneNodeHandle]:
        """The ``viser.MeshHandle`` of each phantom body, by body name."""
        return self._view.handles

    @property
    def visible(self) -> bool:
        return self._visible

    def update(self, joint_q: Mapping[str, float]) -> None:
        """Poses the phantom at ``joint_q`` (``Predictor.joint_q()``); names it does not know are ignored.

        While hidden, the values are only kept and sent when it is shown again: a hidden phantom fed at the
        refresh rate would otherwise stream poses nobody sees.
        """
        with self._lock:
            if self._visible:
                self._view.update(joint_q)
            else:
                self._pending.update(joint_q)

    def update_free(self, body_name: str, pos: Sequence[float], wxyz: Sequence[float]) -> None:
        """Places a free-floating body (an ORU) in the world frame; kept, like joints, while hidden.

        Raises:
            KeyError: If the phantom has no such free body (while hidden: when it is shown).
            ValueError: For a quaternion that cannot be normalised (likewise).
        """
        with self._lock:
            if self._visible:
                self._view.update_free(body_name, pos, wxyz)
            else:
                self._pending_free[body_name] = (tuple(pos), tuple(wxyz))

    def set_visible(self, visible: bool) -> None:
        """Shows or hides every phantom node (showing first brings the pose up to date)."""
        with self._lock, self._server.atomic():
            if visible and self._pending:
                self._view.update(self._pending)
                self._pending = {}
            if visible and self._pending_free:
                for name, (pos, wxyz) in self._pending_free.items():
                    self._view.update_free(name, pos, wxyz)
                self._pending_free = {}
            self._visible = visible
            for handle in self._view.handles.values():
                handle.visible = visible

    def remove(self) -> None:
        """Removes every phantom node from the scene."""
        with self._lock:
            self._view.remove()
            self._pending = {}
            self._pending_free = {}


class OverlayUnavailableError(RuntimeError):
    """The overlay cannot render (no offscreen OpenGL context); the caller should turn it off."""


def _render_copy(model: mujoco.MjModel, width: int, height: int) -> mujoco.MjModel:
    """A renderer's own copy of ``model``, its offscreen buffer grown to hold a ``width`` x ``height`` image (the
    copy is the renderer's, so growing it changes nothing else)."""
    m = copy.deepcopy(model)
    m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), width)
    m.vis.global_.offheight = max(int(m.vis.global_.offheight), height)
    return m


class _BoundRenderer:
    """A ``mujoco.Renderer`` made on first use and bound to the thread that made it (its EGL context is,
    STACK-NOTES s.2): the lifecycle :class:`VideoOverlay` and :class:`SyntheticRenderer` share. A renderer that
    cannot be made fails once and then at every call with the same :class:`OverlayUnavailableError`.

    Args:
        owner: The class that renders, for the thread error ("VideoOverlay").
        first_call: Its method that renders first ("composite()").
        what: What it is in prose, for the other errors ("the video overlay").
        model: The model drawn (the owner's own copy).
        width: Image width in pixels.
        height: Image height in pixels.
        made: Called with the renderer once it is made (the overlay enables segmentation).
    """

    def __init__(self, owner: str, first_call: str, what: str, model: mujoco.MjModel, width: int, height: int,
                 made: Callable[[mujoco.Renderer], None] | None = None) -> None:
        self._owner, self._first_call, self._what = owner, first_call, what
        self._model, self._width, self._height, self._made = model, width, height, made
        self._renderer: mujoco.Renderer | None = None
        self._failure: OverlayUnavailableError | None = None
        self._thread: int | None = None

    def get(self) -> mujoco.Renderer:
        """The renderer, made on the first call's thread.

        Raises:
            OverlayUnavailableError: If none can be made (then and at every later call), or after :meth:`close`.
            RuntimeError: From another thread than the first call's.
        """
        if self._failure is not None:
            raise self._failure
        self._check_thread()
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self._model, height=self._height, width=self._width)
            except Exception as exc:  # EGL/OSMesa missing or broken: any of ImportError, RuntimeError, ...
                self._failure = OverlayUnavailableError(
                    f"{self._what} cannot create an offscreen renderer (MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL', 'unset')}): {exc}")
                raise self._failure from exc
            self._thread = threading.get_ident()
            if self._made is not None:
                self._made(self._renderer)
        return self._renderer

    def close(self) -> None:
        """Releases the GL context, on its thread; every later :meth:`get` raises."""
        if self._renderer is not None:
            self._check_thread()
            self._renderer.close()
            self._renderer = None
        self._failure = OverlayUnavailableError(f"{self._what} is closed")

    def _check_thread(self) -> None:
        if self._thread is not None and threading.get_ident() != self._thread:
            raise RuntimeError(f"{self._owner} is bound to the thread of its first {self._first_call} (its EGL "
                               "context is); call it, and close(), from that thread only")


class VideoOverlay:
    """Composites the predicted robot over a delayed camera frame (seed MS-07: Sheridan's predictive
    overlay; the operator sees where the arm will be, drawn over the picture as it was).

    For each frame, the camera is posed from the joint positions *at the frame's time* (``q_camera``, the
    delayed telemetry: a camera on the RMS or the FTS moves with the arm that carried it) and its
    pan/tilt/zoom; the robots' moving bodies are posed from ``q_phantom`` and rendered alone, as a
    segmentation image, from that camera. Their pixels are tinted ``(1 - alpha) * frame + alpha * color``
    and the mask's outline is drawn opaque, so a thin part stays visible. Bay structure and ORUs are not
    rendered, so the phantom is never hidden behind them (it is drawn on top, like Bejczy's phantom on the
    video); a held ORU is not part of the phantom.

    Threads: the offscreen renderer (EGL, per ``MUJOCO_GL``) is bound to the thread that creates it
    (STACK-NOTES s.2), and it is created lazily by the first :meth:`composite`. Every call, :meth:`close`
    included, must come from that one thread; another thread gets a ``RuntimeError``.

    Args:
        model: The scene model as loaded (its camera pointing is the modelled one ``ptz`` offsets from). The
            overlay keeps its own copy, so the caller's model is never changed.
        width: Frame width in pixels; frames of another size are refused.
        height: Frame height in pixels.
        color: RGB of the tint and the outline.
        alpha: Tint weight, 0..1.
        jpeg_quality: Pillow JPEG quality of the output (the robot side sends 70 by default).
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, color: tuple[int, int, int] = (120, 220, 255),
                 alpha: float = 0.45, *, jpeg_quality: int = 70) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"overlay alpha {alpha!r} is outside [0, 1]")
        if width < 1 or height < 1:
            raise ValueError(f"overlay size {width}x{height} must be positive")
        m = _render_copy(model, width, height)
        robot_body = np.array([is_robot_body(m, b) for b in range(m.nbody)], dtype=bool)
        drawn = np.zeros(m.ngeom + 1, dtype=bool)  # one spare slot: segmentation id -1 (nothing) indexes it
        for g in range(m.ngeom):
            rgba = m.geom_rgba[g]
            if int(m.geom_matid[g]) >= 0 and np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
                rgba = m.mat_rgba[int(m.geom_matid[g])]
            # The same visual rule as the 3-D scene (scene3d): groups 0-2, not fully transparent.
            drawn[g] = bool(robot_body[int(m.geom_bodyid[g])]) and int(m.geom_group[g]) in _VISUAL_GROUPS \
                and float(rgba[3]) > 0.0
            if not drawn[g]:
                m.geom_group[g] = _HIDDEN_GROUP
        self._model = m
        self._drawn = drawn
        # Only geoms make the mask: a site drawn over a robot part would punch a hole in it.
        self._scene_option = mujoco.MjvOption()
        self._scene_option.sitegroup[:] = 0
        self._cam_quat0 = m.cam_quat.copy()
        self._cam_fovy0 = m.cam_fovy.copy()
        self._camera_ids = {m.camera(i).name: i for i in range(m.ncam)}
        self._qpos_adr = {m.joint(j).name: int(m.jnt_qposadr[j]) for j in range(m.njnt)
                          if m.joint(j).name and int(m.jnt_type[j]) in (mujoco.mjtJoint.mjJNT_HINGE,
                                                                        mujoco.mjtJoint.mjJNT_SLIDE)}
        self._couplings = joint_couplings(m)
        self._data_camera = mujoco.MjData(m)
        self._data_phantom = mujoco.MjData(m)
        self.width, self.height = width, height
        self.color = np.array(color, dtype=np.float32)
        self.alpha = alpha
        self.jpeg_quality = jpeg_quality
        self._bound = _BoundRenderer("VideoOverlay", "composite()", "the video overlay", m, width, height,
                                     made=lambda r: r.enable_segmentation_rendering())

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self._camera_ids)

    def composite(self, jpeg: bytes, camera: str, q_camera: Mapping[str, float], q_phantom: Mapping[str, float],
                  ptz: Mapping[str, float] | None = None) -> bytes:
        """The frame ``jpeg`` of ``camera`` with the phantom at ``q_phantom`` tinted on top, as a JPEG of the
        same size.

        Args:
            jpeg: The delayed frame, ``width`` x ``height``.
            camera: The camera that took it.
            q_camera: Joint positions (rad, m) at the frame's time; they pose the camera.
            q_phantom: Predicted joint positions; they pose the robot drawn.
            ptz: The camera's pan, tilt and fovy (degrees, ``State.cameras``) at the frame's time; a missing
                or non-finite axis is the modelled pointing.

        Joints a mapping omits keep the value of the last call (the model's qpos0 at first); unknown names
        and non-finite values are ignored.

        Raises:
            OverlayUnavailableError: If no offscreen renderer can be made (then and at every later call).
            ValueError: For an unknown camera, or a frame of another size.
            PIL.UnidentifiedImageError: If ``jpeg`` is not an image.
        """
        frame = np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"))
        if frame.shape[:2] != (self.height, self.width):
            raise ValueError(f"frame of {camera} is {frame.shape[1]}x{frame.shape[0]}, the overlay renders "
                             f"{self.width}x{self.height}")
        out = tint(frame, self.mask(camera, q_camera, q_phantom, ptz), self.color, self.alpha)
        buf = io.BytesIO()
        Image.fromarray(out).save(buf, format="JPEG", quality=self.jpeg_quality)
        return buf.getvalue()

    def mask(self, camera: str, q_camera: Mapping[str, float], q_phantom: Mapping[str, float],
             ptz: Mapping[str, float] | None = None) -> _BoolImage:
        """The (height, width) pixels the phantom covers in ``camera``'s image; arguments and errors as in
        :meth:`composite`."""
        cid = self._camera_ids.get(camera)
        if cid is None:
            raise ValueError(f"unknown camera {camera!r}; cameras: {', '.join(self._camera_ids)}")
        renderer = self._bound.get()
        m = self._model
        ptz = ptz or {}
        if camera not in NECK_CAMERAS:  # a neck camera's pan/tilt are its joints' angles: q_camera points it
            m.cam_quat[cid] = ptz_camera_quat(self._cam_quat0[cid], _axis(ptz, "pan", 0.0), _axis(ptz, "tilt", 0.0))
        m.cam_fovy[cid] = _axis(ptz, "fovy", float(self._cam_fovy0[cid]))

        cam = self._data_camera
        self._set_joints(cam, q_camera)
        mujoco.mj_kinematics(m, cam)
        mujoco.mj_comPos(m, cam)  # camera modes that track a centre of mass need it
        mujoco.mj_camlight(m, cam)
        phantom = self._data_phantom
        self._set_joints(phantom, q_phantom)
        mujoco.mj_kinematics(m, phantom)
        # The scene's GL camera comes from data.cam_xpos/cam_xmat (mjv_updateScene, fixed camera): giving
        # the phantom's data the delayed camera pose renders the predicted robot from where the frame was shot.
        phantom.cam_xpos[cid] = cam.cam_xpos[cid]
        phantom.cam_xmat[cid] = cam.cam_xmat[cid]
        renderer.update_scene(phantom, camera=cid, scene_option=self._scene_option)
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        seg = renderer.render()
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return self._drawn[ids]

    def close(self) -> None:
        """Releases the GL context, on the thread that composited; the overlay cannot be used after."""
        self._bound.close()

    def _set_joints(self, data: mujoco.MjData, joint_q: Mapping[str, float]) -> None:
        qpos = data.qpos
        for name, q in joint_q.items():
            adr = self._qpos_adr.get(name)
            if adr is not None and math.isfinite(q):
                qpos[adr] = q
        apply_couplings(qpos, self._couplings)


class SyntheticRenderer:
    """The synthetic view: the station's scene from a :class:`SyntheticView`'s viewpoint, the phantom in it.

    The robots are posed from telemetry's joints (as the 3-D bay shows them) and the ORUs from its poses; the
    phantom (``q_phantom``, the predictor's joints) is added to the same scene as translucent, uniformly coloured
    copies of the robots' moving bodies (``mjv_addGeoms`` on a second model whose other geoms are hidden), so
    one render draws both. The headlight is on and shadows off: a scene generator's view, legible whatever the
    bay's lights (and cheap on llvmpipe, STACK-NOTES s.2).

    Threads: as :class:`VideoOverlay`, the EGL renderer is created by the first :meth:`render` and bound to that
    thread (the station's overlay thread); every call, :meth:`close` included, must come from it.

    Args:
        model: The scene model as loaded; the renderer keeps its own copies.
        width: Image width in pixels.
        height: Image height in pixels.
        color: RGB of the phantom.
        alpha: The phantom's opacity, 0..1.
        jpeg_quality: JPEG quality of :meth:`render_jpeg` (the robot side's 70 by default).
    """

    def __init__(self, model: mujoco.MjModel, width: int = 320, height: int = 240,
                 color: tuple[int, int, int] = (120, 220, 255), alpha: float = 0.4, *, jpeg_quality: int = 70) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"phantom alpha {alpha!r} is outside [0, 1]")
        if width < 1 or height < 1:
            raise ValueError(f"synthetic view size {width}x{height} must be positive")
        m = _render_copy(model, width, height)
        m.vis.headlight.active = 1
        m.vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
        m.vis.headlight.diffuse[:] = (0.55, 0.55, 0.55)
        self._model = m
        phantom = copy.deepcopy(m)
        robot_body = np.array([is_robot_body(phantom, b) for b in range(phantom.nbody)], dtype=bool)
        for g in range(phantom.ngeom):
            if not robot_body[int(phantom.geom_bodyid[g])] or int(phantom.geom_group[g]) not in _VISUAL_GROUPS:
                phantom.geom_group[g] = _HIDDEN_GROUP
        self._phantom_model = phantom
        self._kin = Kinematics(m)
        self._kin_phantom = Kinematics(phantom)
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # no site markers in a scene generator's picture
        self._perturb = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.width, self.height = width, height
        self.rgba = np.array([*(c / 255.0 for c in color), alpha], dtype=np.float32)
        self.jpeg_quality = jpeg_quality
        self._image = np.zeros((height, width, 3), dtype=np.uint8)
        self._bound = _BoundRenderer("SyntheticRenderer", "render()", "the synthetic view", m, width, height)

    def render(self, view: SyntheticView, q: Mapping[str, float],
               free: Mapping[str, Sequence[float]] | None = None,
               q_phantom: Mapping[str, float] | None = None) -> npt.NDArray[np.uint8]:
        """The (height, width, 3) RGB picture (one reused buffer: copy it to keep it).

        Args:
            view: The viewpoint and its pan/tilt/zoom.
            q: Joint positions (rad, m) the robots are drawn at (telemetry's).
            free: World poses (x, y, z, qw, qx, qy, qz) of free bodies (the ORUs), by body name; others keep theirs.
            q_phantom: The phantom's joints; None draws no phantom.

        Unknown names and non-finite values are ignored, a degenerate quaternion keeps that body's last pose.

        Raises:
            OverlayUnavailableError: If no offscreen renderer can be made (then and at every later call).
            RuntimeError: From another thread than the first call's.
        """
        renderer = self._bound.get()
        kin = self._kin
        kin.set_joints(q)
        for body, pose in (free or {}).items():
            if body in kin.free_adr and len(pose) == 7 and all(map(math.isfinite, pose)):
                try:
                    kin.set_free(body, pose[:3], pose[3:])
                except ValueError:
                    pass
        kin.forward()
        self._aim(view)
        renderer.update_scene(kin.data, camera=self._camera, scene_option=self._option)
        scene = renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        if q_phantom is not None:
            pk = self._kin_phantom
            pk.set_joints(q_phantom)
            pk.forward()
            first = scene.ngeom
            mujoco.mjv_addGeoms(self._phantom_model, pk.data, self._option, self._perturb,
                                int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scene)
            for i in range(first, scene.ngeom):
                g = scene.geoms[i]
                g.rgba[:] = self.rgba
                g.matid = -1  # the uniform tint, not the part's material
                g.transparent = 1
                g.castshadow = 0
        return renderer.render(out=self._image)

    def render_jpeg(self, view: SyntheticView, q: Mapping[str, float],
                    free: Mapping[str, Sequence[float]] | None = None,
                    q_phantom: Mapping[str, float] | None = None) -> bytes:
        """:meth:`render` as a JPEG (libjpeg-turbo, 4:2:0, as the robot side's frames)."""
        rgb = self.render(view, q, free, q_phantom)
        return simplejpeg.encode_jpeg(rgb, quality=self.jpeg_quality, colorspace="RGB", colorsubsampling="420")

    def _aim(self, view: SyntheticView) -> None:
        target, offset, azimuth, elevation, distance, fovy, relative = view.camera()
        data = self._kin.data
        lookat = np.array(offset, dtype=np.float64)
        if target is not None:
            bid = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_BODY, target)
            if bid >= 0:
                xmat = data.xmat[bid].reshape(3, 3)
                lookat = data.xpos[bid] + xmat @ lookat
                if relative:
                    azimuth += math.degrees(math.atan2(xmat[1, 0], xmat[0, 0]))
        cam = self._camera
        cam.lookat[:] = lookat
        cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
        self._model.vis.global_.fovy = fovy  # a free camera's field of view

    def close(self) -> None:
        """Releases the GL context, on the thread that rendered; the renderer cannot be used after."""
        self._bound.close()


def _axis(ptz: Mapping[str, float], key: str, modelled: float) -> float:
    value = float(ptz.get(key, modelled))
    return value if math.isfinite(value) else modelled  # one bad sample must not blank the overlay


def tint(frame: npt.NDArray[np.uint8], mask: _BoolImage, color: npt.ArrayLike, alpha: float) -> npt.NDArray[np.uint8]:
    """``frame`` (H, W, 3) with ``(1 - alpha) * frame + alpha * color`` where ``mask`` is set and ``color``
    itself on the mask's outline, which keeps a part a few pixels wide visible at any alpha."""
    rgb = np.asarray(color, dtype=np.float32)
    out = frame.astype(np.float32)
    out[mask] = (1.0 - alpha) * out[mask] + alpha * rgb
    out[outline(mask)] = rgb
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def outline(mask: _BoolImage) -> _BoolImage:
    """The mask pixels with a 4-neighbour outside the mask; beyond the image edge counts as inside, so a
    phantom running out of the picture is not boxed in by a line along the border."""
    p = np.pad(mask, 1, mode="edge")
    interior = p[1:-1, 1:-1] & p[:-2, 1:-1] & p[2:, 1:-1] & p[1:-1, :-2] & p[1:-1, 2:]
    return mask & ~interior
