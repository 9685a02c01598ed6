"""Viser 3-D view of a MuJoCo model: one mesh per moving body, posed from joint positions."""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh
import viser

__all__ = ["AddBodyNode", "RobotSceneView", "apply_couplings", "body_visual_mesh", "joint_couplings"]

POSE_EPS = 1e-6
"""A body is re-sent only when a position component (m) or quaternion component moves more than this."""

_SECTIONS = 16
_SPHERE_SUBDIVISIONS = 2  # 320 faces: round enough under flat shading, still cheap
_VISUAL_GROUPS = frozenset((0, 1, 2))
# MuJoCo's own rule (mjv_addGeoms/setMaterial): a geom rgba equal to this default defers to its material.
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)

_FloatArray = npt.NDArray[np.float64]
_Part = tuple[_FloatArray, npt.NDArray[np.int64], npt.NDArray[np.uint8]]

AddBodyNode = Callable[[str, trimesh.Trimesh, _FloatArray, _FloatArray], viser.SceneNodeHandle]
"""Adds one moving body's node: (node name, mesh in the body frame, position, wxyz) -> its handle."""


class _Coupling(NamedTuple):
    """One `<equality><joint>`: qpos addresses (leader -1 if none), their qpos0 and the polycoef."""

    follower: int
    leader: int
    follower_ref: float
    leader_ref: float
    polycoef: npt.NDArray[np.float64]


def _quat_to_mat(wxyz: npt.ArrayLike) -> _FloatArray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


def _primitive(model: mujoco.MjModel, geom_id: int) -> tuple[_FloatArray, npt.NDArray[np.int64]] | None:
    """Vertices and faces of one geom in its own frame, or None for types this view does not draw."""
    gtype = int(model.geom_type[geom_id])
    size = model.geom_size[geom_id]
    geom = mujoco.mjtGeom
    mesh: trimesh.Trimesh
    if gtype == geom.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2.0 * size)
    elif gtype == geom.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIVISIONS, radius=float(size[0]))
    elif gtype == geom.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIVISIONS, radius=1.0)
        mesh.apply_scale(size)
    elif gtype == geom.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(
            height=2.0 * float(size[1]), radius=float(size[0]), count=(_SECTIONS, _SECTIONS // 2)
        )
    elif gtype == geom.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(
            radius=float(size[0]), height=2.0 * float(size[1]), sections=_SECTIONS
        )
    elif gtype == geom.mjGEOM_PLANE:
        hx, hy = float(size[0]), float(size[1])
        if hx <= 0.0 or hy <= 0.0:
            return None  # an infinite plane has no finite quad to draw
        verts = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
        # Both windings, because the GLB material is single-sided and the bay floor is seen from below too.
        faces = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], dtype=np.int64)
        return verts, faces
    elif gtype == geom.mjGEOM_MESH:
        mesh_id = int(model.geom_dataid[geom_id])
        if mesh_id < 0:
            return None
        vadr, vnum = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
        fadr, fnum = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
        # Already in the geom frame: the compiler recentred the mesh and folded the offset into geom_pos.
        verts = np.asarray(model.mesh_vert[vadr : vadr + vnum], dtype=np.float64)
        faces = np.asarray(model.mesh_face[fadr : fadr + fnum], dtype=np.int64)
        return verts, faces
    else:
        return None  # hfield, sdf: not drawn
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def _geom_rgba(model: mujoco.MjModel, geom_id: int) -> npt.NDArray[np.float32]:
    rgba = np.asarray(model.geom_rgba[geom_id], dtype=np.float32)
    matid = int(model.geom_matid[geom_id])
    if matid >= 0 and np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
        return np.asarray(model.mat_rgba[matid], dtype=np.float32)
    return rgba


def _is_visual(model: mujoco.MjModel, geom_id: int) -> bool:
    return int(model.geom_group[geom_id]) in _VISUAL_GROUPS and float(_geom_rgba(model, geom_id)[3]) > 0.0


def _geom_parts(
    model: mujoco.MjModel, geom_ids: Sequence[int], rotations: _FloatArray, translations: _FloatArray
) -> list[_Part]:
    parts: list[_Part] = []
    for geom_id, rot, pos in zip(geom_ids, rotations, translations, strict=True):
        prim = _primitive(model, geom_id)
        if prim is None:
            continue
        verts, faces = prim
        colour = np.clip(np.round(_geom_rgba(model, geom_id) * 255.0), 0, 255).astype(np.uint8)
        parts.append((verts @ rot.T + pos, faces, np.tile(colour, (len(verts), 1))))
    return parts


def _merge(parts: Sequence[_Part]) -> trimesh.Trimesh:
    offsets = np.cumsum([0] + [len(v) for v, _, _ in parts[:-1]])
    # Per-geom vertex colours (each geom owns its vertices) carry exactly the face colours, without
    # trimesh's face->vertex averaging; a fresh unprocessed mesh also carries no cached normals, so
    # the GLB has none and three.js shades it flat, which keeps box edges crisp.
    return trimesh.Trimesh(
        vertices=np.concatenate([v for v, _, _ in parts]),
        faces=np.concatenate([f + off for (_, f, _), off in zip(parts, offsets, strict=True)]),
        vertex_colors=np.concatenate([c for _, _, c in parts]),
        process=False,
    )


