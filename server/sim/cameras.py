"""Camera pan/tilt/zoom as camera parameters, and offscreen rendering of any camera from a snapshot.

Pan, tilt and zoom are not physical joints here: the bay CCTV (seed TR-05: pan, tilt and zoom at each
corner of the bay) and the RMS elbow camera (TR-04: pan and tilt; zoom is our assumption) are MuJoCo
cameras whose orientation (``model.cam_quat``) and vertical field of view (``model.cam_fovy``) the
:class:`CameraRig` rewrites as it slews, so that ``mj_camlight`` and the renderer see them. Limits and
rates come from the robots' ``control.toml`` (``[cameras.ptz.<name>]``); all are assumptions (NIS, DIGEST
3.4). The FTS head camera sits in the head body on its pan/tilt neck (WH-18): its table names the neck's
joints, so its pan and tilt command ``fts_head_pan`` / ``fts_head_tilt`` through their servos and read back
their angles, and only its zoom is a camera parameter (issue 20: the PTZ keys point it as they do a bay camera).

Rendering is done by :class:`CameraRenderer` from a :class:`RenderSnapshot`, never from the physics
``MjData``: the loop thread copies what rendering needs at the video rate and the render thread applies it
to its own model copy and ``MjData``. No threads here; the composition root owns them (STACK-NOTES s.2:
an EGL renderer is bound to the thread that created it).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from server.sim.config import PtzControl
from server.sim.exceptions import OutOfRangeError, UnknownNameError
from server.sim.servo import Servos
from server.sim.world import World

MAX_RENDER_LIGHTS = 8
"""MuJoCo's OpenGL renderer lights the scene with the first 8 active lights, the headlight included, and
silently ignores the rest (measured with mujoco 4.0.1: a 9th active light leaves the image unchanged)."""

_AXES = ("pan", "tilt", "fovy")

# The modelled (MJCF) camera orientations and fields of view of each World, recorded the first time a rig
# is built on it: a rig rewrites model.cam_quat, and a new SimLoop on the same World (tests do this) must
# start again from the modelled pointing, not from wherever the previous rig left the cameras.
_PRISTINE: weakref.WeakKeyDictionary[World, tuple[np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _axis_quat(axis: tuple[float, float, float], angle_rad: float) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_axisAngle2Quat(out, np.array(axis, dtype=float), angle_rad)
    return out


class CameraRig:
    """Commanded and actual pan, tilt and fovy (degrees) of every camera with a ``[cameras.ptz.*]`` table.

    ``pan`` turns the camera about its mount's vertical (the parent body's z axis: world up for the bay
    cameras, the lower boom's z for the elbow camera; + turns the view left), ``tilt`` about the camera's
    own horizontal axis (+ raises the view), both as offsets from the modelled pointing; ``fovy`` is the
    vertical field of view. :meth:`step` slews each axis toward its target at a constant rate.

    A camera on a neck (``PtzControl.joints``) is pointed by those joints instead: its pan/tilt targets go to
    their servos (``servos``), its actual pan and tilt are their angles, and only its fovy is slewed here.

    Args:
        world: The world whose model's camera parameters this rig owns.
        servos: The servos that drive the neck joints; without them a neck camera's pan/tilt targets are only
            recorded (a review model that poses the joints from telemetry).
    """

    def __init__(self, world: World, servos: Servos | None = None) -> None:
        self._model = world.model
        self._data = world.data
        self._servos = servos
        if world not in _PRISTINE:
            _PRISTINE[world] = (world.model.cam_quat.copy(), world.model.cam_fovy.copy())
        self._quat0, fovy0 = _PRISTINE[world]
        controls: dict[str, PtzControl] = {}
        # name -> (rig row, pan joint index, tilt joint index, pan qpos address, tilt qpos address, tilt sign)
        self._necks: dict[str, tuple[int, int, int, int, int, float]] = {}
        for rc in world.controls.values():
            for table in rc.ptz:
                p = self._resolve_neck(world, table) if table.joints else table
                if p.joints:
                    pan_j, tilt_j = world.joint(str(p.pan_joint)), world.joint(str(p.tilt_joint))
                    self._necks[p.name] = (len(controls), world.joint_index[pan_j.name],
                                           world.joint_index[tilt_j.name], pan_j.qpos_adr, tilt_j.qpos_adr,
                                           p.tilt_sign)
                controls[p.name] = p
        self.controls = controls
        self.necks: tuple[str, ...] = tuple(self._necks)
        """The cameras pointed by neck joints (their pose follows the kinematics; only fovy is written)."""
        self.names: tuple[str, ...] = tuple(controls)
        self._all_cameras = tuple(world.model.camera(i).name for i in range(world.model.ncam))
        ids = []
        for name, pc in controls.items():
            cid = mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cid < 0:
                raise UnknownNameError(f"control.toml gives pan/tilt/zoom for camera {name!r}, not in the model")
            if not (pc.pan[0] <= 0 <= pc.pan[1] and pc.tilt[0] <= 0 <= pc.tilt[1]
                    and pc.fovy[0] <= fovy0[cid] <= pc.fovy[1]):
                raise OutOfRangeError(f"camera {name}: the modelled pointing (pan 0, tilt 0, fovy {fovy0[cid]:g}) "
                                      f"must lie inside its limits")
            ids.append(cid)
        self._ids = np.array(ids, dtype=int)
        self._index = {name: i for i, name in enumerate(self.names)}
        self._neck_rows = [name in self._necks for name in self.names]
        self._neck_seen: tuple[tuple[float, float], ...] = ()
        self._neck_base: dict[str, tuple[float, float, float]] | None = None
        self._neck_report: dict[str, tuple[float, float, float]] = {}
        self._lo = np.array([[pc.pan[0], pc.tilt[0], pc.fovy[0]] for pc in controls.values()]).reshape(-1, 3)
        self._hi = np.array([[pc.pan[1], pc.tilt[1], pc.fovy[1]] for pc in controls.values()]).reshape(-1, 3)
        self._rate = np.array([[pc.pan_rate, pc.tilt_rate, pc.zoom_rate] for pc in controls.values()]).reshape(-1, 3)
        for row, *_ in self._necks.values():
            # A neck's pan/tilt columns only record the command (its servos slew the joints): they land at once.
            self._rate[row, :2] = math.inf
        home = np.column_stack([np.zeros(len(ids)), np.zeros(len(ids)), fovy0[self._ids]]).reshape(-1, 3)
        self.target = home.copy()
        self.actual = home.copy()
        # Restore the modelled values of every camera, so a rig on a reused World starts at home.
        self._model.cam_quat[:] = self._quat0
        self._model.cam_fovy[:] = fovy0
        self._moving = False
        self._reported: dict[str, tuple[float, float, float]] = {}
        self._refresh_report()

    def set_target(self, camera: str, pan: float | None = None, tilt: float | None = None,
                   fovy: float | None = None) -> tuple[float, float, float]:
        """Sets absolute targets (degrees) for any subset of the axes; returns the camera's whole target.

        Raises:
            UnknownNameError: For a camera without pan/tilt/zoom (naming the ones that have it).
            OutOfRangeError: For a non-finite value, one outside the camera's limits, or no axis at all.
        Nothing changes unless every given value is valid.
        """
        i = self._index.get(camera)
        if i is None:
            ptz = ", ".join(self.names)
            if camera in self._all_cameras:
                raise UnknownNameError(f"camera {camera!r} has no pan/tilt/zoom; cameras with it: {ptz}")
            raise UnknownNameError(f"unknown camera {camera!r}; cameras with pan/tilt/zoom: {ptz}")
        values = (pan, tilt, fovy)
        if all(v is None for v in values):
            raise OutOfRangeError(f"camera_ptz for {camera}: give at least one of pan, tilt, fovy")
        for k, v in enumerate(values):
            if v is None:
                continue
            if not math.isfinite(v):
                raise OutOfRangeError(f"{_AXES[k]} for {camera} must be finite, got {v!r}")
            lo, hi = self._lo[i, k], self._hi[i, k]
            if not lo <= v <= hi:
                raise OutOfRangeError(f"{_AXES[k]} {v:g} deg for {camera} is outside its limits [{lo:g}, {hi:g}] deg")
        for k, v in enumerate(values):
            if v is not None:
                self.target[i, k] = v
        neck = self._necks.get(camera)
        if neck is not None and self._servos is not None:
            _, pan_j, tilt_j, _, _, sign = neck
            if pan is not None:
                self._servos.set_target(pan_j, math.radians(pan))
            if tilt is not None:
                self._servos.set_target(tilt_j, sign * math.radians(tilt))
        self._moving = True
        return self.target_of(camera)

    def drives_joints(self, camera: str, pan: float | None, tilt: float | None) -> bool:
        """Whether this command would move neck joints (refused under an emergency stop, as any joint target)."""
        return camera in self._necks and (pan is not None or tilt is not None)

    def target_of(self, camera: str) -> tuple[float, float, float]:
        """The camera's whole target (deg); a neck camera's pan and tilt are its servos' targets, whoever set
        them (a ``joint_target`` on the neck too, or the keyframe before any command)."""
        i = self._index[camera]
        neck = self._necks.get(camera)
        if neck is not None and self._servos is not None:
            _, pan_j, tilt_j, _, _, sign = neck
            target = self._servos.target
            return (math.degrees(float(target[pan_j])), sign * math.degrees(float(target[tilt_j])),
                    float(self.target[i, 2]))
        return float(self.target[i, 0]), float(self.target[i, 1]), float(self.target[i, 2])

    def step(self, dt: float) -> None:
        """Slews every axis toward its target by at most its rate times ``dt``, and writes the model."""
        if not self._moving or dt <= 0:
            return
        err = self.target - self.actual
        reach = self._rate * dt
        # Land exactly on the target (actual + err can miss it by an ulp), else move one rate step.
        self.actual = np.where(np.abs(err) <= reach, self.target, self.actual + np.clip(err, -reach, reach))
        self._moving = bool(np.any(self.actual != self.target))
        self._write()
        self._refresh_report()

    def actual_deg(self) -> dict[str, tuple[float, float, float]]:
        """Actual (pan, tilt, fovy) in degrees by camera, a neck camera's pan and tilt read from its joints now.
        The dict is replaced, never mutated: treat it as read-only (the loop hands it to telemetry at 60 Hz
        without copying)."""
        if not self._necks:
            return self._reported
        qpos = self._data.qpos
        necks = tuple((float(qpos[pan_adr]), float(qpos[tilt_adr])) for _, _, _, pan_adr, tilt_adr, _ in
                      self._necks.values())
        if necks != self._neck_seen or self._reported is not self._neck_base:
            # Rebuilt only when a neck moved or a camera slewed: a still head costs two reads at the state rate.
            out = dict(self._reported)
            for (name, (row, *_, sign)), (q_pan, q_tilt) in zip(self._necks.items(), necks, strict=True):
                out[name] = (math.degrees(q_pan), sign * math.degrees(q_tilt), float(self.actual[row, 2]))
            self._neck_seen, self._neck_base, self._neck_report = necks, self._reported, out
        return self._neck_report

    @staticmethod
    def _resolve_neck(world: World, p: PtzControl) -> PtzControl:
        """A neck camera's limits from its joints' ranges (narrowed by the table's own) and its rates from
        their rate limits, in degrees.

        Raises:
            UnknownNameError: For a neck joint the world does not have.
            OutOfRangeError: For a table range that leaves nothing of the joint's.
        """
        pan_j, tilt_j = world.joint(str(p.pan_joint)), world.joint(str(p.tilt_joint))

        def within(axis: str, joint_deg: tuple[float, float], given: tuple[float, float]) -> tuple[float, float]:
            lo, hi = max(joint_deg[0], given[0]), min(joint_deg[1], given[1])
            if not lo <= hi:
                raise OutOfRangeError(f"[cameras.ptz.{p.name}] {axis} {list(given)} lies outside its joint's "
                                      f"range {[round(v, 3) for v in joint_deg]} deg")
            return lo, hi

        tilt_deg = sorted(p.tilt_sign * math.degrees(v) for v in (tilt_j.lower, tilt_j.upper))
        return PtzControl(
            name=p.name, pan=within("pan", (math.degrees(pan_j.lower), math.degrees(pan_j.upper)), p.pan),
            tilt=within("tilt", (tilt_deg[0], tilt_deg[1]), p.tilt), fovy=p.fovy,
            pan_rate=math.degrees(pan_j.control.rate_limit), tilt_rate=math.degrees(tilt_j.control.rate_limit),
            zoom_rate=p.zoom_rate, pan_joint=p.pan_joint, tilt_joint=p.tilt_joint, tilt_sign=p.tilt_sign)

    def _refresh_report(self) -> None:
        self._reported = {name: (float(a[0]), float(a[1]), float(a[2])) for name, a in zip(self.names, self.actual,
                                                                                           strict=True)}

    def _write(self) -> None:
        m = self._model
        for i, cid in enumerate(self._ids):
            pan, tilt, fovy = self.actual[i]
            if self._neck_rows[i]:
                m.cam_fovy[cid] = fovy  # the neck's joints point it, through the kinematics
                continue
            # Pan pre-multiplies (about the parent body's z), tilt post-multiplies (about the camera's own
            # x, its image horizontal), so tilt stays about a horizontal axis whatever the pan.
            q = _quat_mul(_axis_quat((0.0, 0.0, 1.0), math.radians(pan)), self._quat0[cid])
            m.cam_quat[cid] = _quat_mul(q, _axis_quat((1.0, 0.0, 0.0), math.radians(tilt)))
            m.cam_fovy[cid] = fovy


@dataclass(frozen=True)
class RenderSnapshot:
    """Everything rendering needs from the physics side at one instant, copied so the render thread never
    reads the physics ``MjData`` or the model's changing camera and light parameters."""

    time: float
    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    cam_quat: np.ndarray
    cam_fovy: np.ndarray
    light_active: np.ndarray
    light_diffuse: np.ndarray
    light_specular: np.ndarray
    light_ambient: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, data: mujoco.MjData) -> RenderSnapshot:
        """Copies the state; call it on the thread that owns ``data`` (the loop thread)."""
        return cls(
            time=float(data.time),
            qpos=data.qpos.copy(),
            mocap_pos=data.mocap_pos.copy(),
            mocap_quat=data.mocap_quat.copy(),
            cam_quat=model.cam_quat.copy(),
            cam_fovy=model.cam_fovy.copy(),
            light_active=model.light_active.copy(),
            light_diffuse=model.light_diffuse.copy(),
            light_specular=model.light_specular.copy(),
            light_ambient=model.light_ambient.copy(),
        )


