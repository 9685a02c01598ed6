"""Command authority among cooperative workstations, split by function (seed WH-31: one transmitter active; the
other station displays, acts on or stores the first's commands; WH-05, SW-14: "different numbers of operators
sharing different functions at different workstation panels"; ARCHITECTURE.md section 4).

Each function of :data:`~server.protocol.vocabulary.AUTHORITY_FUNCTIONS` (``rms``, ``fts_left``, ``fts_right``,
``cameras``) has its own holder (one station or none), its own pending request and its own timers.
``fts/station/<id>/cmd/authority`` ``{"action": A, "functions"?: [...]}`` acts on the functions named, all four
when left out (the whole station, as before the split):

- ``request``: each function nobody holds is granted at once; each held by another station waits for its holder
  to ``grant`` or ``deny`` and lapses after ``request_timeout_s``.
- ``takeover``: like a request, but if the holder does not answer within ``takeover_timeout_s`` it succeeds anyway
  (a holder who walked away cannot lock the others out); ``deny`` refuses it.
- ``grant`` / ``deny``: the holder answers the requests pending on the functions it holds.
- ``release``: the holder gives the functions up (to the station waiting for each, if one is).

A holder that sends nothing (no command, input, panel or heartbeat) for ``holder_timeout_s`` loses every function
it holds; the node then holds those functions' arms (only those). Emergency stop is accepted from anyone, always.
Which functions a command needs is the contract's rule (:func:`server.protocol.verbs.needs_of`).

Pure: time comes in as an argument, so tests drive it without sleeping.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from server.protocol import verbs
from server.protocol.verbs import Needs
from server.protocol.vocabulary import ARM_FUNCTIONS, AUTHORITY_ACTIONS, AUTHORITY_FUNCTIONS, DISCRETE_FUNCTIONS

ACTIONS = AUTHORITY_ACTIONS
FUNCTIONS = AUTHORITY_FUNCTIONS


class AuthorityError(Exception):
    """A command or an authority action refused by the authority rules; nothing changed."""


@dataclass(frozen=True)
class AuthorityConfig:
    takeover_timeout_s: float = 10.0
    request_timeout_s: float = 30.0
    holder_timeout_s: float = 5.0
    required: bool = False
    """If true, nobody may command a function while nobody holds it; if false (the default) an unheld function is
    open to any client, as a single-operator bench is."""


@dataclass
class Pending:
    station: str
    takeover: bool
    since: float


@dataclass(frozen=True)
class Acted:
    """What one authority action did: ``outcome`` in words for the reply (one word when every function went the
    same way, as before the split) and per function."""

    outcome: str
    functions: dict[str, str]


def _summary(per_function: Mapping[str, str]) -> str:
    outcomes = list(dict.fromkeys(per_function.values()))
    if len(outcomes) == 1:
        return outcomes[0]
    return "; ".join(f"{o} {', '.join(f for f, v in per_function.items() if v == o)}" for o in outcomes)


def _over(functions: Iterable[str]) -> str:
    """`` over rms, fts_left`` for a subset of the functions, nothing for all of them (the whole station)."""
    functions = tuple(functions)
    return "" if set(functions) >= set(FUNCTIONS) else f" over {', '.join(functions)}"


def check_functions(functions: Iterable[str] | None) -> tuple[str, ...]:
    """The functions an authority action names, in :data:`FUNCTIONS` order (all four for None).

    Raises:
        AuthorityError: Naming the field and the unknown function.
    """
    if functions is None:
        return FUNCTIONS
    named = tuple(functions)
    unknown = [f for f in named if f not in FUNCTIONS]
    if unknown:
        raise AuthorityError(f"functions: unknown function {unknown[0]!r}; functions: {', '.join(FUNCTIONS)}")
    if not named:
        raise AuthorityError(f"functions: name at least one of {', '.join(FUNCTIONS)} (or leave it out: all four)")
    return tuple(f for f in FUNCTIONS if f in named)


@dataclass
class Authority:
    config: AuthorityConfig = field(default_factory=AuthorityConfig)
    holders: dict[str, str | None] = field(default_factory=lambda: dict.fromkeys(FUNCTIONS))
    pendings: dict[str, Pending] = field(default_factory=dict)
    """The request waiting on each function (only while another station holds it)."""
    lost: dict[str, str] = field(default_factory=dict)
    """Function to the station that last lost it by going silent, until someone holds it again."""
    last_seen: dict[str, float] = field(default_factory=dict)
    version: int = 0
    """Counts the changes of holders and pending requests: the loop thread compares it each tick instead of the
    dicts."""
    holder: str | None = field(default=None, init=False)
    """The station holding all four functions, else None (also while they are split): kept by :meth:`_touch`, a
    plain attribute because the loop thread reads it at the state rate."""
    _stations: tuple[str, ...] = field(default=(), init=False, repr=False)

    def __post_init__(self) -> None:
        self._touch()

    def _touch(self) -> None:
        """After any change: the whole-station holder and the distinct holders, kept for the loop thread, which
        reads them every tick and at the state rate."""
        self.version += 1
        stations = tuple(dict.fromkeys(h for h in self.holders.values() if h is not None))
        self._stations = stations
        whole = len(stations) == 1 and None not in self.holders.values()
        self.holder = stations[0] if whole else None

    # --- the whole-station view (State.authority, before the split) ------------------------------------------

    @property
    def pending(self) -> Pending | None:
        """The request waiting on the whole station's holder: the first function's, while one station holds all."""
        if self.holder is None or not self.pendings:
            return None
        return next((self.pendings[f] for f in FUNCTIONS if f in self.pendings), None)

    def held_by(self, station: str | None) -> tuple[str, ...]:
        return tuple(f for f in FUNCTIONS if station is not None and self.holders[f] == station)

    # --- actions ---------------------------------------------------------------------------------------------

    def seen(self, station: str | None, now: float) -> None:
        """Any message from ``station`` shows it is alive."""
        if station:
            self.last_seen[station] = now

    def act(self, station: str | None, action: str, now: float, functions: Iterable[str] | None = None) -> str:
        """Applies one authority action; returns what happened (for the reply). See :meth:`decide`."""
        return self.decide(station, action, now, functions).outcome

    def decide(self, station: str | None, action: str, now: float,
               functions: Iterable[str] | None = None) -> Acted:
        """Applies one authority action to ``functions`` (all four when None), each function on its own.

        Raises:
            AuthorityError: For an action the rules refuse, with the reason; then nothing changed.
        """
        try:
            return self._decide(station, action, now, functions)
        finally:
            self._touch()

    def _decide(self, station: str | None, action: str, now: float, functions: Iterable[str] | None) -> Acted:
        if not station:
            raise AuthorityError('authority actions need "station": ID')
        if action not in ACTIONS:
            raise AuthorityError(f"unknown authority action {action!r}; actions: {', '.join(ACTIONS)}")
        named = check_functions(functions)
        self.seen(station, now)
        if action in ("request", "takeover"):
            return Acted(*self._ask(station, action == "takeover", named, now))
        mine = [f for f in named if self.holders[f] == station]
        if action == "release":
            if not mine:
                raise AuthorityError(f"{station} does not hold authority{_over(named)} ({self._holders_text(named)})")
            out = {}
            for f in named:
                if f not in mine:
                    out[f] = "not held"
                    continue
                self.holders[f] = None
                p = self.pendings.get(f)
                if p is not None:
                    self._give(f, p.station, now)  # someone was waiting: hand it straight on
                    out[f] = f"released to {p.station}"
                else:
                    out[f] = "released"
            return Acted(_summary(out), out)
        # grant / deny: the holder answers the requests pending on its functions.
        if not mine:
            raise AuthorityError(f"only the holder ({self._holders_text(named)}) can {action}")
        asked = [f for f in mine if f in self.pendings]
        if not asked:
            raise AuthorityError(f"no pending request to {action}")
        out = {f: "no request" for f in named}
        for f in asked:
            asker = self.pendings[f].station
            if action == "grant":
                self._give(f, asker, now)
                out[f] = f"granted to {asker}"
            else:
                del self.pendings[f]
                out[f] = f"denied {asker}"
        return Acted(_summary(out), out)

    def _ask(self, station: str, takeover: bool, named: tuple[str, ...], now: float) -> tuple[str, dict[str, str]]:
        for f in named:  # every function first: a refused request changes nothing
            p = self.pendings.get(f)
            if p is not None and p.station != station and self.holders[f] != station:
                raise AuthorityError(f"{p.station} is already waiting for authority{_over((f,))} from "
                                     f"{self.holders[f]}")
        out = {}
        for f in named:
            holder = self.holders[f]
            if holder is None:
                self._give(f, station, now)
                out[f] = "granted"
            elif holder == station:
                out[f] = "already held"
            else:
                p = self.pendings.get(f)
                if p is None:
                    self.pendings[f] = Pending(station, takeover, now)
                elif takeover and not p.takeover:
                    # Asking again keeps the clock running, and a request never downgrades a takeover.
                    self.pendings[f] = Pending(station, True, now)
                out[f] = "pending"
        return _summary(out), out

    def _holders_text(self, functions: Iterable[str]) -> str:
        functions = tuple(functions)
        held = {self.holders[f] for f in functions}
        if len(held) == 1:
            return f"holder: {next(iter(held)) or 'none'}"
        return "holders: " + ", ".join(f"{f} {self.holders[f] or 'none'}" for f in functions)

    # --- checks ---------------------------------------------------------------------------------------------

    def may(self, station: str | None, function: str) -> bool:
        """Whether ``station`` may command ``function`` now: it holds it, or nobody does and authority is open."""
        holder = self.holders[function]
        return station == holder if holder is not None else not self.config.required

    def check(self, station: str | None, verb: str, needs: Needs | None = None) -> None:
        """Raises :class:`AuthorityError` if ``station`` may not send ``verb`` (a request needing ``needs``; all four
        functions when None) now, naming the function refused and its holder."""
        if verbs.is_free(verb):  # VerbSpec.free: estop, authority, video_request
            return
        needs = needs or verbs.WHOLE
        refused = [f for f in needs.functions if not self.may(station, f)]
        if not refused or (needs.any_of and len(refused) < len(needs.functions)):
            return
        who = f"station {station}" if station else 'a command without "station"'
        if needs.any_of:
            holders = ", ".join(f"{f} {self.holders[f] or 'none'}" for f in needs.functions)
            raise AuthorityError(f"{who} does not hold command authority over any of {', '.join(needs.functions)}; "
                                 f"{verb} needs one ({holders})")
        function = refused[0]
        holder = self.holders[function]
        if holder is None:
            raise AuthorityError(f"no station holds command authority over {function}: request it with the "
                                 "authority verb")
        raise AuthorityError(f"{who} does not hold command authority over {function}; {holder} does")

    def may_input(self, station: str | None) -> bool:
        """Whether ``station`` may drive every function (the whole-station rule, before the split)."""
        return all(self.may(station, f) for f in FUNCTIONS)

    def merge_discretes(self, station: str | None, block: Mapping[str, bool],
                        current: Mapping[str, bool]) -> dict[str, bool]:
        """The flags in force after ``station``'s accepted command carried ``block``: each flag of the block counts if
        the station may command a function it concerns (:data:`DISCRETE_FUNCTIONS`; any function for a flag not
        listed), replacing the flags that station may set; the others' flags stay. A station that may command
        everything (the whole-station holder, or anyone on an unheld bench) replaces them all, as before the split."""
        settable = {f for f in FUNCTIONS if self.may(station, f)}

        def counts(flag: str) -> bool:
            return not settable.isdisjoint(DISCRETE_FUNCTIONS.get(flag, FUNCTIONS))

        kept = {k: v for k, v in current.items() if not counts(k)}
        return {**kept, **{k: v for k, v in block.items() if counts(k)}}

    # --- time ---------------------------------------------------------------------------------------------

    def tick(self, now: float) -> list[dict[str, object]]:
        """Expires requests and silent holders; returns what happened, for the command log: each event has
        ``kind`` (``takeover``, ``lapsed``, ``silent``), ``from`` and ``to`` station ids (or None), ``functions``
        (the functions it concerns) and ``event``, a sentence for people. One event per kind and stations: a
        whole-station takeover is one line, as before the split."""
        if not self.pendings:
            # Every tick on the loop thread: with nothing pending, only a silent holder can make an event.
            timeout, last_seen = self.config.holder_timeout_s, self.last_seen
            for h in self._stations:
                if now - last_seen.get(h, now) > timeout:
                    break
            else:
                return []
        grouped: dict[tuple[str, str | None, str | None], list[str]] = {}
        silent_for: dict[str, float] = {}
        for f in FUNCTIONS:
            p = self.pendings.get(f)
            holder = self.holders[f]
            if p is not None and holder is not None:
                if p.takeover and now - p.since >= self.config.takeover_timeout_s:
                    grouped.setdefault(("takeover", holder, p.station), []).append(f)
                    self._give(f, p.station, now)
                elif not p.takeover and now - p.since >= self.config.request_timeout_s:
                    grouped.setdefault(("lapsed", holder, p.station), []).append(f)
                    del self.pendings[f]
        for f in FUNCTIONS:
            holder = self.holders[f]
            if holder is None:
                continue
            seen = self.last_seen.get(holder, now)
            if now - seen > self.config.holder_timeout_s:
                silent_for[holder] = now - seen
                self.lost[f] = holder
                self.holders[f] = None
                p = self.pendings.get(f)
                if p is not None:
                    self._give(f, p.station, now)
                grouped.setdefault(("silent", holder, self.holders[f]), []).append(f)
        if grouped:
            self._touch()
        events: list[dict[str, object]] = []
        for (kind, old, new), functions in grouped.items():
            over = _over(functions)
            if kind == "takeover":
                text = f"takeover{over} by {new}: {old} did not answer"
            elif kind == "lapsed":
                text = f"request{over} by {new} lapsed"
            else:
                arms = "arms hold" if not over else "their arms hold" if set(functions) & set(ARM_FUNCTIONS) else ""
                text = f"{old} silent for {silent_for[old or '']:.1f} s: authority{over} released" + \
                    (f", {arms}" if arms else "")
            # A lapsed request leaves the functions where they were: "to" is the holder, as before the split.
            events.append({"kind": kind, "from": old, "to": old if kind == "lapsed" else new,
                           "functions": list(functions), "event": text})
        return events

    def pending_state(self, now: float) -> dict[str, object] | None:
        """``State.authority_pending``: the whole station's pending request (:attr:`pending`)."""
        if self.holder is None or not self.pendings:  # at the state rate: the usual answer without a call
            return None
        p = self.pending
        return self._pending_data(p, now) if p is not None else None

    def pending_states(self, now: float) -> dict[str, dict[str, object]]:
        """``State.authority_pending_functions``: each function's pending request."""
        return {f: self._pending_data(self.pendings[f], now) for f in FUNCTIONS if f in self.pendings}

    def _pending_data(self, p: Pending, now: float) -> dict[str, object]:
        timeout = self.config.takeover_timeout_s if p.takeover else self.config.request_timeout_s
        return {"station": p.station, "action": "takeover" if p.takeover else "request",
                "expires_in_s": max(0.0, timeout - (now - p.since))}

    def _give(self, function: str, station: str, now: float) -> None:
        self.holders[function] = station
        self.last_seen[station] = now
        self.pendings.pop(function, None)
        self.lost.pop(function, None)
