"""``fts-client experiment``: a session's report, and a scripted subject that runs a session on a station
(docs/experiments.md).

- ``report DIR [--png [OUT]] [--json]`` reads a session's folder (``experiments.report``) and needs no bus.
- ``run --protocol NAME | --file F`` plays a scripted subject (``experiments.subjects``) on a station over the
  bus, as a person at the EXPERIMENT page would: it loads the protocol with the ``experiment`` verb, starts each
  run, watches the tracking display (``ExperimentSample``), drives the run's input, and rates each run by the
  script's own rule (:func:`experiments.subjects.rate_run`).

Arguments are checked before the bus opens (a usage error exits 2 and needs no workstation). A run exits 1 when
the station refuses a step, a run is aborted or does not end; 3 (``fts-client``'s) when nothing answers at all.
"""

from __future__ import annotations

import argparse
import math
import queue
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import msgspec

from experiments import protocol as protocols
from experiments import subjects
from experiments.metrics import Trace, tracking_metrics
from experiments.session import describe, summary
from experiments.summary import format_rows, summary_rows
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.cli import Runner, Subcommand
from server.protocol.errors import BusTimeout, ProtocolError

if TYPE_CHECKING:
    from server.protocol.bus import Sample, Subscription
    from server.protocol.client import Client

DEFAULT_STATION = "afd"
SOURCE = "script"
"""The ``source`` of the THC samples a ``thc`` run streams: the station's input ownership sees a driver."""
THC_PERIOD_S = 0.04
"""A ``thc`` run streams at 25 Hz whatever the display's rate: the robot side holds a stream quiet for 0.2 s."""
ONSCREEN_REFRESH_S = 0.5
"""An unchanged on-screen deflection is sent again this often (as a hand left on the slider)."""
START_TIMEOUT_S = 15.0
"""From START to ``running``, beyond the protocol's countdown: the station sets the condition meanwhile."""
END_MARGIN_S = 15.0
"""A run that is still ``running`` this long past its duration has stalled."""
RATING_TIMEOUT_S = 10.0
"""From the run's end to ``rating``, beyond the downlink delay (the station's settling gives up after 3 s)."""
QUIET_S = 2.0
"""No display sample for this long during a run: ask the station where it is."""


# --- report ----------------------------------------------------------------------------------------------------


def _report(args: argparse.Namespace) -> int:
    from experiments import report as reports  # matplotlib, lazily, only when a figure is drawn

    try:
        report = reports.load(args.folder)
    except (ValueError, OSError) as exc:
        print(f"fts-client experiment report: {exc}", file=sys.stderr)
        return 2
    if args.json:
        rows = summary_rows(report.session.runs)
        print(msgspec.json.encode({"session": report.session, "summary": rows}).decode())
    else:
        print(reports.format_report(report))
    if args.png is not None:
        try:
            paths = reports.write_figures(report, Path(args.png) if args.png else None)
        except ValueError as exc:
            print(f"fts-client experiment report: {exc}", file=sys.stderr)
            return 2
        for path in paths:
            print(f"wrote {path}", file=sys.stderr if args.json else sys.stdout)
    return 0


# --- run: a scripted subject on the bus ------------------------------------------------------------------------


class RunFailed(RuntimeError):
    """The session cannot go on: the station refused a step, a run was aborted or stalled."""


class RunAborted(RunFailed):
    """The station aborted the run (E-STOP, stale telemetry, lost authority) and set it out again."""


@dataclass(frozen=True)
class Plan:
    """What ``run`` was asked to do, checked before the bus opens."""

    protocol: protocols.Protocol
    load: dict[str, Any]
    """The ``load`` command's fields: ``protocol`` (a library name) or ``toml`` (the file's text), ``subject``."""
    operator: subjects.OperatorName
    station: str | None
    reaction_s: float
    retries: int = 0
    """How many aborted runs it starts again, as a person presses START again, before it gives up."""


