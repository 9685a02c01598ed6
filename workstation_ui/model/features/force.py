"""The force and torque display and controls (issue 17 items 3 to 5; seed JL-02, JL-07 "F/T as bar graphs",
WH-30, MC-10): what ``fts/state`` ``wrench`` and ``compliance``, ``fts/info`` ``force_sensors`` and
``fts/feedback/<device>`` say, made ready to draw, and the FORCE page's and POS CTL's COMPLY and TARE keys.

- the bar graphs: per sensor (``fts_left``, ``fts_right``, ``rms``) six bars, Fx Fy Fz (N) and Tx Ty Tz (N m)
  in the sensor's tool frame, full scale the sensor's range, with marks at the load limit and the overload
  level; a bar is amber past the limit and red past the overload, and the sensor's row says LIMITING while the
  load limiter holds the arm back; ``--`` while telemetry is stale or carries no wrench;
- the wrench arrows in the 3-D bay: from each tool along the force it feels, in world axes, length by
  magnitude, none below :data:`ARROW_MIN_N` (noise) or while telemetry is stale;
- the last 10 s of each sensor's force and torque magnitude, decimated for a plot (:class:`ForceHistory`);
- the reflected force each force-reflecting device renders (``fts/feedback/<device>``), as a fraction of the
  device's largest force, ``--`` once the stream is 0.5 s old.

Telemetry comes off the bus: a number that cannot be drawn (not finite) reads ``--``, never reaches a view.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from server.protocol import messages as msg
from server.protocol.poses import quat_to_matrix
from server.protocol.vocabulary import FTS_ARMS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.panel_types import PanelFacts

Rgb = tuple[int, int, int]
Vec3 = tuple[float, float, float]

SENSORS = ("fts_left", "fts_right", "rms")
"""The sensors in the display's order (another one telemetry names follows them)."""
SENSOR_LABELS = {"fts_left": "FTS L", "fts_right": "FTS R", "rms": "RMS"}
SENSOR_FRAMES = {"fts_left": "fts_left_tool", "fts_right": "fts_right_tool", "rms": "rms_end_effector"}
"""The pose in ``State.poses`` each sensor's wrench is given in, until ``Info.force_sensors`` says."""
AXES = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
LEVELS = ("clear", "limit", "overload")
LEVEL_COLORS: dict[str, Rgb] = {"clear": (40, 200, 80), "limit": (255, 176, 0), "overload": (208, 16, 16)}
"""Green, and the annunciators' amber and red (views/annunciators.py)."""
DEFAULT_RANGE = (100.0, 10.0)
"""Full scale (N, N m) of a sensor ``fts/info`` has not described yet: the bars show, without limit marks."""

ARROW_MIN_N = 1.0
"""Below this the arrow is hidden: the filtered, tared sensor's noise and the inertia it carries off stay under it."""
ARROW_M_PER_N = 0.01
"""Arrow length per newton: 10 N, a guarded move's stop, is a 10 cm arrow at a tool a few cm across."""
ARROW_MAX_M = 1.0
"""The longest arrow: an RMS overload (hundreds of N) must not draw across the bay."""
ARROW_QUANTUM_M = 1e-3
"""Arrow ends are rounded to this, so a tool at rest sends the page nothing new."""

HISTORY_S = 10.0
"""The rolling plot's window."""
HISTORY_BUCKET_S = 0.05
"""One plot point per this much sim time (the largest magnitude in it, so a short spike is not lost): 200 points
for 10 s, which a plot 300 px wide cannot show more of, instead of 600 states."""

FEEDBACK_DEVICES = ("minimaster/left", "minimaster/right", "thc", "rhc")
FEEDBACK_LABELS = {"minimaster/left": "MASTER L", "minimaster/right": "MASTER R", "thc": "THC", "rhc": "RHC"}
FEEDBACK_STALE_S = 0.5
"""A device's reflected force older than this reads ``--`` (the stream runs at >= 100 Hz; as telemetry's)."""

