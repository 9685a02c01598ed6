"""The Foxglove well-known messages derived from the bus stream, so Foxglove shows the robot without a custom panel
(docs/recording.md, "Foxglove").

:class:`FoxgloveDeriver` runs on the recorder's writer thread (:mod:`recording.recorder`) and owns a private
copy of the scene model's kinematics (:class:`robots.visuals.Kinematics`, the one the station's 3-D view uses):

- ``foxglove/tf`` (``FrameTransforms``), per state: every moving body's frame (the body's name) and every
  camera's frame (the camera's name), each as a child of ``world``. One flat tree rather than MuJoCo's body
  tree: a frame's transform *is* its world pose, which is what a reader of the recording wants, and a client
  that missed a message cannot be left with a broken chain.
- ``foxglove/scene`` (``SceneUpdate``), once per file, on an info change and for a new live subscriber: one
  entity per moving body in its own frame (``frame_locked``, so it follows the transforms), one per static body
  in ``world``, and the keep-out and caution regions of ``Info.regions`` translucent in ``world``.
- ``foxglove/joints`` (``JointStates``), per state: every joint of ``State.joints`` with a finite position and rate.
- ``foxglove/cw`` (``Log``): a caution (level warning) or warning (level error) as it comes on, and info as it
  clears, named by the annunciator id.
- ``foxglove/calibration/<camera>`` (``CameraCalibration``), with the scene and when a camera zooms: a pinhole
  of the info's video size and the camera's field of view, for each camera that streams, so the 3-D panel can
  project ``<prefix>/video/<camera>`` into the scene.

A camera's frame is the optical convention Foxglove's ``CameraCalibration`` expects (z forward, x right, y down),
not MuJoCo's (looking along -z, y up), so a ``CompressedImage`` with ``frame_id`` = the camera sits in the 3-D
panel the right way round. ``python -m recording.foxglove`` prints the Foxglove layout
(``docs/foxglove/fts-workstation-layout.json``).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt
from foxglove.messages import (
    CameraCalibration,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    JointState,
    JointStates,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

import robots
from recording.model import CW_TOPIC, DERIVED_PREFIX, JOINTS_TOPIC, SCENE_TOPIC, TF_TOPIC
from robots.visuals import Kinematics, body_visual_geoms, geom_primitive, geom_rgba, is_static_body
from server.protocol import messages as msg
from server.protocol.keys import Keys
from server.protocol.vocabulary import NECK_CAMERAS

__all__ = ["CALIBRATION_TOPIC", "REGION_COLOURS", "WORLD_FRAME", "FoxgloveDeriver", "calibration_topic", "layout"]

WORLD_FRAME = "world"
"""The root of every transform and the frame of the static bodies and the regions (MuJoCo's world body)."""

REGION_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "keep_out": (0.9, 0.1, 0.1, 0.25),
    "caution_region": (1.0, 0.65, 0.0, 0.18),
}
"""RGBA of a region by kind: translucent, so what is inside stays visible."""

REGION_ENTITY_PREFIX = "region/"

CALIBRATION_TOPIC = f"{DERIVED_PREFIX}/calibration"
"""``<this>/<camera>``: the camera's ``CameraCalibration``."""


def calibration_topic(camera: str) -> str:
    return f"{CALIBRATION_TOPIC}/{camera}"


_CW_LEVELS = {"caution": LogLevel.Warning, "warning": LogLevel.Error}

# MuJoCo's camera looks along its -z with y up; the optical frame looks along +z with y down: a half turn about x.
_OPTICAL_FROM_MUJOCO = np.array([0.0, 1.0, 0.0, 0.0])

_FloatArray = npt.NDArray[np.float64]
_Primitives = dict[str, list[Any]]
"""A SceneEntity's primitive lists by field name (``cubes``, ``spheres``, ...)."""


