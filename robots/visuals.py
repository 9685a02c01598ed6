"""The scene model's visuals and kinematics without a renderer: which geoms are drawn, their shapes and colours,
and the bodies' poses from named joint positions.

One implementation for every view of the model that is not the simulation itself: the station's 3-D view
(``workstation_ui/views/scene3d.py``, viser) and the Foxglove messages derived from the state
(``recording/foxglove.py``). Needs MuJoCo, numpy and trimesh, so ``robots/__init__.py`` does not import it.

    >>> import robots, robots.visuals as visuals
    >>> kin = visuals.Kinematics(robots.load_scene_model())
    >>> kin.set_joints({"fts_left_elbow_pitch": 0.3})
    set()
    >>> kin.forward()          # kin.data.xpos / xquat now hold every body's world pose
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
import numpy.typing as npt
import trimesh

__all__ = [
    "VISUAL_GROUPS",
    "Coupling",
    "Kinematics",
    "apply_couplings",
    "body_visual_geoms",
    "body_visual_mesh",
    "geom_parts",
    "geom_primitive",
    "geom_rgba",
    "is_static_body",
    "is_visual",
    "joint_couplings",
    "merge_parts",
    "quat_to_mat",
]

_SECTIONS = 16
_SPHERE_SUBDIVISIONS = 2  # 320 faces: round enough under flat shading, still cheap
VISUAL_GROUPS = frozenset((0, 1, 2))
"""The geom groups drawn (MuJoCo's viewer shows 0-2 by default; collision-only and region geoms sit above)."""
# MuJoCo's own rule (mjv_addGeoms/setMaterial): a geom rgba equal to this default defers to its material.
_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)

_FloatArray = npt.NDArray[np.float64]
Part = tuple[_FloatArray, npt.NDArray[np.int64], npt.NDArray[np.uint8]]
"""One geom as a mesh: vertices, faces and per-vertex RGBA (0-255)."""


class Coupling(NamedTuple):
    """One `<equality><joint>`: qpos addresses (leader -1 if none), their qpos0 and the polycoef."""

    follower: int
    leader: int
    follower_ref: float
    leader_ref: float
    polycoef: npt.NDArray[np.float64]


def quat_to_mat(wxyz: npt.ArrayLike) -> _FloatArray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=np.float64))
    return mat.reshape(3, 3)


def geom_primitive(model: mujoco.MjModel, geom_id: int) -> tuple[_FloatArray, npt.NDArray[np.int64]] | None:
    """Vertices and faces of one geom in its own frame, or None for types that are not drawn."""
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
        return mesh_arrays(model, geom_id)
    else:
        return None  # hfield, sdf: not drawn
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def mesh_arrays(model: mujoco.MjModel, geom_id: int) -> tuple[_FloatArray, npt.NDArray[np.int64]] | None:
    """A mesh geom's vertices and faces in the geom frame, or None if it has no mesh."""
    mesh_id = int(model.geom_dataid[geom_id])
    if mesh_id < 0:
        return None
    vadr, vnum = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    fadr, fnum = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    # Already in the geom frame: the compiler recentred the mesh and folded the offset into geom_pos.
    verts = np.asarray(model.mesh_vert[vadr : vadr + vnum], dtype=np.float64)
    faces = np.asarray(model.mesh_face[fadr : fadr + fnum], dtype=np.int64)
    return verts, faces


def geom_rgba(model: mujoco.MjModel, geom_id: int) -> npt.NDArray[np.float32]:
    """The colour a geom is drawn in (0-1): its own rgba, or its material's where the rgba is the default."""
    rgba = np.asarray(model.geom_rgba[geom_id], dtype=np.float32)
    matid = int(model.geom_matid[geom_id])
    if matid >= 0 and np.array_equal(rgba, _DEFAULT_GEOM_RGBA):
        return np.asarray(model.mat_rgba[matid], dtype=np.float32)
    return rgba


def is_visual(model: mujoco.MjModel, geom_id: int) -> bool:
    """Whether a geom is drawn: in a visual group and not fully transparent."""
    return int(model.geom_group[geom_id]) in VISUAL_GROUPS and float(geom_rgba(model, geom_id)[3]) > 0.0


def body_visual_geoms(model: mujoco.MjModel, body_id: int) -> list[int]:
    """The drawn geoms of one body, in model order."""
    first = int(model.body_geomadr[body_id])
    return [g for g in range(first, first + int(model.body_geomnum[body_id])) if is_visual(model, g)]


def is_static_body(model: mujoco.MjModel, body_id: int) -> bool:
    """Whether a body never moves: welded to the world (and not a mocap body, which a program moves)."""
    return int(model.body_weldid[body_id]) == 0 or int(model.body_mocapid[body_id]) >= 0


def geom_parts(
    model: mujoco.MjModel, geom_ids: Sequence[int], rotations: _FloatArray, translations: _FloatArray
) -> list[Part]:
    """Each drawable geom as a mesh, placed by its rotation matrix and translation, in its colour."""
    parts: list[Part] = []
    for geom_id, rot, pos in zip(geom_ids, rotations, translations, strict=True):
        prim = geom_primitive(model, geom_id)
        if prim is None:
            continue
        verts, faces = prim
        colour = np.clip(np.round(geom_rgba(model, geom_id) * 255.0), 0, 255).astype(np.uint8)
        parts.append((verts @ rot.T + pos, faces, np.tile(colour, (len(verts), 1))))
    return parts


