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
from operator import itemgetter
from typing import NamedTuple

import mujoco
import numpy as np

from server.sim.world import World

PARTS: dict[str, tuple[str, ...]] = {
    "rms_booms": ("rms_base", "rms_shoulder_yaw_link", "rms_upper_arm", "rms_lower_arm"),
    "rms_wrist": ("rms_wrist_", "rms_end_effector_link", "rms_ee_attach"),
    "fts_body": ("fts_base", "fts_head_"),
    "fts_left_hand": ("fts_left_wrist_", "fts_left_hand", "fts_left_finger"),
    "fts_left": ("fts_left_",),
    "fts_right_hand": ("fts_right_wrist_", "fts_right_hand", "fts_right_finger"),
    "fts_right": ("fts_right_",),
}
"""Each moving part and the prefixes of its bodies' names (a body belongs to the first part whose prefix it has):
a hand (palm and fingers) apart from its arm, since it may touch what it grasps and the arm may not."""
ARM_OF_PART = {"rms_booms": "rms", "rms_wrist": "rms", "fts_body": "fts", "fts_left": "fts_left",
               "fts_left_hand": "fts_left", "fts_right": "fts_right", "fts_right_hand": "fts_right"}
"""The arm (or robot) a part's minimum is reported under."""
_ARMS = tuple(dict.fromkeys(ARM_OF_PART.values()))
HAND_OF_ARM = {"fts_left": "fts_left_hand", "fts_right": "fts_right_hand"}
"""The part an object held by an arm joins."""
_FTS_LIMBS = ("fts_left", "fts_left_hand", "fts_right", "fts_right_hand")
PART_PAIRS: tuple[tuple[str, str], ...] = (
    ("fts_left", "fts_right"), ("fts_left", "fts_right_hand"), ("fts_left_hand", "fts_right"),
    ("fts_left_hand", "fts_right_hand"),
    *((limb, rms) for limb in _FTS_LIMBS for rms in ("rms_booms", "rms_wrist")),
    ("fts_body", "rms_booms"),
)
"""Pairs of moving parts checked against each other, besides every part against each class of structure. The FTS
body and the RMS wrist are joined (the FTS rides on the end effector), as are each arm and its hand, so those are
no pairs; the FTS body and its own arms are adjacent links (CA-04 prunes adjacent links)."""
ORBITER = "orbiter"
PAYLOADS = "payloads"
KEEP_OUT = "keep_out"
CAUTION_REGION = "caution_region"
STRUCTURE_CLASSES = (ORBITER, PAYLOADS, KEEP_OUT, CAUTION_REGION)
"""Structure by what it is: the Orbiter's own (the bay body: floor, sills, longerons, bulkheads), the payloads
(worksite, receptacle, stowage, ORUs nobody holds), and the scene's keep-out and caution regions (geoms named
``region_<name>`` that touch nothing, robots/orbiter_payload_bay/regions.toml)."""
ORBITER_BODY = "bay"
RANGE_M = 1.6
"""Distances are searched up to this (m): beyond it a pair is clear (the widest rule's caution distance is 5 ft,
1.52 m)."""
REPORTED_PAIRS = 4
"""How many of the closest pairs ``fts/state.clearance`` carries."""
TOLERANCE_M = 0.001
RELATIVE_TOLERANCE = 0.02
"""A pair of parts whose two sides have together moved less than ``max(TOLERANCE_M, RELATIVE_TOLERANCE * d)`` since
its last exact answer ``d`` keeps that answer: the distance is then within 1 mm, or 2 % of itself, of the truth:
far inside every rule's margin (1.2 cm at the RMS's 2 ft; CA-06 asks that all margins together stay within the
arm's stopping distance, 100 mm for HERA). Most parts move slowly most of the time (the RMS carrying the FTS), and
far pairs matter least, so most pairs are not queried again every period."""
MOTION_SLACK_M = 0.05
"""How far any point of any geom may move before the broad phase runs again (temporal coherence, see
:meth:`ClearanceMonitor.update`)."""


class Approach(NamedTuple):
    """The closest approach of two parts (or a part and a class of structure): their names, ``object`` (the body,
    part or region the closest point of ``part_b`` lies on), the distance (m; negative when they interpenetrate),
    the nearest point on each (world frame) and the geoms they lie on. A named tuple: a few dozen are made a period,
    and a frozen dataclass costs several times as much to make."""

    part_a: str
    part_b: str
    distance_m: float
    point_a_world: tuple[float, float, float]
    point_b_world: tuple[float, float, float]
    geom_a: int = -1
    geom_b: int = -1
    object: str = ""


