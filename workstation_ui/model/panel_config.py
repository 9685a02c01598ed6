"""The panel definition (``panel.toml``): PDP pages, camera labels, monitors, backup switches, annunciators.

Everything an operator sees on the panel is data, so a new function is a new line in the file and no
view code changes (seed WH-22). The loader validates the whole file and names the first problem; what an
action's arguments may be is the action's own check (:mod:`workstation_ui.model.actions`), found in the
registry the feature models are assembled into.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from server.protocol.vocabulary import MONITORS
from workstation_ui.model.actions import ActionRegistry
from workstation_ui.model.panel_types import (
    COLS,
    MAX_LEGEND_CHARS,
    MAX_LEGEND_LINES,
    ROWS,
    AnnunciatorDef,
    BackupSwitchDef,
    Page,
    PanelConfig,
    PanelConfigError,
    PanelFacts,
    SwitchDef,
    seed_problem,
)
from workstation_ui.model.registry import REGISTRY

DEFAULT_PATH = Path(__file__).with_name("panel.toml")


def load_panel_config(path: Path | str = DEFAULT_PATH, registry: ActionRegistry = REGISTRY) -> PanelConfig:
    """Reads and validates a panel definition.

    Raises:
        PanelConfigError: Naming where the definition is wrong.
    """
    with open(path, "rb") as f:
        return parse_panel_config(tomllib.load(f), registry)


def parse_panel_config(data: dict[str, Any], registry: ActionRegistry = REGISTRY) -> PanelConfig:
    """Validates a panel definition against ``registry``'s action kinds and conditions.

    Raises:
        PanelConfigError: Naming where the definition is wrong.
    """
    labels = {str(k): str(v) for k, v in data.get("camera_labels", {}).items()}
    facts = PanelFacts(labels, tuple(str(p["name"]) for p in data.get("pages", [])))
    pages: dict[str, Page] = {}
    for page_data in data.get("pages", []):
        name = str(page_data["name"])
        if name in pages:
            raise PanelConfigError(f"page {name!r} is defined twice")
        pages[name] = Page(name, _parse_switches(name, page_data.get("switches", []), facts, registry))
    if not pages:
        raise PanelConfigError("the panel has no pages")
    start = str(data.get("start_page", next(iter(pages))))
    if start not in pages:
        raise PanelConfigError(f"start_page {start!r} is not a page")
    monitors = {m: data.get("monitors", {}).get(m) for m in MONITORS}
    for m, cam in monitors.items():
        if cam is not None and cam not in labels:
            raise PanelConfigError(f"monitor {m}: unknown camera {cam!r}")
    unknown = set(data.get("monitors", {})) - set(MONITORS)
    if unknown:
        raise PanelConfigError(f"unknown monitor(s) {sorted(unknown)}; monitors are {', '.join(MONITORS)}")
    backups = tuple(BackupSwitchDef(str(b["name"]), str(b["legend"]), str(b.get("hint", "")), str(b.get("seed", "")))
                    for b in data.get("backup_switches", []))
    for b in backups:
        bad = seed_problem(b.seed) if b.seed else None
        if bad:
            raise PanelConfigError(f"backup switch {b.name!r}: {bad}")
    annunciators = tuple(
        AnnunciatorDef(str(a["id"]), str(a["legend"]), str(a["level"]), tuple(a.get("match", [])), a.get("station"))
        for a in data.get("annunciators", [])
    )
    for a in annunciators:
        if a.level not in ("caution", "warning"):
            raise PanelConfigError(f"annunciator {a.id!r}: level must be caution or warning, not {a.level!r}")
        if a.station is not None and a.station not in registry.station_conditions:
            raise PanelConfigError(f"annunciator {a.id!r}: unknown station condition {a.station!r}; known: "
                                   f"{', '.join(registry.station_conditions)}")
    procedure_labels: dict[str, tuple[str, ...]] = {}
    for name, lines in data.get("procedure_labels", {}).items():
        legend = tuple(str(line) for line in lines) if isinstance(lines, list) else (str(lines),)
        if not 1 <= len(legend) <= MAX_LEGEND_LINES or any(len(line) > MAX_LEGEND_CHARS for line in legend):
            raise PanelConfigError(f"procedure_labels.{name}: 1 to {MAX_LEGEND_LINES} lines of at most "
                                   f"{MAX_LEGEND_CHARS} characters, got {list(legend)}")
        procedure_labels[str(name)] = legend
    return PanelConfig(start, pages, labels, monitors, backups, annunciators, procedure_labels)


def _parse_switches(page: str, items: list[dict[str, Any]], facts: PanelFacts,
                    registry: ActionRegistry) -> dict[tuple[int, int], SwitchDef]:
    out: dict[tuple[int, int], SwitchDef] = {}
    for item in items:
        row, col = int(item["row"]), int(item["col"])
        where = f"page {page!r} switch {row},{col}"
        if not (0 <= row < ROWS and 0 <= col < COLS):
            raise PanelConfigError(f"{where}: outside the {ROWS} x {COLS} matrix")
        if (row, col) in out:
            raise PanelConfigError(f"{where}: position used twice")
        legend = tuple(str(line) for line in item["legend"])
        if not 1 <= len(legend) <= MAX_LEGEND_LINES:
            raise PanelConfigError(f"{where}: a legend has 1 to {MAX_LEGEND_LINES} lines")
        for line in legend:
            if "{" not in line and len(line) > MAX_LEGEND_CHARS:
                raise PanelConfigError(f"{where}: legend line {line!r} is longer than {MAX_LEGEND_CHARS} characters")
        try:
            action = registry.parse(str(item["action"]))
        except PanelConfigError as exc:
            raise PanelConfigError(f"{where}: {exc}") from None
        bad = registry.check(action, facts)
        if bad:
            raise PanelConfigError(f"{where}: {bad}")
        cond = item.get("enabled_if")
        if cond is not None and cond not in registry.conditions:
            raise PanelConfigError(f"{where}: unknown condition {cond!r}; known: {', '.join(registry.conditions)}")
        goto = item.get("goto")
        if goto is not None and str(goto) not in facts.pages:
            raise PanelConfigError(f"{where}: goto: no page {goto!r}")
        seed = str(item.get("seed", ""))
        bad = seed_problem(seed) if seed else None
        if bad:
            raise PanelConfigError(f"{where}: {bad}")
        out[(row, col)] = SwitchDef(row, col, legend, action, cond, str(item.get("hint", "")),
                                    None if goto is None else str(goto), seed)
    return out