def merge_parts(parts: Sequence[Part]) -> trimesh.Trimesh:
    """The parts as one mesh, each part keeping its own colour."""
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
    geom_ids = body_visual_geoms(model, body_id)
    rotations = np.array([quat_to_mat(model.geom_quat[g]) for g in geom_ids]).reshape(-1, 3, 3)
    parts = geom_parts(model, geom_ids, rotations, np.asarray(model.geom_pos[geom_ids]).reshape(-1, 3))
    return merge_parts(parts) if parts else None


def joint_couplings(model: mujoco.MjModel) -> list[Coupling]:
    """Active joint equalities, ordered so a follower that leads another is resolved first."""
    qpos0 = model.qpos0
    pending: list[Coupling] = []
    for e in range(model.neq):
        if int(model.eq_type[e]) != mujoco.mjtEq.mjEQ_JOINT or not bool(model.eq_active0[e]):
            continue
        j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
        a1 = int(model.jnt_qposadr[j1])
        a2 = int(model.jnt_qposadr[j2]) if j2 >= 0 else -1
        ref2 = float(qpos0[a2]) if a2 >= 0 else 0.0
        pending.append(Coupling(a1, a2, float(qpos0[a1]), ref2, np.array(model.eq_data[e, :5])))
    ordered: list[Coupling] = []
    while pending:
        followers = {c.follower for c in pending}
        ready = [i for i, c in enumerate(pending) if c.leader not in followers] or [0]  # a cycle: as written
        ordered.extend(pending[i] for i in ready)
        pending = [c for i, c in enumerate(pending) if i not in ready]
    return ordered


def apply_couplings(qpos: _FloatArray, couplings: Sequence[Coupling]) -> None:
    """Sets each follower joint in `qpos` from its leader, as the joint equalities of `joint_couplings` say."""
    for follower, leader, ref1, ref2, coef in couplings:
        # MuJoCo's joint equality couples offsets from qpos0, not raw positions (checked on efc_pos).
        d = qpos[leader] - ref2 if leader >= 0 else 0.0
        qpos[follower] = ref1 + coef[0] + d * (coef[1] + d * (coef[2] + d * (coef[3] + d * coef[4])))


class Kinematics:
    """A private ``MjData`` of a model posed from telemetry: named hinge and slide joints, the free bodies'
    world poses, the joint couplings, then MuJoCo's forward kinematics. Not thread-safe: one owner.

    Telemetry names joints, so an unnamed joint cannot be set; a free body is set by its body's name.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        jnt = mujoco.mjtJoint
        self.qpos_adr: dict[str, int] = {}
        """Each named hinge or slide joint's qpos address."""
        self.free_adr: dict[str, int] = {}
        """Each free body's (by body name) qpos address."""
        for j in range(model.njnt):
            name = model.joint(j).name
            if not name:
                continue
            jtype = int(model.jnt_type[j])
            if jtype in (jnt.mjJNT_HINGE, jnt.mjJNT_SLIDE):
                self.qpos_adr[name] = int(model.jnt_qposadr[j])
            elif jtype == jnt.mjJNT_FREE:
                self.free_adr[model.body(int(model.jnt_bodyid[j])).name] = int(model.jnt_qposadr[j])
        self.couplings = joint_couplings(model)
        self.forward()

    def set_joints(self, joint_q: Mapping[str, float]) -> set[str]:
        """Sets the named joints (the others keep their last value); a non-finite value is ignored, so one bad
        sample cannot blank a view. Returns the names that are not hinge or slide joints of the model."""
        qpos = self.data.qpos
        adrs = self.qpos_adr
        unknown: set[str] = set()
        for name, q in joint_q.items():
            adr = adrs.get(name)
            if adr is None:
                unknown.add(name)
            elif math.isfinite(q):  # math, not numpy: a tenth of the cost per scalar
                qpos[adr] = q
        return unknown

    def set_free(self, body_name: str, pos: Sequence[float], wxyz: Sequence[float]) -> None:
        """Places a free body (world position and wxyz quaternion, normalised here).

        Raises:
            KeyError: If the body has no free joint.
            ValueError: If the quaternion cannot be normalised.
        """
        adr = self.free_adr[body_name]
        quat = np.asarray(wxyz, dtype=np.float64)
        norm = float(np.linalg.norm(quat))
        if norm == 0.0 or not np.isfinite(norm):
            raise ValueError(f"quaternion {tuple(wxyz)} for {body_name!r} cannot be normalised")
        self.data.qpos[adr : adr + 3] = pos
        self.data.qpos[adr + 3 : adr + 7] = quat / norm

    def forward(self) -> None:
        """Resolves the couplings and runs the forward kinematics: ``data.xpos``/``xquat`` (bodies),
        ``geom_xpos``/``geom_xmat`` and ``site_xpos`` are then current (cameras are not: ``mj_camlight``)."""
        apply_couplings(self.data.qpos, self.couplings)
        mujoco.mj_kinematics(self.model, self.data)
