"""What every feature model of a station shares: its id and clocks, the latest telemetry, the command log,
the redraw revision, the inbox, and the one path commands go out by.

All mutation happens on the station loop's thread: views and bus callbacks call :meth:`StationCore.post`
or hand in telemetry, and :meth:`StationCore.poll` applies them at a fixed point of each refresh
(ARCHITECTURE.md section 2).
"""

from __future__ import annotations

import queue
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import msgspec

from server.protocol import messages as msg
from workstation_ui.model.authority import AuthorityView
from workstation_ui.model.commands import NO_REPLY, CommandSink
from workstation_ui.model.delay import DelayMonitor, reply_timeout_s

STALE_AFTER_S = 0.5
"""Telemetry older than this marks the link stale on the panel (assumption; ~25 missed states)."""
UNMEASURED_VERBS = ("link", "procedure")
"""Commands whose round trip is not the link's: a ``link`` command goes up the old link and comes down the new
one; ``procedure`` is answered by the procedure service, which today sits before the robot side's link
(server/app.py) and so answers at once whatever the delay."""
LOG_LENGTH = 200


@dataclass(frozen=True)
class LogEntry:
    wall_time: float
    text: str
    ok: bool
    origin: str | None = None
    """None for this station's own commands (logged from their replies); else who sent it, as
    ``fts/log/cmd`` reports it: a station id, ``robot`` (an authority event) or ``no station``."""


