"""Programmable display pushbuttons: the faces a page shows (seed WH-22).

A switch's state is derived from the feature models every time, never stored: each action kind says when
it is ``latched``, ``lit`` or ``unlit`` and when it is enabled (:class:`~workstation_ui.model.actions.Action`);
a switch whose ``enabled_if`` condition is false, or a blank position, is ``disabled``.
"""

from __future__ import annotations

from server.protocol.messages import Switch
from workstation_ui.model.actions import LiveActions
from workstation_ui.model.panel_types import COLS, ROWS, Page, SwitchDef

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
