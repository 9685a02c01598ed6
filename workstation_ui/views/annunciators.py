"""Caution and warning annunciators (seed WH-29): dead legends until active, master alarm, audible alarm."""

from __future__ import annotations

import base64
import html
import io
import math
import struct
import time
import wave
from functools import cache

import viser

from workstation_ui.model.features.cw import CautionAndWarning

# state -> (text, background, border); "alarm" flashes
_COLORS = {
    "caution": {"dead": ("#3b3320", "#141414", "#2a2a2a"), "active": ("#1a1200", "#ffb000", "#ffb000"),
                "alarm": ("#1a1200", "#ffb000", "#fff"), "latched": ("#ffb000", "#2a1f00", "#ffb000")},
    "warning": {"dead": ("#3b2020", "#141414", "#2a2a2a"), "active": ("#fff", "#d01010", "#d01010"),
                "alarm": ("#fff", "#d01010", "#fff"), "latched": ("#ff5050", "#2a0808", "#d01010")},
}
_CELL = ("font:bold 10px/12px 'Liberation Mono',monospace;text-align:center;padding:6px 2px;border-radius:3px;"
         "border:2px solid")
_FLASH = ("<style>@keyframes fts-flash{50%{filter:brightness(0.45)}}"
          ".fts-cw-alarm{animation:fts-flash 0.8s steps(1) infinite}</style>")


@cache
def alarm_tone_data_uri() -> str:
    """A 0.4 s, 880 Hz two-tone beep as a WAV data URI, generated here rather than shipped."""
    rate, seconds = 8000, 0.4
    frames = bytearray()
    for i in range(int(rate * seconds)):
        f = 880.0 if (i // 400) % 2 == 0 else 660.0
        frames += struct.pack("<h", int(9000 * math.sin(2 * math.pi * f * i / rate)))
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(bytes(frames))
    return "data:audio/wav;base64," + base64.b64encode(buf.getvalue()).decode()


def annunciator_html(cw: CautionAndWarning) -> str:
    cells = []
    for a in cw.annunciators.values():
        fg, bg, border = _COLORS[a.definition.level][a.state]
        cls = "fts-cw fts-cw-alarm" if a.state == "alarm" else "fts-cw"
        cells.append(f'<div class="{cls}" data-id="{a.definition.id}" data-state="{a.state}" '
                     f'style="{_CELL} {border};color:{fg};background:{bg}">{html.escape(a.definition.legend)}</div>')
    master = cw.master_alarm
    flash = " fts-cw-alarm" if master else ""
    # The reason sits in the master alarm's own cell: the operator looks there first.
    reason = cw.master_alarm_reason
    label = "MASTER ALARM" + (f": {html.escape(reason)}" if reason else "")
    master_cell = (f'<div class="fts-master-alarm{flash}" data-state="{"on" if master else "off"}" '
                   f'data-reason="{html.escape(reason)}" '
                   f'style="{_CELL} {"#fff" if master else "#2a2a2a"};color:{"#fff" if master else "#442"};'
                   f'background:{"#d01010" if master else "#141414"};grid-column:span 3">{label}</div>')
    audio = (f'<audio class="fts-audible-alarm" src="{alarm_tone_data_uri()}" autoplay loop></audio>'
             if cw.audible else "")
    return (f'{_FLASH}<div style="display:grid;grid-template-columns:repeat(3,1fr);gap:4px">{master_cell}'
            f'{"".join(cells)}</div>{audio}')


class AnnunciatorView:
    """The annunciator panel, its ACK button and the time-stamped C&W history."""

    def __init__(self, server: viser.ViserServer, cw: CautionAndWarning) -> None:
        self._cw = cw
        self.panel = server.gui.add_html("")
        color, disabled = cw.ack_button()
        self.ack = server.gui.add_button("C&W ACK", color=color, icon=viser.Icon.BELL_OFF, disabled=disabled,
                                         hint="Acknowledge: silence the master alarm; legends stay lit while active "
                                              "(shortcut K). Seed: WH-29")
        self.ack.on_click(lambda _: cw.core.post(cw.acknowledge))
        self._shown = ""
        self.refresh()

    def refresh(self) -> None:
        content = annunciator_html(self._cw)
        if content != self._shown:
            self._shown = content
            self.panel.content = content
        color, disabled = self._cw.ack_button()
        if self.ack.color != color:
            self.ack.color = color
        if self.ack.disabled != disabled:
            self.ack.disabled = disabled


def history_markdown(cw: CautionAndWarning, limit: int = 30) -> str:
    entries = list(cw.history)[-limit:]
    if not entries:
        return "_no caution or warning events_"
    lines = ["| time | legend | event | detail |", "|:--|:--|:--|:--|"]
    for h in reversed(entries):
        stamp = time.strftime("%H:%M:%S", time.localtime(h.wall_time)) + f".{int(h.wall_time * 10) % 10}"
        legend = cw.annunciators[h.annunciator].definition.legend
        lines.append(f"| {stamp} | {legend} | {h.event.upper()} | {html.escape(h.detail)[:60]} |")
    return "\n".join(lines)
