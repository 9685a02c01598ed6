"""The 4 x 5 programmable display pushbutton matrix (seed WH-22) as LED-faced switches in the browser.

viser has no grid of buttons, so each row is an HTML strip of LED faces (styled like the Litton
16 x 35 LED legends) followed by a button group of five keys. Clicking a face clicks its key; the key
rows are visually hidden but stay in the page (and in the accessibility tree). If a viser upgrade
changes its DOM, the keys simply become visible, and every switch still works.

Each face's tooltip is its switch's ``hint`` and ``seed`` from the panel file; latched, lit, unlit and disabled
faces differ in colour, border and opacity, so the state reads at a glance. While the HELP page is up, every page's
keys and the keyboard shortcuts are listed under the matrix, generated from the panel file and the shortcut table.
"""

from __future__ import annotations

import html
from dataclasses import dataclass
from functools import cache

import viser

from server.protocol.messages import Switch
from workstation_ui.model.panel_types import COLS, ROWS, SwitchDef
from workstation_ui.model.pdp import help_lines, tooltip
from workstation_ui.model.shortcuts import shortcut_rows
from workstation_ui.model.station import StationModel

HELP_PAGE = "HELP"


@dataclass(frozen=True)
class FaceStyle:
    text: str
    background: str
    border: str
    glow: str = "none"
    opacity: float = 1.0
    cursor: str = "pointer"


# Amber LED faces. Lit and unlit differ in legend, face and border colour; disabled faces are dark, dashed and
# faded, so each state reads at a glance (the walk-through of issue 20 could not tell them apart).
STYLES = {
    "latched": FaceStyle("#fff1a8", "#5c4300", "2px solid #ffc640", "0 0 6px #ffb000"),
    "lit": FaceStyle("#ffb000", "#2e2100", "2px solid #a87400"),
    "unlit": FaceStyle("#a8906a", "#121212", "2px solid #484848"),
    "disabled": FaceStyle("#4a4436", "#060606", "2px dashed #2a2a2a", opacity=0.45, cursor="not-allowed"),
}
_FACE_CSS = (
    "font:bold 11px/13px 'Liberation Mono',monospace;letter-spacing:1px;text-align:center;"
    "height:42px;display:flex;align-items:center;justify-content:center;"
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


def face_html(row: int, col: int, switch: Switch, definition: SwitchDef | None = None) -> str:
    """One LED face; ``definition`` (the panel file's switch, None for a blank) gives its tooltip."""
    st = STYLES[switch.state]
    text = "<br>".join(html.escape(line) for line in switch.legend) or "&nbsp;"
    key = key_label(row, col)
    click = f"[...document.querySelectorAll('button')].find(b=>b.textContent.trim()==='{key}')?.click()"
    title = _title(definition, key, switch.state)
    return (f'<div class="fts-pdp-face" data-row="{row}" data-col="{col}" data-state="{switch.state}" '
            f'title="{title}" onclick="{click}" style="{_FACE_CSS};color:{st.text};background-color:{st.background};'
            f'border:{st.border};text-shadow:{st.glow};opacity:{st.opacity};cursor:{st.cursor}">{text}</div>')


@cache
def _title(definition: SwitchDef | None, key: str, state: str) -> str:
    # Cached: a page's faces are redrawn whenever one changes, and the tooltips are most of a face's text.
    return html.escape(f"{tooltip(definition)}\n{key} · {state}", quote=True).replace("\n", "&#10;")


def row_html(row: int, switches: tuple[Switch, ...],
             definitions: dict[tuple[int, int], SwitchDef] | None = None) -> str:
    defs = definitions or {}
    faces = "".join(face_html(row, c, sw, defs.get((row, c))) for c, sw in enumerate(switches))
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
        self.help: viser.GuiHtmlHandle | None = None
        """The HELP page's list, placed by :meth:`add_help` where the page wants it."""
        self._shown: tuple[str, tuple[tuple[Switch, ...], ...]] | None = None
        self.refresh()

    def add_help(self, server: viser.ViserServer) -> None:
        """Adds the HELP page's list here in the column: the station puts it after Caution & warning, so a list a
        third of the window high never pushes C&W below the fold while HELP is up (issue 20 item 3). Made once: the
        panel file and the shortcut table do not change while the station runs."""
        self.help = server.gui.add_html(help_html(self._model), visible=self._model.page == HELP_PAGE)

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
        page = self._model.page
        self.title.content = f"**PDP** &nbsp; page `{page}`"
        definitions = self._model.config.pages[page].switches
        for r, handle in enumerate(self.rows):
            content = row_html(r, faces[r], definitions)
            if handle.content != content:
                handle.content = content
        if self.help is not None and self.help.visible != (page == HELP_PAGE):
            self.help.visible = page == HELP_PAGE


_HELP_CSS = ("max-height:min(40vh,340px);overflow-y:auto;font:11px/14px 'Liberation Mono',monospace;color:#cfc6b0;"
             "border:1px solid #3a3a3a;border-radius:3px;padding:4px 6px;background:#0c0c0c")


def help_html(model: StationModel) -> str:
    """The HELP page's list: the keyboard shortcuts, then each page's keys with their hints and seed IDs (all
    from the shortcut table and the panel file)."""
    out = [f'<div class="fts-pdp-help" style="{_HELP_CSS}">',
           "<b>Keyboard shortcuts</b> (not while typing in a field)<table>"]
    table = model.shortcuts
    for key, name, hint, seed in shortcut_rows(tuple(s for s in table.shortcuts if s.key in table.switches)):
        out.append(f'<tr class="fts-help-shortcut"><td><b>{html.escape(key)}</b></td><td>{html.escape(name)}: '
                   f"{html.escape(hint)} <i>({html.escape(seed)})</i></td></tr>")
    out.append("</table>")
    page = None
    for line in help_lines(model.config):
        if line.page != page:
            if page is not None:
                out.append("</table>")
            page = line.page
            out.append(f'<b>{html.escape(page)}</b><table data-page="{html.escape(page, quote=True)}">')
        out.append(f'<tr class="fts-help-key"><td>{line.key}</td><td><b>{html.escape(line.legend)}</b></td>'
                   f"<td>{html.escape(line.hint)} <i>({html.escape(line.seed)})</i></td></tr>")
    out.append("</table></div>")
    return "".join(out)


class ShortcutView:
    """The keyboard shortcuts (:mod:`workstation_ui.model.shortcuts`) as hotkeys of viser's command palette: each
    posts its press to the model, as a click on a key does. The page does not fire them while focus is in a
    text or number field."""

    def __init__(self, server: viser.ViserServer, model: StationModel) -> None:
        self.commands: dict[str, viser.CommandHandle] = {}
        for key, sw in model.shortcuts.switches.items():
            command = server.gui.add_command(sw.legend[0], description=sw.hint,
                                             hotkey=key)  # type: ignore[arg-type]  # keys are checked in the table
            command.on_trigger(lambda _, key=key: model.post(lambda: model.press_shortcut(key)))
            self.commands[key] = command
