"""Programmable display pushbuttons: the faces a page shows (seed WH-22).

A switch's state is derived from the feature models every time, never stored: each action kind says when
it is ``latched``, ``lit`` or ``unlit`` and when it is enabled (:class:`~workstation_ui.model.actions.Action`);
a switch whose ``enabled_if`` condition is false, or a blank position, is ``disabled``. Each key's tooltip and
its line on the HELP page come from its ``hint`` and ``seed`` in the panel file.
"""

from __future__ import annotations

from dataclasses import dataclass

from server.protocol.messages import Switch
from workstation_ui.model.actions import LiveActions
from workstation_ui.model.panel_types import COLS, NO_SEED, ROWS, Page, PanelConfig, SwitchDef

BLANK = Switch(legend=(), state="disabled")


def faces(page: Page, live: LiveActions) -> tuple[tuple[Switch, ...], ...]:
    """The 4 x 5 faces of ``page``, row 0 first."""
    fields: dict[str, str] | None = None
    if any("{" in line for sw in page.switches.values() for line in sw.legend):
        fields = live.legend_fields()  # once per page, not once per face
    return tuple(
        tuple(face(page.switches[(r, c)], live, fields) if (r, c) in page.switches else BLANK
              for c in range(COLS))
        for r in range(ROWS)
    )


def face(sw: SwitchDef, live: LiveActions, fields: dict[str, str] | None = None) -> Switch:
    return Switch(legend=live.legend(sw, fields), state=live.state(sw))


def tooltip(sw: SwitchDef | None) -> str:
    """A key's tooltip: what it does (its ``hint``) and the seed items it comes from (``seed``); a blank
    position says so."""
    if sw is None:
        return "blank"
    text = sw.hint or " ".join(sw.legend)
    if sw.seed.startswith(NO_SEED):
        return f"{text}\nSeed: none ({sw.seed[len(NO_SEED):].strip()})"
    return f"{text}\nSeed: {sw.seed}" if sw.seed else text


@dataclass(frozen=True)
class HelpLine:
    page: str
    key: str
    """``r,c`` on the matrix."""
    legend: str
    hint: str
    seed: str


def help_lines(config: PanelConfig) -> list[HelpLine]:
    """Every page's keys in matrix order (the start page first, HELP itself last), from the panel file: the
    HELP page's content, never written by hand."""
    names = sorted(config.pages, key=lambda n: (n != config.start_page, n == "HELP"))
    return [HelpLine(name, f"{sw.row},{sw.col}", " ".join(sw.legend), sw.hint, sw.seed)
            for name in names for _, sw in sorted(config.pages[name].switches.items())]
