"""Run metrics from the bus stream (issue 18 item 4; docs/recording.md, "Run metrics").

:class:`RunMetrics` is fed every bus message in log-time order, by the recorder as it writes, by ``fts-client
metrics`` from a recording and by the station from what it hears, and reports :class:`msg.RunMetrics`: the
task time, the move-and-wait fraction (seed MS-05), the time at rate and joint limits, the C&W onsets, each
arm's closest approach, each force sensor's peak and, per procedure run, its outcome and the time of each step.

All times are the messages' log times (the listener's clock, unix ns), kept as integer nanoseconds so a
stream's durations add up exactly. A state holds from its log time until the next (zero-order hold), so the
limit times are the summed intervals that start at a state with the limit's caution on.

Pure: no MuJoCo, Foxglove, MCAP or numpy, so the station's model imports it.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import msgspec

from recording.model import BusMessage
from server.protocol import messages as msg
from server.protocol.keys import Keys

NS = 1_000_000_000

INPUT_STALE_S = 0.2
"""A device with no sample for longer than this counts as at rest (the robot side holds a stale device)."""
DEFAULT_DEADBAND = 0.02
"""The hand controllers' deadband (fraction of full deflection, vector norm) when no ``Info.cartesian`` has
been heard: the value both arms' ``control.toml`` give."""
MASTER_REST_RAD_S = 0.02
"""A mini-master moves when one of its joints changes faster than this between two samples (about 1 deg/s:
above a hand's tremor at rest, well below any deliberate motion)."""
RMS_JOINT_REST_RAD_S = 1e-4
"""An ``rms_joint`` sample commands motion when its rate's size is above this."""

RATE_LIMIT_CW = "rate_limit/"
"""The robot side's caution for a joint whose commanded motion is clipped at its rate limit
(``server/sim/safety.py`` ``rate_limit_cautions``)."""
JOINT_LIMIT_CW = "joint_at_limit/"
"""The robot side's warning for a joint at its travel limit (``joint_limit_cautions``: within
``AT_LIMIT_FRACTION`` of its span)."""
LIMIT_KINDS = {RATE_LIMIT_CW: "rate", JOINT_LIMIT_CW: "joint"}

ACTIVE = frozenset({"running", "paused", "confirm", "manual"})
"""A procedure run is under way in these states (``procedures/runner.py``)."""
OUTCOMES = {"done": "completed", "failed": "failed", "aborted": "aborted"}
"""A run's terminal state and the outcome it is reported as."""


# Partial views of the state: msgspec skips the fields not named, so the recorder (which feeds every state)
# does not build the joints, poses and clearance pairs it never reads.
class _CwView(msgspec.Struct):
    id: str
    level: str = "caution"


class _ClearanceView(msgspec.Struct):
    min_m: dict[str, float] = msgspec.field(default_factory=dict)


class _WrenchView(msgspec.Struct):
    force: tuple[float, float, float]
    torque: tuple[float, float, float]


class _StateView(msgspec.Struct):
    cw: tuple[_CwView, ...] = ()
    clearance: _ClearanceView | None = None
    wrench: dict[str, _WrenchView] = msgspec.field(default_factory=dict)
    procedure: msg.ProcedureStatus | None = None


_STATE = msgspec.json.Decoder(_StateView)
_PROCEDURE = msgspec.json.Decoder(msg.ProcedureStatus)
_INFO = msgspec.json.Decoder(msg.Info)
_INPUTS = {device: msgspec.json.Decoder(cls) for device, cls in msg.INPUTS.items()}

StateLike = msg.State | _StateView
"""What :meth:`RunMetrics.feed_state` reads: ``cw`` ids, ``clearance.min_m``, ``wrench``, ``procedure``."""


@dataclass
class _Device:
    """One input stream (a station's device): whether its newest sample moves it, and until when."""

    last_ns: int
    q: tuple[float, ...] | None = None
    moving_until_ns: int | None = None
    """The newest sample's time plus the stale time, while that sample moves the device."""


@dataclass
class _Step:
    step: int
    emove: str
    title: str
    start_ns: int
    source: str


@dataclass
class _Run:
    serial: int
    name: str
    start_ns: int
    state: str
    message: str = ""
    steps: list[_Step] = field(default_factory=list)
    wait_at_start_ns: int = 0
    move_at_start_ns: int = 0


