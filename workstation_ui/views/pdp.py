"""The 4 x 5 programmable display pushbutton matrix (seed WH-22) as LED-faced switches in the browser.

viser has no grid of buttons, so each row is an HTML strip of LED faces (styled like the Litton
16 x 35 LED legends) followed by a button group of five keys. Clicking a face clicks its key; the key
rows are visually hidden but stay in the page (and in the accessibility tree). If a viser upgrade
changes its DOM, the keys simply become visible, and every switch still works.
"""

from __future__ import annotations

import html

import viser

from server.protocol.messages import Switch
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel

# Amber LED faces: (text, background, glow) per state.
_STYLE = {
    "latched": ("#ffe27a", "#4a3600", "0 0 6px #ffb000"),
    "lit": ("#ffb000", "#241a00", "none"),
    "unlit": ("#a8873a", "#0d0d0d", "none"),
    "disabled": ("#3c3628", "#080808", "none"),
}
_FACE_CSS = (
    "cursor:pointer;font:bold 11px/13px 'Liberation Mono',monospace;letter-spacing:1px;text-align:center;"
    "height:42px;display:flex;align-items:center;justify-content:center;border:2px solid #3a3a3a;"
    "border-radius:3px;user-select:none;"
    "background-image:radial-gradient(rgba(255,255,255,0.06) 1px,transparent 1px);background-size:3px 3px"
)
# Hides the key row that follows each face strip, keeping it clickable from script (see module docstring).
_HIDE_NEXT = (
    "<style>div:has(> div.fts-pdp-row) + div{position:absolute!important;width:1px;height:1px;"
    "overflow:hidden;clip-path:inset(50%);}</style>"
)


def key_label(row: int, col: int) -> str:
    return f"PDP {row},{col}"


def face_html(row: int, col: int, switch: Switch) -> str:
    fg, bg, glow = _STYLE[switch.state]
    text = "<br>".join(html.escape(line) for line in switch.legend) or "&nbsp;"
    key = key_label(row, col)
    click = f"[...document.querySelectorAll('button')].find(b=>b.textContent.trim()==='{key}')?.click()"
    return (f'<div class="fts-pdp-face" data-row="{row}" data-col="{col}" data-state="{switch.state}" '
            f'title="{key}" onclick="{click}" style="{_FACE_CSS};color:{fg};background-color:{bg};'
            f'text-shadow:{glow}">{text}</div>')


def row_html(row: int, switches: tuple[Switch, ...]) -> str:
    faces = "".join(face_html(row, c, sw) for c, sw in enumerate(switches))
    return (f'{_HIDE_NEXT}<div class="fts-pdp-row" style="display:grid;grid-template-columns:repeat({COLS},1fr);'
            f'gap:5px;padding:0 2px">{faces}</div>')


class PdpView:
    """The PDP matrix, bound to a :class:`StationModel`."""

    def __init__(self, server: viser.ViserServer, model: StationModel) -> None:
        self._model = model
        self.title = server.gui.add_markdown("")
        self.rows: list[viser.GuiHtmlHandle] = []
        self.keys: list[viser.GuiButtonGroupHandle] = []
        for r in range(ROWS):
            self.rows.append(server.gui.add_html(""))
            keys = server.gui.add_button_group("", [key_label(r, c) for c in range(COLS)])
            keys.on_click(lambda ev, r=r: self._on_key(r, ev.target.value))
            self.keys.append(keys)
        self._shown: tuple[str, tuple[tuple[Switch, ...], ...]] | None = None
        self.refresh()

    def _on_key(self, row: int, value: str) -> None:
        col = int(value.rsplit(",", 1)[1])
        # The model re-checks disabled switches when the press runs: a click that reaches the server
        # for a disabled switch does nothing.
        self._model.post(lambda: self._model.press(row, col))

    def refresh(self) -> None:
        faces = self._model.panel_state().switches
        shown = (self._model.page, faces)
        if shown == self._shown:
            return
        self._shown = shown
        self.title.content = f"**PDP** &nbsp; page `{self._model.page}`"
        for r, handle in enumerate(self.rows):
            content = row_html(r, faces[r])
            if handle.content != content:
                handle.content = content
