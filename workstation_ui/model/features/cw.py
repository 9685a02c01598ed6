"""Caution and warning on the panel (seed WH-29): the annunciators' logic (:mod:`workstation_ui.model.cw`)
fed by telemetry's ``cw`` and the station's own conditions, and the ACK switch."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
from typing import ClassVar

from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.cw import Annunciator, CautionWarning, HistoryEntry
from workstation_ui.model.panel_types import AnnunciatorDef


class CautionAndWarning(Feature):
    """The annunciator panel as this station shows it.

    Args:
        core: The station's shared core.
        annunciators: The panel file's annunciators.
        station_conditions: The station-only conditions holding now (every feature's); asked on each update.
    """

    STATION_CONDITIONS = ("telemetry_stale",)
    ACTIONS: ClassVar[tuple[type[Action[CautionAndWarning]], ...]]

    def __init__(self, core: StationCore, annunciators: Iterable[AnnunciatorDef],
                 station_conditions: Callable[[], Iterable[str]]) -> None:
        self.core = core
        self._logic = CautionWarning(annunciators)
        self._station_conditions = station_conditions
        self.annunciators: dict[str, Annunciator] = self._logic.annunciators
        self.history: deque[HistoryEntry] = self._logic.history

    @property
    def master_alarm(self) -> bool:
        return self._logic.master_alarm

    @property
    def audible(self) -> bool:
        return self._logic.audible

    @property
    def master_alarm_reason(self) -> str:
        """Which legends tripped the master alarm (``TLM STALE``), empty without one."""
        return self._logic.master_alarm_reason

    def ack_button(self) -> tuple[str, bool]:
        """The C&W ACK button's (colour, disabled): amber and pressable only while something waits for
        acknowledgement; grey and disabled otherwise (issue 20: it was bright orange with nothing to ACK)."""
        return ("yellow", False) if self.master_alarm else ("gray", True)

    def update(self) -> None:
        """Re-evaluates caution and warning from the latest telemetry and the station's own checks."""
        state = self.core.state
        cw = state.cw if state else ()
        texts = {a.id: a.text for a in cw}
        if self._logic.update([a.id for a in cw], self._station_conditions(), self.core.wall_clock(), texts,
                              mono=self.core.clock()):
            self.core.bump()

    def acknowledge(self) -> None:
        """Silences the master alarm; active legends stay lit."""
        if self._logic.acknowledge(self.core.wall_clock()):
            self.core.bump()

    def station_conditions(self) -> list[str]:
        # Stale telemetry is the core's; C&W raises it since no other feature owns the telemetry link.
        return ["telemetry_stale"] if self.core.state is not None and not self.core.link_ok() else []


class Acknowledge(Action[CautionAndWarning]):
    """``ack``: lit while an alarm waits for acknowledgement."""

    kind, arity = "ack", 0

    def state(self, args: tuple[str, ...]) -> str:
        return "lit" if self.feature.master_alarm else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.acknowledge()


CautionAndWarning.ACTIONS = (Acknowledge,)