class RunMetrics:
    """Accumulates one run's metrics from the bus messages fed to it in log-time order.

    Args:
        keys: The bus's key prefix.
    """

    def __init__(self, keys: Keys | None = None) -> None:
        self.keys = keys or Keys()
        self.bad: dict[str, int] = {}
        """Messages that did not decode, by topic: skipped, nothing else changed."""
        self._input_head = f"{self.keys.prefix}/station/"
        self._info_payload: bytes | None = None
        self._deadband = DEFAULT_DEADBAND
        self.reset()

    def reset(self) -> None:
        """Starts a new run: everything so far is forgotten (the station's NEW RUN)."""
        self._first_state_ns: int | None = None
        self._last_state_ns: int | None = None
        self._states = 0
        self._state_cw: frozenset[str] = frozenset()
        self._cw_counts: dict[str, int] = {}
        self._cw_levels: dict[str, int] = {}
        self._limits_on: frozenset[str] = frozenset()
        self._limit_ns: dict[str, int] = {}
        self._min_clearance: dict[str, float] = {}
        self._peak_force: dict[str, float] = {}
        self._peak_torque: dict[str, float] = {}
        self._clock_ns: int | None = None
        self._devices: dict[str, _Device] = {}
        self._in_use = False
        self._move_ns = 0
        self._wait_ns = 0
        self._pending_wait_ns = 0
        self._runs: list[msg.ProcedureMetrics] = []
        self._run: _Run | None = None
        self._serial = 0
        self._source_state: dict[str, str] = {}
        self._source_run: dict[str, int] = {}

    # --- feeding ---------------------------------------------------------------------------------------

    def feed(self, m: BusMessage) -> msg.RunMetrics | None:
        """Takes one bus message; returns the report when it ends a procedure run, else None. A message that
        does not decode is counted in :attr:`bad` and changes nothing."""
        topic = m.topic
        k = self.keys
        try:
            if topic == k.state:
                return self.feed_state(m.log_time_ns, _STATE.decode(m.payload))
            if topic == k.procedure_status:
                return self.feed_procedure(m.log_time_ns, _PROCEDURE.decode(m.payload))
            if topic == k.info:
                if m.payload != self._info_payload:
                    self._info_payload = m.payload
                    self.feed_info(_INFO.decode(m.payload))
                return None
            if topic.startswith(self._input_head):
                route = k.input_of(topic)
                if route is not None and route.station is not None:
                    decoder = _INPUTS.get(route.name)
                    if decoder is not None:
                        self.feed_input(m.log_time_ns, f"{route.station}/{route.name}", decoder.decode(m.payload))
        except (msgspec.DecodeError, msgspec.ValidationError, ValueError):
            self.bad[topic] = self.bad.get(topic, 0) + 1
        return None

    def feed_info(self, info: msg.Info) -> None:
        """Takes the hand controllers' deadband from ``Info.cartesian`` (the smallest of the arms')."""
        deadbands = [c.deadband for c in info.cartesian.values() if math.isfinite(c.deadband) and c.deadband >= 0]
        self._deadband = min(deadbands) if deadbands else DEFAULT_DEADBAND

    def feed_state(self, t_ns: int, state: StateLike) -> msg.RunMetrics | None:
        """Takes one state heard at ``t_ns``; returns the report if its copy of the procedure status ends a run."""
        self._advance(t_ns)
        if self._last_state_ns is not None and t_ns > self._last_state_ns:
            for kind in self._limits_on:
                self._limit_ns[kind] = self._limit_ns.get(kind, 0) + t_ns - self._last_state_ns
        if self._first_state_ns is None:
            self._first_state_ns = t_ns
        self._last_state_ns = max(t_ns, self._last_state_ns or t_ns)
        self._states += 1
        ids = frozenset(a.id for a in state.cw)
        for a in state.cw:
            if a.id not in self._state_cw:
                self._cw_counts[a.id] = self._cw_counts.get(a.id, 0) + 1
                self._cw_levels[a.level] = self._cw_levels.get(a.level, 0) + 1
        self._state_cw = ids
        self._limits_on = frozenset(kind for prefix, kind in LIMIT_KINDS.items()
                                    if any(cw.startswith(prefix) for cw in ids))
        if state.clearance is not None:
            for arm, d in state.clearance.min_m.items():
                if math.isfinite(d) and d < self._min_clearance.get(arm, math.inf):
                    self._min_clearance[arm] = d
        for sensor, w in state.wrench.items():
            f, tq = math.hypot(*w.force), math.hypot(*w.torque)
            if math.isfinite(f) and f > self._peak_force.get(sensor, -1.0):
                self._peak_force[sensor] = f
            if math.isfinite(tq) and tq > self._peak_torque.get(sensor, -1.0):
                self._peak_torque[sensor] = tq
        if state.procedure is not None:
            return self._procedure(t_ns, state.procedure, "state")
        return None

    def feed_procedure(self, t_ns: int, status: msg.ProcedureStatus) -> msg.RunMetrics | None:
        """Takes a ``<prefix>/procedure/status`` heard at ``t_ns``; returns the report if it ends a run."""
        self._advance(t_ns)
        return self._procedure(t_ns, status, "topic")

    def feed_input(self, t_ns: int, device: str, sample: msg.InputSample) -> None:
        """Takes one input sample heard at ``t_ns`` from ``device`` (``<station>/<device>``: each station's
        stream of a device is a controller of its own)."""
        self._advance(t_ns)
        d = self._devices.get(device)
        moving = False
        if isinstance(sample, msg.MinimasterInput):
            q = tuple(sample.q)
            if d is not None and d.q is not None and t_ns > d.last_ns and not sample.freeze:
                dt = (t_ns - d.last_ns) / NS
                moving = max(abs(a - b) for a, b in zip(q, d.q, strict=True)) / dt > MASTER_REST_RAD_S
            if d is None:
                d = self._devices[device] = _Device(t_ns)
            d.q = q
        else:
            if isinstance(sample, msg.TranslationInput):
                moving = _above(math.hypot(*sample.v), self._deadband)
            elif isinstance(sample, msg.RotationInput):
                moving = _above(math.hypot(*sample.w), self._deadband)
            elif isinstance(sample, msg.RmsJointInput):
                moving = _above(abs(sample.rate), RMS_JOINT_REST_RAD_S)
            if d is None:
                d = self._devices[device] = _Device(t_ns)
        d.last_ns = t_ns
        d.moving_until_ns = t_ns + int(INPUT_STALE_S * NS) if moving else None
        if moving:
            self._in_use = True
            self._wait_ns += self._pending_wait_ns  # the wait before this move is over: it counts now
            self._pending_wait_ns = 0

    # --- the report ------------------------------------------------------------------------------------

    def report(self) -> msg.RunMetrics:
        """The run so far (a procedure under way is reported with its state as the outcome)."""
        runs = list(self._runs)
        if self._run is not None and self._last_state_ns is not None:
            runs.append(self._close(self._run, max(self._clock_ns or 0, self._run.start_ns), self._run.state))
        first, last = self._first_state_ns, self._last_state_ns
        used = self._move_ns + self._wait_ns
        return msg.RunMetrics(
            start_wall_time=first / NS if first is not None else 0.0,
            end_wall_time=last / NS if last is not None else 0.0,
            task_time_s=(last - first) / NS if first is not None and last is not None else 0.0,
            move_and_wait_fraction=self._wait_ns / used if used > 0 else None,
            wait_s=self._wait_ns / NS, move_s=self._move_ns / NS,
            limit_time_s={kind: ns / NS for kind, ns in sorted(self._limit_ns.items())},
            cw_counts=dict(sorted(self._cw_counts.items())),
            cw_kinds=cw_kinds(self._cw_counts), cw_levels=dict(sorted(self._cw_levels.items())),
            min_clearance_m=dict(sorted(self._min_clearance.items())),
            peak_wrench={s: msg.PeakWrench(force_n=self._peak_force[s], torque_nm=self._peak_torque.get(s, 0.0))
                         for s in sorted(self._peak_force)},
            procedures=tuple(runs), states=self._states)

    # --- internals -------------------------------------------------------------------------------------

    def _advance(self, t_ns: int) -> None:
        """Adds the time since the last message to moving or waiting. Between messages no device changes
        except by going stale, so the controllers move until the last moving device's sample goes stale."""
        clock = self._clock_ns
        if clock is None or t_ns <= clock:
            self._clock_ns = t_ns if clock is None else clock
            return
        if self._in_use:
            until = max((d.moving_until_ns for d in self._devices.values() if d.moving_until_ns is not None),
                        default=clock)
            moving_end = min(t_ns, max(until, clock))
            if moving_end > clock:
                # A wait counts once the controllers move again: the rest after the last move is not waiting.
                self._wait_ns += self._pending_wait_ns
                self._pending_wait_ns = 0
                self._move_ns += moving_end - clock
            self._pending_wait_ns += t_ns - moving_end
        self._clock_ns = t_ns

    def _procedure(self, t_ns: int, status: msg.ProcedureStatus, source: str) -> msg.RunMetrics | None:
        # Two sources report the same run: the state's copy and the status topic, which cross the link apart
        # (either may lead). Each source follows the run that was open when it saw one start; a run starts,
        # steps and ends at the first source to say so, and a lagging source's word on a run already past is
        # ignored, so neither starts a second run nor ends the next one.
        was = self._source_state.get(source, "idle") in ACTIVE
        self._source_state[source] = status.state
        active = status.state in ACTIVE
        run = self._run
        if active and not was:
            if run is None:
                self._serial += 1
                run = self._run = _Run(self._serial, status.name, t_ns, status.state,
                                       wait_at_start_ns=self._wait_ns, move_at_start_ns=self._move_ns)
            self._source_run[source] = run.serial
        if run is None or self._source_run.get(source) != run.serial:
            return None
        if active:
            run.state, run.message = status.state, status.message
            current = run.steps[-1] if run.steps else None
            if status.step < status.steps and (current is None or status.step > current.step):
                run.steps.append(_Step(status.step, status.emove, status.step_title, t_ns, source))
            elif current is not None and status.step == current.step and current.source == source \
                    and (status.emove or status.step_title):
                # The runner names a step on the tick after it counts the one before done.
                current.emove, current.title = status.emove, status.step_title
            return None
        if not was:
            return None
        run.message = status.message
        self._runs.append(self._close(run, t_ns, OUTCOMES.get(status.state, status.state)))
        self._run = None
        return self.report()

    def _close(self, run: _Run, end_ns: int, outcome: str) -> msg.ProcedureMetrics:
        steps = []
        for i, s in enumerate(run.steps):
            stop = run.steps[i + 1].start_ns if i + 1 < len(run.steps) else end_ns
            steps.append(msg.StepTime(step=s.step + 1, emove=s.emove, title=s.title,
                                      seconds=max(0, stop - s.start_ns) / NS))
        wait, move = self._wait_ns - run.wait_at_start_ns, self._move_ns - run.move_at_start_ns
        return msg.ProcedureMetrics(name=run.name, outcome=outcome, seconds=max(0, end_ns - run.start_ns) / NS,
                                    steps=tuple(steps), start_wall_time=run.start_ns / NS, message=run.message,
                                    wait_s=wait / NS, move_s=move / NS,
                                    move_and_wait_fraction=wait / (wait + move) if wait + move > 0 else None)


