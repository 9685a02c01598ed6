"""One session of a protocol (docs/experiments.md): its runs in order, the run under way, and what each run
leaves (trace, metrics, rating, files).

Pure and single-threaded: the clock is passed in, and the station's EXPERIMENT feature
(``workstation_ui/model/features/experiment.py``) drives it from its refresh. That feature sets each run's
condition on the station and the robot (link delay, predictor, FILTER, RATE LIM, the arm's mode) and feeds what
it sees; this class keeps the session's book.

A run's two clocks are one: the station's wall clock. The display's samples (:meth:`Session.sample`: what it
showed, what was commanded) are taken at the station's refresh; the tool's true position comes with telemetry
stamped at the robot (its ``wall_time``: one clock on one machine, NTP across machines) and arrives a downlink
delay later (:meth:`Session.tool`). When the run's time is up the session waits (``settling``) for telemetry
stamped past the run's end, then interpolates the true tool at every sample's instant, so the trace holds where
the target and the tool really were at each moment, and what the display showed then.

Phases: ``ready`` (the next run is set out) -> ``countdown`` (START pressed; the feature sets the condition) ->
``running`` -> ``settling`` -> ``rating`` (the run's metrics are shown; a rating ends it) -> ``ready`` for the
next run, or ``done`` after the last. ABORT during a run drops it (recorded as aborted) and sets out the same run
again; ABORT between runs ends the session (a run waiting for its rating is kept, unrated).
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path

import msgspec

from experiments import bound, files
from experiments.metrics import Trace, best_attempt, tracking_metrics
from experiments.protocol import PlannedRun, Protocol
from experiments.summary import aids_text
from experiments.target import Motion
from server.protocol import messages as msg

SETTLE_MARGIN_S = 0.5
"""Telemetry stamped this far past the run's end closes it (the true tool is known to the last sample)."""
SETTLE_TIMEOUT_S = 3.0
"""Beyond the downlink delay, how long settling waits for that telemetry before it closes the run with what it
has (a link that stopped must not hang the session)."""
MAX_SAMPLES = 200_000
"""Samples kept per run: 30 min at 100 Hz; a longer run keeps its first ones (the protocol allows 30 min)."""


class SessionError(ValueError):
    """An action that does not fit the phase (START while running, a rating with no run to rate)."""


