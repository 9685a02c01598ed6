"""Caution and warning: dead-legend annunciators, master alarm, acknowledge, history (seed WH-29).

Rules:
- an annunciator is *active* while any of its conditions holds (robot-side ``cw`` ids matched by prefix,
  or a station-side condition such as stale telemetry);
- a newly active annunciator is *unacknowledged*: it lights, the master alarm lights, and a warning
  sounds the audible alarm;
- acknowledge silences and clears the master alarm; a legend stays lit while its condition lasts;
- a condition that clears before it was acknowledged keeps its legend lit until acknowledged, so a
  transient is never missed; once acknowledged and clear, the legend goes dead again.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from workstation_ui.model.panel_types import AnnunciatorDef

HISTORY_LENGTH = 500


@dataclass
class Annunciator:
    definition: AnnunciatorDef
    active: bool = False
    acknowledged: bool = True
    sources: tuple[str, ...] = ()  # the cw ids or station conditions that hold it
    details: tuple[str, ...] = ()  # the same, as the robot side's text names them where it sent one

    @property
    def lit(self) -> bool:
        return self.active or not self.acknowledged

    @property
    def state(self) -> str:
        """``dead``, ``active`` (acknowledged), ``alarm`` (active, unacknowledged), ``latched`` (cleared,
        unacknowledged)."""
        if not self.lit:
            return "dead"
        if self.acknowledged:
            return "active"
        return "alarm" if self.active else "latched"


@dataclass(frozen=True)
class HistoryEntry:
    wall_time: float
    annunciator: str
    event: str  # "on", "off", "ack"
    detail: str = ""


@dataclass
class CautionWarning:
    """The annunciator panel's logic."""

    definitions: Iterable[AnnunciatorDef]
    annunciators: dict[str, Annunciator] = field(init=False)
    history: deque[HistoryEntry] = field(init=False)

    def __post_init__(self) -> None:
        self.annunciators = {d.id: Annunciator(d) for d in self.definitions}
        self.history = deque(maxlen=HISTORY_LENGTH)

    def update(self, robot_ids: Iterable[str], station_conditions: Iterable[str], now: float,
               texts: Mapping[str, str] | None = None) -> bool:
        """Applies the current conditions; returns whether any legend or the master alarm changed.

        ``texts``: the robot side's text of each id (``PROXIMITY FTS LEFT HAND - WORKSITE``), which the history
        records instead of the id, so it names the parts. A source that joins an annunciator already active
        gets an ``on`` entry of its own: a second arm closing on structure under a lit PROXIMITY is recorded.
        """
        robot_ids = tuple(robot_ids)
        texts = texts or {}
        station = set(station_conditions)
        changed = False
        for a in self.annunciators.values():
            d = a.definition
            sources = tuple(i for i in robot_ids if any(i == p or (p.endswith("/") and i.startswith(p))
                                                        for p in d.match))
            if d.station is not None and d.station in station:
                sources += (d.station,)
            active = bool(sources)
            details = tuple(texts.get(i) or i for i in sources)
            if active and not a.active:
                a.acknowledged = False
                self.history.append(HistoryEntry(now, d.id, "on", ", ".join(details)))
                changed = True
            elif active:
                joined = [text for i, text in zip(sources, details, strict=True) if i not in a.sources]
                if joined:
                    self.history.append(HistoryEntry(now, d.id, "on", ", ".join(joined)))
            elif not active and a.active:
                self.history.append(HistoryEntry(now, d.id, "off"))
                changed = True
            if sources != a.sources:
                changed = True
            a.active, a.sources, a.details = active, sources, details
        return changed

    def acknowledge(self, now: float) -> bool:
        """Silences the alarm; returns whether anything was waiting for acknowledgement."""
        waiting = [a for a in self.annunciators.values() if not a.acknowledged]
        for a in waiting:
            a.acknowledged = True
            self.history.append(HistoryEntry(now, a.definition.id, "ack"))
        return bool(waiting)

    @property
    def master_alarm(self) -> bool:
        return any(not a.acknowledged for a in self.annunciators.values())

    @property
    def audible(self) -> bool:
        """The audible alarm sounds for unacknowledged warnings (conditions needing immediate attention)."""
        return any(not a.acknowledged and a.definition.level == "warning" for a in self.annunciators.values())
