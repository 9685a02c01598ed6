"""The panel definition (``panel.toml``): PDP pages, camera labels, monitors, backup switches, annunciators.

Everything an operator sees on the panel is data, so a new function is a new line in the file and no
view code changes (seed WH-22). The loader validates the whole file and names the first problem.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from server.protocol.messages import ARMS, FTS_MODES, MONITORS, RMS_MODES
from workstation_ui.model.hand_controllers import FTS_ARMS, RMS_JOINTS
from workstation_ui.model.procedures import PROC_ACTIONS

ROWS, COLS = 4, 5
"""The Litton switch matrix: 4 x 5 programmable display pushbuttons (seed WH-22, L1966)."""
MAX_LEGEND_LINES = 3
MAX_LEGEND_CHARS = 7  # a 16 x 35 LED face holds about 7 characters of a 5-dot-wide font per line

DEFAULT_PATH = Path(__file__).with_name("panel.toml")

ACTION_ARITY = {"page": 1, "camera": 1, "route": 1, "ptz": 2, "mode": 2, "frame": 1, "rate": 1, "light": 1,
                "ack": 0, "estop": 0, "hc": 1, "grip": 2, "joint": 1, "drive": 1, "flyto": 0, "authority": 1,
                "link_delay": 1, "link_jitter": 1, "toggle": 1, "proc_select": 1, "proc": 1}
CONDITIONS = ("camera_selected", "ptz")
STATION_CONDITIONS = ("telemetry_stale", "camera_feed_lost", "authority_requested")
"""Conditions only the station can see, which an annunciator may name as ``station``."""
AUTHORITY_ACTIONS = ("request", "release", "grant", "deny", "takeover")
"""``authority:`` arguments: the ``authority`` verb's actions (messages.AuthorityCommand; docs/bus.md)."""
FRAMES = ("body", "tool", "camera")
RATE_SCALES = ("coarse", "vernier")
PTZ_AXES = ("pan", "tilt", "fovy")
GRIPS = ("open", "close")
DRIVES = {"+": 1, "-": -1, "0": 0}
"""``drive:`` arguments and the direction each commands."""
TOGGLES = {"predict": "PREDICT", "filter": "FILTER", "rate_limit": "RATE LIM"}
"""``toggle:`` arguments (the station's local delay compensations, seed MS-06, MS-07) and their names."""
MAX_LOOP_DELAY_S = 20.0
MAX_JITTER_S = 2.0
"""The robot side's link limits (docs/bus.md, "The link": each delay 0..10 s, jitter 0..2 s), so no panel
file can wire a preset the robot side must refuse."""


class PanelConfigError(ValueError):
    """The panel definition is inconsistent; the message names the page, switch and problem."""


@dataclass(frozen=True)
class Action:
    """What a switch does, parsed from ``kind:arg:arg``."""

    kind: str
    args: tuple[str, ...] = ()

    @classmethod
    def parse(cls, text: str) -> Action:
        kind, *args = text.split(":")
        if kind not in ACTION_ARITY:
            raise PanelConfigError(f"unknown action {kind!r} in {text!r}; known: {', '.join(ACTION_ARITY)}")
        if len(args) != ACTION_ARITY[kind]:
            raise PanelConfigError(f"action {text!r} takes {ACTION_ARITY[kind]} argument(s)")
        return cls(kind, tuple(args))

    def __str__(self) -> str:
        return ":".join((self.kind, *self.args))


@dataclass(frozen=True)
class SwitchDef:
    row: int
    col: int
    legend: tuple[str, ...]
    action: Action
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
class PanelConfig:
    start_page: str
    pages: dict[str, Page]
    camera_labels: dict[str, str]
    monitors: dict[str, str | None]
    backup_switches: tuple[BackupSwitchDef, ...]
    annunciators: tuple[AnnunciatorDef, ...]
    procedure_labels: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Legends of the PROC page's procedure switches by procedure name; others are made from the name."""


def load_panel_config(path: Path | str = DEFAULT_PATH) -> PanelConfig:
    """Reads and validates a panel definition.

    Raises:
        PanelConfigError: Naming where the definition is wrong.
    """
    with open(path, "rb") as f:
        return parse_panel_config(tomllib.load(f))