class Session:
    """A protocol's session.

    Args:
        protocol: The protocol.
        subject: The subject id (names the folder).
        station: The station that runs it.
        wall_time: When the session starts (names the folder).
        root: Where the session's folder goes; None: nothing is written (a dry run, a unit test).
        protocol_text: The protocol file as loaded (kept in the folder).
        filter_tau_per_round_trip: The station's FILTER rule, for each run's corner frequency.
    """

    def __init__(self, protocol: Protocol, subject: str, station: str, wall_time: float, root: Path | None = None,
                 protocol_text: str = "", filter_tau_per_round_trip: float = 0.0) -> None:
        self.protocol = protocol
        self.subject = subject or protocol.subject or "subject"
        self.station = station
        self.started = wall_time
        self.filter_tau = filter_tau_per_round_trip
        self.plan: tuple[PlannedRun, ...] = protocol.plan()
        self.results: list[msg.ExperimentRun] = []
        self.phase: msg.ExperimentPhase = "ready"
        self.index = 0
        """The run under way or next, 0-based into :attr:`plan`."""
        self.message = f"{protocol.name}: {len(self.plan)} runs; START for run 1"
        self._trace = Trace()
        self.folder: Path | None = None
        if root is not None:
            self.folder = _new_folder(Path(root), files.folder_name(self.subject, wall_time))
            (self.folder / files.PROTOCOL_FILE).write_text(protocol_text, encoding="utf-8")
            self._write()
        self._reset_run()

    # --- what is under way ---------------------------------------------------------------------------

    @property
    def current(self) -> PlannedRun | None:
        return self.plan[self.index] if self.index < len(self.plan) else None

    @property
    def motion(self) -> Motion | None:
        return self._motion

    @property
    def run_start(self) -> float | None:
        """The wall time the run under way started (running, settling), else None."""
        return self._t0

    def elapsed(self, now: float) -> float:
        return 0.0 if self._t0 is None else max(0.0, now - self._t0)

    def countdown_left(self, now: float) -> float:
        return 0.0 if self._countdown_end is None else max(0.0, self._countdown_end - now)

    def target_at(self, wall_time: float) -> float:
        """The run's target (m, from the run's origin) at ``wall_time``; 0 before the run."""
        if self._motion is None or self._t0 is None:
            return 0.0
        return self._motion.position(wall_time - self._t0)

    def trace(self) -> Trace:
        """The last closed run's trace (empty before one closes)."""
        return self._trace

    # --- the run's steps (the feature calls these) ---------------------------------------------------

    def begin(self, now: float) -> PlannedRun:
        """START: the next run's countdown begins; the caller sets its condition now.

        Raises:
            SessionError: Unless the session is ready for a run.
        """
        run = self.current
        if self.phase != "ready" or run is None:
            raise SessionError(f"START needs a run set out; the experiment is {self.phase}")
        self.phase = "countdown"
        self._countdown_end = now + self.protocol.countdown_s
        self.message = f"run {run.run}: setting {describe(run.condition)}"
        return run

    def start_running(self, now: float) -> None:
        """The countdown is over and the condition is in force: the run's clock starts at ``now``.

        Raises:
            SessionError: Outside the countdown.
        """
        run = self.current
        if self.phase != "countdown" or run is None:
            raise SessionError(f"a run starts from its countdown; the experiment is {self.phase}")
        self.phase = "running"
        self._t0 = now
        self._motion = Motion(run.target, run.condition.duration_s, run.motion_seed)
        self._samples = Trace()
        self._tool_t, self._tool_x = [], []
        self.message = f"run {run.run} of {len(self.plan)}: {describe(run.condition)}"

    def sample(self, now: float, target_seen: float, tool_seen: float, command: float) -> None:
        """What the display showed at ``now`` and the command then (running only; ignored otherwise)."""
        if self.phase != "running" or self._t0 is None or len(self._samples) >= MAX_SAMPLES:
            return
        t = now - self._t0
        if self._samples.t and t <= self._samples.t[-1]:
            return  # one sample per instant, in order
        self._samples.append(t, self.target_at(now), math.nan, command, target_seen, tool_seen)

    def tool(self, wall_time: float, position: float) -> None:
        """Where the tool really was at ``wall_time`` (a telemetry sample's stamp), from the run's origin."""
        if self._t0 is None or self.phase not in ("running", "settling") or not math.isfinite(position):
            return
        t = wall_time - self._t0
        if self._tool_t and t <= self._tool_t[-1]:
            return
        if len(self._tool_t) < MAX_SAMPLES:
            self._tool_t.append(t)
            self._tool_x.append(position)

    def time_up(self, now: float) -> bool:
        run = self.current
        return self.phase == "running" and run is not None and self.elapsed(now) >= run.condition.duration_s

    def end_running(self, now: float) -> None:
        """The run's time is up: wait for the telemetry of its last moments."""
        if self.phase == "running":
            self.phase = "settling"
            self._settle_since = now
            self.message = "run over: waiting for the last telemetry"

    def settled(self, now: float, downlink_s: float) -> bool:
        """Telemetry stamped past the run's end has come in, or it is overdue."""
        run = self.current
        if self.phase != "settling" or run is None:
            return False
        if self._tool_t and self._tool_t[-1] >= run.condition.duration_s + SETTLE_MARGIN_S:
            return True
        return now - (self._settle_since or now) > downlink_s + SETTLE_TIMEOUT_S

    def close(self, now: float) -> msg.ExperimentRun:
        """Ends the run: its trace (the true tool at every sample), metrics, CSV; the rating is asked next.

        Raises:
            SessionError: Unless the run is running or settling.
        """
        run = self.current
        if self.phase not in ("running", "settling") or run is None or self._t0 is None:
            raise SessionError(f"no run to close; the experiment is {self.phase}")
        duration = run.condition.duration_s
        trace = Trace()
        for i, t in enumerate(self._samples.t):
            if t > duration + 1e-9:
                break
            x = _interp(self._tool_t, self._tool_x, t)
            if math.isnan(x):
                continue  # before the first telemetry of the run
            trace.append(t, self._samples.target[i], x, self._samples.command[i], self._samples.target_seen[i],
                         self._samples.tool_seen[i])
        self._trace = trace
        metrics = tracking_metrics(trace, run.condition.loop_delay_s, self.protocol.scored_from_s, duration)
        csv_name = None
        if self.folder is not None:
            csv_name = files.trace_name(run.run)
            files.write_trace(self.folder / csv_name, trace)
        delay = run.condition.loop_delay_s
        self._pending = msg.ExperimentRun(
            run=run.run, condition=run.condition, metrics=metrics, csv=csv_name,
            bound_hz=bound.bound_hz(delay, self.protocol.zeta) if delay > 0.0 else None,
            filter_corner_hz=bound.filter_corner_hz(delay, self.filter_tau),
            start_wall_time=self._t0, end_wall_time=self._t0 + duration)
        self.phase = "rating"
        self.message = f"run {run.run}: {summary(metrics)}; rate it"
        return self._pending

    def rate(self, rating: msg.Rating, comment: str = "") -> msg.ExperimentRun:
        """The subject's rating of the run just closed ends it; the next run is set out.

        Raises:
            SessionError: Unless a run waits for its rating.
        """
        if self.phase != "rating" or self._pending is None:
            raise SessionError(f"no run to rate; the experiment is {self.phase}")
        rated = msgspec.structs.replace(self._pending, rating=rating, comment=comment.strip()[:500])
        self._record(rated)
        self.index += 1
        self._reset_run()
        if self.index >= len(self.plan):
            self.phase = "done"
            self.message = f"session done: {len(self.plan)} runs" + (f" in {self.folder}" if self.folder else "")
        else:
            self.phase = "ready"
            self.message = f"run {rated.run} rated {rating}; START for run {self.index + 1}"
        return rated

    def abort(self, now: float, why: str = "aborted") -> msg.ExperimentRun | None:
        """ABORT: a run under way is dropped (recorded as aborted) and set out again; between runs the session
        ends. Returns the dropped run, if any."""
        run = self.current
        if self.phase in ("countdown", "running", "settling") and run is not None:
            dropped = msg.ExperimentRun(run=run.run, condition=run.condition, metrics=None, aborted=True,
                                        comment=why, start_wall_time=self._t0 or now, end_wall_time=now)
            self._record(dropped)
            self._reset_run()
            self.phase = "ready"
            self.message = f"run {run.run} {why}; START to run it again"
            return dropped
        if self.phase in ("ready", "rating"):
            if self._pending is not None:
                # The run was whole and its trace is written: it is kept in the book, unrated, not dropped.
                self._record(msgspec.structs.replace(self._pending, comment=why if why != "aborted" else ""))
                self.index += 1
            self._reset_run()
            self.phase = "done"
            self.message = f"session ended: {self.index} of {len(self.plan)} runs done"
        return None

    # --- the book --------------------------------------------------------------------------------------

    def kept(self) -> list[msg.ExperimentRun]:
        """Each condition's best attempt (the summary's rows), in condition order."""
        return [r for r in self.results if r.kept]

    def file(self) -> files.SessionFile:
        p = self.protocol
        return files.SessionFile(protocol=p.name, subject=self.subject, station=self.station,
                                 started_wall_time=self.started, zeta=p.zeta, runs=tuple(self.results),
                                 description=p.description, axis=p.axis, arm=p.arm,
                                 filter_tau_per_round_trip=self.filter_tau)

    def _record(self, run: msg.ExperimentRun) -> None:
        self.results.append(run)
        # The kept attempt of each condition is its least RMS error so far (MS-05: "the best run is saved").
        number = run.condition.condition
        same = [i for i, r in enumerate(self.results) if r.condition.condition == number]
        best = best_attempt([self.results[i] for i in same])
        for j, i in enumerate(same):
            keep = best is not None and j == best
            if self.results[i].kept != keep:
                self.results[i] = msgspec.structs.replace(self.results[i], kept=keep)
        self._write()

    def _write(self) -> None:
        if self.folder is not None:
            files.write_session(self.folder, self.file())

    def _reset_run(self) -> None:
        self._t0: float | None = None
        self._countdown_end: float | None = None
        self._settle_since: float | None = None
        self._motion: Motion | None = None
        self._samples = Trace()
        self._tool_t: list[float] = []
        self._tool_x: list[float] = []
        self._pending: msg.ExperimentRun | None = None