def body_visual_mesh(model: mujoco.MjModel, body_id: int) -> trimesh.Trimesh | None:
    """The visual geoms of one body merged into one mesh in that body's frame, or None if it has none."""
    first = int(model.body_geomadr[body_id])
    geom_ids = [g for g in range(first, first + int(model.body_geomnum[body_id])) if _is_visual(model, g)]
    rotations = np.array([_quat_to_mat(model.geom_quat[g]) for g in geom_ids]).reshape(-1, 3, 3)
    parts = _geom_parts(model, geom_ids, rotations, np.asarray(model.geom_pos[geom_ids]).reshape(-1, 3))
    return _merge(parts) if parts else None


def joint_couplings(model: mujoco.MjModel) -> list[_Coupling]:
    """Active joint equalities, ordered so a follower that leads another is resolved first."""
    qpos0 = model.qpos0
    pending: list[_Coupling] = []
    for e in range(model.neq):
        if int(model.eq_type[e]) != mujoco.mjtEq.mjEQ_JOINT or not bool(model.eq_active0[e]):
            continue
        j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
        a1 = int(model.jnt_qposadr[j1])
        a2 = int(model.jnt_qposadr[j2]) if j2 >= 0 else -1
        ref2 = float(qpos0[a2]) if a2 >= 0 else 0.0
        pending.append(_Coupling(a1, a2, float(qpos0[a1]), ref2, np.array(model.eq_data[e, :5])))
    ordered: list[_Coupling] = []
    while pending:
        followers = {c.follower for c in pending}
        ready = [i for i, c in enumerate(pending) if c.leader not in followers] or [0]  # a cycle: as written
        ordered.extend(pending[i] for i in ready)
        pending = [c for i, c in enumerate(pending) if i not in ready]
    return ordered


def apply_couplings(qpos: _FloatArray, couplings: Sequence[_Coupling]) -> None:
    """Sets each follower joint in `qpos` from its leader, as the joint equalities of `joint_couplings` say."""
    for follower, leader, ref1, ref2, coef in couplings:
        # MuJoCo's joint equality couples offsets from qpos0, not raw positions (checked on efc_pos).
        d = qpos[leader] - ref2 if leader >= 0 else 0.0
        qpos[follower] = ref1 + coef[0] + d * (coef[1] + d * (coef[2] + d * (coef[3] + d * coef[4])))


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
        self._data = mujoco.MjData(model)
        self._root = root.rstrip("/")
        self._lock = threading.Lock()
        self.unknown_joints: set[str] = set()

        jnt = mujoco.mjtJoint
        self._qpos_adr: dict[str, int] = {}
        self._free_adr: dict[str, int] = {}
        for j in range(model.njnt):
            jtype = int(model.jnt_type[j])
            if not model.joint(j).name:
                continue  # telemetry addresses joints by name; an unnamed one cannot be commanded
            if jtype in (jnt.mjJNT_HINGE, jnt.mjJNT_SLIDE):
                self._qpos_adr[model.joint(j).name] = int(model.jnt_qposadr[j])
            elif jtype == jnt.mjJNT_FREE:
                self._free_adr[model.body(int(model.jnt_bodyid[j])).name] = int(model.jnt_qposadr[j])
        self._couplings = joint_couplings(model)

        self._apply_couplings()
        mujoco.mj_kinematics(model, self._data)

        static_geoms: list[int] = []
        moving: list[tuple[int, trimesh.Trimesh]] = []
        for b in range(model.nbody):
            if bodies is not None and not bodies(b):
                continue
            if int(model.body_weldid[b]) == 0 or int(model.body_mocapid[b]) >= 0:
                first = int(model.body_geomadr[b])
                static_geoms.extend(
                    g for g in range(first, first + int(model.body_geomnum[b])) if _is_visual(model, g)
                )
            else:
                mesh = body_visual_mesh(model, b)
                if mesh is not None:
                    moving.append((b, mesh))

        self._static_handle: viser.GlbHandle | None = None
        static_parts = _geom_parts(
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
                    f"{self._root}/static", _merge(static_parts)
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

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The hinge and slide joints `update()` accepts."""
        return tuple(self._qpos_adr)

    def update(self, joint_q: Mapping[str, float]) -> None:
        """Sets the named joints (others keep their last value), runs forward kinematics on the view's
        own MjData, and moves the bodies whose pose changed, all inside one `with server.atomic():` batch
        so the browser gets one update per call.

        Names the view does not know (or joints that are not hinge/slide) are collected in
        `unknown_joints`; non-finite values are ignored so one bad telemetry sample cannot blank the scene.
        """
        with self._lock:
            qpos = self._data.qpos
            for name, q in joint_q.items():
                adr = self._qpos_adr.get(name)
                if adr is None:
                    self.unknown_joints.add(name)
                elif np.isfinite(q):
                    qpos[adr] = q
            self._apply_couplings()
            self._push()

    def update_free(self, body_name: str, pos: Sequence[float], wxyz: Sequence[float]) -> None:
        """Places a free-floating body (world frame position and wxyz quaternion) and pushes the change.

        Raises KeyError if the body has no free joint.
        """
        adr = self._free_adr[body_name]
        quat = np.asarray(wxyz, dtype=np.float64)
        norm = float(np.linalg.norm(quat))
        if norm == 0.0 or not np.isfinite(norm):
            raise ValueError(f"quaternion {tuple(wxyz)} for {body_name!r} cannot be normalised")
        with self._lock:
            self._data.qpos[adr : adr + 3] = pos
            self._data.qpos[adr + 3 : adr + 7] = quat / norm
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

    def _apply_couplings(self) -> None:
        apply_couplings(self._data.qpos, self._couplings)

    def _push(self) -> None:
        mujoco.mj_kinematics(self._model, self._data)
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
