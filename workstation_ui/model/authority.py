"""Command authority as one station sees it, and other stations' commands in its log (seed WH-31).

The robot side decides who holds authority (``fts/station/<id>/cmd/authority``; docs/bus.md, "Command authority");
the station only reads ``fts/state`` ``authority`` and ``authority_pending`` and derives what its AUTH
page and status line show. WH-31: with one station transmitting, the cooperative station must "display
them, act on them, or at least store them": :func:`describe` turns each ``fts/log/cmd`` entry into a
log line marked with the station that sent it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from server.protocol import messages as msg

ROBOT = "robot"
"""Origin of the robot side's own authority events (``verb`` ``authority`` with ``args.event``)."""
NO_STATION = "no station"
"""Origin of a command sent without ``"station"`` (a script that set no id)."""
ARGS_SHOWN = 80
"""Characters of a command's arguments a log line shows; the stored log keeps them all."""


@dataclass(frozen=True)
class AuthorityView:
    """Who holds command authority and who waits for it, from this station's point of view.

    Args:
        station: This station's id.
        holder: ``State.authority``: the holder, or None.
        pending: ``State.authority_pending``: the station waiting, or None.
        known: Whether any telemetry has arrived (before it, nothing is known and nothing is refused here).
        required: ``Info.authority.required``: with nobody holding, every command but estop is refused.
    """

    station: str
    holder: str | None = None
    pending: msg.AuthorityPending | None = None
    known: bool = False
    required: bool = False

    @classmethod
    def of(cls, station: str, state: msg.State | None, info: msg.Info | None = None) -> AuthorityView:
        required = bool(info is not None and info.authority is not None and info.authority.required)
        if state is None:
            return cls(station, required=required)
        return cls(station, state.authority, state.authority_pending, True, required)

    @property
    def held_here(self) -> bool:
        return self.holder is not None and self.holder == self.station

    @property
    def held_elsewhere(self) -> bool:
        """Another station holds authority: this station's commands are refused, its inputs dropped."""
        return self.holder is not None and self.holder != self.station

    @property
    def asked_here(self) -> bool:
        """This station holds authority and another one asks for it (AUTH REQ)."""
        return self.held_here and self.pending is not None and self.pending.station != self.station

    @property
    def waiting_here(self) -> str | None:
        """``request`` or ``takeover`` while this station's own request is pending, else None."""
        p = self.pending
        return p.action if p is not None and p.station == self.station else None

    @property
    def may_command(self) -> bool:
        """Whether the robot side takes this station's commands and inputs now (estop it always takes)."""
        return self.held_here or (self.holder is None and not self.required)

    def enabled(self, action: str) -> bool:
        """Whether an AUTH switch can do anything the robot side would accept."""
        if not self.known:
            return action in ("request", "takeover")  # nothing known yet: let the robot side answer
        if action == "request":
            # Another station's request is already waiting: the robot side refuses a second one. A request
            # while this station's takeover waits would turn it back into a request that can lapse.
            return (self.held_here or self.pending is None or self.pending.station == self.station) \
                and self.waiting_here != "takeover"
        if action == "takeover":
            return self.held_elsewhere and (self.pending is None or self.pending.station == self.station)
        if action == "release":
            return self.held_here
        if action in ("grant", "deny"):
            return self.asked_here
        return False

    def switch_state(self, action: str) -> str:
        """``latched``, ``lit`` or ``unlit`` for an enabled AUTH switch."""
        if action == "request":
            return "latched" if self.held_here else "lit" if self.waiting_here == "request" else "unlit"
        if action == "takeover":
            return "lit" if self.waiting_here == "takeover" else "unlit"
        if action in ("grant", "deny"):
            return "lit" if self.asked_here else "unlit"
        return "unlit"

    def status(self) -> str:
        """One status line (markdown): who holds authority, what that means here, who waits and how long."""
        if not self.known:
            return "unknown"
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