def _above(value: float, threshold: float) -> bool:
    return math.isfinite(value) and value > threshold


def metrics_of(messages: Iterable[BusMessage], keys: Keys | None = None) -> msg.RunMetrics:
    """The metrics of a whole stream (a recording's messages, in log-time order)."""
    m = RunMetrics(keys)
    for message in messages:
        m.feed(message)
    return m.report()


# --- output ------------------------------------------------------------------------------------------------


def rows(report: msg.RunMetrics) -> list[tuple[str, str, float | int | str | None, str]]:
    """One metric per row: (metric, key, value, unit); the CSV's rows and the metadata's entries."""
    out: list[tuple[str, str, float | int | str | None, str]] = [
        ("start_wall_time", "", report.start_wall_time, "unix_s"),
        ("end_wall_time", "", report.end_wall_time, "unix_s"),
        ("task_time", "", report.task_time_s, "s"),
        ("states", "", report.states, "count"),
        ("move_and_wait_fraction", "", report.move_and_wait_fraction, "fraction"),
        ("wait_time", "", report.wait_s, "s"),
        ("move_time", "", report.move_s, "s"),
    ]
    out += [("limit_time", kind, s, "s") for kind, s in report.limit_time_s.items()]
    out += [("cw_level", level, n, "count") for level, n in report.cw_levels.items()]
    out += [("cw_kind", kind, n, "count") for kind, n in report.cw_kinds.items()]
    out += [("cw_count", cw, n, "count") for cw, n in report.cw_counts.items()]
    out += [("min_clearance", arm, d, "m") for arm, d in report.min_clearance_m.items()]
    for sensor, w in report.peak_wrench.items():
        out += [("peak_force", sensor, w.force_n, "N"), ("peak_torque", sensor, w.torque_nm, "N m")]
    for i, p in enumerate(report.procedures, 1):
        key = f"{i}:{p.name}"
        out += [("procedure_outcome", key, p.outcome, ""), ("procedure_time", key, p.seconds, "s"),
                ("procedure_move_and_wait_fraction", key, p.move_and_wait_fraction, "fraction")]
        out += [("step_time", f"{key}:{s.step}:{s.title}", s.seconds, "s") for s in p.steps]
    return out


