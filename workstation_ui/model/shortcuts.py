"""Keyboard shortcuts for the frequent actions (issue 20 item 5): each one presses a PDP action, checked and run
exactly as a key of that action is, so a shortcut can do nothing a switch could not.

The table is data (:data:`SHORTCUTS`); the view registers each with viser's command palette as a hotkey
(``server.gui.add_command``), which the page ignores while focus is in a text or number field (measured in
headless chromium: a field keeps its keys). W, A, S, D, Q, E and the arrow keys are the 3-D view's own camera
moves in viser 1.1.1, so no shortcut takes them. The HELP page and docs/panel.md list the table
(:func:`shortcut_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass

from workstation_ui.model.actions import ActionRegistry, LiveActions
from workstation_ui.model.panel_types import PanelConfigError, PanelFacts, SwitchDef, seed_problem

VIEW_KEYS = frozenset("WASDQE") | {"arrowup", "arrowdown", "arrowleft", "arrowright"}
"""Keys viser's 3-D view moves its camera with: a shortcut on one would do both."""


@dataclass(frozen=True)
class Shortcut:
    key: str
    """viser's hotkey name: an upper-case letter, a digit, or a named key (``escape``)."""
    action: str
    """What it presses, as ``panel.toml`` writes a switch's action (``page:MAIN``, ``route:primary``)."""
    label: str
    """Its name in the command palette and on the HELP page."""
    hint: str
    seed: str
    enabled_if: str | None = None
    """As a switch's: the shortcut does nothing while the condition is false."""

    @property
    def shown(self) -> str:
        """The key as the HELP page prints it."""
        return {"escape": "Esc"}.get(self.key, self.key)


SHORTCUTS: tuple[Shortcut, ...] = (
    Shortcut("escape", "estop", "E-STOP", "emergency stop: brake every joint of the RMS and the FTS", "WH-32"),
    Shortcut("F", "mode:all:hold", "HOLD ALL (freeze)",
             "every arm to hold: the nearest PDP action to a freeze (the mini-master's FREEZE is held on the master, "
             "WH-26)", "WH-22 b, WH-26"),
    Shortcut("K", "ack", "C&W ACK", "acknowledge caution and warning (silences the master alarm)", "WH-29"),
    Shortcut("1", "route:primary", "Selected camera to PRI", "show the selected camera on the primary monitor",
             "WH-18, WH-20", "camera_selected"),
    Shortcut("2", "route:secondary_1", "Selected camera to SEC 1", "show the selected camera on secondary monitor 1",
             "WH-18, WH-20", "camera_selected"),
    Shortcut("3", "route:secondary_2", "Selected camera to SEC 2", "show the selected camera on secondary monitor 2",
             "WH-18, WH-20", "camera_selected"),
    Shortcut("M", "page:MAIN", "Page MAIN", "show the MAIN page", "WH-22"),
    Shortcut("C", "page:CAMERA", "Page CAMERA", "show the CAMERA page: select, route, pan/tilt/zoom", "WH-22 a"),
    Shortcut("O", "page:MODE", "Page MODE", "show the MODE page: FTS and RMS modes", "WH-22 b"),
    Shortcut("P", "page:POS CTL", "Page POS CTL", "show the POS CTL page: hand controllers, fly-to, grippers",
             "WH-22 c"),
    Shortcut("J", "page:RMS JNT", "Page RMS JNT", "show the RMS JNT page: single-joint, direct and backup drive",
             "ES-03"),
    Shortcut("L", "page:LIGHTS", "Page LIGHTS", "show the LIGHTS page: bay floods and worksite lights", "WH-22 d"),
    Shortcut("H", "page:HELP", "Page HELP", "show the HELP page: every key and shortcut", "SW-18"),
)


class ShortcutTable:
    """The shortcuts as switches of no page, checked against the panel's action kinds at construction.

    A shortcut whose action this panel file cannot take (a page it does not have) is left out and named in
    :attr:`skipped`, so a station with a panel file of its own still starts.

    Raises:
        PanelConfigError: Naming the shortcut: an unknown action or condition, a key used twice or one the 3-D
            view moves with, a malformed seed.
    """

    def __init__(self, registry: ActionRegistry, facts: PanelFacts,
                 shortcuts: tuple[Shortcut, ...] = SHORTCUTS) -> None:
        self.shortcuts = shortcuts
        self.switches: dict[str, SwitchDef] = {}
        self.skipped: dict[str, str] = {}
        """key -> why its shortcut is left out on this panel."""
        for s in shortcuts:
            where = f"shortcut {s.shown!r} ({s.label})"
            if s.key in self.switches:
                raise PanelConfigError(f"{where}: key used twice")
            if s.key in VIEW_KEYS:
                raise PanelConfigError(f"{where}: the 3-D view moves its camera with {s.key}")
            try:
                ref = registry.parse(s.action)
            except PanelConfigError as exc:
                raise PanelConfigError(f"{where}: {exc}") from None
            if s.enabled_if is not None and s.enabled_if not in registry.conditions:
                raise PanelConfigError(f"{where}: unknown condition {s.enabled_if!r}")
            bad = seed_problem(s.seed)
            if bad:
                raise PanelConfigError(f"{where}: {bad}")
            bad = registry.check(ref, facts)
            if bad:
                self.skipped[s.key] = f"{where}: {bad}"
                continue
            self.switches[s.key] = SwitchDef(-1, -1, (s.label,), ref, s.enabled_if, s.hint, None, s.seed)

    def press(self, actions: LiveActions, key: str) -> str | None:
        """Presses ``key``'s action as a PDP key would; None if it acted, else why not."""
        sw = self.switches.get(key)
        if sw is None:
            return f"no shortcut on {key!r}"
        if sw.action.kind not in actions.actions:
            return f"shortcut {key} ({sw.legend[0]}): this station has no {sw.action.kind!r} action"
        if not actions.enabled(sw):
            return f"shortcut {key} ({sw.legend[0]}) is disabled now"
        actions.press(sw)
        return None


def shortcut_rows(shortcuts: tuple[Shortcut, ...] = SHORTCUTS) -> list[tuple[str, str, str, str]]:
    """(key, name, what it does, seed) per shortcut, for the HELP page and docs/panel.md."""
    return [(s.shown, s.label, s.hint + (" (needs a camera selected)" if s.enabled_if == "camera_selected" else ""),
             s.seed) for s in shortcuts]


def shortcut_table_markdown(shortcuts: tuple[Shortcut, ...] = SHORTCUTS) -> str:
    """The shortcut table as docs/panel.md carries it (a test holds the file to it)."""
    lines = ["| key | does | seed |", "| --- | --- | --- |"]
    lines += [f"| `{key}` | **{name}**: {hint} | {seed} |" for key, name, hint, seed in shortcut_rows(shortcuts)]
    return "\n".join(lines)
