"""The panel's shared types, at the bottom of the model's layers: the switch matrix, what a switch is, the
panel definition, and the error a bad definition raises.

Everything above (the action protocol, the feature models, the ``panel.toml`` parser, the PDP faces, the
station) imports these; this module imports nothing of the workstation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

ROWS, COLS = 4, 5
"""The Litton switch matrix: 4 x 5 programmable display pushbuttons (seed WH-22, L1966)."""
MAX_LEGEND_LINES = 3
MAX_LEGEND_CHARS = 7  # a 16 x 35 LED face holds about 7 characters of a 5-dot-wide font per line


class PanelConfigError(ValueError):
    """The panel definition is inconsistent; the message names the page, switch and problem."""


@dataclass(frozen=True)
class ActionRef:
    """What a switch does, as the panel file writes it (``kind:arg:arg``); the kind's
    :class:`~workstation_ui.model.actions.Action` says what that means."""

    kind: str
    args: tuple[str, ...] = ()

    def __str__(self) -> str:
        return ":".join((self.kind, *self.args))


@dataclass(frozen=True)
class SwitchDef:
    row: int
    col: int
    legend: tuple[str, ...]
    action: ActionRef
    enabled_if: str | None = None
    hint: str = ""
    goto: str | None = None
    """A page to show after the action, so a mode switch can lead to the page that works the mode."""


@dataclass(frozen=True)
class Page:
    name: str
    switches: dict[tuple[int, int], SwitchDef]


@dataclass(frozen=True)
class BackupSwitchDef:
    name: str
    legend: str


@dataclass(frozen=True)
class AnnunciatorDef:
    id: str
    legend: str
    level: str
    match: tuple[str, ...] = ()
    station: str | None = None


@dataclass(frozen=True)
class PanelFacts:
    """What a load-time action check may look at besides its own arguments: the rest of the panel file."""

    camera_labels: dict[str, str]
    pages: tuple[str, ...]


@dataclass(frozen=True)
class PanelConfig:
    start_page: str
    pages: dict[str, Page]
    camera_labels: dict[str, str]
    monitors: dict[str, str | None]
    backup_switches: tuple[BackupSwitchDef, ...]
    annunciators: tuple[AnnunciatorDef, ...]
    procedure_labels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Legends of the PROC page's procedure switches by procedure name; others are made from the name."""