def to_csv(report: msg.RunMetrics) -> str:
    """The report as CSV with a header: ``metric,key,value,unit``, one metric per row (an empty value where a
    metric has none, e.g. no controller used)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(("metric", "key", "value", "unit"))
    for metric, key, value, unit in rows(report):
        w.writerow((metric, key, "" if value is None else _csv_value(value), unit))
    return buf.getvalue()


def _csv_value(value: float | int | str) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def flat_metadata(report: msg.RunMetrics) -> dict[str, str]:
    """The report as MCAP metadata (string to string): ``metric[/key]`` to its value."""
    return {(f"{metric}/{key}" if key else metric): ("" if value is None else _csv_value(value))
            for metric, key, value, _ in rows(report)}


def cw_kinds(counts: dict[str, int]) -> dict[str, int]:
    """Onsets by kind: an annunciator id's first chunk (``rate_limit`` of ``rate_limit/rms_shoulder_pitch``), the
    family the robot side raises it from (``server/sim/safety.py``, ``avoidance.py``, ``force.py``)."""
    out: dict[str, int] = {}
    for cw, n in counts.items():
        kind = cw.split("/", 1)[0]
        out[kind] = out.get(kind, 0) + n
    return dict(sorted(out.items()))


def _s(seconds: float) -> str:
    return f"{seconds:.1f} s"


def format_table(report: msg.RunMetrics) -> str:
    """The report as a human table (``fts-client metrics``)."""
    lines = [f"task time            {_s(report.task_time_s)}  ({report.states} states)"]
    if report.move_and_wait_fraction is None:
        lines.append("move-and-wait        -  (no controller moved)")
    else:
        lines.append(f"move-and-wait        {100 * report.move_and_wait_fraction:.1f} %  "
                     f"(wait {_s(report.wait_s)}, move {_s(report.move_s)})")
    limits = ", ".join(f"{kind} {_s(s)}" for kind, s in report.limit_time_s.items()) or "none"
    lines.append(f"at limits            {limits}")
    if report.min_clearance_m:
        lines.append("min clearance        "
                     + ", ".join(f"{arm} {d:.3f} m" for arm, d in report.min_clearance_m.items()))
    if report.peak_wrench:
        lines.append("peak wrench          " + ", ".join(f"{s} {w.force_n:.1f} N {w.torque_nm:.2f} N m"
                                                        for s, w in report.peak_wrench.items()))
    if report.cw_counts:
        levels = ", ".join(f"{n} {level}" for level, n in report.cw_levels.items())
        kinds = ", ".join(f"{kind} {n}" for kind, n in report.cw_kinds.items())
        lines.append(f"C&W onsets           {levels}; by kind: {kinds}")
        width = max(len(cw) for cw in report.cw_counts)
        lines += [f"  {cw:<{width}}  {n}" for cw, n in report.cw_counts.items()]
    else:
        lines.append("C&W onsets           none")
    for p in report.procedures:
        lines.append(procedure_line(p))
        if p.message and p.outcome != "completed":
            lines.append(f"  {p.message}")
        lines += [f"  {s.step:>3}  {_s(s.seconds):>9}  {s.emove}: {s.title}" for s in p.steps]
    return "\n".join(lines)


def procedure_line(p: msg.ProcedureMetrics) -> str:
    """``procedure oru_changeout: completed in 52.3 s, move-and-wait 40 %``."""
    mw = "" if p.move_and_wait_fraction is None else f", move-and-wait {100 * p.move_and_wait_fraction:.0f} %"
    return f"procedure {p.name}: {p.outcome} in {_s(p.seconds)}{mw}"