_distance = itemgetter(2)  # an Approach's distance_m, as a sort key


class ClearanceMonitor:
    """Measures the closest approaches of the world's parts (module docstring); :meth:`update` once a period."""

    def __init__(self, world: World, range_m: float = RANGE_M) -> None:
        m = world.model
        self._model = m
        self.range_m = range_m
        region_of = {world.region_geoms[r.name]: r for r in world.regions}  # geom id: its region
        collision = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g] or g in region_of]
        part_of_body = {b: self._part_of(m.body(b).name) for b in range(m.nbody)}
        bay = m.body(ORBITER_BODY).id
        fixed: dict[str, list[int]] = {p: [] for p in PARTS}
        structure: dict[str, list[int]] = {c: [] for c in STRUCTURE_CLASSES}
        self._object_of: dict[int, str] = {}
        for g in collision:
            body = int(m.geom_bodyid[g])
            part = part_of_body[body]
            if part is not None:
                fixed[part].append(g)
                self._object_of[g] = part
            elif g in region_of:
                structure[region_of[g].kind].append(g)
                self._object_of[g] = region_of[g].name
            elif body == bay:  # its own geoms; the worksite is a child body of it, a payload
                structure[ORBITER].append(g)
                self._object_of[g] = m.geom(g).name.removesuffix("_collision")  # bay_longeron_port: which piece
            else:
                structure[PAYLOADS].append(g)
                self._object_of[g] = m.body(body).name
        # Free objects a hand can hold (their own body and its children), by body name: grasping names them so.
        free = {m.body(b).name for b in range(1, m.nbody)
                if m.body_jntnum[b] and m.jnt_type[m.body_jntadr[b]] == mujoco.mjtJoint.mjJNT_FREE}
        self._object_geoms = {name: np.array([g for g in structure[PAYLOADS]
                                              if self._under(int(m.geom_bodyid[g]), m.body(name).id)], dtype=int)
                              for name in free}
        self._structure = {c: np.array(g, dtype=int) for c, g in structure.items()}
        self._parts = {p: np.array(g, dtype=int) for p, g in fixed.items()}
        self._collision = np.array(collision, dtype=int)
        self._slot = np.full(m.ngeom, -1, dtype=int)
        self._slot[self._collision] = np.arange(len(collision))
        self._aabb_centre = m.geom_aabb[self._collision, :3].copy()  # geom frame
        self._aabb_half = m.geom_aabb[self._collision, 3:].copy()
        self._rbound = m.geom_rbound[self._collision].copy()
        # Geoms on bodies welded to the world never move: the motion bookkeeping skips them (their motion is zero,
        # so no maximum or sum it feeds changes), which halves its arrays.
        weld = m.body_weldid[m.geom_bodyid[self._collision]]
        moving = np.flatnonzero(weld != 0)
        self._moving_geoms = self._collision[moving]
        self._moving_slots = moving
        self._moving_rbound = self._rbound[moving][:, None].copy()
        self._data: mujoco.MjData | None = None
        self._xpos = self._xmat = np.zeros((0, 3))
        self._held: dict[str, str | None] = {}
        self._pairs = self._compose({})
        self._fromto = np.zeros(6)
        # Per pair of parts: its candidate geom pairs [key, geom a, geom b], by key: a lower bound of the pair's
        # distance plus how far the two parts had moved since the broad phase when it was taken (see update).
        self._candidates: list[list[list[float]]] | None = None
        self._drift = np.zeros(0)  # per pair of parts: how far its two sides have moved since the broad phase
        self._stale = np.zeros(0)  # per pair of parts: how far they have moved since its last exact answer
        self._last_m = np.zeros(0)  # per pair of parts: its last answer's distance (0 without one)
        self._threshold = np.zeros(0)  # per pair of parts: how far it may move before its answer is stale
        n = len(moving)
        self._moved_total = np.zeros(n)  # per moving geom, since the broad phase (a sum of bounds)
        # Each moving geom's centre and its rotation scaled by its bounding radius, at the last update and now (the
        # two swap each update): one difference bounds how far any of its points has moved (see _moved).
        self._pose1 = np.zeros((n, 12))
        self._pose = np.zeros((n, 12))
        self._delta = np.zeros((n, 12))
        self._per_geom = np.zeros(n)
        self._found: list[Approach | None] = []  # per pair of parts, at the last update
        self._masks: dict[frozenset[str], np.ndarray] = {}  # per set of parts: the pairs of parts with one of them
        self.updates = 0
        """How many updates ran (a new answer each)."""
        self.full_updates = 0
        """How many updates ran the broad phase (the rest reused its candidates): for the bench."""
        self.approaches: list[Approach] = []
        """Every checked pair within range, closest first (after :meth:`update`)."""
        self.min_by_arm: dict[str, float] = {}
        """The smallest distance of any part of each arm (``rms``, ``fts``, ``fts_left``, ``fts_right``) to anything
        it is checked against, capped at the range."""

    @property
    def pair_names(self) -> list[tuple[str, str]]:
        """The checked pairs: (part, part or structure class)."""
        return self._pairs[0]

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
        parts), with each held object moved from the payloads to its arm's hand; sets the bookkeeping of them the
        updates use (each geom's part or class, each pair's two, where each pair's run of geom pairs starts)."""
        geoms = dict(self._parts)
        taken: list[np.ndarray] = []
        for arm, obj in held.items():
            hand = HAND_OF_ARM.get(arm)
            if obj is None or obj not in self._object_geoms or hand is None:
                continue
            geoms[hand] = np.concatenate([geoms[hand], self._object_geoms[obj]])
            taken.append(self._object_geoms[obj])
        for cls, g in self._structure.items():
            geoms[cls] = g[~np.isin(g, np.concatenate(taken))] if taken else g
        names = [(part, cls) for part in PARTS for cls in STRUCTURE_CLASSES if len(geoms[cls])] + list(PART_PAIRS)
        # Each part and class of structure by number ("entity"), which one each geom is (by slot), and the two of
        # each pair of parts: how far each has moved is what the coherent updates track.
        entities = list(geoms)
        owner = np.zeros(len(self._collision), dtype=int)
        for e, name in enumerate(entities):
            owner[self._slot[geoms[name]]] = e
        self._owner = owner[self._moving_slots]  # of the moving geoms, which the motion bookkeeping covers
        self._moved = np.zeros(len(entities))  # per part or class of structure: how far it moved, this update
        self._entity_a = np.array([entities.index(a) for a, _ in names], dtype=int)
        self._entity_b = np.array([entities.index(b) for _, b in names], dtype=int)
        self._n_entities = len(entities)
        self._arms_of = {(a, b): tuple(dict.fromkeys(ARM_OF_PART[p] for p in (a, b) if p in ARM_OF_PART))
                         for a, b in names}
        self._masks = {}
        ga, gb, group = [], [], []
        for k, (a, b) in enumerate(names):
            aa, bb = np.meshgrid(geoms[a], geoms[b], indexing="ij")
            ga.append(aa.ravel())
            gb.append(bb.ravel())
            group.append(np.full(aa.size, k))
        groups = np.concatenate(group)
        self._group_start = _starts(groups)
        return names, np.concatenate(ga), np.concatenate(gb), groups

    def update(self, data: mujoco.MjData, held: Mapping[str, str | None] | None = None,
               parts: frozenset[str] | None = None) -> None:
        """Measures every pair from ``data``'s geometry (after a physics step: ``geom_xpos`` is current). ``held``:
        the object each FTS arm holds (``Grasping.held``), which then counts as part of that arm's hand. ``parts``:
        measure only the pairs with one of these parts (the others keep their last answers, their motion counted
        for the next time), e.g. those of the FTS arms whose primitive period this is.

        Temporal coherence: the broad phase keeps, for each pair of parts, every geom pair whose lower bound was
        within ``4 * MOTION_SLACK_M`` of that pair's best upper bound. While no point of any geom has moved more
        than the slack since (its centre's displacement plus its bounding radius times its rotation's change, summed
        over the updates), no other geom pair can have become the closest (each distance changes by at most twice
        the slack, the best by as much), so the update runs only exact queries of those candidates, and of those
        only the ones whose last known bound, less the motion since, is under the best found; and none for a pair of
        parts that has moved less than :data:`TOLERANCE_M` since its last answer."""
        if (held or {}) != self._held:
            self._held = dict(held or {})
            self._pairs = self._compose(self._held)
            self._candidates = None
        # Once or twice a primitive period: the bookkeeping below is a few whole-array steps, and each numpy call
        # costs more than its arithmetic on these few rows, so the steps write into kept arrays.
        if data is not self._data:  # MjData's arrays are views of one buffer: taken once, not at every update
            self._data, self._xpos, self._xmat = data, data.geom_xpos, data.geom_xmat
        pose, pose1 = self._pose, self._pose1
        moving = self._moving_geoms
        pose[:, :3] = self._xpos.take(moving, axis=0)
        np.multiply(self._xmat.take(moving, axis=0), self._moving_rbound, out=pose[:, 3:])
        names = self._pairs[0]
        groups: list[int]
        if self._candidates is not None:
            per_geom = _moved(pose, pose1, self._delta, self._per_geom)
            self._moved_total += per_geom
            if max(self._moved_total.tolist(), default=0.0) > MOTION_SLACK_M:  # (a list's max: cheaper here)
                self._candidates = None
        if self._candidates is None:
            geoms = self._collision
            self._candidates = self._broad_phase(data, self._xpos[geoms], self._xmat[geoms])
            self._drift = np.zeros(len(names))
            self._stale = np.zeros(len(names))
            self._last_m = np.zeros(len(names))
            # A pair of parts with no candidates has no answer to refresh until the next broad phase: never stale.
            self._threshold = np.where([bool(c) for c in self._candidates], TOLERANCE_M, np.inf)
            self._found = [None] * len(names)
            self._moved_total[:] = 0.0
            self.full_updates += 1
            groups = list(range(len(names)))
            fresh = True
        else:
            # Each distance has changed by at most how far its two sides moved since the last update: a pair of parts
            # that has moved less than its tolerance since its last answer keeps it, and a moved one's best is no
            # more than the last best plus that motion.
            moved = self._moved
            moved[:] = 0.0
            np.maximum.at(moved, self._owner, per_geom)
            shift = moved[self._entity_a] + moved[self._entity_b]
            self._drift += shift
            self._stale += shift
            need = self._stale >= self._threshold
            if parts is not None:
                need &= self._mask(parts)
            groups = need.nonzero()[0].tolist()
            fresh = False
        self._pose, self._pose1 = pose1, pose  # this update's pose is the next one's reference
        m = self._model
        fromto = self._fromto
        found = self._found
        object_of = self._object_of
        drift, stale, last_m, threshold = self._drift, self._stale, self._last_m, self._threshold
        candidates = self._candidates
        range_m = self.range_m
        changed = fresh
        for g in groups:
            pairs = candidates[g]
            if not pairs:
                continue  # nothing of this pair of parts within range at the broad phase: no answer to keep either
            last = found[g]
            limit = range_m if fresh or last is None else min(range_m, last.distance_m + float(stale[g]) + 1e-9)
            stale[g] = 0.0
            # A geom pair's key less the drift is a lower bound of its distance now: its box bound at the broad
            # phase, or its exact distance when last queried, each less the motion since. Keys are sorted, so the
            # first bound at or over the best ends the search; most pairs are never queried twice.
            now_drift = float(drift[g])
            best, point, closest = limit, None, (-1, -1)
            queried = False
            for entry in pairs:
                if entry[0] - now_drift >= best:
                    break
                a, b = entry[1], entry[2]
                d = mujoco.mj_geomDistance(m, data, a, b, best, fromto)
                entry[0] = d + now_drift  # exact, or at least best (MuJoCo stops at distmax)
                queried = True
                if d < best:
                    best, point, closest = d, fromto.tolist(), (a, b)
            if queried:
                pairs.sort()
            if point is not None:
                part_a, part_b = names[g]
                found[g] = Approach(part_a, part_b, float(best), (point[0], point[1], point[2]),
                                    (point[3], point[4], point[5]), closest[0], closest[1],
                                    object_of.get(closest[1], part_b))
                last_m[g] = best
                threshold[g] = max(TOLERANCE_M, RELATIVE_TOLERANCE * best)
                changed = True
            elif last is not None and limit >= range_m:
                found[g] = None  # moved out of range
                last_m[g] = 0.0
                threshold[g] = TOLERANCE_M
                changed = True
        if not changed:
            return  # nothing moved enough to change an answer
        out = [x for x in found if x is not None]
        out.sort(key=_distance)
        self.approaches = out
        self.updates += 1
        # Closest first, so an arm's first pair is its minimum (every answer is within range).
        first: dict[str, float] = {}
        arms_of = self._arms_of
        for x in out:
            for arm in arms_of[x.part_a, x.part_b]:
                if arm not in first:
                    first[arm] = x.distance_m
            if len(first) == len(_ARMS):
                break
        self.min_by_arm = {arm: first.get(arm, range_m) for arm in _ARMS}

    def _mask(self, parts: frozenset[str]) -> np.ndarray:
        mask = self._masks.get(parts)
        if mask is None:
            mask = self._masks[parts] = np.array([a in parts or b in parts for a, b in self._pairs[0]])
        return mask

    def _broad_phase(self, data: mujoco.MjData, xpos: np.ndarray, xmat: np.ndarray
                     ) -> list[list[list[float]]]:
        """The candidate geom pairs of each pair of parts [lower bound, geom a, geom b], by their lower bound:
        world-aligned boxes around each collision geom (MuJoCo's local AABB, rotated) and the distance between the
        boxes of every geom pair, a lower bound of the geoms' distance (tight for the bay's long axis-aligned boxes,
        where bounding spheres bound nothing); and an upper bound, the distance of the geoms' centres (a convex
        primitive holds its own centre). Only pairs whose lower bound is under the best upper bound of their pair of
        parts, plus the slack the geoms may move before the next broad phase, can be closest until then."""
        names, ga, gb, group = self._pairs
        rot = xmat.reshape(-1, 3, 3)
        centre = xpos + np.einsum("nij,nj->ni", rot, self._aabb_centre)
        half = np.einsum("nij,nj->ni", np.abs(rot), self._aabb_half)
        ia, ib = self._slot[ga], self._slot[gb]
        delta = centre[ia] - centre[ib]
        gap = np.maximum(np.abs(delta) - half[ia] - half[ib], 0.0)
        lower = np.sqrt(np.einsum("ij,ij->i", gap, gap))
        centres = xpos[ia] - xpos[ib]
        upper = np.sqrt(np.einsum("ij,ij->i", centres, centres))
        cap = np.minimum(np.minimum.reduceat(upper, self._group_start), self.range_m) + 4.0 * MOTION_SLACK_M
        keep = np.flatnonzero(lower <= cap[group])
        keep = keep[np.lexsort((lower[keep], group[keep]))]  # by pair of parts, then by bound
        # Overlapping boxes bound nothing: the geoms may interpenetrate, and a signed distance can be any negative.
        keys = np.where(lower[keep] > 0.0, lower[keep], -np.inf)
        out: list[list[list[float]]] = [[] for _ in names]
        for g, low, a, b in zip(group[keep].tolist(), keys.tolist(), ga[keep].tolist(), gb[keep].tolist(),
                                strict=True):
            out[g].append([low, a, b])
        return out

    def state(self) -> dict[str, object]:
        """``fts/state`` ``clearance`` without the rules' verdicts: the closest pairs (at most
        :data:`REPORTED_PAIRS`) and each arm's minimum."""
        return {"range_m": self.range_m,
                "pairs": [{"a": x.part_a, "b": x.part_b, "object": x.object, "distance_m": x.distance_m,
                           "point_a": x.point_a_world, "point_b": x.point_b_world}
                          for x in self.approaches[:REPORTED_PAIRS]],
                "min_m": dict(self.min_by_arm)}


_TWOS = np.full(12, 2.0)


def _moved(pose: np.ndarray, pose0: np.ndarray, delta: np.ndarray, out: np.ndarray) -> np.ndarray:
    """How far any point of each geom can have moved from ``pose0``: rows of its centre and its rotation matrix
    times its bounding radius; the centre's displacement plus the radius times the rotation's change (whose
    Frobenius norm bounds the spectral one) is at most sqrt(2) times the norm of the whole row's change. Into
    ``out`` (``delta``: scratch of the poses' shape); the rows' sums as one product (an einsum's setup costs
    several times more at this size)."""
    np.subtract(pose, pose0, out=delta)
    np.square(delta, out=delta)
    np.matmul(delta, _TWOS, out=out)
    return np.sqrt(out, out=out)


def _starts(group: np.ndarray) -> np.ndarray:
    """Where each run of one pair of parts begins in the (grouped) geom-pair arrays."""
    return np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
