"""Viser 3-D view of a MuJoCo model: one mesh per moving body, posed from joint positions.

The geometry and the kinematics are :mod:`robots.visuals` (shared with the Foxglove scene of
``recording/foxglove.py``); this module only puts them into viser.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Mapping, Sequence

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
import viser

from robots.visuals import (
    Kinematics,
    apply_couplings,
    body_visual_geoms,
    body_visual_mesh,
    geom_parts,
    is_static_body,
    joint_couplings,
    merge_parts,
    quat_to_mat,
)
from server.protocol import messages as msg
from server.protocol.vocabulary import NECK_CAMERAS
from workstation_ui.model.features.viewpoints import CameraPose

__all__ = ["AddBodyNode", "RobotSceneView", "apply_couplings", "body_visual_mesh", "joint_couplings", "light_scene",
           "ptz_camera_quat"]

POSE_EPS = 1e-6
"""A body is re-sent only when a position component (m) or quaternion component moves more than this."""

_FloatArray = npt.NDArray[np.float64]

AddBodyNode = Callable[[str, trimesh.Trimesh, _FloatArray, _FloatArray], viser.SceneNodeHandle]
"""Adds one moving body's node: (node name, mesh in the body frame, position, wxyz) -> its handle."""


def ptz_camera_quat(quat0: npt.ArrayLike, pan_deg: float, tilt_deg: float) -> _FloatArray:
    """The ``cam_quat`` of a camera panned and tilted from its modelled ``quat0``, as
    ``server.sim.cameras.CameraRig`` writes it: pan about the mount's z, then tilt about the camera's own x."""
    pan_q, tilt_q, q, out = np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    mujoco.mju_axisAngle2Quat(pan_q, np.array([0.0, 0.0, 1.0]), math.radians(pan_deg))
    mujoco.mju_axisAngle2Quat(tilt_q, np.array([1.0, 0.0, 0.0]), math.radians(tilt_deg))
    mujoco.mju_mulQuat(q, pan_q, np.asarray(quat0, dtype=np.float64))
    mujoco.mju_mulQuat(out, q, tilt_q)
    return out