COMPLY_TARGETS = ("hc", *FTS_ARMS)
TARE_TARGETS = (*SENSORS, "all")


@dataclass(frozen=True)
class DeviceLimits:
    """A force-reflecting device's largest force (N) and torque (N m), the full scale of its bar."""

    max_force_n: float
    max_torque_nm: float


@dataclass(frozen=True)
class Bar:
    """One axis of a sensor's bar graph. Fractions are of full scale, signed, in [-1, 1] (a value past the range
    is pinned at the end); ``limit`` and ``overload`` are where the marks sit (0 to 1, drawn either side of zero),
    None without ``fts/info``."""

    axis: str
    value: float | None  # N or N m; None: no data
    text: str  # "+12.3 N", "-0.40 Nm", "--"
    fraction: float
    level: str  # clear | limit | overload
    limit: float | None
    overload: float | None
    full_scale: float


@dataclass(frozen=True)
class SensorRow:
    sensor: str
    label: str
    level: str  # the sensor's own (Wrench.level): clear | limit | overload
    limiting: bool
    text: str  # "FTS L 12.3 N 0.40 Nm", "FTS L --"
    bars: tuple[Bar, ...]
    live: bool


@dataclass(frozen=True)
class Arrow:
    """A sensor's force drawn at its tool: from ``start`` along the force (world axes) to ``end``."""

    sensor: str
    start: Vec3
    end: Vec3
    magnitude_n: float
    color: Rgb


@dataclass(frozen=True)
class FeedbackRow:
    """What one force-reflecting device renders now: force (or, for a torque-only device, torque) magnitude."""

    device: str
    label: str
    text: str  # "THC 3.2 N FTS L", "RHC 0.40 Nm", "THC --"
    fraction: float | None  # of the device's largest; None: stale, or its largest unknown
    saturated: bool
    live: bool


class ForceHistory:
    """The last :data:`HISTORY_S` of each sensor's force and torque magnitude, one point per
    :data:`HISTORY_BUCKET_S` of sim time holding the largest magnitude in it."""

    def __init__(self, window_s: float = HISTORY_S, bucket_s: float = HISTORY_BUCKET_S) -> None:
        self.window_s = window_s
        self.bucket_s = bucket_s
        self.sensors: tuple[str, ...] = ()
        self.points: deque[tuple[float, tuple[float, ...], tuple[float, ...]]] = deque()
        self._open: tuple[float, list[float], list[float]] | None = None  # bucket start, its force and torque maxima
        self.serial = 0

    def clear(self) -> None:
        self.points.clear()
        self._open = None
        self.serial += 1

    def add(self, t: float, wrench: Mapping[str, msg.Wrench]) -> None:
        """Takes one state's wrenches at sim time ``t``; an earlier ``t`` than the last (the sim was reset) starts
        the history again."""
        if not math.isfinite(t):
            return
        sensors = tuple([*(s for s in SENSORS if s in wrench), *sorted(set(wrench) - set(SENSORS))])
        if sensors != self.sensors or (self._open is not None and t < self._open[0]):
            self.clear()
            self.sensors = sensors
        f = [_norm(wrench[s].force) for s in sensors]
        tq = [_norm(wrench[s].torque) for s in sensors]
        if self._open is not None and t < self._open[0] + self.bucket_s:
            start, fmax, tmax = self._open
            self._open = (start, [max(a, b) for a, b in zip(fmax, f, strict=True)],
                          [max(a, b) for a, b in zip(tmax, tq, strict=True)])
        else:
            if self._open is not None:
                self._close()
            self._open = (t, f, tq)
        while self.points and self.points[0][0] < t - self.window_s:
            self.points.popleft()
        self.serial += 1

    def _close(self) -> None:
        assert self._open is not None
        start, fmax, tmax = self._open
        self.points.append((start, tuple(fmax), tuple(tmax)))

    def series(self) -> tuple[tuple[float, ...], dict[str, tuple[float, ...]], dict[str, tuple[float, ...]]]:
        """Times (s, relative to the newest point: -10 to 0) and each sensor's force and torque magnitudes."""
        pts = list(self.points)
        if self._open is not None:
            pts.append((self._open[0], tuple(self._open[1]), tuple(self._open[2])))
        if not pts:
            return (), {}, {}
        now = pts[-1][0]
        times = tuple(p[0] - now for p in pts)
        force = {s: tuple(p[1][i] for p in pts) for i, s in enumerate(self.sensors)}
        torque = {s: tuple(p[2][i] for p in pts) for i, s in enumerate(self.sensors)}
        return times, force, torque


