"""Clearance at run time (issue 16 item 1): the closest approach between each moving part of the robots and the
structure, between the two FTS arms, and between the FTS and the RMS, from MuJoCo's own distance queries.

The seed's operators work by clearance, not contact (ES-04: at least 2 ft between the payload and Orbiter
structure while manoeuvring, slow within 5 ft; WH-33: collision detection for the FTS on the RMS; CA-01..CA-11:
separation distances). This module measures; the rules that act on the distances come on top of it.

Parts are groups of collision geoms by body (:data:`PARTS`, by body-name prefix): the RMS's booms and its wrist,
the FTS body (with its head), each FTS arm with its hand, and an ORU while a hand holds it (it then moves with that
arm and stops being structure). Structure is every other collision geom that no part owns: the bay, the worksite,
the receptacle, the stowage, and the ORUs nobody holds. Parts that are joined to each other (the RMS wrist and the
FTS body it carries) are not paired.

Cost: a broad phase on world-aligned boxes around the geoms (MuJoCo's local ``geom_aabb``, rotated): the distance
between the boxes of every geom pair of every pair of parts is one numpy expression and a lower bound of the geoms'
distance, and the narrow phase (``mujoco.mj_geomDistance``) runs in order of that bound only while the bound is
below the closest distance found so far for that pair of parts, so a handful of exact queries a period.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from server.sim.world import World

PARTS: dict[str, tuple[str, ...]] = {
    "rms_booms": ("rms_base", "rms_shoulder_yaw_link", "rms_upper_arm", "rms_lower_arm"),
    "rms_wrist": ("rms_wrist_", "rms_end_effector_link", "rms_ee_attach"),
    "fts_body": ("fts_base", "fts_head_"),
    "fts_left": ("fts_left_",),
    "fts_right": ("fts_right_",),
}
"""Each moving part and the prefixes of its bodies' names (a body belongs to the first part whose prefix it has)."""
ARM_OF_PART = {"rms_booms": "rms", "rms_wrist": "rms", "fts_body": "fts", "fts_left": "fts_left",
               "fts_right": "fts_right"}
"""The arm (or robot) a part's minimum is reported under."""
PART_PAIRS: tuple[tuple[str, str], ...] = (
    ("fts_left", "fts_right"),
    ("fts_left", "rms_booms"), ("fts_right", "rms_booms"), ("fts_body", "rms_booms"),
    ("fts_left", "rms_wrist"), ("fts_right", "rms_wrist"),
)
"""Pairs of moving parts checked against each other, besides every part against the structure. The FTS body and
the RMS wrist are joined (the FTS rides on the end effector) and so are not a pair."""
STRUCTURE = "structure"
RANGE_M = 3.0
"""Distances are searched up to this (m): beyond it a pair is clear (2 ft and 5 ft are 0.61 m and 1.52 m)."""
REPORTED_PAIRS = 4
"""How many of the closest pairs ``fts/state.clearance`` carries."""


@dataclass(frozen=True)
class Approach:
    """The closest approach of two parts: their names, the distance (m; negative when they interpenetrate) and the
    nearest point on each, world frame."""

    part_a: str
    part_b: str
    distance_m: float
    point_a_world: tuple[float, float, float]
    point_b_world: tuple[float, float, float]
    geom_a: int = -1
    """The geoms the points lie on (model ids)."""
    geom_b: int = -1