def describe(c: msg.ExperimentCondition) -> str:
    """``T 2.0 s, predictor, 0.03 Hz, attempt 1/2``."""
    aids = aids_text(c.predictor, c.filter, c.rate_limit, "no aids")
    return f"T {c.loop_delay_s:.1f} s, {aids}, {c.max_hz:g} Hz, attempt {c.attempt}/{c.attempts}"


def summary(m: msg.TrackingMetrics | None) -> str:
    if m is None:
        return "nothing scored"
    mw = "--" if m.move_and_wait_fraction is None else f"{100 * m.move_and_wait_fraction:.0f} %"
    return (f"RMS {100 * m.rms_error_m:.1f} cm, lag-removed {100 * m.lag_removed_error_m:.1f} cm at "
            f"{m.lag_s:.1f} s, move-and-wait {mw}, at limit {100 * m.limit_fraction:.0f} %")


def _interp(ts: list[float], xs: list[float], t: float) -> float:
    """Linear interpolation of the tool at ``t``; held past the last sample, nan before the first."""
    if not ts or t < ts[0] - 1e-9:
        return math.nan
    i = bisect.bisect_right(ts, t)
    if i >= len(ts):
        return xs[-1]
    if i == 0:
        return xs[0]
    t0, t1 = ts[i - 1], ts[i]
    return xs[i - 1] + (xs[i] - xs[i - 1]) * (t - t0) / (t1 - t0) if t1 > t0 else xs[i]


def _new_folder(root: Path, name: str) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for n in range(100):
        folder = root / (name if n == 0 else f"{name}-{n}")
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        return folder
    raise OSError(f"cannot make a session folder under {root}: {name} and 99 others exist")