class Force(Feature):
    """The bar graphs, arrows, history and reflected-force bars, and the COMPLY and TARE keys.

    Args:
        core: The station's shared core.
        arms: Which arm the hand controllers fly (``comply:hc``).
        devices: Each force-reflecting device's largest force and torque; ``fts/info`` ``feedback_devices``
            replaces them when it comes.
    """

    ACTIONS: ClassVar[tuple[type[Action[Force]], ...]]

    def __init__(self, core: StationCore, arms: Arms, devices: Mapping[str, DeviceLimits] | None = None) -> None:
        self.core = core
        self.arms = arms
        self.devices = dict(devices or {})
        self.sensor_info: dict[str, msg.ForceSensorInfo] = {}
        self.history = ForceHistory()
        self.feedback: dict[str, tuple[msg.ForceFeedback, float]] = {}
        """The newest ``fts/feedback/<device>`` of each device and when it arrived (model clock)."""

    # --- telemetry ------------------------------------------------------------------------------------------

    def on_info(self, info: msg.Info) -> None:
        devices = {d: DeviceLimits(f.max_force_n, f.max_torque_nm) for d, f in info.feedback_devices.items()}
        if dict(info.force_sensors) != self.sensor_info or (devices and devices != self.devices):
            self.sensor_info = dict(info.force_sensors)
            if devices:
                self.devices = devices
            self.core.bump()

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        if state.wrench:
            self.history.add(state.sim_time, state.wrench)
        elif self.history.points:
            self.history.clear()

    def apply_feedback(self, feedback: msg.ForceFeedback, received_at: float | None = None) -> None:
        """Takes one ``fts/feedback/<device>`` sample (``received_at``: when it arrived, model clock); an older
        one than held (by ``seq``, within one robot side's run) is dropped."""
        held = self.feedback.get(feedback.device)
        if held is not None and feedback.seq <= held[0].seq and feedback.wall_time <= held[0].wall_time:
            return
        self.feedback[feedback.device] = (feedback, self.core.clock() if received_at is None else received_at)

    def wrenches(self) -> Mapping[str, msg.Wrench]:
        """The wrenches to show: none before telemetry, without any, or while it is stale."""
        state = self.core.state
        if state is None or not self.core.link_ok():
            return {}
        return state.wrench

    def sensors(self) -> tuple[str, ...]:
        state = self.core.state
        known = set(self.sensor_info) | set(state.wrench if state is not None else ())
        return (*(s for s in SENSORS if s in known), *sorted(known - set(SENSORS)))

    # --- the bar graphs ---------------------------------------------------------------------------------------

    def rows(self) -> tuple[SensorRow, ...]:
        """One row per sensor that ``fts/info`` or telemetry names, in :data:`SENSORS` order."""
        wrenches = self.wrenches()
        return tuple(self._row(s, wrenches.get(s)) for s in self.sensors())

    def _row(self, sensor: str, w: msg.Wrench | None) -> SensorRow:
        label = SENSOR_LABELS.get(sensor, sensor.replace("_", " ").upper())
        info = self.sensor_info.get(sensor)
        f_range, t_range = (info.force_range_n, info.torque_range_nm) if info is not None else DEFAULT_RANGE
        values: list[float | None] = [None] * 6
        if w is not None:
            values = [v if math.isfinite(v) else None for v in (*w.force, *w.torque)]
        bars = []
        for i, (axis, value) in enumerate(zip(AXES, values, strict=True)):
            torque = i >= 3
            full = t_range if torque else f_range
            limit = overload = None
            if info is not None:
                limit = info.torque_limit_nm if torque else info.force_limit_n
                overload = info.torque_overload_nm if torque else info.force_overload_n
            bars.append(_bar(axis, value, full, limit, overload, "Nm" if torque else "N"))
        live = w is not None and all(v is not None for v in values)
        if not live or w is None:
            return SensorRow(sensor, label, "clear", False, f"{label} --", tuple(bars), False)
        level = w.level if w.level in LEVELS else "clear"
        text = f"{label} {_norm(w.force):.1f} N {_norm(w.torque):.2f} Nm"
        return SensorRow(sensor, label, level, w.limiting, text, tuple(bars), True)

    # --- the 3-D arrows ----------------------------------------------------------------------------------------

    def arrows(self) -> tuple[Arrow, ...]:
        """One arrow per sensor whose force is at least :data:`ARROW_MIN_N` and whose tool pose telemetry gives."""
        state = self.core.state
        wrenches = self.wrenches()
        if state is None:
            return ()
        out = []
        for sensor in self.sensors():
            w = wrenches.get(sensor)
            info = self.sensor_info.get(sensor)
            pose = state.poses.get(info.frame if info is not None else SENSOR_FRAMES.get(sensor, ""))
            if w is None or pose is None or not all(math.isfinite(v) for v in (*w.force, *pose)):
                continue
            magnitude = _norm(w.force)
            quat = pose[3:]
            qn = math.sqrt(sum(c * c for c in quat))
            if magnitude < ARROW_MIN_N or qn < 1e-9:
                continue
            world = (quat_to_matrix(quat) @ np.asarray(w.force)).tolist()  # tool axes to world axes
            length = min(ARROW_MAX_M, magnitude * ARROW_M_PER_N)
            start = pose[:3]
            end = tuple(p + d / magnitude * length for p, d in zip(start, world, strict=True))
            level = w.level if w.level in LEVELS else "clear"
            out.append(Arrow(sensor, _q(start), _q(end), magnitude, LEVEL_COLORS[level]))
        return tuple(out)

    # --- force reflection ------------------------------------------------------------------------------------

    def feedback_rows(self) -> tuple[FeedbackRow, ...]:
        return tuple(self.feedback_row(d) for d in FEEDBACK_DEVICES)

    def feedback_row(self, device: str) -> FeedbackRow:
        """What ``device`` renders now, ``--`` before its first sample and once its newest is
        :data:`FEEDBACK_STALE_S` old."""
        label = FEEDBACK_LABELS.get(device, device.upper())
        held = self.feedback.get(device)
        if held is None or self.core.clock() - held[1] > FEEDBACK_STALE_S:
            return FeedbackRow(device, label, f"{label} --", None, False, False)
        fb = held[0]
        limits = self.devices.get(device)
        # A device with no force to give (an RHC) renders torque: its bar is that.
        use_torque = limits is not None and limits.max_force_n <= 0.0 < limits.max_torque_nm
        magnitude = _norm(fb.torque if use_torque else fb.force)
        if not math.isfinite(magnitude):
            return FeedbackRow(device, label, f"{label} --", None, False, False)
        unit = "Nm" if use_torque else "N"
        top = (limits.max_torque_nm if use_torque else limits.max_force_n) if limits is not None else 0.0
        fraction = min(1.0, magnitude / top) if top > 0.0 else None
        sensor = f" {SENSOR_LABELS.get(fb.sensor, fb.sensor.upper())}" if fb.sensor else ""
        number = f"{magnitude:.2f}" if use_torque else f"{magnitude:.1f}"
        return FeedbackRow(device, label, f"{label} {number} {unit}{sensor}{' SAT' if fb.saturated else ''}",
                           fraction, fb.saturated, True)

    # --- COMPLY and TARE -----------------------------------------------------------------------------------------

    def comply_arm(self, target: str) -> str | None:
        """The arm ``comply:<target>`` acts on: ``hc`` is the arm the hand controllers fly (None unless an FTS arm)."""
        arm = self.arms.hc_setting().arm if target == "hc" else target
        return arm if arm in FTS_ARMS else None

    def compliance(self, arm: str | None) -> msg.ComplianceState | None:
        state = self.core.state
        if arm is None or state is None:
            return None
        return state.compliance.get(arm)

    def set_comply(self, target: str) -> None:
        """Flips the COMPLY switch of the arm ``target`` names, from what telemetry says it is."""
        arm = self.comply_arm(target)
        now = self.compliance(arm)
        if arm is None or now is None:
            return
        self.core.send("comply", {"arm": arm, "on": not now.on})

    def tare_known(self, target: str) -> bool:
        state = self.core.state
        known = set(self.sensor_info) | set(state.wrench if state is not None else ())
        return bool(known) if target == "all" else target in known

    def tare(self, target: str) -> None:
        self.core.send("tare", {} if target == "all" else {"sensor": target})

    def legend_fields(self) -> dict[str, str]:
        c = self.compliance(self.comply_arm("hc"))
        return {"comply": "--" if c is None else "ON" if c.on else "OFF"}


