"""Command authority among cooperative workstations (seed WH-31: one transmitter active; the other station
displays, acts on or stores the first's commands; ARCHITECTURE.md section 4).

Exactly one station, or none, holds authority. ``fts/cmd/authority`` ``{"station": ID, "action": A}``:

- ``request``: granted at once if nobody holds it; otherwise it waits for the holder to ``grant`` or
  ``deny`` and lapses after ``request_timeout_s``.
- ``takeover``: like a request, but if the holder does not answer within ``takeover_timeout_s`` it
  succeeds anyway (a holder who walked away cannot lock the others out); ``deny`` refuses it.
- ``grant`` / ``deny``: the holder answers the pending request.
- ``release``: the holder gives authority up (to nobody).

A holder that sends nothing (no command, input, panel or heartbeat) for ``holder_timeout_s`` loses
authority; the node then puts every arm in hold. Emergency stop is accepted from anyone, always.

Pure: time comes in as an argument, so tests drive it without sleeping.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from server.protocol import verbs
from server.protocol.vocabulary import AUTHORITY_ACTIONS

ACTIONS = AUTHORITY_ACTIONS


class AuthorityError(Exception):
    """A command or an authority action refused by the authority rules; nothing changed."""


@dataclass(frozen=True)
class AuthorityConfig:
    takeover_timeout_s: float = 10.0
    request_timeout_s: float = 30.0
    holder_timeout_s: float = 5.0
    required: bool = False
    """If true, nobody may command while nobody holds authority; if false (the default) an unheld
    workstation is open to any client, as a single-operator bench is."""


@dataclass
class Pending:
    station: str
    takeover: bool
    since: float


@dataclass
class Authority:
    config: AuthorityConfig = field(default_factory=AuthorityConfig)
    holder: str | None = None
    pending: Pending | None = None
    lost: str | None = None
    """The station that last lost authority by going silent, until someone holds it again."""
    last_seen: dict[str, float] = field(default_factory=dict)

    def seen(self, station: str | None, now: float) -> None:
        """Any message from ``station`` shows it is alive."""
        if station:
            self.last_seen[station] = now

    def act(self, station: str | None, action: str, now: float) -> str:
        """Applies one authority action; returns what happened (for the reply).

        Raises:
            AuthorityError: For an action the rules refuse, with the reason.
        """
        if not station:
            raise AuthorityError('authority actions need "station": ID')
        if action not in ACTIONS:
            raise AuthorityError(f"unknown authority action {action!r}; actions: {', '.join(ACTIONS)}")
        self.seen(station, now)
        if action in ("request", "takeover"):
            if self.holder is None:
                self._give(station, now)
                return "granted"
            if self.holder == station:
                return "already held"
            if self.pending is not None and self.pending.station != station:
                raise AuthorityError(f"{self.pending.station} is already waiting for authority from {self.holder}")
            if self.pending is not None:
                # Asking again keeps the clock running, and a request never downgrades a takeover.
                if action == "takeover" and not self.pending.takeover:
                    self.pending = Pending(station, True, now)
                return "pending"
            self.pending = Pending(station, action == "takeover", now)
            return "pending"
        if action == "release":
            if self.holder != station:
                raise AuthorityError(f"{station} does not hold authority (holder: {self.holder or 'none'})")
            self.holder = None
            if self.pending is not None:
                self._give(self.pending.station, now)  # someone was waiting: hand it straight on
                return f"released to {self.holder}"
            return "released"
        # grant / deny: the holder answers the pending request.
        if self.holder != station:
            raise AuthorityError(f"only the holder ({self.holder or 'none'}) can {action}")
        if self.pending is None:
            raise AuthorityError(f"no pending request to {action}")
        if action == "grant":
            self._give(self.pending.station, now)
            return f"granted to {self.holder}"
        denied = self.pending.station
        self.pending = None
        return f"denied {denied}"

    def check(self, station: str | None, verb: str) -> None:
        """Raises :class:`AuthorityError` if ``station`` may not send ``verb`` now."""
        if verbs.is_free(verb):  # VerbSpec.free: estop, authority, video_request
            return
        if self.holder is None:
            if self.config.required:
                raise AuthorityError("no station holds command authority: request it with the authority verb")
            return
        if station != self.holder:
            who = f"station {station}" if station else 'a command without "station"'
            raise AuthorityError(f"{who} does not hold command authority; {self.holder} does")

    def may_input(self, station: str | None) -> bool:
        if self.holder is None:
            return not self.config.required
        return station == self.holder

    def tick(self, now: float) -> list[dict[str, object]]:
        """Expires requests and silent holders; returns what happened, for the command log: each event has
        ``kind`` (``takeover``, ``lapsed``, ``silent``), ``from`` and ``to`` station ids (or None) and
        ``event``, a sentence for people."""
        events: list[dict[str, object]] = []
        p = self.pending
        if p is not None and self.holder is not None:
            if p.takeover and now - p.since >= self.config.takeover_timeout_s:
                events.append({"kind": "takeover", "from": self.holder, "to": p.station,
                               "event": f"takeover by {p.station}: {self.holder} did not answer"})
                self._give(p.station, now)
            elif not p.takeover and now - p.since >= self.config.request_timeout_s:
                events.append({"kind": "lapsed", "from": self.holder, "to": self.holder,
                               "event": f"request by {p.station} lapsed"})
                self.pending = None
        if self.holder is not None:
            seen = self.last_seen.get(self.holder, now)
            if now - seen > self.config.holder_timeout_s:
                lost = self.holder
                self.lost = lost
                self.holder = None
                if self.pending is not None:
                    self._give(self.pending.station, now)
                events.append({"kind": "silent", "from": lost, "to": self.holder,
                               "event": f"{lost} silent for {now - seen:.1f} s: authority released, arms hold"})
        return events

    def pending_state(self, now: float) -> dict[str, object] | None:
        p = self.pending
        if p is None:
            return None
        timeout = self.config.takeover_timeout_s if p.takeover else self.config.request_timeout_s
        return {"station": p.station, "action": "takeover" if p.takeover else "request",
                "expires_in_s": max(0.0, timeout - (now - p.since))}

    def _give(self, station: str, now: float) -> None:
        self.holder = station
        self.last_seen[station] = now
        self.pending = None
        self.lost = None
