"""The robot side's command intake: what the node's bus callback does with a request before the tick sees it.

Three paths (docs/bus.md, "Command intake"):

- **E-STOP** (``estop``) goes on a path of its own: a short list the node takes first thing in the next tick,
  before inputs, authority and every other command, and answers as soon as it is applied. It is never rate
  limited, never bounded by a queue and never behind another station's commands. A ``reset`` still waiting
  when an E-STOP is taken is refused (it was sent before the stop, and jumping the queue must not let it
  clear the stop). It is answered from the
  tick, not at once from the callback: the callback runs on a bus thread that must not touch ``MjData``, and
  an ``{"ok": true, "estop": true}`` sent before the brake is applied would be a promise a stalled loop could
  not keep; the tick after arrival is at most one loop period (10 ms) away.
- **Verbs another server answers** (``pdp_press``, ``procedure``) are declined at once from the callback:
  they cost the tick nothing. A station's own verb (``pdp_press``, ``experiment``) that no station will
  claim (its ``station`` cannot be read, or names a station that has published no panel for
  :attr:`IntakeLimits.station_ttl_s`) is refused here instead, so the requester still gets exactly one
  reply. The addressee is the station of the key (``<prefix>/station/<id>/cmd/<verb>``), which is also the
  only one serving that key.
- **Every other command** goes into its station's bounded queue behind a token-bucket rate limit; over
  the limit, or with the queue full, the request is refused at once from the callback with
  ``{"ok": false, "error": "rate limited: ..."}`` and counted per station. The tick drains the queues
  round-robin across stations, so one station's flood does not delay another's command.

Thread-safety: :meth:`CommandIntake.offer` and :meth:`CommandIntake.note_panel` run on bus threads, the
``take_*`` methods on the loop thread; one lock guards the queues, every reply is sent outside it.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.bus import Request, Sample
from server.protocol.keys import Keys

_log = logging.getLogger(__name__)

ESTOP = "estop"
RESET = "reset"
ANONYMOUS = "(none)"
"""The lane of commands without a readable ``station`` (a script without ``--station``, a malformed payload)."""
LOCAL = "(local)"
"""The lane of commands handed in from this process (:meth:`SimNode.submit`: the procedure service)."""
OTHERS = "(others)"
"""The lane every station id beyond :attr:`IntakeLimits.max_stations` shares, so inventing ids buys no rate."""


@dataclass(frozen=True)
class IntakeLimits:
    """Per-station limits. All numbers are assumptions (no seed source), sized so that a 200 Hz flood is
    refused within a fraction of a second while a human or a script never meets them: an operator clicks a
    few times a second, a PDP action sends at most a few commands at once, and a script that waits for each
    reply (as ``Client.cmd`` does) gets it in the tick after sending, so it cannot send more than the
    loop's 100 ticks a second.

    Attributes:
        rate_hz: Commands per second a station may send, sustained (the token bucket's refill).
        burst: Commands a station may send at once after being quiet (the bucket's size).
        queue_max: Commands of one station waiting for the tick; the bucket keeps a station under it
            unless the loop stalls, and then this bounds what one client can make the robot side hold.
        local_queue_max: The same for commands from this process, which have no rate limit.
        max_stations: Distinct station ids that get a lane of their own; later ones share :data:`OTHERS`.
        station_ttl_s: How long a station counts as on the bus after its last panel (as video routing).
    """

    rate_hz: float = 100.0
    burst: int = 50
    queue_max: int = 64
    local_queue_max: int = 256
    max_stations: int = 32
    station_ttl_s: float = 3.0


class TokenBucket:
    """``rate_hz`` tokens a second up to ``burst``; starts full."""

    def __init__(self, rate_hz: float, burst: int, now: float) -> None:
        self.rate_hz = rate_hz
        self.burst = float(burst)
        self.tokens = float(burst)
        self._at = now

    def take(self, now: float) -> bool:
        """Takes one token if there is one; ``now`` from a monotonic clock."""
        self.tokens = min(self.burst, self.tokens + max(0.0, now - self._at) * self.rate_hz)
        self._at = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


@dataclass
class _Lane:
    bucket: TokenBucket | None  # None: no rate limit (the local lane)
    queue_max: int
    queue: deque[Request] = field(default_factory=deque)
    accepted: int = 0
    rate_limited: int = 0
    queue_full: int = 0


def key_station(keys: Keys) -> Callable[[Request], str | None]:
    """Who sent a request: the ``<id>`` of its key (``<prefix>/station/<id>/cmd/<verb>``, contract v2), None
    for a v1 key (nobody's). The one place the intake learns the sender."""

    def station(request: Request) -> str | None:
        route = keys.command_of(request.key)
        return route.station if route is not None else None

    return station


def refusal(error: str) -> bytes:
    """An ``ok: false`` reply, encoded as the node encodes its own."""
    return codec.dumps(msg.Reply(ok=False, error=error).to_data())


class CommandIntake:
    """The node's command intake; see the module docstring.

    Args:
        keys: Key expressions of the contract (the verb of a request is the last chunk of its key).
        limits: Per-station rate and queue limits.
        monotonic: Clock of the rate limit and of station liveness.
        station_of_request: Who sent a request; :func:`key_station` unless given.
    """

    def __init__(self, keys: Keys, limits: IntakeLimits | None = None,
                 monotonic: Callable[[], float] = time.monotonic,
                 station_of_request: Callable[[Request], str | None] | None = None) -> None:
        self.keys = keys
        self.limits = limits or IntakeLimits()
        self._monotonic = monotonic
        self._station_of = station_of_request or key_station(keys)
        self._lock = threading.Lock()
        self._estops: list[Request] = []
        self._lanes: dict[str, _Lane] = {}
        self._ready: deque[str] = deque()  # lanes with queued work, in round-robin order; each at most once
        self._panels: dict[str, float] = {}  # station -> when its panel was last heard
        self._closed = False
        self.estops = 0
        self.declined = 0
        self.presses_answered = 0

    # --- bus threads -------------------------------------------------------------------------------------

    def offer(self, request: Request) -> None:
        """The bus callback of ``<prefix>/cmd/*``: routes one request to its path; never blocks on the tick."""
        try:
            self._route(request)
        except Exception:  # a bug of ours must cost the client one refusal, never its reply
            _log.exception("command on %s not taken", request.key)
            if not request.answered:
                request.reply(refusal("internal error taking the command"))

    def _route(self, request: Request) -> None:
        verb = self.keys.verb_of(request.key)
        if verb == ESTOP:
            with self._lock:
                if not self._closed:
                    self._estops.append(request)
                    return
            request.reply(refusal("robot side shutting down"))
            return
        if verbs.declined_by_robot(verb):
            self._not_ours(verb, request)
            return
        station = self._station_of(request)
        self._enqueue(station if station is not None else ANONYMOUS, request)

    def offer_local(self, request: Request) -> None:
        """A command from this process: E-STOP takes its path, the rest the local lane (no rate limit)."""
        verb = self.keys.verb_of(request.key)
        if verb == ESTOP or verbs.declined_by_robot(verb):
            self.offer(request)
        else:
            self._enqueue(LOCAL, request)

    def note_panel(self, sample: Sample) -> None:
        """Subscriber of ``<prefix>/station/*/panel``: which stations are on the bus to answer their presses."""
        station = self.keys.station_of(sample.key)
        if station:
            with self._lock:
                self._panels[station] = self._monotonic()

    def _enqueue(self, station: str, request: Request) -> None:
        now = self._monotonic()
        with self._lock:
            if self._closed:
                error = "robot side shutting down"
            else:
                name, lane = self._lane(station, now)
                if len(lane.queue) >= lane.queue_max:
                    lane.queue_full += 1
                    error = (f"rate limited: station {name} has {lane.queue_max} commands waiting for the "
                             f"robot side's tick; command dropped, send it again later")
                elif lane.bucket is not None and not lane.bucket.take(now):
                    lane.rate_limited += 1
                    error = (f"rate limited: station {name} is over {self.limits.rate_hz:g} commands/s "
                             f"(burst {self.limits.burst}); command dropped")
                else:
                    lane.accepted += 1
                    if not lane.queue:
                        self._ready.append(name)
                    lane.queue.append(request)
                    return
        request.reply(refusal(error))

    def _lane(self, station: str, now: float) -> tuple[str, _Lane]:
        lane = self._lanes.get(station)
        if lane is not None:
            return station, lane
        if station == LOCAL:
            lane = _Lane(None, self.limits.local_queue_max)
        elif station != OTHERS and len(self._lanes) >= self.limits.max_stations:
            return self._lane(OTHERS, now)
        else:
            lane = _Lane(TokenBucket(self.limits.rate_hz, self.limits.burst, now), self.limits.queue_max)
        self._lanes[station] = lane
        return station, lane

    def _not_ours(self, verb: str, request: Request) -> None:
        spec = verbs.VERBS.get(verb)
        if spec is not None and spec.served_by == "station":
            # Served on the station's own key (pdp_press, experiment): the key's station is the one to answer it.
            station = self._station_of(request)
            if station is None:
                self._answer_press(request, f"{verb} refused: send it on {self.keys.prefix}/station/<id>/cmd/"
                                            f"{verb}, <id> the station that answers it")
                return
            now = self._monotonic()
            with self._lock:
                heard = self._panels.get(station)
                live = self._live(now)
            if heard is None or now - heard > self.limits.station_ttl_s:
                self._answer_press(request, f"no station {station!r} on the bus (no panel from it for "
                                            f"{self.limits.station_ttl_s:g} s); stations: "
                                            f"{', '.join(live) or 'none'}")
                return
        with self._lock:
            self.declined += 1
        request.decline()  # the addressee (a station, the procedure service) replies

    def _live(self, now: float) -> list[str]:
        return sorted(s for s, at in self._panels.items() if now - at <= self.limits.station_ttl_s)

    def stations_on_bus(self) -> list[str]:
        """The stations whose presses are theirs to answer: a panel heard within ``station_ttl_s``."""
        now = self._monotonic()
        with self._lock:
            return self._live(now)

    def _answer_press(self, request: Request, error: str) -> None:
        with self._lock:
            self.presses_answered += 1
        request.reply(refusal(error))

    # --- the loop thread ---------------------------------------------------------------------------------

    def take_estops(self) -> list[Request]:
        """Every E-STOP that arrived since the last call: the tick applies them before anything else."""
        if not self._estops:  # every tick, nearly always empty: a list's truth is read whole under the GIL
            return []
        with self._lock:
            taken, self._estops = self._estops, []
        self.estops += len(taken)
        return taken

    def supersede_resets(self) -> list[Request]:
        """The ``reset`` commands waiting now, taken out of their queues, which the tick must refuse once it has
        applied an E-STOP: an E-STOP jumps the queues, so a reset sent just before it would otherwise be applied
        after it and clear the stop. (A refused E-STOP, a malformed one, stops nothing and supersedes nothing.)"""
        superseded: list[Request] = []
        with self._lock:
            for station, lane in self._lanes.items():
                resets = [r for r in lane.queue if self.keys.verb_of(r.key) == RESET]
                if not resets:
                    continue
                superseded.extend(resets)
                lane.queue = deque(r for r in lane.queue if self.keys.verb_of(r.key) != RESET)
                if not lane.queue:
                    self._ready.remove(station)
        return superseded

    def take(self, limit: int) -> list[Request]:
        """Up to ``limit`` queued commands, one station at a time in turn (round-robin)."""
        out: list[Request] = []
        if not self._ready:  # as take_estops: a request arriving now is taken next tick
            return out
        with self._lock:
            while self._ready and len(out) < limit:
                station = self._ready.popleft()
                lane = self._lanes[station]
                out.append(lane.queue.popleft())
                if lane.queue:
                    self._ready.append(station)
        return out

    def pending(self) -> dict[str, int]:
        """Commands waiting per station, E-STOPs under ``estop``."""
        with self._lock:
            out = {s: len(lane.queue) for s, lane in self._lanes.items() if lane.queue}
            if self._estops:
                out[ESTOP] = len(self._estops)
        return out

    def diagnostics(self) -> dict[str, object]:
        """What ``fts/diagnostics`` ``intake`` reports: the limits and, per station, commands accepted,
        refused over the rate limit, refused with the queue full, and waiting now."""
        now = self._monotonic()
        with self._lock:
            on_bus = self._live(now)
            stations = {s: {"accepted": lane.accepted, "rate_limited": lane.rate_limited,
                            "queue_full": lane.queue_full, "queued": len(lane.queue)}
                        for s, lane in self._lanes.items()}
            estops_waiting = len(self._estops)
        return {"rate_hz": self.limits.rate_hz, "burst": self.limits.burst, "queue_max": self.limits.queue_max,
                "stations": stations, "estops": self.estops, "estops_waiting": estops_waiting,
                "declined": self.declined, "presses_answered": self.presses_answered, "stations_on_bus": on_bus}

    def close(self, error: str = "robot side shutting down") -> None:
        """Refuses everything still waiting and everything offered from now on: each gets its one reply."""
        with self._lock:
            self._closed = True
            waiting = list(self._estops)
            self._estops = []
            for lane in self._lanes.values():
                waiting.extend(lane.queue)
                lane.queue.clear()
            self._ready.clear()
        for request in waiting:
            request.reply(refusal(error))
