"""The clearance display (issue 16 item 4; seed ES-04, CA-01, KR-02, KR-05): what ``fts/state`` ``clearance``
and ``fts/info`` ``regions`` say, made ready to draw.

- the readout for the primary display: each arm's smallest distance with the closest pair named
  (``RMS 1.42 m BOOMS-BAY``, ``FTS L 0.06 m HAND-RECEPTACLE``), its level (clear, caution, warning), what
  the rules do to its motion (slowed, stopped), ``INHIBIT`` while CLEARANCE INHIBIT is on, ``--`` without
  clearance data;
- the 3-D lines: one per reported pair, from the moving part's closest point to the other's, with its
  distance, coloured by level (green clear, amber caution, red warning); none while telemetry is stale or
  carries no clearance, since a line that no longer matches the robot misleads more than no line;
- the keep-out (red) and caution (amber) regions as translucent shapes.

Telemetry comes off the bus: a pair or region whose numbers cannot be drawn is dropped (a region with the
reason, in the command log), never passed on to the view.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from server.protocol import messages as msg
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore

Rgb = tuple[int, int, int]
Vec3 = tuple[float, float, float]

ARMS = ("rms", "fts", "fts_left", "fts_right")
"""``ClearanceState.min_m``'s arms, in the readout's order (another arm telemetry names follows them)."""
ARM_LABELS = {"rms": "RMS", "fts": "FTS", "fts_left": "FTS L", "fts_right": "FTS R"}
PART_ARM = {"rms_booms": "rms", "rms_wrist": "rms", "fts_body": "fts", "fts_left": "fts_left",
            "fts_left_hand": "fts_left", "fts_right": "fts_right", "fts_right_hand": "fts_right"}
"""Which arm's minimum each moving part of ``ClearancePair.a`` counts in."""
PART_SHORT = {"rms_booms": "BOOMS", "rms_wrist": "WRIST", "fts_body": "BODY", "fts_left": "ARM",
              "fts_left_hand": "HAND", "fts_right": "ARM", "fts_right_hand": "HAND"}
"""A part as its own arm's row names it (the row's label already says which arm)."""
PART_FULL = {"rms_booms": "RMS BOOMS", "rms_wrist": "RMS WRIST", "fts_body": "FTS BODY", "fts_left": "FTS L ARM",
             "fts_left_hand": "FTS L HAND", "fts_right": "FTS R ARM", "fts_right_hand": "FTS R HAND"}
"""A part as another arm's row names it."""

LEVELS = ("clear", "caution", "warning")
LEVEL_COLORS: dict[str, Rgb] = {"clear": (40, 200, 80), "caution": (255, 176, 0), "warning": (208, 16, 16)}
"""Line colours by level; amber and red are the annunciators' (views/annunciators.py)."""
REGION_COLORS: dict[str, Rgb] = {"keep_out": (208, 16, 16), "caution_region": (255, 176, 0)}
REGION_OPACITY = {"keep_out": 0.25, "caution_region": 0.18}
"""Translucent enough to see the arm inside a region and the structure behind it."""
POINT_QUANTUM_M = 1e-3
"""Line ends are rounded to this, so an arm at rest (or one ringing by less) sends the page nothing new."""
PAIR_MATCH_M = 0.005
"""A reported pair names an arm's minimum when it is this close to it: the same measurement whatever rounding
either went through, and at the readout's centimetres a pair within half of one names it well enough."""
REGION_SIZES = {"box": 3, "sphere": 1, "capsule": 2}
"""``Region.size``: half extents x, y, z; radius; radius and half length along z."""


@dataclass(frozen=True)
class ReadoutRow:
    """One arm's line of the clearance readout."""

    arm: str
    label: str  # RMS, FTS, FTS L, FTS R
    text: str  # "RMS 1.42 m BOOMS-BAY", "RMS >3.0 m", "RMS --"
    level: str  # clear | caution | warning
    distance_m: float | None
    pair: str | None  # "BOOMS-BAY": the arm's part and what it approaches
    motion: str  # "" free, "SLOW 40%", "STOPPED" (what the rules do to its motion toward the obstacle)


@dataclass(frozen=True)
class Readout:
    rows: tuple[ReadoutRow, ...]
    inhibit: bool
    """CLEARANCE INHIBIT is on: the rules annunciate but do not slow or stop (shown whatever the data)."""
    live: bool
    """Clearance data from fresh telemetry; False shows every row as ``--``."""