def _plan(args: argparse.Namespace) -> Plan | int:
    where = "fts-client experiment run"
    try:
        if args.protocol is not None:
            library = protocols.library()
            if args.protocol not in library:
                print(f"{where}: --protocol {args.protocol!r} is not in the library ({', '.join(library)})",
                      file=sys.stderr)
                return 2
            proto = protocols.load(library[args.protocol])
            load: dict[str, Any] = {"protocol": args.protocol}
        else:
            proto = protocols.load(args.file)
            load = {"toml": Path(args.file).read_text(encoding="utf-8")}
    except (protocols.ProtocolFileError, OSError) as exc:
        print(f"{where}: {exc}", file=sys.stderr)
        return 2
    if args.subject_id is not None:
        if not protocols.SUBJECT_PATTERN.match(args.subject_id):
            print(f"{where}: --subject-id {args.subject_id!r}: letters, digits and _ . - only, at most 40",
                  file=sys.stderr)
            return 2
        load["subject"] = args.subject_id
    if not (math.isfinite(args.reaction) and 0.0 <= args.reaction <= 5.0):
        print(f"{where}: --reaction must be within 0..5 s, got {args.reaction}", file=sys.stderr)
        return 2
    if not 0 <= args.retries <= 100:
        print(f"{where}: --retries must be within 0..100, got {args.retries}", file=sys.stderr)
        return 2
    return Plan(proto, load, args.operator, args.target_station, args.reaction, args.retries)