def light_scene(server: viser.ViserServer, model: mujoco.MjModel | None = None) -> None:
    """Lights the 3-D view for depth (issue 20: "no lighting contrast to judge depth by"): the model's sun as the key
    light, two weaker fills from the other sides so no face is black, and a lamp over the worksite, instead of
    viser's default lights and image-based environment. The environment map was the only light the white bay, booms
    and arms had, so they read as one flat white; and in a software-rendered browser its HDR image took seconds to
    decode, the scene meanwhile nearly black. viser's ambient and hemisphere lights did not light these meshes
    (measured: ambient at 3.0 left every face turned from the other lights black), hence the directional fills.
    No shadows: on the software renderer they cost more than the rest of the scene."""
    server.scene.configure_default_lights(enabled=False, cast_shadow=False)
    server.scene.configure_environment_map(hdri=None)
    sun = np.array([0.3, -0.25, -1.0])
    if model is not None:
        for i in range(model.nlight):
            if model.light(i).name == "sun":
                sun = np.asarray(model.light_dir[i], dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    with server.atomic():
        # A directional light shines from its position toward the origin: the key up the sun's beam, the fills from
        # the opposite side and from below (the bay's lit floor, as it were).
        for name, position, intensity in (("sun", -20.0 * sun, 2.0), ("fill", (20.0, 12.0, 6.0), 0.9),
                                          ("floor", (-6.0, -10.0, -14.0), 0.6), ("aft", (-30.0, 4.0, 4.0), 0.5)):
            server.scene.add_light_directional(f"/lights/{name}", intensity=intensity,
                                               position=tuple(float(v) for v in position))
        server.scene.add_light_point("/lights/worksite", intensity=20.0, distance=0.0, decay=2.0,
                                     position=(-8.8, -1.2, 2.6))


class RobotSceneView:
    """Draws every body of an MjModel as a viser mesh and poses the moving ones from joint positions.

    Both options default to drawing the whole model in its own colours. `bodies` chooses the bodies
    drawn (static or moving; the rest are left out of the scene entirely) and `add_body_node` makes each
    moving body's node, so a view of some bodies in another style (the phantom robot,
    `views/phantom.py`) shares this FK and push logic instead of repeating it.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        root: str = "/world",
        *,
        bodies: Callable[[int], bool] | None = None,
        add_body_node: AddBodyNode | None = None,
    ) -> None:
        self._server = server
        self._model = model
        self._kin = Kinematics(model)
        self._data = self._kin.data
        self._root = root.rstrip("/")
        self._lock = threading.Lock()
        self.unknown_joints: set[str] = set()


        static_geoms: list[int] = []
        moving: list[tuple[int, trimesh.Trimesh]] = []
        for b in range(model.nbody):
            if bodies is not None and not bodies(b):
                continue
            if is_static_body(model, b):
                static_geoms.extend(body_visual_geoms(model, b))
            else:
                mesh = body_visual_mesh(model, b)
                if mesh is not None:
                    moving.append((b, mesh))

        self._static_handle: viser.GlbHandle | None = None
        static_parts = geom_parts(
            model,
            static_geoms,
            np.asarray(self._data.geom_xmat[static_geoms]).reshape(-1, 3, 3),
            np.asarray(self._data.geom_xpos[static_geoms]).reshape(-1, 3),
        )
        self._body_ids = np.array([b for b, _ in moving], dtype=np.int64)
        self._names = tuple(model.body(b).name or f"body{b}" for b, _ in moving)
        self._handles: dict[str, viser.SceneNodeHandle] = {}
        if add_body_node is None:
            def add_body_node(node: str, mesh: trimesh.Trimesh, position: _FloatArray,
                              wxyz: _FloatArray) -> viser.SceneNodeHandle:
                return server.scene.add_mesh_trimesh(node, mesh, position=tuple(position), wxyz=tuple(wxyz))
        used = {"static"}
        with server.atomic():
            if static_parts:
                self._static_handle = server.scene.add_mesh_trimesh(
                    f"{self._root}/static", merge_parts(static_parts)
                )
            for name, (b, mesh) in zip(self._names, moving, strict=True):
                # A '/' would make viser nest the node under another body's frame and double-apply poses.
                node = name.replace("/", "_")
                while node in used:
                    node = f"{node}_"
                used.add(node)
                self._handles[name] = add_body_node(
                    f"{self._root}/{node}", mesh, np.array(self._data.xpos[b]), np.array(self._data.xquat[b])
                )
        self._sent_pos = np.array(self._data.xpos[self._body_ids]).reshape(-1, 3)
        self._sent_quat = np.array(self._data.xquat[self._body_ids]).reshape(-1, 4)

    @property
    def model(self) -> mujoco.MjModel:
        return self._model

    @property
    def body_names(self) -> tuple[str, ...]:
        """The moving bodies that have a node, in node order (static bodies share `{root}/static`)."""
        return self._names

    @property
    def handles(self) -> Mapping[str, viser.SceneNodeHandle]:
        """The scene node of each moving body, by body name (a `viser.GlbHandle` unless `add_body_node`
        made another kind)."""
        return self._handles

    @property
    def static_handle(self) -> viser.GlbHandle | None:
        """The single node holding every body welded to the world, or None if there are none."""
        return self._static_handle

    def camera_pose(self, name: str, ptz: msg.PtzSample | None = None) -> CameraPose | None:
        """Where a model camera is and looks, posed with the view's last joints and pointed by the robot side's
        pan, tilt and zoom (``ptz``, from ``fts/state``; None: its mounting pointing and modelled field of view);
        None for a camera the model does not have. A neck camera's pan and tilt are its joints' angles, already in
        the joints (issue 20); only its zoom applies here. MuJoCo cameras look down their -z with +y up."""
        cam = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cam < 0:
            return None
        quat, fovy = self._model.cam_quat[cam], float(self._model.cam_fovy[cam])
        if ptz is not None and all(map(math.isfinite, (ptz.pan, ptz.tilt, ptz.fovy))):
            if name not in NECK_CAMERAS:
                quat = ptz_camera_quat(quat, ptz.pan, ptz.tilt)
            fovy = ptz.fovy if 0.0 < ptz.fovy < 180.0 else fovy
        with self._lock:
            body = int(self._model.cam_bodyid[cam])
            rot = np.asarray(self._data.xmat[body]).reshape(3, 3) @ quat_to_mat(quat)
            pos = np.asarray(self._data.xpos[body]) + np.asarray(self._data.xmat[body]).reshape(3, 3) @ \
                self._model.cam_pos[cam]
        look, up = pos - rot[:, 2], rot[:, 1]
        return CameraPose(tuple(map(float, pos)), tuple(map(float, look)), tuple(map(float, up)),  # type: ignore[arg-type]
                          math.radians(fovy))

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The hinge and slide joints `update()` accepts."""
        return tuple(self._kin.qpos_adr)

    def update(self, joint_q: Mapping[str, float]) -> None:
        """Sets the named joints (others keep their last value), runs forward kinematics on the view's
        own MjData, and moves the bodies whose pose changed, all inside one `with server.atomic():` batch
        so the browser gets one update per call.

        Names the view does not know (or joints that are not hinge/slide) are collected in
        `unknown_joints`; non-finite values are ignored so one bad telemetry sample cannot blank the scene.
        """
        with self._lock:
            self.unknown_joints |= self._kin.set_joints(joint_q)
            self._push()

    def update_free(self, body_name: str, pos: Sequence[float], wxyz: Sequence[float]) -> None:
        """Places a free-floating body (world frame position and wxyz quaternion) and pushes the change.

        Raises KeyError if the body has no free joint.
        """
        with self._lock:
            self._kin.set_free(body_name, pos, wxyz)
            self._push()

    def remove(self) -> None:
        """Removes every node this view added from the scene."""
        with self._lock, self._server.atomic():
            for handle in self._handles.values():
                handle.remove()
            if self._static_handle is not None:
                self._static_handle.remove()
            self._handles = {}
            self._static_handle = None
            self._names = ()
            self._body_ids = self._body_ids[:0]
            self._sent_pos = self._sent_pos[:0]
            self._sent_quat = self._sent_quat[:0]

    def _push(self) -> None:
        self._kin.forward()
        pos = self._data.xpos[self._body_ids]
        quat = self._data.xquat[self._body_ids]
        moved = (np.abs(pos - self._sent_pos).max(axis=1, initial=0.0) > POSE_EPS) | (
            np.abs(quat - self._sent_quat).max(axis=1, initial=0.0) > POSE_EPS
        )
        idx = np.flatnonzero(moved)
        if idx.size == 0:
            return
        with self._server.atomic():
            for i in idx:
                handle = self._handles[self._names[i]]
                handle.position = pos[i]
                handle.wxyz = quat[i]
        self._sent_pos[idx] = pos[idx]
        self._sent_quat[idx] = quat[idx]