def parse_panel_config(data: dict[str, Any]) -> PanelConfig:
    labels = {str(k): str(v) for k, v in data.get("camera_labels", {}).items()}
    pages: dict[str, Page] = {}
    for page_data in data.get("pages", []):
        name = str(page_data["name"])
        if name in pages:
            raise PanelConfigError(f"page {name!r} is defined twice")
        pages[name] = Page(name, _parse_switches(name, page_data.get("switches", []), labels))
    if not pages:
        raise PanelConfigError("the panel has no pages")
    start = str(data.get("start_page", next(iter(pages))))
    if start not in pages:
        raise PanelConfigError(f"start_page {start!r} is not a page")
    for page in pages.values():
        for sw in page.switches.values():
            if sw.action.kind == "page" and sw.action.args[0] not in pages:
                raise PanelConfigError(f"page {page.name!r} switch {sw.row},{sw.col}: no page {sw.action.args[0]!r}")
            if sw.goto is not None and sw.goto not in pages:
                raise PanelConfigError(f"page {page.name!r} switch {sw.row},{sw.col}: goto: no page {sw.goto!r}")
    monitors = {m: data.get("monitors", {}).get(m) for m in MONITORS}
    for m, cam in monitors.items():
        if cam is not None and cam not in labels:
            raise PanelConfigError(f"monitor {m}: unknown camera {cam!r}")
    unknown = set(data.get("monitors", {})) - set(MONITORS)
    if unknown:
        raise PanelConfigError(f"unknown monitor(s) {sorted(unknown)}; monitors are {', '.join(MONITORS)}")
    backups = tuple(BackupSwitchDef(str(b["name"]), str(b["legend"])) for b in data.get("backup_switches", []))
    annunciators = tuple(
        AnnunciatorDef(str(a["id"]), str(a["legend"]), str(a["level"]), tuple(a.get("match", [])), a.get("station"))
        for a in data.get("annunciators", [])
    )
    for a in annunciators:
        if a.level not in ("caution", "warning"):
            raise PanelConfigError(f"annunciator {a.id!r}: level must be caution or warning, not {a.level!r}")
        if a.station is not None and a.station not in STATION_CONDITIONS:
            raise PanelConfigError(f"annunciator {a.id!r}: unknown station condition {a.station!r}; known: "
                                   f"{', '.join(STATION_CONDITIONS)}")
    procedure_labels: dict[str, tuple[str, ...]] = {}
    for name, lines in data.get("procedure_labels", {}).items():
        legend = tuple(str(line) for line in lines) if isinstance(lines, list) else (str(lines),)
        if not 1 <= len(legend) <= MAX_LEGEND_LINES or any(len(line) > MAX_LEGEND_CHARS for line in legend):
            raise PanelConfigError(f"procedure_labels.{name}: 1 to {MAX_LEGEND_LINES} lines of at most "
                                   f"{MAX_LEGEND_CHARS} characters, got {list(legend)}")
        procedure_labels[str(name)] = legend
    return PanelConfig(start, pages, labels, monitors, backups, annunciators, procedure_labels)


def _parse_switches(page: str, items: list[dict[str, Any]], labels: dict[str, str]) -> dict[tuple[int, int], SwitchDef]:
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
            action = Action.parse(str(item["action"]))
        except PanelConfigError as exc:
            raise PanelConfigError(f"{where}: {exc}") from None
        _check_action(where, action, labels)
        cond = item.get("enabled_if")
        if cond is not None and cond not in CONDITIONS:
            raise PanelConfigError(f"{where}: unknown condition {cond!r}; known: {', '.join(CONDITIONS)}")
        goto = item.get("goto")
        out[(row, col)] = SwitchDef(row, col, legend, action, cond, str(item.get("hint", "")),
                                    None if goto is None else str(goto))
    return out


def _check_action(where: str, action: Action, labels: dict[str, str]) -> None:
    kind, args = action.kind, action.args
    bad = None
    if kind == "camera" and args[0] not in labels:
        bad = f"unknown camera {args[0]!r} (add it to [camera_labels])"
    elif kind == "route" and args[0] not in MONITORS:
        bad = f"unknown monitor {args[0]!r}"
    elif kind == "ptz":
        if args[0] not in PTZ_AXES:
            bad = f"unknown PTZ axis {args[0]!r}"
        else:
            try:
                float(args[1])
            except ValueError:
                bad = f"PTZ step {args[1]!r} is not a number"
    elif kind == "mode":
        arm, mode = args
        if arm != "all" and arm not in ARMS:
            bad = f"unknown arm {arm!r}"
        elif mode not in (RMS_MODES if arm == "rms" else FTS_MODES if arm != "all" else ("hold",)):
            bad = f"unknown mode {mode!r} for {arm}"
    elif kind == "frame" and args[0] not in FRAMES:
        bad = f"unknown frame {args[0]!r}"
    elif kind == "rate" and args[0] not in RATE_SCALES:
        bad = f"unknown rate scale {args[0]!r}"
    elif kind == "hc" and args[0] not in ARMS:
        bad = f"unknown arm {args[0]!r}; the hand controllers fly {', '.join(ARMS)}"
    elif kind == "grip":
        if args[0] not in FTS_ARMS:
            bad = f"unknown gripper arm {args[0]!r}; grippers: {', '.join(FTS_ARMS)}"
        elif args[1] not in GRIPS:
            bad = f"grip {args[1]!r} must be open or close"
    elif kind == "joint" and args[0] not in RMS_JOINTS:
        bad = f"unknown RMS joint {args[0]!r}; joints: {', '.join(RMS_JOINTS)}"
    elif kind == "drive" and args[0] not in DRIVES:
        bad = f"drive {args[0]!r} must be +, - or 0"
    elif kind == "authority" and args[0] not in AUTHORITY_ACTIONS:
        bad = f"unknown authority action {args[0]!r}; actions: {', '.join(AUTHORITY_ACTIONS)}"
    elif kind in ("link_delay", "link_jitter"):
        top = MAX_LOOP_DELAY_S if kind == "link_delay" else MAX_JITTER_S
        try:
            value = float(args[0])
        except ValueError:
            value = math.nan
        if not 0.0 <= value <= top:  # NaN fails too
            bad = f"{kind} {args[0]!r} must be a number of seconds in [0, {top:g}]"
    elif kind == "toggle" and args[0] not in TOGGLES:
        bad = f"unknown switch {args[0]!r}; switches: {', '.join(TOGGLES)}"
    elif kind == "proc_select" and not (args[0].isdigit() and int(args[0]) < ROWS * COLS):
        bad = f"proc_select {args[0]!r} must be a procedure slot 0..{ROWS * COLS - 1}"
    elif kind == "proc" and args[0] not in PROC_ACTIONS:
        bad = f"unknown procedure action {args[0]!r}; actions: {', '.join(PROC_ACTIONS)}"
    if bad:
        raise PanelConfigError(f"{where}: {bad}")