class ScriptedSubject:
    """One scripted subject at station ``station``'s EXPERIMENT page, through the bus.

    It speaks on the station's own keys (the ``experiment`` verb is served by the station of the key, and a THC
    sample drives for the station of its key), as ``fts-client --station ID drive`` does.

    Args:
        client: The connected client.
        station: The station running the experiment.
        plan: The checked arguments.
        say: Where progress lines go.
    """

    def __init__(self, client: Client, station: str, plan: Plan, say: Any = print) -> None:
        self.client = client
        self.station = station
        self.plan = plan
        self.protocol = plan.protocol
        self.say = say
        self.keys = client.keys
        self.timeout = max(client.timeout, 5.0)
        self._samples: queue.SimpleQueue[msg.ExperimentSample] = queue.SimpleQueue()
        self._status: msg.ExperimentStatus | None = None
        self._subs: list[Subscription] = [
            client.bus.subscribe(self.keys.experiment_sample(station), self._on_sample),
            client.bus.subscribe(self.keys.experiment_status(station), self._on_status),
        ]
        self.v_max = 0.0
        self._aborts_before = 0

    # --- the bus -------------------------------------------------------------------------------------------

    def _on_sample(self, sample: Sample) -> None:
        try:
            self._samples.put(codec.decode(msg.ExperimentSample, sample.payload))
        except ProtocolError:
            return  # a station of another version: the display sample is not read, the run goes on

    def _on_status(self, sample: Sample) -> None:
        try:
            self._status = codec.decode(msg.ExperimentStatus, sample.payload)
        except ProtocolError:
            return

    def request(self, action: str, **fields: Any) -> msg.ExperimentStatus:
        """One ``experiment`` command to the station; its status.

        Raises:
            RunFailed: If the station (or the robot side on its behalf) refuses it.
            BusTimeout: If nothing answers.
        """
        body = {"action": action, "station": self.station, **fields}
        reply = self.client.request("experiment", codec.dumps(body), self.timeout, sender=self.station)
        if not reply.ok:
            raise RunFailed(f"station {self.station} refused experiment {action}: {reply.error}")
        try:
            status = codec.from_data(msg.ExperimentStatus, reply.data)
        except ProtocolError as exc:
            raise RunFailed(f"experiment {action}: the reply is not an ExperimentStatus: {exc}") from None
        self._status = status
        return status

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        self._subs.clear()

    # --- the session -----------------------------------------------------------------------------------------

    def run_session(self) -> msg.ExperimentStatus:
        """Loads the protocol, runs and rates every run, and returns the station's last status.

        Raises:
            RunFailed: As :meth:`request`; also for an aborted or stalled run.
        """
        # Telemetry first, then the robot side's info: a query sent before the new session has heard the
        # network's queryables finds none and ends at once with no reply.
        self.client.wait_for_state(timeout=self.timeout)
        info = self.client.info(timeout=self.timeout)
        hc = info.cartesian.get(self.protocol.arm)
        if hc is None:
            raise RunFailed(f"the robot side has no hand-controller scaling for {self.protocol.arm}")
        self.v_max = hc.max_linear * (hc.vernier if self.protocol.scale == "vernier" else 1.0)
        status = self.request("load", **self.plan.load)
        self.say(f"station {self.station}: {status.protocol}, {status.runs} runs, subject {status.subject}, "
                 f"operator {self.plan.operator}; {status.message}")
        retries = 0
        while status.phase != "done":
            if status.phase != "ready":
                raise RunFailed(f"station {self.station}'s experiment is {status.phase}, not ready for a run: "
                                f"{status.message}")
            try:
                status = self.one_run(status.run)
            except RunAborted as exc:
                if retries >= self.plan.retries:
                    raise
                retries += 1
                self.say(f"{exc}; starting it again ({retries} of --retries {self.plan.retries})")
                status = self.request("status")
        return status

    def one_run(self, number: int) -> msg.ExperimentStatus:
        """START, drive, rate run ``number``; the status after the rating."""
        while True:  # display samples of an earlier run are stale
            try:
                self._samples.get_nowait()
            except queue.Empty:
                break
        status = self.request("start")
        # An earlier attempt at this run that was aborted is in the book already: only a new one counts.
        self._aborts_before = sum(1 for r in status.results if r.run == number and r.aborted)
        condition = status.condition
        if condition is None:
            raise RunFailed(f"run {number}: the station's status after START has no condition")
        status = self._wait(number, ("running",), self.protocol.countdown_s + START_TIMEOUT_S, "to start")
        seen = self._drive(number, status.condition or condition, status.wall_time)
        status = self._wait(number, ("rating",), condition.loop_delay_s + RATING_TIMEOUT_S, "to be rated")
        seen_metrics = self._seen_metrics(seen, condition)
        rating, why = subjects.rate_run(seen_metrics, self._amplitude(condition))
        comment = f"scripted {self.plan.operator} operator (the script's rating rule, not the seed's): {why}"
        status = self.request("rate", rating=rating, comment=comment[:500])
        # The station's metrics (the true tool, not the display's) are in its book once the run is rated.
        ended = next((r for r in reversed(status.results) if r.run == number), None)
        kept = " (kept so far: its condition's best)" if ended is not None and ended.kept else ""
        self.say(f"run {number}/{status.runs}: {describe(condition)}: "
                 f"{summary(ended.metrics if ended is not None else None)}; rated {rating}{kept}")
        return status

    def _amplitude(self, condition: msg.ExperimentCondition) -> float:
        """The target's mean peak amplitude in this run's trial (a trial may override the protocol's)."""
        for trial in self.protocol.trials:
            if (trial.loop_delay_s, trial.predictor, trial.filter, trial.rate_limit) == (
                    condition.loop_delay_s, condition.predictor, condition.filter, condition.rate_limit):
                lo, hi = self.protocol.target_for(trial).amplitude_m
                return 0.5 * (lo + hi)
        lo, hi = self.protocol.target.amplitude_m
        return 0.5 * (lo + hi)

    def _wait(self, number: int, phases: tuple[str, ...], timeout_s: float, what: str) -> msg.ExperimentStatus:
        deadline = time.monotonic() + timeout_s
        while True:
            status = self.request("status")
            self._check_not_aborted(number, status)
            if status.phase in phases and status.run == number:
                return status
            if time.monotonic() > deadline:
                raise RunFailed(f"run {number} did not come {what} within {timeout_s:.0f} s: the experiment is "
                                f"{status.phase}: {status.message}")
            time.sleep(0.1)

    def _check_not_aborted(self, number: int, status: msg.ExperimentStatus) -> None:
        aborted = [r for r in status.results if r.run == number and r.aborted]
        if len(aborted) > self._aborts_before:
            raise RunAborted(f"run {number} was aborted: {aborted[-1].comment or status.message}")
        if status.phase in ("done", "idle") and not any(r.run == number and not r.aborted for r in status.results):
            raise RunFailed(f"the session ended before run {number} did: {status.message}")

    def _drive(self, number: int, condition: msg.ExperimentCondition, since: float) -> Trace:
        """Follows the display and drives the run's input until the run is no longer running; returns what the
        subject saw (the target and the tool as shown, and its command). ``since``: the station's wall time of
        the status that said the run is running (a status put before it is stale)."""
        operator = subjects.make_operator(self.plan.operator, self.v_max, condition.loop_delay_s,
                                          condition.predictor, reaction_s=self.plan.reaction_s)
        keys = subjects.TwoKeys(self.protocol.key_step)
        axis = "xyz".index(self.protocol.axis)
        seen = Trace()
        command, sent, sent_at, thc_at, heard = 0.0, math.nan, -math.inf, -math.inf, time.monotonic()
        deadline = time.monotonic() + condition.duration_s + END_MARGIN_S
        synced = False
        while not self._run_over(number, since):
            now = time.monotonic()
            fresh = self._drain(number)
            for s in fresh:
                if not synced:
                    keys.sync(s.command)  # the level the station starts the run at
                    synced = True
                command = operator.command(s.t, s.target_seen_m - s.tool_seen_m)
                seen.append(s.t, s.target_seen_m, s.tool_seen_m, command, s.target_seen_m, s.tool_seen_m)
            if fresh:
                heard = now
            elif now - heard > QUIET_S:
                # No display for a while: ask rather than wait for a status put that may not come.
                status = self.request("status")
                self._check_not_aborted(number, status)
                if status.phase != "running" or status.run != number:
                    break
                heard = now
            if condition.input == "thc":
                if now - thc_at >= THC_PERIOD_S:
                    self._thc(axis, command)
                    thc_at = now
            elif fresh and condition.input == "keys":
                for key in keys.presses(command):
                    if not self._press(number, key, keys):
                        break
            elif fresh and (abs(command - sent) > 0.005 or now - sent_at > ONSCREEN_REFRESH_S):
                if self._command_while_running(number, "input", value=round(command, 4)) is None:
                    break
                sent, sent_at = command, now
            if now > deadline:
                raise RunFailed(f"run {number} still running {END_MARGIN_S:.0f} s past its "
                                f"{condition.duration_s:g} s")
        if condition.input == "thc":
            for _ in range(3):  # let go: the arm ramps to rest rather than holding on a stale stream
                self._thc(axis, 0.0)
        return seen

    def _run_over(self, number: int, since: float) -> bool:
        """The station's status put since the run began says it is no longer running."""
        status = self._status
        if since <= 0.0 or status is None or status.wall_time < since:
            return False
        if status.phase == "running" and status.run == number:
            return False
        self._check_not_aborted(number, status)
        return True

    def _drain(self, number: int) -> list[msg.ExperimentSample]:
        out = []
        try:
            out.append(self._samples.get(timeout=THC_PERIOD_S))
            while True:
                out.append(self._samples.get_nowait())
        except queue.Empty:
            pass
        return [s for s in out if s.run == number]

    def _press(self, number: int, key: subjects.Key, keys: subjects.TwoKeys) -> bool:
        status = self._command_while_running(number, "key", key=key)
        if status is None:
            return False
        keys.sync(status.command)
        return True

    def _command_while_running(self, number: int, action: str, **fields: Any) -> msg.ExperimentStatus | None:
        """A key press or an on-screen value; None if the run ended meanwhile (the station refuses input then)."""
        try:
            return self.request(action, **fields)
        except RunFailed:
            status = self.request("status")
            self._check_not_aborted(number, status)
            if status.phase != "running" or status.run != number:
                return None
            raise

    def _thc(self, axis: int, command: float) -> None:
        v = [0.0, 0.0, 0.0]
        v[axis] = command
        sample = msg.TranslationInput(v=(v[0], v[1], v[2]), station=self.station, source=SOURCE)
        self.client.send_input("thc", sample, sender=self.station)

    def _seen_metrics(self, seen: Trace, condition: msg.ExperimentCondition) -> msg.TrackingMetrics | None:
        """The metrics of what the display showed (the subject's own view of the run, which its rating reads)."""
        return tracking_metrics(seen, condition.loop_delay_s, self.protocol.scored_from_s, condition.duration_s)


