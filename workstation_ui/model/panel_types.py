"""The panel's shared types, at the bottom of the model's layers: the switch matrix, what a switch is, the
panel definition, and the error a bad definition raises.

Everything above (the action protocol, the feature models, the ``panel.toml`` parser, the PDP faces, the
station) imports these; this module imports nothing of the workstation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

ROWS, COLS = 4, 5
"""The Litton switch matrix: 4 x 5 programmable display pushbuttons (seed WH-22, L1966)."""
MAX_LEGEND_LINES = 3
MAX_LEGEND_CHARS = 7  # a 16 x 35 LED face holds about 7 characters of a 5-dot-wide font per line


class PanelConfigError(ValueError):
    """The panel definition is inconsistent; the message names the page, switch and problem."""


SEED_ID = re.compile(r"[A-Z]{2}-\d{2}(?: [a-z])?")
"""One seed digest item as ``seed`` fields cite it: ``WH-22``, or one of its lettered parts, ``WH-22 a``."""
NO_SEED = "none:"
"""A ``seed`` field that starts so says why the switch has no seed item (a function of ours)."""


def seed_problem(seed: str) -> str | None:
    """Why a ``seed`` field is malformed, or None: comma-separated IDs (:data:`SEED_ID`) or ``none: <why>``."""
    if seed.startswith(NO_SEED):
        return None if seed[len(NO_SEED):].strip() else "'none:' needs a reason after it"
    bad = [part for part in seed_ids(seed) if not SEED_ID.fullmatch(part)]
    if not seed_ids(seed) or bad:
        return (f"seed {seed!r}: comma-separated digest IDs like 'WH-22' or 'WH-22 a', or 'none: <why>'"
                + (f"; not an ID: {bad}" if bad else ""))
    return None


def seed_ids(seed: str) -> tuple[str, ...]:
    """The IDs a ``seed`` field cites (none for ``none: ...``)."""
    if seed.startswith(NO_SEED):
        return ()
    return tuple(part.strip() for part in seed.split(",") if part.strip())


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
    seed: str = ""
    """The seed digest's item IDs the switch comes from (``WH-22 a, MS-07``), or ``none: <why>``; with ``hint``
    it is the face's tooltip and the HELP page's line."""


@dataclass(frozen=True)
class Page:
    name: str
    switches: dict[tuple[int, int], SwitchDef]


@dataclass(frozen=True)
class BackupSwitchDef:
    name: str
    legend: str
    hint: str = ""
    seed: str = ""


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
