"""The force display (issue 17 items 4 and 5): the FORCE tab's bar graphs and its rolling 10 s plots, a wrench
arrow at each tool in the 3-D bay, and the reflected force of each force-reflecting device beside the on-screen
controls.

Thin: :class:`workstation_ui.model.features.force.Force` decides what shows. The arrows are one scene node per
sensor made once and moved in place (hidden when small); the bars and plots are redrawn at the text rate, and the
bars at once when a level or LIMITING changes (a colour is what the operator must not miss).
"""

from __future__ import annotations

import html
from collections.abc import Sequence

import numpy as np
import viser
from viser import uplot

from workstation_ui.model.features.force import (
    FEEDBACK_DEVICES,
    HISTORY_S,
    SENSOR_LABELS,
    SENSORS,
    Arrow,
    Bar,
    FeedbackRow,
    SensorRow,
)
from workstation_ui.model.features.force import Force as ForceModel

ROOT = "/force"
SERIES_COLORS = {"fts_left": "#3cc8ff", "fts_right": "#ff5ad2", "rms": "#e8e8e8"}
"""One colour per sensor in both plots (the sensor's label in the bars carries the same colour)."""
PLOT_HEIGHT = 130

_LEVEL_STYLE = {"clear": "#28c850", "limit": "#ffb000", "overload": "#d01010"}
_FONT = "font:bold 11px/14px 'Liberation Mono',monospace"
_ROW_STYLE = {
    "clear": "color:#9c9;background:#141414;border-color:#2a2a2a",
    "limit": "color:#1a1200;background:#ffb000;border-color:#ffb000",
    "overload": "color:#fff;background:#d01010;border-color:#d01010",
}


def _bar_html(sensor: str, b: Bar) -> str:
    # A centre-zero track: the fill runs from the middle toward the value's side; the marks stand at +/- the limit
    # (amber) and the overload (red).
    half = abs(b.fraction) * 50.0
    left = 50.0 - half if b.fraction < 0 else 50.0
    marks = []
    for where, colour in ((b.limit, _LEVEL_STYLE["limit"]), (b.overload, _LEVEL_STYLE["overload"])):
        if where is None or where > 1.0:
            continue
        for side in (-1.0, 1.0):
            marks.append(f'<span class="fts-force-mark" style="position:absolute;top:0;bottom:0;width:2px;'
                         f'left:calc({50.0 + side * where * 50.0:.2f}% - 1px);background:{colour}"></span>')
    value = "" if b.value is None else f"{b.value:.1f}" if not b.axis.startswith("T") else f"{b.value:.2f}"
    return (f'<div class="fts-force-bar" data-sensor="{html.escape(sensor)}" data-axis="{b.axis}" '
            f'data-value="{value}" data-level="{b.level}" '
            f'style="display:grid;grid-template-columns:22px 1fr 70px;gap:4px;align-items:center">'
            f'<span style="color:#888">{b.axis}</span>'
            f'<span style="position:relative;height:10px;background:#222;border:1px solid #333">'
            f'<span style="position:absolute;top:0;bottom:0;left:calc(50% - 0.5px);width:1px;background:#555"></span>'
            f'<span class="fts-force-fill" style="position:absolute;top:1px;bottom:1px;left:{left:.2f}%;'
            f'width:{half:.2f}%;background:{_LEVEL_STYLE[b.level]}"></span>{"".join(marks)}</span>'
            f'<span class="fts-force-text" style="text-align:right;color:#ddd">{html.escape(b.text)}</span></div>')


def bars_html(rows: Sequence[SensorRow]) -> str:
    """The FORCE tab's bars: per sensor a heading (its level, LIMITING while the limiter holds), then Fx..Tz."""
    blocks = []
    for r in rows:
        limiting = " · LIMITING" if r.limiting else ""
        colour = SERIES_COLORS.get(r.sensor, "#ccc")
        blocks.append(
            f'<div class="fts-force-sensor" data-sensor="{html.escape(r.sensor)}" data-level="{r.level}" '
            f'data-limiting="{int(r.limiting)}" data-live="{int(r.live)}" style="margin-bottom:6px">'
            f'<div class="fts-force-row" style="padding:1px 6px;border:2px solid;border-radius:3px;'
            f'{_ROW_STYLE[r.level]}"><span style="color:{colour}">&#9632;</span> {html.escape(r.text)}{limiting}'
            f'</div>{"".join(_bar_html(r.sensor, b) for b in r.bars)}</div>')
    if not blocks:
        blocks.append('<div style="color:#888">no force/torque sensors reported</div>')
    return (f'<div class="fts-force" style="{_FONT};display:grid;gap:2px;padding:0 8px 0 4px">'
            f'<div style="font:bold 10px monospace;color:#888">FORCE / TORQUE (tool frame; marks: limit, '
            f'overload)</div>{"".join(blocks)}</div>')