def _run(plan: Plan, client: Client, args: argparse.Namespace) -> int:
    station = plan.station or args.station or DEFAULT_STATION
    subject = ScriptedSubject(client, station, plan, say=lambda line: print(line, flush=True))
    try:
        final = subject.run_session()
    except RunFailed as exc:
        print(f"fts-client experiment run: {exc}", file=sys.stderr)
        _abort(subject)
        return 1
    except KeyboardInterrupt:
        _abort(subject)
        raise
    finally:
        subject.close()
    print(format_rows(summary_rows(final.results)))
    print(f"session folder: {final.session_dir}")
    return 0


def _abort(subject: ScriptedSubject) -> None:
    """Leaves the station's session as a person walking away would: ABORT the run under way (best effort)."""
    try:
        status = subject.request("status")
        if status.phase in ("countdown", "running", "settling"):
            subject.request("abort")
    except (RunFailed, BusTimeout):
        pass


# --- the subcommand --------------------------------------------------------------------------------------------


def configure(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="experiment_action", required=True, metavar="{report,run}")
    rep = sub.add_parser("report", help="print a session's runs and summary, and draw its figures (no bus)")
    rep.add_argument("folder", metavar="DIR", help="a session's folder (with session.json)")
    rep.add_argument("--png", nargs="?", const="", default=None, metavar="OUT",
                     help="also write the figures as PNG into OUT (default DIR) and print their paths")
    rep.add_argument("--json", action="store_true",
                     help="print the session (session.json) and its summary rows as JSON instead of the table")
    run = sub.add_parser("run", help="a scripted subject runs a session on a station over the bus")
    which = run.add_mutually_exclusive_group(required=True)
    which.add_argument("--protocol", metavar="NAME", help="a protocol of the station's library "
                                                          f"({', '.join(protocols.library())})")
    which.add_argument("--file", metavar="F", help="a protocol file (TOML), sent whole to the station")
    run.add_argument("--subject-id", default=None, help="the subject id (names the session's folder)")
    run.add_argument("--operator", choices=subjects.OPERATORS, default="move-and-wait",
                     help="the scripted operator's strategy (default move-and-wait, the seed's observation)")
    run.add_argument("--target-station", default=None, metavar="ID",
                     help=f"the station running the experiment (default --station, else {DEFAULT_STATION})")
    run.add_argument("--retries", type=int, default=0, metavar="N",
                     help="start a run the station aborted again, up to N times in the session (default 0: exit 1)")
    run.add_argument("--reaction", type=float, default=subjects.REACTION_S, metavar="S",
                     help=f"the operator's reaction time (default {subjects.REACTION_S} s)")


def start(args: argparse.Namespace) -> int | Runner:
    if args.experiment_action == "report":
        return _report(args)
    plan = _plan(args)
    if isinstance(plan, int):
        return plan
    return lambda client: _run(plan, client, args)


EXPERIMENT = Subcommand("experiment", "delay experiments: 'report DIR' prints and plots a session (no bus); "
                                      "'run --protocol NAME' runs a scripted subject on a station",
                        configure, start)
