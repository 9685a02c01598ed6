"""Caution and warning: dead-legend annunciators, master alarm, acknowledge, history (seed WH-29).

Rules:
- an annunciator is *active* while any of its conditions holds (robot-side ``cw`` ids matched by prefix,
  or a station-side condition such as stale telemetry);
- a newly active annunciator is *unacknowledged*: it lights, the master alarm lights, and a warning
  sounds the audible alarm;
- acknowledge silences and clears the master alarm; a legend stays lit while its condition lasts;
- a condition that clears before it was acknowledged keeps its legend lit until acknowledged, so a
  transient is never missed; once acknowledged and clear, the legend goes dead again;
- the annunciators in :data:`DEBOUNCE` (the staleness and feed checks and RATE LIMIT, which blink for a tenth
  of a second on a loaded machine: issue 20's walk-through) take a source only once it has held for a minimum
  time, and let it go only once it has been clear for a while (hysteresis); a shorter blip never reaches the
  panel. Debounced here, on the station, for robot-side ids too: the robot side keeps reporting what holds
  each tick (recordings and scripts see the raw conditions), and the operator's panel decides what is worth
  an alarm;
- the master alarm names what tripped it (:attr:`CautionWarning.master_alarm_reason`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from workstation_ui.model.panel_types import AnnunciatorDef

HISTORY_LENGTH = 500


@dataclass(frozen=True)
class Debounce:
    on_s: float
    """A source must hold this long, continuously, before the annunciator takes it."""
    off_s: float
    """A source taken is let go only after it has been clear this long."""


BLIP = Debounce(on_s=0.5, off_s=1.0)
"""Assumption: a condition of half a second is one the operator should know of, a shorter one is the loaded
machine's scheduling; one second clear keeps a flapping condition one event."""
DEBOUNCE: dict[str, Debounce] = {"link": BLIP, "input": BLIP, "camera": BLIP, "rate_limit": BLIP}
"""Annunciators (panel.toml ids) whose sources are debounced: TLM STALE, INPUT STALE, CAMERA FEED, RATE LIMIT.
Warnings that need the operator now (E-STOP, CONTACT, CLEARANCE) are not: they alarm on the first report."""


@dataclass
class Annunciator:
    definition: AnnunciatorDef
    active: bool = False
    acknowledged: bool = True
    sources: tuple[str, ...] = ()  # the cw ids or station conditions that hold it
    details: tuple[str, ...] = ()  # the same, as the robot side's text names them where it sent one
    tripped_at: float | None = None
    """When it last went from acknowledged to waiting for acknowledgement (orders the master alarm's reason)."""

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
    debounce: Mapping[str, Debounce] = field(default_factory=lambda: dict(DEBOUNCE))
    annunciators: dict[str, Annunciator] = field(init=False)
    history: deque[HistoryEntry] = field(init=False)
    _seen: dict[tuple[str, str], list[float | bool]] = field(init=False)
    """(annunciator, source) -> [onset, last seen, taken] of the debounced sources."""

    def __post_init__(self) -> None:
        self.annunciators = {d.id: Annunciator(d) for d in self.definitions}
        self.history = deque(maxlen=HISTORY_LENGTH)
        self._seen = {}

    def _debounced(self, ann: str, raw: tuple[str, ...], now: float, rule: Debounce) -> tuple[str, ...]:
        """The sources of ``ann`` that count now: held ``rule.on_s`` or more, or taken and clear less than
        ``rule.off_s``; a blip shorter than ``on_s`` is forgotten when it clears."""
        out = []
        for source in raw:
            seen = self._seen.setdefault((ann, source), [now, now, False])
            seen[1] = now
            if not seen[2] and now - float(seen[0]) >= rule.on_s:
                seen[2] = True
            if seen[2]:
                out.append(source)
        for key, (_, last, taken) in list(self._seen.items()):
            if key[0] != ann or key[1] in raw:
                continue
            if taken and now - float(last) < rule.off_s:
                out.append(key[1])
            else:
                del self._seen[key]
        return tuple(out)

    def pending(self) -> dict[str, tuple[str, ...]]:
        """Debounced sources seen but not yet held long enough, by annunciator (shown on no legend)."""
        out: dict[str, tuple[str, ...]] = {}
        for (ann, source), (_, _, taken) in self._seen.items():
            if not taken:
                out[ann] = (*out.get(ann, ()), source)
        return out

    def update(self, robot_ids: Iterable[str], station_conditions: Iterable[str], now: float,
               texts: Mapping[str, str] | None = None, mono: float | None = None) -> bool:
        """Applies the current conditions; returns whether any legend or the master alarm changed.

        ``texts``: the robot side's text of each id (``PROXIMITY FTS LEFT HAND - WORKSITE``), which the history
        records instead of the id, so it names the parts. A source that joins an annunciator already active
        gets an ``on`` entry of its own: a second arm closing on structure under a lit PROXIMITY is recorded.
        ``mono``: a monotonic time for the debounce (the wall clock may step); ``now`` serves when not given.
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
            rule = self.debounce.get(d.id)
            if rule is not None:
                sources = self._debounced(d.id, sources, now if mono is None else mono, rule)
            active = bool(sources)
            details = tuple(texts.get(i) or i for i in sources)
            if active and not a.active:
                if a.acknowledged:
                    a.tripped_at = now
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
    def master_alarm_reason(self) -> str:
        """The legends waiting for acknowledgement, the first to trip first (``TLM STALE · RATE LIMIT``); empty
        with no master alarm. Shown beside it, so the operator knows which annunciator to look at."""
        waiting = sorted((a for a in self.annunciators.values() if not a.acknowledged),
                         key=lambda a: a.tripped_at if a.tripped_at is not None else float("inf"))
        return " · ".join(a.definition.legend for a in waiting)

    @property
    def audible(self) -> bool:
        """The audible alarm sounds for unacknowledged warnings (conditions needing immediate attention)."""
        return any(not a.acknowledged and a.definition.level == "warning" for a in self.annunciators.values())