def feedback_html(rows: Sequence[FeedbackRow]) -> str:
    """The reflected force of each device: a bar against the device's largest, ``--`` while stale."""
    cells = []
    for r in rows:
        width = 0.0 if r.fraction is None else r.fraction * 100.0
        colour = _LEVEL_STYLE["overload"] if r.saturated else _LEVEL_STYLE["clear"]
        cells.append(
            f'<div class="fts-feedback" data-device="{html.escape(r.device)}" data-live="{int(r.live)}" '
            f'style="display:grid;grid-template-columns:1fr 80px;gap:4px;align-items:center">'
            f'<span style="color:#ddd">{html.escape(r.text)}</span>'
            f'<span style="position:relative;height:8px;background:#222;border:1px solid #333">'
            f'<span style="position:absolute;top:0;bottom:0;left:0;width:{width:.1f}%;background:{colour}"></span>'
            f'</span></div>')
    return (f'<div class="fts-feedback-list" style="{_FONT};display:grid;gap:2px;padding:0 12px">'
            f'<div style="font:bold 10px monospace;color:#888">FORCE REFLECTION</div>{"".join(cells)}</div>')


def _levels(rows: Sequence[SensorRow]) -> tuple[object, ...]:
    return tuple((r.sensor, r.level, r.limiting, r.live, tuple(b.level for b in r.bars)) for r in rows)


class ForceView:
    """The bars and plots (made in the GUI container it is built in) and the 3-D arrows.

    Args:
        server: The station's viser server.
        force: The force model.
        root: The scene node the arrows hang under.
    """

    def __init__(self, server: viser.ViserServer, force: ForceModel, root: str = ROOT) -> None:
        self._model = force
        rows = force.rows()
        self.bars = server.gui.add_html(bars_html(rows))
        self._levels = _levels(rows)
        empty = tuple(np.zeros(1) for _ in range(1 + len(SENSORS)))
        self.force_plot = server.gui.add_uplot(empty, _series("N"), title="|F| last 10 s (N)", **_plot_options())
        self.torque_plot = server.gui.add_uplot(empty, _series("Nm"), title="|T| last 10 s (N m)",
                                                **_plot_options())
        self.plot_serial = -1
        self.arrows: dict[str, viser.ArrowsHandle] = {}
        for sensor in SENSORS:
            self.arrows[sensor] = server.scene.add_arrows(
                f"{root}/{sensor}", np.zeros((1, 2, 3), dtype=np.float32), (255, 255, 255), shaft_radius=0.006,
                head_radius=0.016, head_length=0.03, visible=False)
        self.shown: dict[str, Arrow | None] = dict.fromkeys(SENSORS)

    def refresh(self, text: bool = True) -> None:
        """Moves the arrows (every refresh); the bars and plots at the text rate, the bars also at once when a
        level changes."""
        arrows = {a.sensor: a for a in self._model.arrows()}
        for sensor, handle in self.arrows.items():
            arrow = arrows.get(sensor)
            if arrow == self.shown[sensor]:
                continue
            self.shown[sensor] = arrow
            if arrow is None:
                handle.visible = False
                continue
            handle.points = np.array([[arrow.start, arrow.end]], dtype=np.float32)
            handle.colors = np.array([arrow.color], dtype=np.uint8)
            handle.visible = True
        rows = self._model.rows()
        levels = _levels(rows)
        if text or levels != self._levels:
            content = bars_html(rows)
            if content != self.bars.content:
                self.bars.content = content
            self._levels = levels
        history = self._model.history
        if text and history.serial != self.plot_serial:
            self.plot_serial = history.serial
            times, force, torque = history.series()
            if times:
                t = np.asarray(times, dtype=np.float64)
                self.force_plot.data = (t, *(_column(force, s, len(t)) for s in SENSORS))
                self.torque_plot.data = (t, *(_column(torque, s, len(t)) for s in SENSORS))


class FeedbackView:
    """The reflected-force bars of some devices (made in the GUI container it is built in): each mini-master's in
    its folder, the THC's and RHC's under the POS CTL keys.

    Args:
        server: The station's viser server.
        force: The force model.
        devices: The devices shown (``FEEDBACK_DEVICES`` order by default: all four).
    """

    def __init__(self, server: viser.ViserServer, force: ForceModel,
                 devices: Sequence[str] = FEEDBACK_DEVICES) -> None:
        self._model = force
        self.devices = tuple(devices)
        self.html = server.gui.add_html(feedback_html(self._rows()))

    def _rows(self) -> tuple[FeedbackRow, ...]:
        return tuple(self._model.feedback_row(d) for d in self.devices)

    def refresh(self) -> None:
        content = feedback_html(self._rows())
        if content != self.html.content:
            self.html.content = content


def _column(values: dict[str, tuple[float, ...]], sensor: str, n: int) -> np.ndarray:
    # A sensor telemetry does not report is drawn at zero rather than left out: the series stay fixed.
    return np.asarray(values.get(sensor, (0.0,) * n), dtype=np.float64)


def _series(unit: str) -> tuple[uplot.Series, ...]:
    return (uplot.Series(label="s"),
            *(uplot.Series(label=f"{SENSOR_LABELS[s]} {unit}", stroke=SERIES_COLORS[s], width=1.5) for s in SENSORS))


def _plot_options() -> dict[str, object]:
    return {"scales": {"x": uplot.Scale(time=False, range=(-HISTORY_S, 0.0)), "y": uplot.Scale(auto=True)},
            "height": PLOT_HEIGHT, "aspect": 2.0}

