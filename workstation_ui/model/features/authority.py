"""Command authority on the AUTH page (seed WH-31; WH-05, SW-14: functions shared between operators at different
panels): request, take over, release, grant, deny for the whole station, a key per function (RMS, FTS L, FTS R,
CAM), and who holds what on the legends. The robot side decides; the station reads telemetry
(:class:`AuthorityView`)."""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import AUTHORITY_ACTIONS
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS as FUNCTIONS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.authority import AuthorityView, short_id
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import PanelFacts

SPLIT_LEGEND = "SPLIT"
"""``{holder}`` while the functions have different holders."""


class Authority(Feature):
    STATION_CONDITIONS = ("authority_requested",)
    ACTIONS: ClassVar[tuple[type[Action[Authority]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core

    def view(self) -> AuthorityView:
        """Who holds command authority over each function and who waits, as the latest telemetry says."""
        return self.core.authority()

    def act(self, action: str, functions: tuple[str, ...] | None = None) -> Future[msg.Reply] | None:
        """Sends the ``authority`` verb: ``request``, ``takeover``, ``release``, ``grant`` or ``deny``, over
        ``functions`` (None: the whole station, sent without ``functions``).

        Returns None (and logs why) for a request or takeover of this station's that is already waiting on every
        function named that it does not hold: sending it again would restart its timeout, so a takeover pressed
        twice would wait twice as long.
        """
        view = self.view()
        others = [view.pendings.get(f) for f in functions or FUNCTIONS if view.holders.get(f) != view.station]
        if action in ("request", "takeover") and others and all(
                p is not None and p.station == view.station and p.action == action for p in others):
            left = math.ceil(min(p.expires_in_s for p in others if p is not None))
            self.core.note(f"AUTHORITY {action.upper()}: already waiting ({left} s left)", ok=True)
            return None
        body: dict[str, object] = {"action": action}
        if functions is not None:
            body["functions"] = list(functions)
        return self.core.send("authority", body)

    def toggle(self, function: str) -> Future[msg.Reply] | None:
        """A function's key: releases the function while this station holds it, else requests it."""
        held = self.view().holders.get(function) == self.core.station_id
        return self.act("release" if held else "request", (function,))

    def legend_fields(self) -> dict[str, str]:
        view = self.view()
        fields = {"holder": SPLIT_LEGEND if view.split else short_id(view.holder), "pending": short_id(view.asking())}
        fields.update({f"holder_{f}": short_id(view.holders.get(f)) for f in FUNCTIONS})
        return fields

    def station_conditions(self) -> list[str]:
        return ["authority_requested"] if self.view().asked_here else []


class AuthoritySwitch(Action[Authority]):
    """``authority:<action>``: the whole station (all four functions); enabled when the robot side would accept
    it; REQUEST latched while this station holds every function, lit while its request waits; GRANT and DENY lit
    while another station asks for a function this station holds."""

    kind, arity = "authority", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0] in AUTHORITY_ACTIONS:
            return None
        return f"unknown authority action {args[0]!r}; actions: {', '.join(AUTHORITY_ACTIONS)}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.view().enabled(args[0])

    def state(self, args: tuple[str, ...]) -> str:
        return self.feature.view().switch_state(args[0])

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.act(args[0])


class FunctionSwitch(Action[Authority]):
    """``auth:<function>`` (rms | fts_left | fts_right | cameras): requests the function, or releases it while this
    station holds it. Latched while held here, lit while this station's request for it waits; disabled while
    another station's request for it waits (the robot side would refuse a second)."""

    kind, arity = "auth", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0] in FUNCTIONS:
            return None
        return f"unknown authority function {args[0]!r}; functions: {', '.join(FUNCTIONS)}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        view = self.feature.view()
        return view.holders.get(args[0]) == view.station or view.enabled("request", (args[0],))

    def state(self, args: tuple[str, ...]) -> str:
        return self.feature.view().switch_state("request", (args[0],))

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.toggle(args[0])


Authority.ACTIONS = (AuthoritySwitch, FunctionSwitch)