def _stamp(log_time_ns: int) -> Timestamp:
    return Timestamp(sec=log_time_ns // 1_000_000_000, nsec=log_time_ns % 1_000_000_000)


def _pose(pos: Sequence[float], wxyz: Sequence[float]) -> Pose:
    return Pose(position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                orientation=Quaternion(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0])))


def _colour(rgba: Sequence[float]) -> Color:
    return Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _quat_mul(a: npt.ArrayLike, b: npt.ArrayLike) -> _FloatArray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


def _axis_quat(axis: tuple[float, float, float], angle: float) -> _FloatArray:
    s = math.sin(0.5 * angle)
    return np.array([math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s])


def _quat_mul_rows(a: _FloatArray, b: _FloatArray) -> _FloatArray:
    """Row-wise Hamilton products of two (n, 4) wxyz arrays (one numpy pass instead of n MuJoCo calls)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=1)


def _shape(prims: _Primitives, shape: int | str, size: Sequence[float], pos: _FloatArray, wxyz: _FloatArray,
           colour: Color) -> bool:
    """Adds one MuJoCo-style shape (box half extents, sphere/ellipsoid radii, cylinder or capsule radius and half
    length along z) as Foxglove primitives; False if the shape has no Foxglove primitive."""
    geom = mujoco.mjtGeom
    if shape in (geom.mjGEOM_BOX, "box"):
        prims["cubes"].append(CubePrimitive(pose=_pose(pos, wxyz), color=colour,
                                            size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2])))
    elif shape in (geom.mjGEOM_SPHERE, "sphere"):
        d = 2.0 * float(size[0])
        prims["spheres"].append(SpherePrimitive(pose=_pose(pos, wxyz), color=colour, size=Vector3(x=d, y=d, z=d)))
    elif shape == geom.mjGEOM_ELLIPSOID:
        prims["spheres"].append(SpherePrimitive(pose=_pose(pos, wxyz), color=colour,
                                                size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2])))
    elif shape in (geom.mjGEOM_CYLINDER, geom.mjGEOM_CAPSULE, "capsule"):
        r, half = float(size[0]), float(size[1])
        d = 2.0 * r
        prims["cylinders"].append(CylinderPrimitive(pose=_pose(pos, wxyz), color=colour, bottom_scale=1.0,
                                                    top_scale=1.0, size=Vector3(x=d, y=d, z=2.0 * half)))
        if shape != geom.mjGEOM_CYLINDER:  # a capsule: the cylinder and a sphere on each end
            axis = np.empty(9)
            mujoco.mju_quat2Mat(axis, wxyz)
            z = axis.reshape(3, 3)[:, 2] * half
            for end in (pos + z, pos - z):
                prims["spheres"].append(SpherePrimitive(pose=_pose(end, wxyz), color=colour,
                                                        size=Vector3(x=d, y=d, z=d)))
    else:
        return False
    return True


def _geom_primitives(model: mujoco.MjModel, geom_ids: Sequence[int], positions: _FloatArray,
                     quats: _FloatArray) -> _Primitives:
    """The geoms as Foxglove primitives, each at its given pose (in the entity's frame)."""
    prims: _Primitives = {"cubes": [], "spheres": [], "cylinders": [], "triangles": []}
    for g, pos, wxyz in zip(geom_ids, positions, quats, strict=True):
        colour = _colour(geom_rgba(model, g))
        gtype = int(model.geom_type[g])
        if gtype == mujoco.mjtGeom.mjGEOM_PLANE:
            size = model.geom_size[g]
            if size[0] > 0 and size[1] > 0:  # a finite plane: a thin slab (an infinite one is not drawn)
                prims["cubes"].append(CubePrimitive(pose=_pose(pos, wxyz), color=colour,
                                                    size=Vector3(x=2 * size[0], y=2 * size[1], z=1e-3)))
            continue
        if _shape(prims, gtype, model.geom_size[g], pos, wxyz, colour):
            continue
        mesh = geom_primitive(model, g)  # a mesh: its triangles as they are
        if mesh is None:
            continue
        verts, faces = mesh
        prims["triangles"].append(TriangleListPrimitive(
            pose=_pose(pos, wxyz), color=colour,
            points=[Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in verts.tolist()],
            indices=[int(i) for i in faces.reshape(-1).tolist()]))
    return prims


class FoxgloveDeriver:
    """Derives the Foxglove transforms, scene, joints and C&W logs from the bus's state and info.

    Args:
        model: The scene model to pose; the scene the station's 3-D view draws by default. Not modified: the
            cameras' pan and tilt are applied here, not written into ``cam_quat``.
    """

    def __init__(self, model: mujoco.MjModel | None = None) -> None:
        self.model = model if model is not None else robots.load_scene_model()
        m = self.model
        self._kin = Kinematics(m)
        data = self._kin.data
        self._moving = np.array([b for b in range(m.nbody) if not is_static_body(m, b)], dtype=np.int64)
        self.frames: tuple[str, ...] = tuple(self._body_name(b) for b in self._moving)
        """The moving bodies' frames, in transform order (before the cameras')."""
        taken = set(self.frames) | {WORLD_FRAME}
        cams = [c for c in range(m.ncam) if m.camera(c).name and m.camera(c).name not in taken]
        self.cameras: tuple[str, ...] = tuple(m.camera(c).name for c in cams)
        """The cameras with a frame of their own (a camera named like a body has none)."""
        self._cam_body = np.array([int(m.cam_bodyid[c]) for c in cams], dtype=np.int64)
        self._cam_pos = np.array([m.cam_pos[c] for c in cams]).reshape(-1, 3)
        self._cam_quat = np.array([m.cam_quat[c] for c in cams]).reshape(-1, 4)
        self._frames = self.frames + self.cameras
        # The cameras' local frames change only when one is pointed: kept with the pointing they were made for.
        self._cam_pointing: tuple[tuple[float, float], ...] | None = None
        self._cam_local = np.zeros((len(cams), 4))
        self._free = tuple(self._kin.free_adr)
        self._fovy = {m.camera(c).name: float(m.cam_fovy[c]) for c in cams}
        self._video_size: tuple[int, int] | None = None
        self._streamed: tuple[str, ...] = ()
        self._cw: dict[str, tuple[str, str]] = {}

        # The bodies' geometry never changes: built once, only the regions depend on the info.
        self._bodies: list[tuple[str, str, bool, _Primitives]] = []
        for b in range(m.nbody):
            geoms = body_visual_geoms(m, b)
            if not geoms:
                continue
            if is_static_body(m, b):
                quats = np.empty((len(geoms), 4))
                for i, g in enumerate(geoms):
                    mujoco.mju_mat2Quat(quats[i], data.geom_xmat[g])
                prims = _geom_primitives(m, geoms, np.asarray(data.geom_xpos[geoms]), quats)
                self._bodies.append((self._body_name(b), WORLD_FRAME, False, prims))
            else:
                prims = _geom_primitives(m, geoms, np.asarray(m.geom_pos[geoms]), np.asarray(m.geom_quat[geoms]))
                self._bodies.append((self._body_name(b), self._body_name(b), True, prims))
        self._regions: tuple[tuple[msg.Region, ...], list[tuple[str, _Primitives]]] = ((), [])
        """The last info's regions and their primitives: an info is asked for again every few seconds."""
        self._region_ids: set[str] = set()

    def _body_name(self, b: int) -> str:
        return self.model.body(int(b)).name or f"body{int(b)}"

    @property
    def visual_bodies(self) -> tuple[str, ...]:
        """The bodies that have a scene entity (those with visual geoms), static and moving."""
        return tuple(name for name, _, _, _ in self._bodies)

    # -- the scene ---------------------------------------------------------------------------------------

    def scene(self, info: msg.Info | None, log_time_ns: int) -> list[tuple[str, Any]]:
        """The scene's geometry and ``info``'s regions (none without an info) as one ``SceneUpdate``."""
        ts = _stamp(log_time_ns)
        regions = info.regions if info is not None else ()
        if self._regions[0] != regions:
            self._regions = (regions, [(f"{REGION_ENTITY_PREFIX}{r.name}", prims) for r in regions
                                       if (prims := self._region(r)) is not None])
        region_prims = self._regions[1]
        entities = [SceneEntity(timestamp=ts, frame_id=frame, id=name, frame_locked=locked, **prims)
                    for name, frame, locked, prims in self._bodies]
        entities += [SceneEntity(timestamp=ts, frame_id=WORLD_FRAME, id=name, **prims) for name, prims in region_prims]
        current = {name for name, _ in region_prims}
        # A region the info no longer has would otherwise stay drawn: Foxglove keeps an entity until deleted.
        deletions = [SceneEntityDeletion(timestamp=ts, type=SceneEntityDeletionType.MatchingId, id=gone)
                     for gone in sorted(self._region_ids - current)]
        self._region_ids = current
        if info is not None and info.video.width > 0 and info.video.height > 0:
            self._video_size = (int(info.video.width), int(info.video.height))
            self._streamed = tuple(c for c in self.cameras if c in info.video.cameras)
        return [(SCENE_TOPIC, SceneUpdate(deletions=deletions, entities=entities)),
                *((calibration_topic(c), self._calibration(c, ts)) for c in self._streamed)]

    def _calibration(self, camera: str, ts: Timestamp) -> CameraCalibration:
        """A pinhole with square pixels and the principal point in the middle: what MuJoCo renders."""
        assert self._video_size is not None
        w, h = self._video_size
        f = 0.5 * h / math.tan(math.radians(self._fovy[camera]) / 2.0)
        cx, cy = w / 2.0, h / 2.0
        return CameraCalibration(timestamp=ts, frame_id=camera, width=w, height=h, distortion_model="plumb_bob",
                                 D=[0.0] * 5, K=[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
                                 R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                                 P=[f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0])

    @staticmethod
    def _region(region: msg.Region) -> _Primitives | None:
        """The region's primitives, or None for one that cannot be drawn (too few or non-finite sizes): the
        info comes off the bus, and one bad region must not cost the rest of the scene."""
        needed = {"box": 3, "sphere": 1, "capsule": 2}.get(region.shape, 0)
        numbers = (*region.size[:needed], *region.position)
        if not needed or len(region.size) < needed or not all(map(math.isfinite, numbers)):
            return None
        prims: _Primitives = {"cubes": [], "spheres": [], "cylinders": []}
        colour = _colour(REGION_COLOURS.get(region.kind, REGION_COLOURS["caution_region"]))
        wxyz = np.asarray(region.quat, dtype=np.float64)
        norm = float(np.linalg.norm(wxyz))
        wxyz = wxyz / norm if norm > 0 and math.isfinite(norm) else np.array([1.0, 0.0, 0.0, 0.0])
        _shape(prims, region.shape, region.size, np.asarray(region.position, dtype=np.float64), wxyz, colour)
        return prims

    # -- per state ---------------------------------------------------------------------------------------

    def state(self, state: msg.State, log_time_ns: int) -> list[tuple[str, Any]]:
        """The transforms and joints of one state, and a log per C&W that came on or cleared since the last."""
        ts = _stamp(log_time_ns)
        kin = self._kin
        joints = state.joints
        kin.set_joints({name: j.q for name, j in joints.items()})
        for body in self._free:
            pose = state.poses.get(body)
            if pose is not None and all(map(math.isfinite, pose)):
                try:
                    kin.set_free(body, pose[:3], pose[3:])
                except ValueError:
                    pass  # a zero quaternion: the body keeps its last pose
        kin.forward()
        data = kin.data
        positions, quats = data.xpos[self._moving], data.xquat[self._moving]
        if self.cameras:
            cam_pos, cam_quat = self._camera_poses(state)
            positions, quats = np.concatenate((positions, cam_pos)), np.concatenate((quats, cam_quat))
        transforms = [
            FrameTransform(timestamp=ts, parent_frame_id=WORLD_FRAME, child_frame_id=frame,
                           translation=Vector3(x=p[0], y=p[1], z=p[2]),
                           rotation=Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]))
            for frame, p, q in zip(self._frames, positions.tolist(), quats.tolist(), strict=True)]
        out: list[tuple[str, Any]] = [
            (TF_TOPIC, FrameTransforms(transforms=transforms)),
            (JOINTS_TOPIC, JointStates(timestamp=ts, joints=[
                JointState(name=name, position=j.q, velocity=j.qd)
                for name, j in joints.items() if math.isfinite(j.q) and math.isfinite(j.qd)])),
        ]
        out += [(CW_TOPIC, log) for log in self._cw_logs(state.cw, ts)]
        for camera in self._streamed:
            ptz = state.cameras.get(camera)
            if ptz is not None and ptz.fovy != self._fovy[camera] and 0.0 < ptz.fovy < 180.0:
                self._fovy[camera] = ptz.fovy
                out.append((calibration_topic(camera), self._calibration(camera, ts)))
        return out

    def _camera_poses(self, state: msg.State) -> tuple[_FloatArray, _FloatArray]:
        """The cameras' optical frames in the world: positions (n, 3) and wxyz (n, 4)."""
        data = self._kin.data
        body_mat = data.xmat[self._cam_body].reshape(-1, 3, 3)
        positions = data.xpos[self._cam_body] + (body_mat @ self._cam_pos[:, :, None])[:, :, 0]
        pointing = tuple((p.pan, p.tilt) for p in map(state.cameras.get, self.cameras) if p is not None)
        if pointing != self._cam_pointing:
            self._cam_pointing = pointing
            self._cam_local = np.array([self._camera_local(i, state.cameras.get(name))
                                        for i, name in enumerate(self.cameras)])
        return positions, _quat_mul_rows(data.xquat[self._cam_body], self._cam_local)

    def _camera_local(self, i: int, ptz: msg.PtzSample | None) -> _FloatArray:
        """Camera ``i``'s optical frame in its body's frame at this pointing."""
        # A neck camera's pan/tilt are its joints' angles, already in its body's pose (issue 20).
        pan, tilt = (ptz.pan, ptz.tilt) if ptz is not None and self.cameras[i] not in NECK_CAMERAS else (0.0, 0.0)
        if not (math.isfinite(pan) and math.isfinite(tilt)):
            pan = tilt = 0.0
        # As server/sim/cameras.py points a camera: pan about the parent body's z before the modelled
        # orientation, tilt about the camera's own x after it.
        q = _quat_mul(_quat_mul(_axis_quat((0.0, 0.0, 1.0), math.radians(pan)), self._cam_quat[i]),
                      _axis_quat((1.0, 0.0, 0.0), math.radians(tilt)))
        return _quat_mul(q, _OPTICAL_FROM_MUJOCO)

    def _cw_logs(self, cw: Sequence[msg.Annunciation], ts: Timestamp) -> list[Log]:
        now = {a.id: (a.level, a.text) for a in cw}
        if now == self._cw:
            return []
        logs: list[Log] = []
        for ident, (level, text) in now.items():
            if self._cw.get(ident, (None, None))[0] != level:  # new, or a caution become a warning
                logs.append(Log(timestamp=ts, level=_CW_LEVELS.get(level, LogLevel.Warning), name=ident,
                                message=f"{level.upper()} {ident}: {text}"))
        for ident, (level, text) in self._cw.items():
            if ident not in now:
                logs.append(Log(timestamp=ts, level=LogLevel.Info, name=ident,
                                message=f"cleared {level} {ident}: {text}"))
        self._cw = now
        return logs