class Comply(Action[Force]):
    """``comply:hc|fts_left|fts_right``: flip an FTS arm's COMPLY switch (``hc``: the arm the hand controllers fly);
    latched while on, disabled unless the arm is an FTS arm whose compliance telemetry reports."""

    kind, arity = "comply", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in COMPLY_TARGETS else \
            f"comply takes {', '.join(COMPLY_TARGETS)}, not {args[0]!r}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.compliance(self.feature.comply_arm(args[0])) is not None

    def state(self, args: tuple[str, ...]) -> str:
        c = self.feature.compliance(self.feature.comply_arm(args[0]))
        return "latched" if c is not None and c.on else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_comply(args[0])


class Tare(Action[Force]):
    """``tare:fts_left|fts_right|rms|all``: zero a force/torque sensor (its reading now becomes its bias), or every
    one; disabled until ``fts/info`` or telemetry names the sensor."""

    kind, arity = "tare", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in TARE_TARGETS else f"tare takes {', '.join(TARE_TARGETS)}, not {args[0]!r}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.tare_known(args[0])

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.tare(args[0])


Force.ACTIONS = (Comply, Tare)


def _norm(v: Sequence[float]) -> float:
    return math.sqrt(sum(c * c for c in v))


def _q(point: Sequence[float]) -> Vec3:
    x, y, z = (round(v / ARROW_QUANTUM_M) * ARROW_QUANTUM_M + 0.0 for v in point)
    return (x, y, z)


def _bar(axis: str, value: float | None, full: float, limit: float | None, overload: float | None,
         unit: str) -> Bar:
    full = full if math.isfinite(full) and full > 0.0 else 1.0
    lim = limit / full if limit is not None and math.isfinite(limit) and limit > 0 else None
    ovl = overload / full if overload is not None and math.isfinite(overload) and overload > 0 else None
    if value is None:
        return Bar(axis, None, "--", 0.0, "clear", lim, ovl, full)
    size = abs(value)
    level = "overload" if overload is not None and size > overload else \
        "limit" if limit is not None and size > limit else "clear"
    text = f"{value:+.2f} {unit}" if unit == "Nm" else f"{value:+.1f} {unit}"
    return Bar(axis, value, text, max(-1.0, min(1.0, value / full)), level, lim, ovl, full)