class ClearanceMonitor:
    """Measures the closest approaches of the world's parts (module docstring); :meth:`update` once a period."""

    def __init__(self, world: World, range_m: float = RANGE_M, grasped_bodies: Mapping[str, str] | None = None
                 ) -> None:
        m = world.model
        self._model = m
        self.range_m = range_m
        collision = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]
        part_of_body = {b: self._part_of(m.body(b).name) for b in range(m.nbody)}
        fixed: dict[str, list[int]] = {p: [] for p in PARTS}
        structure: list[int] = []
        self._object_geoms: dict[str, np.ndarray] = {}
        for g in collision:
            part = part_of_body[int(m.geom_bodyid[g])]
            if part is not None:
                fixed[part].append(g)
            else:
                structure.append(g)
        # Free objects a hand can hold (their own body and its children), by body name: grasping names them so.
        self._free_objects = {m.body(b).name for b in range(1, m.nbody)
                              if m.body_jntnum[b] and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE}
        for name in self._free_objects:
            bid = m.body(name).id
            self._object_geoms[name] = np.array([g for g in structure if self._under(int(m.geom_bodyid[g]), bid)],
                                                dtype=int)
        self._structure = np.array(structure, dtype=int)
        self._parts = {p: np.array(g, dtype=int) for p, g in fixed.items()}
        self._collision = np.array(collision, dtype=int)
        self._slot = np.full(m.ngeom, -1, dtype=int)
        self._slot[self._collision] = np.arange(len(collision))
        self._aabb_centre = m.geom_aabb[self._collision, :3].copy()  # geom frame
        self._aabb_half = m.geom_aabb[self._collision, 3:].copy()
        self._held: dict[str, str | None] = {}
        self._pairs = self._compose({})
        self._group_start = _starts(self._pairs[3])
        self._fromto = np.zeros(6)
        self.approaches: list[Approach] = []
        """Every checked pair within range, closest first (after :meth:`update`)."""
        self.min_by_arm: dict[str, float] = {}
        """The smallest distance of any part of each arm (``rms``, ``fts``, ``fts_left``, ``fts_right``) to anything
        it is checked against, capped at the range."""

    @staticmethod
    def _part_of(body: str) -> str | None:
        for part, prefixes in PARTS.items():
            if body.startswith(prefixes):
                return part
        return None

    def _under(self, body: int, ancestor: int) -> bool:
        while body > 0:
            if body == ancestor:
                return True
            body = int(self._model.body_parentid[body])
        return False

    def _compose(self, held: Mapping[str, str | None]) -> tuple[list[tuple[str, str]], np.ndarray, np.ndarray,
                                                                 np.ndarray]:
        """The checked pairs of parts, and every geom pair of them as three arrays (geom a, geom b, which pair of
        parts), with each held object moved from the structure to its arm."""
        geoms = dict(self._parts)
        taken: list[np.ndarray] = []
        for arm, obj in held.items():
            if obj is None or obj not in self._object_geoms or arm not in geoms:
                continue
            geoms[arm] = np.concatenate([geoms[arm], self._object_geoms[obj]])
            taken.append(self._object_geoms[obj])
        structure = self._structure
        if taken:
            structure = structure[~np.isin(structure, np.concatenate(taken))]
        geoms[STRUCTURE] = structure
        names = [(part, STRUCTURE) for part in PARTS] + list(PART_PAIRS)
        ga, gb, group = [], [], []
        for k, (a, b) in enumerate(names):
            aa, bb = np.meshgrid(geoms[a], geoms[b], indexing="ij")
            ga.append(aa.ravel())
            gb.append(bb.ravel())
            group.append(np.full(aa.size, k))
        return names, np.concatenate(ga), np.concatenate(gb), np.concatenate(group)

    def update(self, data: mujoco.MjData, held: Mapping[str, str | None] | None = None) -> None:
        """Measures every pair from ``data``'s geometry (after a physics step: ``geom_xpos`` is current). ``held``:
        the object each FTS arm holds (``Grasping.held``), which then counts as part of that arm."""
        held = dict(held or {})
        if held != self._held:
            self._held = held
            self._pairs = self._compose(held)
            self._group_start = _starts(self._pairs[3])
        names, ga, gb, group = self._pairs
        m = self._model
        # Broad phase: world-aligned boxes around each collision geom (MuJoCo's local AABB, rotated), and the
        # distance between the boxes of every geom pair, a lower bound of the geoms' distance. Tight for the bay's
        # long axis-aligned boxes, where bounding spheres bound nothing.
        geoms = self._collision
        rot = data.geom_xmat[geoms].reshape(-1, 3, 3)
        centre = data.geom_xpos[geoms] + np.einsum("nij,nj->ni", rot, self._aabb_centre)
        half = np.einsum("nij,nj->ni", np.abs(rot), self._aabb_half)
        ia, ib = self._slot[ga], self._slot[gb]
        delta = centre[ia] - centre[ib]
        gap = np.maximum(np.abs(delta) - half[ia] - half[ib], 0.0)
        lower = np.sqrt(np.einsum("ij,ij->i", gap, gap))
        # An upper bound too: a convex primitive holds its own centre, so two geoms are no further apart than their
        # centres. Only pairs whose lower bound is under the best upper bound of their pair of parts can be closest.
        centres = data.geom_xpos[ga] - data.geom_xpos[gb]
        upper = np.sqrt(np.einsum("ij,ij->i", centres, centres))
        cap = np.minimum(np.minimum.reduceat(upper, self._group_start), self.range_m)
        keep = np.flatnonzero(lower <= cap[group])
        keep = keep[np.argsort(lower[keep])]
        best = [self.range_m] * len(names)
        points: list[np.ndarray | None] = [None] * len(names)
        closest = [(-1, -1)] * len(names)
        fromto = self._fromto
        for g, low, a, b in zip(group[keep].tolist(), lower[keep].tolist(), ga[keep].tolist(), gb[keep].tolist(),
                                strict=True):
            if low >= best[g]:
                continue
            d = mujoco.mj_geomDistance(m, data, a, b, best[g], fromto)
            if d < best[g]:
                best[g] = d
                points[g] = fromto.copy()
                closest[g] = (a, b)
        out = [Approach(a, b, float(best[k]), (float(p[0]), float(p[1]), float(p[2])),
                        (float(p[3]), float(p[4]), float(p[5])), *closest[k])
               for k, ((a, b), p) in enumerate(zip(names, points, strict=True)) if p is not None]
        out.sort(key=lambda x: x.distance_m)
        self.approaches = out
        minimum = {arm: self.range_m for arm in ARM_OF_PART.values()}
        for x in out:
            for part in (x.part_a, x.part_b):
                arm = ARM_OF_PART.get(part)
                if arm is not None and x.distance_m < minimum[arm]:
                    minimum[arm] = x.distance_m
        self.min_by_arm = minimum

    def state(self) -> dict[str, object]:
        """``fts/state`` ``clearance``: the closest pairs (at most :data:`REPORTED_PAIRS`) and each arm's minimum."""
        return {"range_m": self.range_m,
                "pairs": [{"a": x.part_a, "b": x.part_b, "distance_m": x.distance_m, "point_a": x.point_a_world,
                           "point_b": x.point_b_world} for x in self.approaches[:REPORTED_PAIRS]],
                "min_m": dict(self.min_by_arm)}


def _starts(group: np.ndarray) -> np.ndarray:
    """Where each run of one pair of parts begins in the (grouped) geom-pair arrays."""
    return np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