# -- the layout ------------------------------------------------------------------------------------------

LAYOUT_CAMERAS = ("fts_head", "fts_left_wrist", "fts_right_wrist")
"""The monitors of the layout: the FTS head camera and both wrist cameras (``Info.cameras``)."""
LAYOUT_JOINTS = ("fts_left_shoulder_pitch", "fts_left_elbow_pitch", "fts_right_shoulder_pitch",
                 "fts_right_elbow_pitch", "rms_shoulder_pitch", "rms_elbow_pitch")
"""The joints plotted by the layout."""


def layout(keys: Keys | None = None) -> dict[str, Any]:
    """The Foxglove layout (the JSON Foxglove's "Import from file" reads, as its "Export to file" writes it):
    the 3-D scene in ``world``, the three monitors, a joint plot, the C&W log and the raw state."""
    keys = keys or Keys()
    images = {f"Image!{cam}": {"imageMode": {"imageTopic": keys.video(cam)}, "foxglovePanelTitle": cam}
              for cam in LAYOUT_CAMERAS}
    config: dict[str, Any] = {
        "3D!fts": {
            "foxglovePanelTitle": "FTS Orbiter scene",
            "followTf": WORLD_FRAME,
            "fixedFrame": WORLD_FRAME,
            "followMode": "follow-none",
            "cameraState": {"distance": 14.0, "perspective": True, "phi": 60.0, "thetaOffset": 135.0,
                            "target": [0.0, 0.0, 0.0], "targetOffset": [0.0, 0.0, 0.0],
                            "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.05, "far": 500.0},
            "scene": {"transforms": {"showLabel": False, "axisScale": 0.3}},
            "transforms": {},
            "topics": {SCENE_TOPIC: {"visible": True}},
            "layers": {"grid": {"visible": True, "layerId": "foxglove.Grid", "frameId": WORLD_FRAME,
                                "size": 20, "divisions": 20}},
        },
        **images,
        "Plot!joints": {
            "foxglovePanelTitle": "Joint positions (rad)",
            "paths": [{"value": f'{JOINTS_TOPIC}.joints[:]{{name=="{j}"}}.position', "enabled": True,
                       "timestampMethod": "receiveTime", "label": j} for j in LAYOUT_JOINTS],
            "showLegend": True,
            "legendDisplay": "floating",
            "isSynced": True,
            "xAxisVal": "timestamp",
            "followingViewWidth": 30,
        },
        "RosOut!cw": {"foxglovePanelTitle": "Caution and warning", "topicToRender": CW_TOPIC,
                      "searchTerms": [], "minLogLevel": 1},
        "RawMessages!state": {"foxglovePanelTitle": "State", "topicPath": keys.state, "diffEnabled": False,
                              "diffMethod": "custom", "diffTopicPath": "", "showFullMessageForDiff": False,
                              "expansion": "none"},
    }
    monitors = {"first": "Image!fts_head",
                "second": {"first": "Image!fts_left_wrist", "second": "Image!fts_right_wrist", "direction": "row"},
                "direction": "column", "splitPercentage": 50}
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "first": {"first": "3D!fts", "second": monitors, "direction": "row", "splitPercentage": 55},
            "second": {"first": "Plot!joints",
                       "second": {"first": "RosOut!cw", "second": "RawMessages!state", "direction": "row"},
                       "direction": "row", "splitPercentage": 40},
            "direction": "column",
            "splitPercentage": 65,
        },
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m recording.foxglove",
                                     description="Print the Foxglove layout of the FTS Orbiter Workstation.")
    parser.add_argument("--prefix", default=Keys().prefix, help="the bus key prefix (default %(default)s)")
    args = parser.parse_args(argv)
    print(json.dumps(layout(Keys(args.prefix)), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