class StationCore:
    """The shared core each feature model gets in its constructor.

    Args:
        station_id: This station's id, stamped on every command it sends.
        sink: Where commands go.
        clock: Monotonic clock, injectable for tests.
        wall_clock: Unix clock: telemetry ``wall_time`` is compared with it; log and C&W entries carry it.
    """

    def __init__(self, station_id: str, sink: CommandSink, clock: Callable[[], float] = time.monotonic,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.station_id = station_id
        self._sink = sink
        self.clock = clock
        self.wall_clock = wall_clock
        self.state: msg.State | None = None
        self.state_received_at: float | None = None
        self.info: msg.Info | None = None
        self.joint_info: dict[str, msg.JointInfo] = {}
        self.telemetry_returns = 0
        """Times telemetry came back after going stale, or from a robot side that restarted (its ``seq``
        fell): after either, the robot side may be another one than the one whose ``fts/info`` is held."""
        self.infos_taken = 0
        self._info_returns = 0  # telemetry_returns when the info held was taken
        self.log: deque[LogEntry] = deque(maxlen=LOG_LENGTH)
        self.revision = 0  # bumps on every change a view should redraw
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        # Delay measurement (seed MS-06 d): every command this station sends is timed here.
        self.delay = DelayMonitor(clock)
        self.discretes: dict[str, bool] = {}
        """The backup-switch flags merged into every command block (seed WH-28); the backup switches set them."""
        self.sending_from: str | None = None
        """The control whose press is being handled (``E-STOP``, ``PDP MAIN 1,2``): every command sent meanwhile
        is marked with it, so the status line says which control's command is on its way (issue 20)."""
        self.link_request: dict[str, float] | None = None
        """The link setting this station asked for and telemetry does not show yet: a command waits for its
        reply over it too."""

    # --- the log and the redraw revision ----------------------------------------------------------------

    def bump(self) -> None:
        """Something a view shows changed."""
        self.revision += 1

    def note(self, text: str, ok: bool = False) -> None:
        """A line in the command log for something the station did or would not do by itself."""
        self.log.append(LogEntry(self.wall_clock(), text, ok))
        self.revision += 1

    # --- the inbox --------------------------------------------------------------------------------------

    def post(self, action: Callable[[], Any]) -> None:
        """Queues an operator action for the next :meth:`poll`; safe from any thread."""
        self._inbox.put(action)

    def poll(self) -> None:
        """Runs queued actions; called by the station loop."""
        while True:
            try:
                action = self._inbox.get_nowait()
            except queue.Empty:
                return
            action()

    # --- telemetry ----------------------------------------------------------------------------------------

    def take_state(self, state: msg.State, received_at: float | None = None,
                   received_wall: float | None = None) -> bool:
        """Takes a telemetry sample; False (and nothing changes) for a late duplicate."""
        last = self.state
        if last is not None and state.seq <= last.seq and state.wall_time <= last.wall_time:
            return False  # a late duplicate; a lower seq stamped later means the robot side restarted
        at = self.clock() if received_at is None else received_at
        # A restarting robot side is silent for seconds, far longer than STALE_AFTER_S, so the gap catches
        # every restart; a fallen seq alone misses one whose predecessor had published less than it has.
        if last is not None and (state.seq < last.seq or at - (self.state_received_at or at) > STALE_AFTER_S):
            self.telemetry_returns += 1
        self.state = state
        self.state_received_at = at
        self.revision += 1
        # Downlink delay from the time tag (seed MS-06 d: measured from time-tagged telemetry).
        self.delay.state_age((self.wall_clock() if received_wall is None else received_wall) - state.wall_time)
        if self.link_request is not None and state.link is not None and _link_matches(state.link, self.link_request):
            self.link_request = None
        return True

    def take_info(self, info: msg.Info) -> None:
        self.info = info
        self.joint_info = {j.name: j for j in info.joints}
        self.infos_taken += 1
        self._info_returns = self.telemetry_returns
        self.revision += 1

    @property
    def info_due(self) -> bool:
        """``fts/info`` is to be asked for: none yet, or telemetry went away and came back since the one held
        was taken (the robot side may have restarted, with other options or another version). The old one
        serves until the new one arrives."""
        return self.info is None or self._info_returns != self.telemetry_returns

    @property
    def estop_active(self) -> bool:
        return bool(self.state and self.state.estop)

    def telemetry_age(self) -> float | None:
        if self.state_received_at is None:
            return None
        return max(0.0, self.clock() - self.state_received_at)

    def link_ok(self) -> bool:
        age = self.telemetry_age()
        return age is not None and age < STALE_AFTER_S

    def configured_link(self) -> msg.LinkState | None:
        """The link setting telemetry reports (None before telemetry, or from a robot side without a link)."""
        return self.state.link if self.state is not None else None

    def authority(self) -> AuthorityView:
        """Who holds command authority and who waits, as the latest telemetry says (seed WH-31)."""
        return AuthorityView.of(self.station_id, self.state, self.info)

    def reply_timeout_s(self, link_change: dict[str, Any] | None = None) -> float | None:
        """How long a command waits for its reply under the link (delay_up + delay_down + 2 x jitter + 2 s),
        also over the setting this station asked for and telemetry does not show yet, and over
        ``link_change`` (a ``link`` command's own reply comes down the link it sets)."""
        link = self.configured_link()
        candidates = [link]
        for change in (self.link_request, link_change):
            if change:
                candidates.append(_with_link(link, change))
        return reply_timeout_s(*candidates)

    # --- commands -------------------------------------------------------------------------------------------

    def send(self, verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        """Sends one command: stamps the station, merges the backup discretes, times its round trip, waits
        for the reply as long as the link needs, and logs the reply."""
        body = {**body, "station": self.station_id}
        # The procedure service reads its commands strictly and merges no flags: discretes stay off them.
        if verb != "procedure" and not self.authority().held_elsewhere:
            # Backup-switch discretes are merged into every command block (seed WH-28). Not while another
            # station holds authority: the robot side merges the flags of any command it accepts, an estop
            # or an authority request included, and this station's flags must not overwrite the holder's.
            body["discretes"] = dict(self.discretes)
        link = self.configured_link()
        # A link command goes up the old link and its reply comes down the new one: neither setting's
        # round trip, so it is shown in flight but not measured.
        expected = None
        if verb == "link" and link is not None:
            expected = link.delay_up_s + float(body.get("delay_down_s", link.delay_down_s))
        token = self.delay.sent(verb, link, measure=verb not in UNMEASURED_VERBS, expected_s=expected,
                                origin=self.sending_from)
        future = self._sink.send(verb, body, timeout=self.reply_timeout_s(body if verb == "link" else None))

        def done(f: Future[msg.Reply]) -> None:
            at = self.clock()  # stamped on arrival, not when the refresh gets round to it
            reply = f.result()
            # The reply lands on a bus thread; log it via the inbox so the log is only touched in poll().
            self.post(lambda: self._replied(token, at, verb, body, reply))

        future.add_done_callback(done)
        return future

    @contextmanager
    def control(self, origin: str) -> Iterator[None]:
        """Marks the commands sent inside with the control that sent them (:attr:`sending_from`)."""
        outer, self.sending_from = self.sending_from, origin
        try:
            yield
        finally:
            self.sending_from = outer

    def _replied(self, token: int, at: float, verb: str, body: dict[str, Any], reply: msg.Reply) -> None:
        self.delay.replied(token, at, answered=not reply.data.get(NO_REPLY, False))
        if verb == "link" and not reply.ok:
            self.link_request = None
        self.log.append(LogEntry(self.wall_clock(), _reply_line(verb, body, reply), reply.ok))
        self.revision += 1


def _reply_line(verb: str, body: dict[str, Any], reply: msg.Reply) -> str:
    head = verb.upper()
    if verb in ("authority", "procedure"):
        head += f" {str(body.get('action', '')).upper()}"
    if verb == "procedure" and body.get("action") == "start":
        head += f" {body.get('name')}"
    outcome = reply.data.get("outcome") if verb == "authority" else None
    if verb == "procedure" and body.get("action") == "list" and reply.ok:
        outcome = f"{len(reply.data.get('procedures', []))} procedures"
    return f"{head}: " + (str(outcome or "ok") if reply.ok else f"REFUSED: {reply.error}")


def _link_matches(link: msg.LinkState, request: dict[str, float]) -> bool:
    return all(abs(float(getattr(link, name)) - value) <= 1e-3 for name, value in request.items())


def _with_link(link: msg.LinkState | None, change: dict[str, Any]) -> msg.LinkState:
    fields = {k: float(v) for k, v in change.items() if k in ("delay_up_s", "delay_down_s", "jitter_s")}
    return msgspec.structs.replace(link or msg.LinkState(), **fields)
