"""Command authority as one station sees it, and other stations' commands in its log (seed WH-31).

The robot side decides who holds authority over each function (``fts/station/<id>/cmd/authority``; docs/bus.md,
"Command authority"); the station only reads ``fts/state`` ``authority_functions`` and
``authority_pending_functions`` (``authority`` and ``authority_pending`` from a robot side before the split) and
derives what its AUTH page and status line show, and what it streams. WH-31: with one station transmitting, the
cooperative station must "display them, act on them, or at least store them": :func:`describe` turns each
``fts/log/cmd`` entry into a log line marked with the station that sent it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from server.protocol import messages as msg
from server.protocol.verbs import input_function
from server.protocol.vocabulary import ARM_FUNCTIONS
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS as FUNCTIONS

ROBOT = "robot"
"""Origin of the robot side's own authority events (``verb`` ``authority`` with ``args.event``)."""
NO_STATION = "no station"
"""Origin of a command sent without ``"station"`` (a script that set no id)."""
ARGS_SHOWN = 80
"""Characters of a command's arguments a log line shows; the stored log keeps them all."""


FUNCTION_LABELS = {"rms": "RMS", "fts_left": "FTS L", "fts_right": "FTS R", "cameras": "CAM"}
"""How the status line and the AUTH page name each authority function."""


@dataclass(frozen=True)
class AuthorityView:
    """Who holds command authority over each function and who waits for it, from this station's point of view.

    Args:
        station: This station's id.
        holder: ``State.authority``: the station holding all four functions, or None.
        pending: ``State.authority_pending``: the station waiting for the whole station's holder, or None.
        known: Whether any telemetry has arrived (before it, nothing is known and nothing is refused here).
        required: ``Info.authority.required``: with nobody holding a function, commands needing it are refused.
        holders: ``State.authority_functions``: each function's holder.
        pendings: ``State.authority_pending_functions``: the request waiting on each function that has one.
    """

    station: str
    holder: str | None = None
    pending: msg.AuthorityPending | None = None
    known: bool = False
    required: bool = False
    holders: Mapping[str, str | None] = field(default_factory=lambda: dict.fromkeys(FUNCTIONS))
    pendings: Mapping[str, msg.AuthorityPending] = field(default_factory=dict)

    @classmethod
    def of(cls, station: str, state: msg.State | None, info: msg.Info | None = None) -> AuthorityView:
        required = bool(info is not None and info.authority is not None and info.authority.required)
        if state is None:
            return cls(station, required=required)
        holders: Mapping[str, str | None] = state.authority_functions
        pendings: Mapping[str, msg.AuthorityPending] = state.authority_pending_functions
        if not holders:
            # A robot side from before the split: one holder of everything, one pending request.
            holders = dict.fromkeys(FUNCTIONS, state.authority)
            pendings = dict.fromkeys(FUNCTIONS, state.authority_pending) if state.authority_pending else {}
        return cls(station, state.authority, state.authority_pending, True, required, holders, pendings)

    # --- per function ---------------------------------------------------------------------------------------

    def may_station(self, station: str | None, function: str) -> bool:
        """Whether the robot side takes ``station``'s commands for ``function`` now."""
        holder = self.holders.get(function)
        return station == holder if holder is not None else not self.required

    def may(self, function: str) -> bool:
        """Whether the robot side takes this station's commands for ``function`` now (estop it always takes)."""
        return self.may_station(self.station, function)

    def may_drive(self, device: str, hc_arm: str | None) -> bool:
        """Whether the robot side applies this station's samples of ``device`` (the THC and RHC fly ``hc_arm``)."""
        function = input_function(device, hc_arm or "rms")
        return function is not None and self.may(function)

    def holds(self) -> tuple[str, ...]:
        """The functions this station holds."""
        return tuple(f for f in FUNCTIONS if self.holders.get(f) == self.station)

    @property
    def split(self) -> bool:
        """The functions have different holders (some may have none)."""
        return len(set(self.holders.values())) > 1

    def _asks(self, functions: tuple[str, ...]) -> list[str]:
        """Of ``functions``, those this station holds and another station asks for."""
        return [f for f in functions if self.holders.get(f) == self.station
                and (p := self.pendings.get(f)) is not None and p.station != self.station]

    def _waiting(self, functions: tuple[str, ...]) -> str | None:
        actions = {p.action for f in functions if (p := self.pendings.get(f)) is not None
                   and p.station == self.station}
        return "takeover" if "takeover" in actions else "request" if actions else None

    # --- the whole station (and the AUTH page's switches over any set of functions) ---------------------------

    @property
    def held_here(self) -> bool:
        """This station holds all four functions."""
        return self.holder is not None and self.holder == self.station

    @property
    def held_elsewhere(self) -> bool:
        """Other stations hold every function: this station's commands are refused, its inputs dropped."""
        return all(h is not None and h != self.station for h in self.holders.values())

    @property
    def asked_here(self) -> bool:
        """This station holds a function another station asks for (AUTH REQ)."""
        return bool(self._asks(FUNCTIONS))

    @property
    def waiting_here(self) -> str | None:
        """``request`` or ``takeover`` while a request of this station's is pending, else None."""
        return self._waiting(FUNCTIONS)

    @property
    def may_command(self) -> bool:
        """Whether the robot side takes this station's commands for every function now (estop it always takes)."""
        return all(self.may(f) for f in FUNCTIONS)

    @property
    def may_command_an_arm(self) -> bool:
        return any(self.may(f) for f in ARM_FUNCTIONS)

    def enabled(self, action: str, functions: tuple[str, ...] = FUNCTIONS) -> bool:
        """Whether an AUTH switch acting on ``functions`` can do anything the robot side would accept."""
        if not self.known:
            return action in ("request", "takeover")  # nothing known yet: let the robot side answer
        elsewhere = [f for f in functions if self.holders.get(f) not in (None, self.station)]
        # Another station's request already waits on a function: the robot side refuses a second one.
        free = all((p := self.pendings.get(f)) is None or p.station == self.station for f in elsewhere)
        if action == "request":
            # A request while this station's takeover waits would turn it back into a request that can lapse.
            return free and self._waiting(functions) != "takeover"
        if action == "takeover":
            return bool(elsewhere) and free
        if action == "release":
            return any(self.holders.get(f) == self.station for f in functions)
        if action in ("grant", "deny"):
            return bool(self._asks(functions))
        return False

    def switch_state(self, action: str, functions: tuple[str, ...] = FUNCTIONS) -> str:
        """``latched``, ``lit`` or ``unlit`` for an enabled AUTH switch acting on ``functions``."""
        if action == "request":
            if all(self.holders.get(f) == self.station for f in functions):
                return "latched"
            return "lit" if self._waiting(functions) == "request" else "unlit"
        if action == "takeover":
            return "lit" if self._waiting(functions) == "takeover" else "unlit"
        if action in ("grant", "deny"):
            return "lit" if self._asks(functions) else "unlit"
        return "unlit"

    def asking(self) -> str | None:
        """The station a GRANT or DENY would answer (one asking for a function this station holds), else the
        station waiting on any function."""
        asks = self._asks(FUNCTIONS)
        if asks:
            return self.pendings[asks[0]].station
        if self.pending is not None:
            return self.pending.station
        return next((p.station for f in FUNCTIONS if (p := self.pendings.get(f)) is not None), None)

    def status(self) -> str:
        """One status line (markdown): who holds authority over what, what that means here, who waits and how
        long."""
        if not self.known:
            return "unknown"
        if self.split:
            return self._split_status()
        if self.holder is None:
            text = "none · commands refused until a station holds it" if self.required \
                else "none · any station may command"
        elif self.held_here:
            text = f"`{self.holder}` (this station)"
        else:
            text = f"`{self.holder}` · **NO AUTHORITY** here: commands from `{self.station}` are refused"
        p = self.pending
        if p is not None:
            left = math.ceil(max(0.0, p.expires_in_s))
            if p.station == self.station:
                text += (f" · takeover in {left} s unless `{self.holder}` denies" if p.action == "takeover"
                         else f" · requested, waiting for `{self.holder}` ({left} s)")
            else:
                ask = "**AUTH REQ**: " if self.held_here else ""
                text += (f" · {ask}`{p.station}` takes over in {left} s unless denied" if p.action == "takeover"
                         else f" · {ask}`{p.station}` asks ({left} s)")
        return text

    def _split_status(self) -> str:
        mine = self.holds()
        parts = []
        for f in FUNCTIONS:
            h = self.holders.get(f)
            parts.append(f"{FUNCTION_LABELS[f]} " + ("**here**" if h == self.station else f"`{h}`" if h else "none"))
        text = "split: " + ", ".join(parts)
        text += f" · this station holds {', '.join(FUNCTION_LABELS[f] for f in mine)}" if mine else \
            " · **NO AUTHORITY** here" if self.held_elsewhere else ""
        for f in FUNCTIONS:
            p = self.pendings.get(f)
            if p is None:
                continue
            left = math.ceil(max(0.0, p.expires_in_s))
            what = "takes over" if p.action == "takeover" else "asks for"
            if p.station == self.station:
                text += f" · {FUNCTION_LABELS[f]}: {p.action} waiting for `{self.holders.get(f)}` ({left} s)"
            elif self.holders.get(f) == self.station:
                text += f" · **AUTH REQ**: `{p.station}` {what} {FUNCTION_LABELS[f]} ({left} s)"
        return text


