"""The PDP's own switches: the page shown, and E-STOP and RESET (every page may carry an E-STOP)."""

from __future__ import annotations

from concurrent.futures import Future
from typing import ClassVar

from server.protocol import messages as msg
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.rms import RmsDrive
from workstation_ui.model.panel_types import PanelFacts


class Pages(Feature):
    """The page the PDP shows, and the emergency stop.

    Args:
        core: The station's shared core.
        start_page: The page shown first.
        arms: E-STOP lets go of the hand controllers at once.
        rms: E-STOP stops the joint drive at once.
    """

    ACTIONS: ClassVar[tuple[type[Action[Pages]], ...]]

    def __init__(self, core: StationCore, start_page: str, arms: Arms, rms: RmsDrive) -> None:
        self.core = core
        self.page = start_page
        self._arms = arms
        self._rms = rms

    def press_estop(self) -> Future[msg.Reply]:
        # Stop this station's own rate inputs at once, not one telemetry sample later.
        self._rms.stop()
        self._arms.gizmo.release()
        return self.core.send("estop", {})

    def press_reset(self) -> Future[msg.Reply]:
        return self.core.send("reset", {})


class ShowPage(Action[Pages]):
    """``page:<name>``: shows another page."""

    kind, arity = "page", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in facts.pages else f"no page {args[0]!r}"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.page = args[0]


class EmergencyStop(Action[Pages]):
    """``estop``: brakes every joint of the RMS and the FTS (any station, any mode)."""

    kind, arity = "estop", 0

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.press_estop()


Pages.ACTIONS = (ShowPage, EmergencyStop)
