"""A recording back onto a bus with its timing, and its timeline (docs/recording.md, "Replay").

A :class:`Player` is the robot side of a replay: it puts every recorded bus message back on its key at its time
(scaled by the speed, or as fast as possible), serves ``<prefix>/info`` with the recording's, answers the
``replay`` verb and refuses every other robot-side verb, since the robot is not live. After a seek it first puts
the latest message at or before the new position of every sticky topic (state, info, panels, procedure status,
each camera's frame), so a station shows that moment at once and not only from the next state on.

The timeline's events (C&W onsets, procedure steps and ends, run metrics) are computed once, at load.
One thread (``replay-player``) publishes; the bus callbacks only change the timeline under a lock and wake it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from bisect import bisect_right
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from recording.channels import is_sticky
from recording.metrics import OUTCOMES
from recording.model import BusMessage
from recording.reader import Recording
from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.bus import Bus, Request, Subscription
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys

_log = logging.getLogger(__name__)

STATUS_HZ = 5.0
"""``<prefix>/replay/status`` goes out this often, and at once on every change."""
FAST_BATCH = 64
"""Messages a fast replay puts per step, between looks at its commands."""
FAST_MESSAGES_PER_S = 20_000.0
FAST_BYTES_PER_S = 50e6
"""A fast replay's ceiling: the Zenoh bus drops what a congested link cannot take (telemetry is latest-wins), so
"as fast as possible" is as fast as a loopback link takes it without dropping: after each batch the player
waits as long as its count or its bytes take at these rates."""
MAX_WAIT_S = 0.05
"""The longest the thread sleeps while playing: a speed change or a seek wakes it anyway, this bounds a lost
wake-up."""


@dataclass(frozen=True)
class PlayerStats:
    """What a player has put on the bus so far."""

    sent: int
    position_s: float
    finished: bool


class Player:
    """Plays one :class:`Recording` onto ``bus``.

    Args:
        bus: Where the messages go; the player also serves ``<prefix>/info`` and the stations' commands on it.
        recording: What to play (its derived ``foxglove/...`` topics are never put back).
        keys: The key prefix the recording was made under.
        clock: Monotonic seconds; the timeline's pace (a test's manual clock drives :meth:`step` itself).
        speed: One of :data:`messages.REPLAY_SPEEDS`.
        playing: Start playing (else paused at ``start_s``).
        fast: Ignore the timing: put everything as fast as the bus takes it (``fts-client play --fast``).
        start_s: Start here (seconds from the recording's start; the sticky messages before it go first); None:
            at the first state, so a replay that starts paused shows the robot at once.
        end_s: Stop here (None: the recording's end).
        name: The file name the status and the refusals give; default the recording's first file.
        serve: Serve ``<prefix>/info`` and the commands (False: only put the messages, for a bus on which a live
            robot side answers them).
    """

    def __init__(self, bus: Bus, recording: Recording, keys: Keys | None = None, *,
                 clock: Callable[[], float] = time.monotonic, speed: float = 1.0, playing: bool = True,
                 fast: bool = False, start_s: float | None = None, end_s: float | None = None, name: str | None = None,
                 serve: bool = True) -> None:
        if speed not in msg.REPLAY_SPEEDS:
            raise ValueError(f"speed {speed!r}: one of {', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")
        self.bus = bus
        self.keys = keys = keys or Keys()
        self.recording = recording
        self._clock = clock
        self.name = name or _files_name(recording)
        own = {keys.replay_status}  # a replay of a replay: this player's status replaces the recorded one
        self._messages = [m for m in recording.messages if not m.derived and m.topic not in own]
        self._times = [m.log_time_ns for m in self._messages]
        self._start_ns = recording.start_ns
        self.duration_s = recording.duration_s
        self._end_s = self.duration_s if end_s is None else min(max(end_s, 0.0), self.duration_s)
        self._sticky = _StickyIndex(self._messages, keys)
        self.events = timeline_events(self._messages, keys, self._start_ns)
        self._listing = procedure_listing(self._messages, keys)
        self._fast = fast
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._speed = speed
        self._playing = playing
        if start_s is None:
            first = next((m for m in self._messages if m.topic == keys.state), None)
            start_s = (first.log_time_ns - self._start_ns) * 1e-9 if first is not None else 0.0
        self._anchor_pos = self._clamp(start_s)  # the position at _anchor_wall
        self._seek_to = self._anchor_pos
        self._anchor_wall = clock()
        self._cursor = 0
        self._seek_pending = True  # the first step puts the sticky messages at the start position
        self._first_of: tuple[str, ...] = ()
        self._fast_pause = 0.0
        self._dirty = True
        self._seq = 0
        self._next_status = 0.0
        self._sent = 0
        self._thread: threading.Thread | None = None
        self._subs: list[Subscription] = []
        self._serve = serve
        self._refused: dict[str, int] = {}

    # -- lifecycle ---------------------------------------------------------------------------------------

    def start(self, thread: bool = True) -> Player:
        """Serves info and the commands, and starts the ``replay-player`` thread (``thread`` False: the caller
        calls :meth:`step`, as a test on a manual clock does)."""
        if self._serve:
            self._subs = [self.bus.serve(self.keys.info, self._on_info),
                          self.bus.serve(self.keys.station_cmd_any, self._on_command)]
        if not thread:
            return self
        self._thread = threading.Thread(target=self._run, name="replay-player", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stops the thread and the servers. Idempotent."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None
        for sub in self._subs:
            sub.close()
        self._subs = []

    def __enter__(self) -> Player:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait(self, timeout: float | None = None) -> bool:
        """Blocks until the replay reached its end (or ``timeout``); True if it did."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.finished:
            if self._stop.is_set() or (deadline is not None and time.monotonic() >= deadline):
                return self.finished
            time.sleep(0.02)
        return True

    # -- the timeline (any thread) -------------------------------------------------------------------------

    def play(self) -> None:
        with self._lock:
            if not self._playing:
                if self._position(self._clock()) >= self._end_s:
                    self._set_position(0.0)  # play at the end starts again
                self._anchor_pos, self._anchor_wall = self._position(self._clock()), self._clock()
                self._playing = True
                self._dirty = True
        self._wake.set()

    def pause(self) -> None:
        with self._lock:
            if self._playing:
                self._anchor_pos, self._anchor_wall = self._position(self._clock()), self._clock()
                self._playing = False
                self._dirty = True
        self._wake.set()

    def seek(self, t: float) -> None:
        """Jumps to ``t`` seconds from the start (clamped to the recording)."""
        with self._lock:
            self._set_position(t)
        self._wake.set()

    def set_speed(self, speed: float) -> None:
        """Raises ValueError for a speed not in :data:`messages.REPLAY_SPEEDS`."""
        if speed not in msg.REPLAY_SPEEDS:
            raise ValueError(f"speed {speed!r}: one of {', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")
        with self._lock:
            now = self._clock()
            self._anchor_pos, self._anchor_wall = self._position(now), now
            self._speed = speed
            self._dirty = True
        self._wake.set()

    def status(self) -> msg.ReplayStatus:
        with self._lock:
            return self._status(self._clock())

    @property
    def position_s(self) -> float:
        with self._lock:
            return self._position(self._clock())

    @property
    def finished(self) -> bool:
        """Everything up to the end was put, and the replay stopped there."""
        with self._lock:
            return not self._playing and self._cursor >= self._end_index() and not self._seek_pending

    def stats(self) -> PlayerStats:
        with self._lock:
            return PlayerStats(self._sent, self._position(self._clock()), not self._playing
                               and self._cursor >= self._end_index())

    # -- one step of the thread ------------------------------------------------------------------------------

    def step(self) -> float:
        """Puts what is due now (after a seek, the sticky messages first); returns how long to wait for the next.

        The thread calls this; a test with a manual clock may call it instead of :meth:`start`.
        """
        with self._lock:
            now = self._clock()
            out: list[BusMessage] = []
            status: msg.ReplayStatus | None = None
            if self._seek_pending:
                self._seek_pending = False
                # At the target, not at now: what came between them is played below, each message once.
                pos = self._seek_to
                at_ns = self._start_ns + round(pos * 1e9)
                out.extend(self._sticky.at(at_ns, first_of=self._first_of))
                self._cursor = bisect_right(self._times, at_ns)
            if self._playing:
                end = self._end_index()
                if self._fast:
                    upto = min(end, self._cursor + FAST_BATCH)
                    if upto > self._cursor:
                        self._anchor_pos = (self._times[upto - 1] - self._start_ns) * 1e-9
                        self._anchor_wall = now
                        size = sum(len(m.payload) for m in self._messages[self._cursor:upto])
                        self._fast_pause = max((upto - self._cursor) / FAST_MESSAGES_PER_S, size / FAST_BYTES_PER_S)
                else:
                    upto = min(end, bisect_right(self._times, self._start_ns + round(self._position(now) * 1e9)))
                out.extend(self._messages[self._cursor:upto])
                self._cursor = max(self._cursor, upto)
                if self._cursor >= end and (self._fast or self._position(now) >= self._end_s):
                    self._anchor_pos, self._anchor_wall = self._end_s, now
                    self._playing = False
                    self._dirty = True
            if self._dirty or now >= self._next_status:
                self._dirty = False
                self._next_status = now + 1.0 / STATUS_HZ
                status = self._status(now)
            wait = self._wait_s(now)
        # Outside the lock: a MemoryBus calls its subscribers here, and one may send a command back.
        if status is not None:
            # Before the sticky messages of a seek: a station that hears the status first knows the next state
            # is the replay's new moment, not a late one.
            self._put_status(status)
        for m in out:
            self.bus.put(m.topic, m.payload, m.attachment)
        with self._lock:
            self._sent += len(out)
        return wait

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                wait = self.step()
            except Exception:  # a bus that failed one put must not end the replay
                _log.exception("replay: a step failed")
                wait = 0.1
            if wait > 0:
                self._wake.wait(wait)
            self._wake.clear()

    def _put_status(self, status: msg.ReplayStatus) -> None:
        self.bus.put(self.keys.replay_status, codec.encode(status))

    # -- the timeline's arithmetic (under the lock) --------------------------------------------------------

    def _clamp(self, t: float) -> float:
        if not t == t:  # NaN
            t = 0.0
        return min(max(float(t), 0.0), self._end_s)

    def _position(self, now: float) -> float:
        if not self._playing or self._fast:
            return self._anchor_pos
        return min(self._end_s, self._anchor_pos + (now - self._anchor_wall) * self._speed)

    def _set_position(self, t: float) -> None:
        self._anchor_pos, self._anchor_wall = self._clamp(t), self._clock()
        self._seek_to = self._anchor_pos
        # A seek before the first state (back to 0) shows the first state and info: else the station would keep
        # showing the moment it left. The start of a play is strict, so `fts-client play` puts each message once.
        self._first_of = (self.keys.state, self.keys.info)
        self._seek_pending = True
        self._dirty = True

    def _end_index(self) -> int:
        return bisect_right(self._times, self._start_ns + round(self._end_s * 1e9))

    def _wait_s(self, now: float) -> float:
        status_in = max(0.0, self._next_status - now)
        if self._seek_pending:
            return 0.0
        if not self._playing:
            return status_in
        if self._fast:
            return self._fast_pause
        if self._cursor < len(self._times):
            due = (self._times[self._cursor] - self._start_ns) * 1e-9
            until = max(0.0, (due - self._position(now)) / self._speed)
        else:
            until = max(0.0, (self._end_s - self._position(now)) / self._speed)
        return min(until, status_in, MAX_WAIT_S)

    def _status(self, now: float) -> msg.ReplayStatus:
        self._seq += 1
        return msg.ReplayStatus(file=self.name, duration_s=self.duration_s, position_s=self._position(now),
                                playing=self._playing, speed=self._speed, start_wall_time=self._start_ns * 1e-9,
                                events=self.events, seq=self._seq, wall_time=time.time())

    # -- the bus's servers (bus threads) -----------------------------------------------------------------------

    def _on_info(self, request: Request) -> None:
        info = self._sticky.latest_or_first(self.keys.info, self._start_ns + round(self.position_s * 1e9))
        if info is None:
            request.decline()  # a recording without an info: nothing to answer with
            return
        request.reply(info.payload)

    def _on_command(self, request: Request) -> None:
        route = self.keys.command_of(request.key)
        verb = route.name if route is not None else ""
        spec = verbs.VERBS.get(verb)
        if spec is not None and spec.served_by == "station":
            request.decline()  # the replay station answers its own presses
            return
        try:
            reply = self._answer(verb, request.payload)
        except Exception as exc:  # a bug of ours costs the client a refusal, never its reply
            _log.exception("replay: answering %s failed", request.key)
            reply = {"ok": False, "error": f"internal error: {type(exc).__name__}"}
        request.reply(codec.dumps(reply))

    def _answer(self, verb: str, payload: bytes) -> dict[str, Any]:
        if verb == "replay":
            return self._replay_verb(payload)
        if verb == "procedure" and self._is_list(payload):
            # The station's step list needs the listing; the recording has what its procedures showed.
            return {"ok": True, "procedures": self._listing}
        self._refused[verb] = self._refused.get(verb, 0) + 1
        return {"ok": False, "error": f"replay of {self.name}: read-only, the robot is not live"}

    @staticmethod
    def _is_list(payload: bytes) -> bool:
        try:
            body = codec.loads(payload) if payload.strip() else {}
        except ProtocolError:
            return False
        return isinstance(body, dict) and body.get("action") == "list"

    def _replay_verb(self, payload: bytes) -> dict[str, Any]:
        try:
            body = codec.loads(payload) if payload.strip() else {}
            if not isinstance(body, dict):
                raise ProtocolError("the payload must be a JSON object")
            body.pop("discretes", None)  # any verb but a station's may carry them (verbs.VerbSpec)
            command = verbs.VERBS["replay"].decode(body)
            self._check(command)
        except ProtocolError as exc:
            return {"ok": False, "error": f"replay: {exc}"}
        if command.action == "seek":
            assert command.t is not None
            self.seek(command.t)
        elif command.action == "speed":
            assert command.speed is not None
            self.set_speed(command.speed)
        elif command.action == "play":
            if command.speed is not None:
                self.set_speed(command.speed)
            self.play()
        elif command.action == "pause":
            self.pause()
        return {"ok": True, **codec.to_data(self.status())}

    @staticmethod
    def _check(command: msg.ReplayCommand) -> None:
        """Raises ProtocolError naming the field, before anything changes."""
        if command.action == "seek":
            if command.t is None:
                raise ProtocolError("t: seek needs t, seconds from the recording's start")
            if not (command.t == command.t and abs(command.t) != float("inf")):
                raise ProtocolError(f"t: {command.t!r} is not a finite number of seconds")
        if command.action == "speed" and command.speed is None:
            raise ProtocolError("speed: the speed action needs a speed")
        if command.speed is not None and command.speed not in msg.REPLAY_SPEEDS:
            raise ProtocolError(f"speed: {command.speed!r} is not one of "
                                f"{', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")

    @property
    def refused(self) -> dict[str, int]:
        """Commands refused per verb (read-only replay)."""
        return dict(self._refused)


class _StickyIndex:
    """Per sticky topic, its messages' times, to find the latest at or before a time by bisection."""

    def __init__(self, messages: list[BusMessage], keys: Keys) -> None:
        self._by_topic: dict[str, tuple[list[int], list[BusMessage]]] = {}
        for m in messages:
            if is_sticky(m.topic, keys):
                times, items = self._by_topic.setdefault(m.topic, ([], []))
                times.append(m.log_time_ns)
                items.append(m)

    def at(self, t_ns: int, first_of: tuple[str, ...] = ()) -> list[BusMessage]:
        """The latest message at or before ``t_ns`` of every sticky topic that has one (of a topic in
        ``first_of``, its first if none is that early), in time order."""
        out = []
        for topic, (times, items) in self._by_topic.items():
            i = bisect_right(times, t_ns)
            if i:
                out.append(items[i - 1])
            elif topic in first_of:
                out.append(items[0])
        out.sort(key=lambda m: m.log_time_ns)
        return out

    def latest_or_first(self, topic: str, t_ns: int) -> BusMessage | None:
        entry = self._by_topic.get(topic)
        if entry is None:
            return None
        i = bisect_right(entry[0], t_ns)
        return entry[1][i - 1] if i else entry[1][0]


CW_EVENT_HOLDOFF_S = 10.0
"""A caution that comes on again within this long of its last event is not a new event: a rate limit flapping at
the tick rate would otherwise bury the steps in the timeline's list (and bloat every ReplayStatus)."""
MAX_CW_EVENTS = 400
"""At most this many C&W events on a timeline (the first ones); steps, run ends and metrics are always listed."""


def timeline_events(messages: list[BusMessage], keys: Keys, start_ns: int) -> tuple[msg.ReplayEvent, ...]:
    """The places a replay's timeline can jump to: every C&W onset (from the states; a flapping one once per
    :data:`CW_EVENT_HOLDOFF_S`, at most :data:`MAX_CW_EVENTS`), every procedure step's start and every run's end
    (from ``<prefix>/procedure/status`` if the recording has it, else the states' ``procedure``), every run metrics
    message."""
    has_status = any(m.topic == keys.procedure_status for m in messages)
    events: list[msg.ReplayEvent] = []
    last_cw_event: dict[str, float] = {}
    cw_events = 0
    active: set[str] = set()
    last_step: tuple[str, str, int] | None = None
    for m in messages:
        t = round((m.log_time_ns - start_ns) * 1e-9, 3)
        procedure: msg.ProcedureStatus | None = None
        if m.topic == keys.state:
            try:
                state = codec.decode(msg.State, m.payload)
            except ProtocolError:
                continue
            now = {a.id: a for a in state.cw}
            for cid, a in now.items():
                if cid not in active and cw_events < MAX_CW_EVENTS and (
                        t - last_cw_event.get(cid, -math.inf) >= CW_EVENT_HOLDOFF_S):
                    events.append(msg.ReplayEvent(t, "cw", f"{a.level.upper()}: {a.text}"))
                    last_cw_event[cid] = t
                    cw_events += 1
            active = set(now)
            if not has_status:
                procedure = state.procedure
        elif m.topic == keys.procedure_status:
            try:
                procedure = codec.decode(msg.ProcedureStatus, m.payload)
            except ProtocolError:
                continue
        elif m.topic == keys.metrics:
            events.append(msg.ReplayEvent(t, "metrics", "run metrics"))
        if procedure is None or not procedure.name:
            continue
        ended = procedure.state in OUTCOMES
        key = (procedure.name, "end" if ended else "run", -1 if ended else procedure.step)
        if procedure.state in ("idle",) or key == last_step:
            continue
        if ended:
            if last_step is not None and last_step[0] == procedure.name and last_step[1] == "run":
                events.append(msg.ReplayEvent(t, "procedure", f"{procedure.name} {OUTCOMES[procedure.state]}"))
        else:
            title = procedure.step_title or f"step {procedure.step + 1}"
            events.append(msg.ReplayEvent(
                t, "procedure", f"{procedure.name} {procedure.step + 1}/{procedure.steps}: {title}"))
        last_step = key
    return tuple(events)


def procedure_listing(messages: list[BusMessage], keys: Keys) -> list[dict[str, Any]]:
    """The ``procedure list`` reply a replay gives: each procedure the recording ran, with the steps it showed
    (a step the run never reached is ``step N``)."""
    runs: dict[str, tuple[str, int, dict[int, tuple[str, str]]]] = {}
    for m in messages:
        procedure: msg.ProcedureStatus | None = None
        try:
            if m.topic == keys.procedure_status:
                procedure = codec.decode(msg.ProcedureStatus, m.payload)
            elif m.topic == keys.state and b'"procedure":{' in m.payload:
                procedure = codec.decode(msg.State, m.payload).procedure
        except ProtocolError:
            continue
        if procedure is None or not procedure.name:
            continue
        title, steps, seen = runs.get(procedure.name, (procedure.title, 0, {}))
        if procedure.step_title and procedure.step < procedure.steps:
            seen[procedure.step] = (procedure.emove, procedure.step_title)
        runs[procedure.name] = (procedure.title or title, max(steps, procedure.steps), seen)
    return [{"name": name, "title": title or name, "purpose": "as recorded", "preconditions": [],
             "steps": [{"emove": seen.get(i, ("", ""))[0], "title": seen.get(i, ("", f"step {i + 1}"))[1],
                        "verb": ""} for i in range(steps)]}
            for name, (title, steps, seen) in runs.items()]


def _files_name(recording: Recording) -> str:
    if not recording.files:
        return "recording"
    first = recording.files[0].name
    return first if len(recording.files) == 1 else f"{first} (+{len(recording.files) - 1} files)"