@dataclass(frozen=True)
class ClearanceLine:
    """A closest approach drawn in the 3-D bay: from ``start`` (on the moving part) to ``end``, labelled
    ``text`` at ``mid``."""

    key: str  # "<a>/<object>"
    start: Vec3
    end: Vec3
    mid: Vec3
    text: str  # "0.06 m"
    level: str
    color: Rgb


@dataclass(frozen=True)
class RegionShape:
    """A keep-out or caution region as the view draws it (world frame)."""

    name: str
    kind: str  # keep_out | caution_region
    shape: str  # box | sphere | capsule
    position: Vec3
    wxyz: tuple[float, float, float, float]  # normalised
    size: tuple[float, ...]  # box: full extents x, y, z; sphere: (radius,); capsule: (radius, half length)
    color: Rgb
    opacity: float


def _finite(values: Iterable[float]) -> bool:
    return all(math.isfinite(v) for v in values)


def _q(point: Sequence[float]) -> Vec3:
    x, y, z = (round(v / POINT_QUANTUM_M) * POINT_QUANTUM_M + 0.0 for v in point)
    return (x, y, z)


def object_label(name: str) -> str:
    """``receptacle`` -> ``RECEPTACLE``; a moving part by its full name (``FTS R HAND``)."""
    return PART_FULL.get(name) or name.replace("_", " ").upper()


def pair_label(pair: msg.ClearancePair, arm: str) -> str:
    """The pair as ``arm``'s row names it: its own part, then what it approaches (``HAND-RECEPTACLE``)."""
    if PART_ARM.get(pair.a) == arm:
        # Another moving part by its part's name, not the body of it the closest point lies on.
        other = pair.object if pair.object in PART_FULL or pair.b not in PART_FULL else pair.b
        return f"{PART_SHORT.get(pair.a, object_label(pair.a))}-{object_label(other)}"
    # The arm is the pair's other side (the FTS arms checked against each other, the FTS against the RMS).
    own = pair.object if PART_ARM.get(pair.object) == arm else pair.b
    return f"{PART_SHORT.get(own, object_label(own))}-{object_label(pair.a)}"


def pair_arms(pair: msg.ClearancePair) -> set[str]:
    return {arm for arm in (PART_ARM.get(pair.a), PART_ARM.get(pair.b), PART_ARM.get(pair.object)) if arm}


def region_shape(region: msg.Region) -> RegionShape:
    """The region as drawn.

    Raises:
        ValueError: Naming the region and the field that cannot be drawn.
    """
    where = f"region {region.name!r}"
    if region.kind not in REGION_COLORS:
        raise ValueError(f"{where}: kind must be keep_out or caution_region, not {region.kind!r}")
    want = REGION_SIZES.get(region.shape)
    if want is None:
        raise ValueError(f"{where}: shape must be box, sphere or capsule, not {region.shape!r}")
    size = tuple(float(v) for v in region.size)
    if len(size) != want or not _finite(size) or any(v <= 0.0 for v in size):
        raise ValueError(f"{where}: size of a {region.shape} is {want} positive number(s), got {list(size)}")
    if not _finite(region.position):
        raise ValueError(f"{where}: position is not finite: {list(region.position)}")
    norm = math.sqrt(sum(c * c for c in region.quat))
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"{where}: quat is not a rotation: {list(region.quat)}")
    w, x, y, z = (c / norm for c in region.quat)
    drawn = tuple(2.0 * v for v in size) if region.shape == "box" else size
    return RegionShape(region.name, region.kind, region.shape, tuple(region.position), (w, x, y, z), drawn,
                       REGION_COLORS[region.kind], REGION_OPACITY[region.kind])


