"""Command authority on the AUTH page (seed WH-31): request, take over, release, grant, deny, and who holds it
on the legends. The robot side decides; the station reads telemetry (:class:`AuthorityView`)."""

from __future__ import annotations

import math
from concurrent.futures import Future
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import AUTHORITY_ACTIONS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.authority import AuthorityView, short_id
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import PanelFacts


class Authority(Feature):
    STATION_CONDITIONS = ("authority_requested",)
    ACTIONS: ClassVar[tuple[type[Action[Authority]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core

    def view(self) -> AuthorityView:
        """Who holds command authority and who waits, as the latest telemetry says."""
        return self.core.authority()

    def act(self, action: str) -> Future[msg.Reply] | None:
        """Sends the ``authority`` verb: ``request``, ``takeover``, ``release``, ``grant`` or ``deny``.

        Returns None (and logs why) for a request or takeover of this station's that is already waiting:
        sending it again would restart its timeout, so a takeover pressed twice would wait twice as long.
        """
        view = self.view()
        if action in ("request", "takeover") and view.waiting_here == action and view.pending is not None:
            left = math.ceil(view.pending.expires_in_s)
            self.core.note(f"AUTHORITY {action.upper()}: already waiting ({left} s left)", ok=True)
            return None
        return self.core.send("authority", {"action": action})

    def legend_fields(self) -> dict[str, str]:
        view = self.view()
        return {"holder": short_id(view.holder), "pending": short_id(view.pending.station if view.pending else None)}

    def station_conditions(self) -> list[str]:
        return ["authority_requested"] if self.view().asked_here else []


class AuthoritySwitch(Action[Authority]):
    """``authority:<action>``: enabled when the robot side would accept it; REQUEST latched while this station
    holds authority, lit while its request waits; GRANT and DENY lit while another station asks."""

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


Authority.ACTIONS = (AuthoritySwitch,)
