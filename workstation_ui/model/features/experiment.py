"""The EXPERIMENT page (issue 19; seed MS-04, MS-05; docs/experiments.md): a delay-tracking session run from the
station. The subject tracks a target moving along one axis of the FTS body frame with the tool, through the link's
delay, with or without the predictor, FILTER and RATE LIM, and rates each run.

The session's book is :class:`experiments.session.Session`; this feature drives it from the station's refresh
(:meth:`Experiment.tick`, every refresh, so a run advances with no telemetry too) and sets each run's condition on
the station and the robot: the link (half the loop delay each way), the LINK page's toggles, the arm in
``cartesian`` with the hand controllers on it in the body frame. What it feeds the session:

- the true tool, from each state's poses (``fts_body`` and ``<arm>_tool``), stamped with the state's
  ``wall_time`` (:meth:`Session.tool`);
- what the display shows at each refresh (:meth:`Session.sample`): the target where it was when the newest state
  was stamped (it is at the robot, so it is seen through the downlink), the tool of that state or the predictor's
  phantom, and the command.

For the ``keys`` and ``onscreen`` inputs the station streams the THC itself (:meth:`Experiment.stream`, through
:meth:`StationModel.input_samples`, so RATE LIM and input ownership apply as to the gizmo); for ``thc`` the command
is the newest THC sample of the source that drives the device, from every station's inputs (queued by the bus
thread, :meth:`Experiment.queue_input`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np

from experiments import bound
from experiments import protocol as protocols
from experiments.metrics import Trace, error_histogram
from experiments.protocol import PlannedRun, Protocol, ProtocolFileError
from experiments.session import Session, SessionError
from experiments.summary import RATINGS, SummaryRow, aids_text, summary_rows  # noqa: F401  (aids_text: for the view)
from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.protocol.keys import source_id
from server.protocol.poses import quat_to_matrix
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.delay import FILTER_TAU_PER_RTT, SETTING_TOL
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.hand_controllers import ZERO, Vec3
from workstation_ui.model.inputs import ONSCREEN
from workstation_ui.model.panel_types import PanelFacts

AXES = {"x": 0, "y": 1, "z": 2}
SETUP_GRACE_S = 10.0
"""Beyond the countdown and the loop delay, how long START waits for telemetry to show the condition in force
(link, mode, hand controllers) before it gives the run up: a refused command must not leave it waiting."""
STATUS_PERIOD_S = 0.5
"""The status goes out at least this often (and at once on a change)."""
THC_QUEUE = 256
"""THC samples kept between two refreshes (every station's; a flood drops the oldest)."""
HISTOGRAM_BINS = 21
PHASE_LEGENDS = {"idle": "--", "ready": "READY", "countdown": "COUNT", "running": "RUN", "settling": "SETTLE",
                 "rating": "RATE", "done": "DONE"}
"""The ``{expt}`` legend field: the phase on a 7-character line."""
UNDER_WAY = ("countdown", "running", "settling")
"""Phases in which the experiment drives the arm (or is about to)."""

PredictedTool = Callable[[str], Vec3 | None]
"""The predictor's tool of an arm in the FTS body frame (m), None before it has one (the app hands it in)."""


@dataclass(frozen=True)
class BoundLine:
    """One curve of the MS-04 plot: the longest stable loop delay (s) at each frequency of a grid."""

    label: str
    delays_s: tuple[float, ...]
    kind: Literal["bound", "filter"]
    bold: bool = False
    """The protocol's own damping."""


def bound_lines(frequencies_hz: Sequence[float], zeta: float) -> list[BoundLine]:
    """MS-04's boundary (delay against target frequency, :func:`experiments.bound.delay_bound_s`) for
    :data:`experiments.bound.ZETA_FAMILY` and ``zeta``, then the FILTER's corner: T = 1 / (2 pi tau f), tau the
    FILTER rule's time constant per loop delay."""
    zetas = list(bound.ZETA_FAMILY)
    if all(abs(z - zeta) > 1e-9 for z in zetas):
        zetas.append(zeta)
    lines = [BoundLine(f"zeta {z:g}", tuple(bound.delay_bound_s(f, z) for f in frequencies_hz), "bound",
                       abs(z - zeta) <= 1e-9) for z in zetas]
    lines.append(BoundLine("FILTER corner", tuple(bound.filter_delay_s(f, FILTER_TAU_PER_RTT)
                                                  for f in frequencies_hz), "filter"))
    return lines


class ExperimentError(ValueError):
    """An experiment action refused: the message names the field or says why; nothing changed."""


def body_frame_tool(poses: dict[str, list[float]] | dict[str, tuple[float, ...]], arm: str) -> Vec3 | None:
    """The tool of ``arm`` in the FTS body frame (m) from world poses, None without both poses."""
    body, tool = poses.get("fts_body"), poses.get(f"{arm}_tool")
    if body is None or tool is None or len(body) < 7 or len(tool) < 3:
        return None
    try:
        r = quat_to_matrix(body[3:7])
    except ValueError:
        return None
    d = r.T @ (np.asarray(tool[:3], dtype=float) - np.asarray(body[:3], dtype=float))
    return (float(d[0]), float(d[1]), float(d[2]))


class Experiment(Feature):
    """A delay-tracking session at this station.

    Args:
        core: The station's core.
        link: The link presets and toggles (PREDICT, FILTER, RATE LIM) each run sets.
        arms: The arm's mode and the hand controllers each run sets.
        root: The station's experiment folder root: each session makes a folder in it; None: nothing written.
        predicted_tool: The phantom's tool (:data:`PredictedTool`); None: a run with the predictor shows the
            delayed tool.
    """

    ACTIONS: ClassVar[tuple[type[Action[Experiment]], ...]]

    def __init__(self, core: StationCore, link: LinkDisplay, arms: Arms, root: Path | None = None,
                 predicted_tool: PredictedTool | None = None) -> None:
        self.core = core
        self.link = link
        self.arms = arms
        self.root = root
        self.predicted_tool = predicted_tool
        self.protocol: Protocol | None = None
        self.protocol_name: str | None = None
        self.session: Session | None = None
        self.level = 0.0
        """The two keys' velocity level (-1..1 of full deflection)."""
        self.onscreen = 0.0
        """The page's slider (-1..1)."""
        self.comment = ""
        """The page's comment box: goes with the next rating from the PDP."""
        self._thc_queue: deque[tuple[str, bytes]] = deque(maxlen=THC_QUEUE)
        self._thc_newest: dict[str, float] = {}  # full source id -> its newest sample's component on the axis
        self._origin: Vec3 | None = None
        self._seen_wall: float | None = None  # the newest state's wall_time during a run
        self._seen_tool: float | None = None  # and its tool on the axis, from the run's origin
        self._setup_deadline: float | None = None
        self.last_sample: msg.ExperimentSample | None = None
        """What the display showed at the latest refresh of a run (the app publishes it), else None."""
        self.closed: tuple[msg.ExperimentRun, Trace] | None = None
        """The last run closed and its trace (the page's plots)."""
        self.serial = 0
        """Bumps on every change the page or the status shows (not the run's clock)."""

    # --- what the page offers -------------------------------------------------------------------------------

    @staticmethod
    def library() -> list[str]:
        return list(protocols.library())

    @property
    def phase(self) -> msg.ExperimentPhase:
        return "idle" if self.session is None else self.session.phase

    @property
    def input(self) -> str | None:
        return None if self.protocol is None else self.protocol.input

    @property
    def current(self) -> PlannedRun | None:
        return None if self.session is None else self.session.current

    @property
    def wants_phantom(self) -> bool:
        """A run with the predictor is set or on: the app then keeps the phantom's tool for it."""
        run = self.current
        return self.phase in UNDER_WAY and run is not None and run.condition.predictor

    def _changed(self) -> None:
        self.serial += 1
        self.core.bump()

    # --- operator actions (the page, the PDP, the ``experiment`` verb) ------------------------------------

    def load(self, protocol: str | None = None, toml: str | None = None, subject: str | None = None) -> None:
        """Loads a protocol (a library name, or TOML text) for ``subject`` and sets out its first run.

        Raises:
            ExperimentError: Neither or both of ``protocol`` and ``toml``, an unknown name, a bad file or subject,
                a run under way or waiting for its rating, or a folder that cannot be made.
        """
        if self.phase in (*UNDER_WAY, "rating"):
            raise ExperimentError(f"load: run {self.current.run if self.current else '?'} is {self.phase}; "
                                  "ABORT it (or rate it) first")
        if (protocol is None) == (toml is None):
            raise ExperimentError("load: give protocol (a library name: "
                                  f"{', '.join(self.library()) or 'none'}) or toml (a protocol's text), one of them")
        if protocol is not None:
            path = protocols.library().get(protocol)
            if path is None:
                raise ExperimentError(f"protocol: no protocol {protocol!r} in the library; "
                                      f"known: {', '.join(self.library()) or 'none'}")
            try:
                text = path.read_text(encoding="utf-8")
                parsed = protocols.parse(text, protocol)
            except (OSError, ProtocolFileError) as exc:
                raise ExperimentError(f"protocol: {exc}") from None
        else:
            text = toml or ""
            try:
                parsed = protocols.parse(text, "toml")
            except ProtocolFileError as exc:
                raise ExperimentError(str(exc)) from None
        who = (subject or "").strip() or parsed.subject
        if who and not protocols.SUBJECT_PATTERN.match(who):
            raise ExperimentError(f"subject: {who!r} must be letters, digits and _ . - only, at most 40")
        try:
            session = Session(parsed, who, self.core.station_id, self.core.wall_clock(), root=self.root,
                              protocol_text=text, filter_tau_per_round_trip=FILTER_TAU_PER_RTT)
        except OSError as exc:
            raise ExperimentError(f"cannot make the session's folder under {self.root}: {exc}") from None
        self.protocol, self.protocol_name, self.session = parsed, parsed.name, session
        self.closed = None
        self._end_run()
        self.core.note(f"EXPERIMENT: {parsed.name} loaded for {session.subject}, {len(session.plan)} runs"
                       + (f" in {session.folder}" if session.folder else ""), ok=True)
        self._changed()

    def start(self) -> None:
        """START: the next run's countdown; sets its condition on the station and the robot.

        Raises:
            ExperimentError: No session, not ready for a run, or no command authority.
        """
        if self.session is None or self.protocol is None:
            raise ExperimentError("start: no protocol loaded; load one first")
        if self.phase != "ready":
            raise ExperimentError(f"start: needs a run set out; the experiment is {self.phase}")
        auth = self.core.authority()
        if self.core.state is None or not auth.may_command:
            why = "no telemetry" if self.core.state is None else f"authority is held by {auth.holder}" \
                if auth.holder else "a run needs all four authority functions" if auth.split \
                else "authority is required and nobody holds it"
            raise ExperimentError(f"start: this station may not command the robot now ({why})")
        now = self.core.wall_clock()
        run = self.session.begin(now)
        self._end_run()
        self._setup_deadline = (now + self.protocol.countdown_s + run.condition.loop_delay_s + SETUP_GRACE_S)
        self._set_condition(run)
        self.core.note(f"EXPERIMENT: run {run.run} of {len(self.session.plan)}: {self.session.message}", ok=True)
        self._changed()

    def rate(self, rating: str, comment: str | None = None) -> msg.ExperimentRun:
        """The subject's rating of the run just closed (the page's comment box unless ``comment`` is given).

        Raises:
            ExperimentError: For a rating that is not one of the three, or no run waiting for one.
        """
        if rating not in RATINGS:
            raise ExperimentError(f"rating: {rating!r} is not satisfactory, marginal or unsatisfactory")
        if self.session is None or self.phase != "rating":
            raise ExperimentError(f"rate: no run waits for a rating; the experiment is {self.phase}")
        text = self.comment if comment is None else comment
        try:
            rated = self.session.rate(rating, text)  # type: ignore[arg-type]
        except SessionError as exc:
            raise ExperimentError(f"rate: {exc}") from None
        self.comment = ""
        if self.closed is not None and self.closed[0].run == rated.run:
            self.closed = (rated, self.closed[1])
        self.core.note(f"EXPERIMENT: run {rated.run} rated {rating}", ok=True)
        self._changed()
        return rated

    def abort(self, why: str = "aborted by the operator") -> None:
        """ABORT: a run under way is dropped and set out again; between runs the session ends.

        Raises:
            ExperimentError: With no session, or one that is done.
        """
        if self.session is None or self.phase == "done":
            raise ExperimentError(f"abort: nothing to abort; the experiment is {self.phase}")
        was = self.phase
        self.session.abort(self.core.wall_clock(), why)
        self._end_run()
        self.core.note(f"EXPERIMENT: {self.session.message}", ok=was not in UNDER_WAY)
        self._changed()

    def key(self, step: Literal["-", "+", "0"]) -> None:
        """One press of the two-key velocity input (MS-05): one ``key_step`` down or up, or STOP (``0``).

        Raises:
            ExperimentError: Unless a run is on with the ``keys`` input.
        """
        if step not in ("-", "+", "0"):
            raise ExperimentError(f"key: {step!r} is not '-' or '+'")
        self._check_driving("key", "keys", "the keys drive")
        if step == "0":
            level = 0.0
        else:
            k = self.protocol.key_step
            level = min(1.0, max(-1.0, self.level + (k if step == "+" else -k)))
            level = 0.0 if abs(level) < 1e-9 else level  # steps that cancel give exactly zero
        if level != self.level:
            self.level = level
            self._changed()

    def set_onscreen(self, value: float) -> None:
        """The page's slider.

        Raises:
            ExperimentError: For a value outside -1..1, or unless a run is on with the ``onscreen`` input.
        """
        if not (math.isfinite(value) and abs(value) <= 1.0):
            raise ExperimentError(f"value: {value!r} must be within -1..1")
        self._check_driving("input", "onscreen", "the on-screen control drives")
        if value != self.onscreen:
            self.onscreen = float(value)
            self._changed()

    def _check_driving(self, action: str, kind: str, what: str) -> None:
        """The page's ``kind`` input drives the tool now: the protocol's input, and a run on."""
        if self.protocol is None or self.protocol.input != kind:
            raise ExperimentError(f"{action}: the protocol's input is {self.input or 'not loaded'}, not {kind}")
        if self.phase != "running":
            raise ExperimentError(f"{action}: {what} the tool only while a run is on; the experiment is {self.phase}")

    def handle(self, cmd: msg.ExperimentCommand) -> msg.ExperimentStatus:
        """One ``experiment`` command; returns the status after it.

        Raises:
            ExperimentError: Naming the field or saying why; nothing changed.
        """
        a = cmd.action
        unused = [f for f in ("protocol", "toml", "subject", "rating", "comment", "key", "value")
                  if getattr(cmd, f) is not None and f not in _FIELDS[a]]
        if unused:
            raise ExperimentError(f"{unused[0]}: not an argument of {a} (it takes "
                                  f"{', '.join(_FIELDS[a]) or 'none'})")
        if a == "load":
            self.load(cmd.protocol, cmd.toml, cmd.subject)
        elif a == "start":
            self.start()
        elif a == "rate":
            if cmd.rating is None:
                raise ExperimentError("rating: rate needs one: satisfactory, marginal or unsatisfactory")
            self.rate(cmd.rating, cmd.comment or "")
        elif a == "abort":
            self.abort()
        elif a == "key":
            if cmd.key is None:
                raise ExperimentError("key: key needs '-' or '+'")
            self.key(cmd.key)
        elif a == "input":
            if cmd.value is None:
                raise ExperimentError("value: input needs a value, -1..1")
            self.set_onscreen(cmd.value)
        return self.status()

    def reply(self, key: str, payload: bytes) -> dict[str, object]:
        """The ``experiment`` verb's reply to one request on this station's own key (``{"ok": false, "error"}``
        for a bad payload or a refused action, else the status)."""
        try:
            cmd = verbs.decode_station_request("experiment", key, payload, self.core.station_id)
        except ProtocolError as exc:
            return {"ok": False, "error": str(exc)}
        try:
            status = self.handle(cmd)
        except ExperimentError as exc:
            return {"ok": False, "error": str(exc)}
        return {"ok": True, **codec.to_data(status)}

    def attempt(self, action: Callable[[], object]) -> None:
        """Runs a page action; a refusal goes in the command log, as a disabled switch's press does."""
        try:
            action()
        except ExperimentError as exc:
            self.core.note(f"EXPERIMENT: {exc}")

    # --- telemetry and inputs ---------------------------------------------------------------------------------

    def queue_input(self, key: str, payload: bytes) -> None:
        """An input sample heard on ``key`` (any station's); safe from the bus thread. Only THC samples are kept,
        and only while a ``thc`` session is loaded."""
        if self.protocol is not None and self.protocol.input == "thc" and key.endswith("/input/thc"):
            self._thc_queue.append((key, payload))

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        s, p = self.session, self.protocol
        if s is None or p is None or s.phase not in ("running", "settling") or self._origin is None:
            return
        x = self._axis_of(body_frame_tool(state.poses, p.arm))
        if x is None:
            return
        s.tool(state.wall_time, x)
        self._seen_wall, self._seen_tool = state.wall_time, x

    def _axis_of(self, tool: Vec3 | None) -> float | None:
        if tool is None or self._origin is None or self.protocol is None:
            return None
        i = AXES[self.protocol.axis]
        return tool[i] - self._origin[i]

    # --- the refresh ---------------------------------------------------------------------------------------------

    def tick(self) -> None:
        """Advances the run under way (every refresh): the countdown's end, the display's sample, time up,
        settling, closing; aborts the run on E-STOP, stale telemetry or lost authority."""
        self.last_sample = None
        s, p = self.session, self.protocol
        self._drain_thc()
        if s is None or p is None or s.phase not in UNDER_WAY:
            return
        now = self.core.wall_clock()
        why = self._must_abort(s.phase)
        if why is not None:
            s.abort(now, why)
            self._end_run()
            self.core.note(f"EXPERIMENT: {s.message}")
            self._changed()
            return
        run = s.current
        if run is None:
            return
        if s.phase == "countdown":
            if s.countdown_left(now) <= 0.0 and self._condition_in_force(run):
                self._begin_running(now, run)
            elif self._setup_deadline is not None and now > self._setup_deadline:
                s.abort(now, f"not started: {self._missing(run)} not in force "
                             f"{now - (self._setup_deadline - SETUP_GRACE_S):.0f} s after the countdown")
                self._end_run()
                self.core.note(f"EXPERIMENT: {s.message}")
                self._changed()
            return
        if s.phase == "running":
            self._sample(now)
            if s.time_up(now):
                s.end_running(now)
                self.level = self.onscreen = 0.0
                self._changed()
        if s.phase == "settling":
            down = self.core.delay.downlink_s() or run.condition.loop_delay_s / 2.0
            if s.settled(now, down):
                closed = s.close(now)
                self.closed = (closed, s.trace())
                self._end_run()
                self.core.note(f"EXPERIMENT: {s.message}", ok=True)
                self._changed()

    def _must_abort(self, phase: str) -> str | None:
        state = self.core.state
        if state is None:
            return "aborted: no telemetry"
        if state.estop:
            return "aborted: E-STOP"
        if not self.core.authority().may_command:
            return "aborted: command authority lost"
        # During the countdown a longer delay leaves a gap in telemetry as the link changes: not a fault.
        if phase != "countdown" and not self.core.link_ok():
            return "aborted: telemetry stale"
        return None

    def _set_condition(self, run: PlannedRun) -> None:
        p, c, state = self.protocol, run.condition, self.core.state
        assert p is not None and state is not None
        half = 0.5 * c.loop_delay_s
        link = state.link
        if link is None or abs(link.delay_up_s - half) > SETTING_TOL or abs(link.delay_down_s - half) > SETTING_TOL:
            self.link.set_link(delay_up_s=half, delay_down_s=half)
        for name, on in (("predict", c.predictor), ("filter", c.filter), ("rate_limit", c.rate_limit)):
            self.link.set_toggle(name, on)
        if state.mode.get(p.arm) != "cartesian":
            self.arms.set_mode(p.arm, "cartesian")
        hc = state.hc
        if hc is None or (hc.arm, hc.frame, hc.scale) != (p.arm, "body", p.scale):
            self.arms.hc_arm, self.arms.frame, self.arms.rate_scale = p.arm, "body", p.scale
            self.core.send("hand_controller", {"arm": p.arm, "frame": "body", "scale": p.scale})

    def _condition_in_force(self, run: PlannedRun) -> bool:
        return not self._missing(run)

    def _missing(self, run: PlannedRun) -> str:
        """What telemetry does not show of the run's condition yet ("" when all is in force)."""
        p, state = self.protocol, self.core.state
        if p is None or state is None:
            return "telemetry"
        missing = []
        half = 0.5 * run.condition.loop_delay_s
        link = state.link
        if link is None or abs(link.delay_up_s - half) > SETTING_TOL or abs(link.delay_down_s - half) > SETTING_TOL:
            missing.append("the link delay")
        if state.mode.get(p.arm) != "cartesian":
            missing.append(f"{p.arm} in cartesian")
        hc = state.hc
        if hc is None or (hc.arm, hc.frame, hc.scale) != (p.arm, "body", p.scale):
            missing.append("the hand controllers")
        if body_frame_tool(state.poses, p.arm) is None:
            missing.append("the tool's pose")
        return ", ".join(missing)

    def _begin_running(self, now: float, run: PlannedRun) -> None:
        s, p, state = self.session, self.protocol, self.core.state
        assert s is not None and p is not None and state is not None
        self._origin = body_frame_tool(state.poses, p.arm)
        self.level = self.onscreen = 0.0
        self._setup_deadline = None
        s.start_running(now)
        self._seen_wall, self._seen_tool = state.wall_time, 0.0
        s.tool(state.wall_time, 0.0)
        self._changed()

    def _sample(self, now: float) -> None:
        s, run = self.session, self.current
        if s is None or run is None or self._seen_wall is None or self._seen_tool is None:
            return
        target_seen = s.target_at(self._seen_wall)
        tool_seen = self._seen_tool
        if run.condition.predictor and self.predicted_tool is not None and self.link.phantom_wanted():
            phantom = self._axis_of(self.predicted_tool(self.protocol.arm if self.protocol else "fts_left"))
            if phantom is not None and math.isfinite(phantom):
                tool_seen = phantom
        command = self.command()
        s.sample(now, target_seen, tool_seen, command)
        self.last_sample = msg.ExperimentSample(station=self.core.station_id, run=run.run, t=s.elapsed(now),
                                                target_seen_m=target_seen, tool_seen_m=tool_seen, command=command,
                                                wall_time=now)

    def _end_run(self) -> None:
        self.level = self.onscreen = 0.0
        self._origin = None
        self._seen_wall = self._seen_tool = None
        self._setup_deadline = None

    def _drain_thc(self) -> None:
        axis = AXES[self.protocol.axis] if self.protocol is not None else 1
        while self._thc_queue:
            key, payload = self._thc_queue.popleft()
            try:
                sample = codec.decode(msg.TranslationInput, payload)
            except ProtocolError:
                continue
            station = key.split("/station/", 1)[-1].split("/", 1)[0]
            v = sample.v[axis]
            if math.isfinite(v):
                self._thc_newest[source_id(station, sample.source)] = max(-1.0, min(1.0, v))

    # --- what goes out ----------------------------------------------------------------------------------------------

    def command(self) -> float:
        """The task's command now (-1..1 of full deflection along the axis); zero outside a run."""
        if self.phase != "running" or self.protocol is None:
            return 0.0
        if self.protocol.input == "keys":
            return self.level
        if self.protocol.input == "onscreen":
            return self.onscreen
        state = self.core.state
        owner = state.inputs.get("thc") if state is not None else None
        if owner is not None and owner.source is not None:
            return self._thc_newest.get(owner.source, 0.0)
        return 0.0

    def streams(self) -> bool:
        """Whether the experiment drives the station's THC stream (``keys`` and ``onscreen``): through a session,
        at zero outside a run, while the hand controllers fly the protocol's arm (between runs the operator may turn
        them to another arm, and the gizmo flies that one)."""
        p, state = self.protocol, self.core.state
        if p is None or p.input == "thc" or self.phase in ("idle", "done"):
            return False
        return self.phase in UNDER_WAY or (state is not None and state.hc is not None and state.hc.arm == p.arm)

    def stream(self, samples: Sequence[tuple[str, msg.InputSample]]) -> list[tuple[str, msg.InputSample]]:
        """The station's rate samples with the experiment's THC in place of the gizmo's (the command along the
        axis, RATE LIM applied; RHC zero), while it :meth:`streams`; unchanged otherwise."""
        if not self.streams() or self.protocol is None:
            return list(samples)
        v = [0.0, 0.0, 0.0]
        if self.core.link_ok():
            v[AXES[self.protocol.axis]] = self.command() * self.link.rate_limit_factor()
        sid = self.core.station_id
        out: list[tuple[str, msg.InputSample]] = []
        for device, sample in samples:
            if device == "thc":
                out.append((device, msg.TranslationInput((v[0], v[1], v[2]), station=sid, source=ONSCREEN)))
            elif device == "rhc":
                out.append((device, msg.RotationInput(ZERO, station=sid, source=ONSCREEN)))
            else:
                out.append((device, sample))
        return out

    def status(self) -> msg.ExperimentStatus:
        """What ``<prefix>/station/<id>/experiment`` carries and the verb answers."""
        s, now = self.session, self.core.wall_clock()
        if s is None:
            return msg.ExperimentStatus(station=self.core.station_id, phase="idle",
                                        message="no protocol loaded", wall_time=now)
        run = s.current
        elapsed = s.countdown_left(now) if s.phase == "countdown" else s.elapsed(now) if s.phase in (
            "running", "settling") else 0.0
        return msg.ExperimentStatus(
            station=self.core.station_id, phase=s.phase, protocol=s.protocol.name, subject=s.subject,
            session_dir=str(s.folder) if s.folder is not None else None,
            run=run.run if run is not None else len(s.plan), runs=len(s.plan),
            condition=run.condition if run is not None else None, elapsed_s=elapsed, command=self.command(),
            message=s.message, results=tuple(s.results), wall_time=now)

    def status_key(self) -> tuple[object, ...]:
        """What a change of makes the status go out at once (the run's clock does not)."""
        return (self.serial, self.phase, self.command())

    def histogram(self) -> tuple[list[float], list[int]]:
        """The last closed run's error histogram over its scored part."""
        if self.closed is None or self.protocol is None:
            return [], []
        return error_histogram(self.closed[1], self.protocol.scored_from_s, bins=HISTOGRAM_BINS)

    def runs(self) -> list[msg.ExperimentRun]:
        return [] if self.session is None else list(self.session.results)

    def summary(self) -> list[SummaryRow]:
        """The session's summary by condition, with the ratings (the same rows as the report's)."""
        return summary_rows(self.runs())

    @property
    def zeta(self) -> float:
        """The damping the session reports the MS-04 bound at."""
        return bound.DEFAULT_ZETA if self.protocol is None else self.protocol.zeta

    def legend_fields(self) -> dict[str, str]:
        s = self.session
        run = s.current if s is not None else None
        return {"expt": PHASE_LEGENDS[self.phase],
                "expt_run": "--" if s is None else f"{run.run if run else len(s.plan)}/{len(s.plan)}",
                "expt_cmd": f"{self.command():+.2f}"}


_FIELDS: dict[str, tuple[str, ...]] = {"load": ("protocol", "toml", "subject"), "start": (),
                                       "rate": ("rating", "comment"), "abort": (), "key": ("key",),
                                       "input": ("value",), "status": ()}
"""The arguments each ``experiment`` action takes; any other given is refused, naming it."""


class ExperimentControl(Action[Experiment]):
    """``experiment:start|abort``: START the next run (needs command authority and a run set out); ABORT the run
    under way (set out again) or, between runs, the session."""

    kind, arity = "experiment", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in ("start", "abort") else f"experiment {args[0]!r} must be start or abort"

    def enabled(self, args: tuple[str, ...]) -> bool:
        f = self.feature
        if args[0] == "start":
            return f.phase == "ready" and f.core.state is not None and f.core.authority().may_command
        return f.phase not in ("idle", "done")

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if args[0] == "start" and self.feature.phase in UNDER_WAY else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        f = self.feature
        f.attempt(f.start if args[0] == "start" else f.abort)


class RateRun(Action[Experiment]):
    """``rating:satisfactory|marginal|unsatisfactory``: rate the run just ended (with the page's comment); enabled
    only while a run waits for its rating."""

    kind, arity = "rating", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in RATINGS else \
            f"rating {args[0]!r} must be satisfactory, marginal or unsatisfactory"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.phase == "rating"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.attempt(lambda: self.feature.rate(args[0]))


class TrackKey(Action[Experiment]):
    """``track:-|+|0``: the two-key velocity input (MS-05) one step down or up, or STOP; enabled while a run is on
    with the ``keys`` input; latched on the side the level is (STOP at zero)."""

    kind, arity = "track", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in ("-", "+", "0") else f"track {args[0]!r} must be -, + or 0"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.phase == "running" and self.feature.input == "keys"

    def state(self, args: tuple[str, ...]) -> str:
        level = self.feature.level
        on = level < 0.0 if args[0] == "-" else level > 0.0 if args[0] == "+" else level == 0.0
        return "latched" if on else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.attempt(lambda: self.feature.key(args[0]))  # type: ignore[arg-type]


Experiment.ACTIONS = (ExperimentControl, RateRun, TrackKey)