class Clearance(Feature):
    """The clearance readout, lines and regions from telemetry and ``fts/info``.

    ``region_serial`` bumps whenever :attr:`regions` changes, so a view rebuilds the shapes only then.
    """

    def __init__(self, core: StationCore) -> None:
        self.core = core
        self.regions: tuple[RegionShape, ...] = ()
        self.rejected: tuple[str, ...] = ()
        """Why each region of ``fts/info`` that is not drawn was dropped."""
        self.region_serial = 0

    def on_info(self, info: msg.Info) -> None:
        shapes: list[RegionShape] = []
        rejected: list[str] = []
        names: set[str] = set()
        for region in info.regions:
            if region.name in names:
                rejected.append(f"region {region.name!r}: name used twice (the first is drawn)")
                continue
            try:
                shapes.append(region_shape(region))
            except ValueError as exc:
                rejected.append(str(exc))
            names.add(region.name)
        if tuple(shapes) != self.regions:
            self.regions = tuple(shapes)
            self.region_serial += 1
            self.core.bump()
        if tuple(rejected) != self.rejected:
            self.rejected = tuple(rejected)
            for reason in rejected:
                self.core.note(f"fts/info: not drawn: {reason}")

    def data(self) -> msg.ClearanceState | None:
        """The clearance telemetry to show: None before any, without any, or while telemetry is stale."""
        state = self.core.state
        if state is None or state.clearance is None or not self.core.link_ok():
            return None
        return state.clearance

    def inhibit(self) -> bool:
        """CLEARANCE INHIBIT as the robot side reports it: in ``clearance``, else the echoed discrete."""
        state = self.core.state
        if state is None:
            return False
        if state.clearance is not None and state.clearance.inhibit:
            return True
        return bool(state.discretes.get("clearance_inhibit", False))

    def pairs(self) -> tuple[msg.ClearancePair, ...]:
        """The reported pairs that can be drawn, closest first."""
        data = self.data()
        if data is None:
            return ()
        good = [p for p in data.pairs if math.isfinite(p.distance_m) and _finite(p.point_a) and _finite(p.point_b)
                and p.level in LEVELS]
        return tuple(sorted(good, key=lambda p: p.distance_m))

    def readout(self) -> Readout:
        data = self.data()
        inhibit = self.inhibit()
        if data is None:
            return Readout(tuple(ReadoutRow(arm, ARM_LABELS[arm], f"{ARM_LABELS[arm]} --", "clear", None, None, "")
                                 for arm in ARMS), inhibit, False)
        pairs = self.pairs()
        arms = [*ARMS, *sorted(set(data.min_m) - set(ARMS))]
        rows = []
        for arm in arms:
            label = ARM_LABELS.get(arm, arm.replace("_", " ").upper())
            closest = next((p for p in pairs if arm in pair_arms(p)), None)
            distance = data.min_m.get(arm)
            if distance is not None and not math.isfinite(distance):
                distance = None
            if distance is None and closest is not None:
                distance = closest.distance_m
            rows.append(_row(arm, label, distance, closest, data, inhibit))
        # Warnings, then cautions, then the rest, each in the fixed arm order: the readout sits in a panel that
        # scrolls, and the arm in trouble must be on top. Rows move only when a level changes.
        rows.sort(key=lambda r: -LEVELS.index(r.level))
        return Readout(tuple(rows), inhibit, True)

    def lines(self) -> tuple[ClearanceLine, ...]:
        """One line per drawable pair, closest first; none while :meth:`data` is None."""
        out = []
        for p in self.pairs():
            start, end = _q(p.point_a), _q(p.point_b)
            mid = _q(tuple((a + b) / 2.0 for a, b in zip(p.point_a, p.point_b, strict=True)))
            out.append(ClearanceLine(f"{p.a}/{p.object}", start, end, mid, f"{p.distance_m:.2f} m", p.level,
                                     LEVEL_COLORS[p.level]))
        return tuple(out)


def _row(arm: str, label: str, distance: float | None, closest: msg.ClearancePair | None,
         data: msg.ClearanceState, inhibit: bool) -> ReadoutRow:
    if distance is None:
        return ReadoutRow(arm, label, f"{label} --", "clear", None, None, "")
    scale = data.scale.get(arm, 1.0)
    motion = ""
    if not inhibit and math.isfinite(scale):
        motion = "STOPPED" if scale <= 0.0 else f"SLOW {round(scale * 100):d}%" if scale < 1.0 else ""
    if distance >= data.range_m:
        # min_m is capped at range_m: nothing is nearer than the range, and no pair need be named.
        return ReadoutRow(arm, label, f"{label} >{data.range_m:.1f} m", "clear", distance, None, motion)
    if closest is None or closest.distance_m > distance + PAIR_MATCH_M:
        # The arm's own closest pair is not among the (at most four) reported: the distance without a name, and
        # the level its scale implies (slowed: inside a caution distance; stopped: at a stop distance).
        level = "clear" if inhibit or not math.isfinite(scale) or scale >= 1.0 else \
            "warning" if scale <= 0.0 else "caution"
        return ReadoutRow(arm, label, f"{label} {distance:.2f} m", level, distance, None, motion)
    pair = pair_label(closest, arm)
    return ReadoutRow(arm, label, f"{label} {distance:.2f} m {pair}", closest.level, distance, pair, motion)