def origin_of(entry: msg.CommandLogEntry) -> str:
    """Who an entry came from: a station id, :data:`ROBOT` for an authority event, or :data:`NO_STATION`."""
    if entry.station:
        return entry.station
    args = entry.args or {}
    return ROBOT if entry.verb == "authority" and "event" in args else NO_STATION


def describe(entry: msg.CommandLogEntry) -> str:
    """A command log line for one ``fts/log/cmd`` entry: verb, what it asked, and how it ended."""
    args: dict[str, Any] = dict(entry.args or {})
    if entry.verb == "authority" and "event" in args:
        return f"AUTHORITY: {args['event']}"
    if entry.verb == "voice" and isinstance(args.get("reply"), str):
        return f"VOICE \"{args.get('heard', '')}\": {args['reply']}"  # another station's spoken reply (issue 21)
    args.pop("station", None)
    head = entry.verb.upper()
    if entry.verb == "authority" and isinstance(args.get("action"), str):
        head += " " + str(args.pop("action")).upper()
    if args:
        shown = json.dumps(args, separators=(", ", ": "), sort_keys=True)
        head += " " + (shown if len(shown) <= ARGS_SHOWN else shown[:ARGS_SHOWN - 1] + "…")
    return f"{head}: " + ("ok" if entry.ok else f"REFUSED: {entry.error or 'refused'}")


def short_id(station: str | None, width: int = 7) -> str:
    """A station id as a PDP legend line shows it (upper case, cut to the face's width), or ``--``."""
    return station.upper()[:width] if station else "--"