class CameraRenderer:
    """Renders named cameras of a snapshot offscreen (EGL or OSMesa, per ``MUJOCO_GL``), shadows off.

    It owns ``model`` (pass a copy of the physics model, ``copy.deepcopy(world.model)``), its own
    ``MjData`` and a ``mujoco.Renderer``. Create, use and close it on ONE thread: an EGL context is bound
    to the thread that made it (STACK-NOTES s.2). Creating it costs 70-540 ms.

    Args:
        model: The renderer's own model; each :meth:`load` overwrites its camera and light parameters.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int) -> None:
        self.model = model
        # The offscreen buffer must hold the image; this copy is ours, so growing it changes nothing else.
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), height)
        self.data = mujoco.MjData(model)
        self.width, self.height = width, height
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._camera_ids = {model.camera(i).name: i for i in range(model.ncam)}
        self.dropped_light_frames = 0
        """Frames rendered with more than :data:`MAX_RENDER_LIGHTS` lights on (the extra ones were dropped)."""

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self._camera_ids)

    def load(self, snap: RenderSnapshot) -> None:
        """Poses the renderer's own model and data as in ``snap`` (kinematics only: no dynamics needed)."""
        m, d = self.model, self.data
        d.time = snap.time
        d.qpos[:] = snap.qpos
        d.mocap_pos[:] = snap.mocap_pos
        d.mocap_quat[:] = snap.mocap_quat
        m.cam_quat[:] = snap.cam_quat
        m.cam_fovy[:] = snap.cam_fovy
        m.light_active[:] = snap.light_active
        m.light_diffuse[:] = snap.light_diffuse
        m.light_specular[:] = snap.light_specular
        m.light_ambient[:] = snap.light_ambient
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)  # camera and light modes that track a centre of mass need it
        mujoco.mj_camlight(m, d)

    def render(self, camera: str, out: np.ndarray | None = None) -> np.ndarray:
        """The (height, width, 3) uint8 RGB image of ``camera`` in the last loaded snapshot.

        Args:
            camera: The camera's name.
            out: A C-contiguous (height, width, 3) uint8 array to draw into and return (the render thread
                reuses one, rather than allocating an image per frame); a new array if None.

        Raises:
            UnknownNameError: For a camera the model does not have.
            ValueError: For an ``out`` of another shape or type (nothing is drawn).
        """
        if out is not None and (out.shape != (self.height, self.width, 3) or out.dtype != np.uint8
                                or not out.flags.c_contiguous):
            raise ValueError(f"out must be a C-contiguous ({self.height}, {self.width}, 3) uint8 array, got "
                             f"{out.shape} {out.dtype}")
        cid = self._camera_ids.get(camera)
        if cid is None:
            raise UnknownNameError(f"unknown camera {camera!r}; cameras: {', '.join(self._camera_ids)}")
        r = self._renderer
        r.update_scene(self.data, camera=cid)
        # Shadows and reflections are most of a frame's cost on llvmpipe (STACK-NOTES s.2).
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        if r.scene.nlight > MAX_RENDER_LIGHTS:
            self.dropped_light_frames += 1
        return r.render(out=out)

    def close(self) -> None:
        """Releases the GL context; call it on the thread that created the renderer."""
        self._renderer.close()

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
