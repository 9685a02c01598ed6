"""The EXPERIMENT tab of the primary display (issue 19; docs/experiments.md): the protocol and subject, the run's
status, the tracking display, the on-screen control, the comment, each run's plots (target and tool against time,
the error histogram), the session's summary by condition, and the MS-04 bound against the target frequency.

Thin: :class:`workstation_ui.model.features.experiment.Experiment` runs the session; this draws it and posts the
page's actions to the refresh. The tracking display is relative (MS-05): the tracker fixed at the centre, the target
drawn where it is from the tool, and no fixed reference or zero-crossing mark.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import viser
from viser import uplot

from server.protocol import messages as msg
from workstation_ui.model.features.experiment import Experiment, ExperimentError, SummaryRow, aids_text, bound_lines

_FONT = "font:11px/15px 'Liberation Mono',monospace"
RATING_COLORS = {"satisfactory": "#28c850", "marginal": "#ffb000", "unsatisfactory": "#e03030", None: "#888"}
TRACK_WIDTH_PX = 320
TRACK_HZ = 15.0
"""The tracking display's redraw rate during a run: each redraw is a page update, and in a software-rendered browser
on a loaded machine 30 a second delayed the operator's clicks by seconds."""
PLOT_HEIGHT = 150
BOUND_W, BOUND_H = 340, 200
BOUND_F = (0.005, 1.0)
"""The bound plot's frequency axis (Hz, log)."""
LINE_COLORS = ("#6a8cff", "#3cc8ff", "#9be7ff", "#ffffff")


def track_html(offset_m: float | None, half_width_m: float, label: str) -> str:
    """The tracking display: the tracker (a bar) fixed at the centre and the target (a ring) at ``offset_m`` from it
    (target seen - tool seen), clipped to the track's ends; nothing but the two marks, so no reference to wait at."""
    if offset_m is None:
        target = ""
        data = ""
    else:
        x = max(-1.0, min(1.0, offset_m / half_width_m)) if half_width_m > 0 else 0.0
        left = 0.5 * (1.0 + x) * TRACK_WIDTH_PX
        target = (f'<span class="fts-expt-target" style="position:absolute;top:8px;left:{left - 9:.1f}px;width:14px;'
                  f'height:14px;border:2px solid #ff5ad2;border-radius:50%"></span>')
        data = f' data-offset="{offset_m:.4f}"'
    return (f'<div class="fts-expt-track"{data} style="{_FONT};padding:0 8px">'
            f'<div style="position:relative;width:{TRACK_WIDTH_PX}px;height:34px;background:#111;'
            f'border:1px solid #333">'
            f'<span class="fts-expt-tracker" style="position:absolute;top:4px;bottom:4px;'
            f'left:{TRACK_WIDTH_PX / 2 - 2}px;width:4px;background:#3cc8ff"></span>{target}</div>'
            f'<div style="color:#999">{html.escape(label)}</div></div>')


def status_html(e: Experiment) -> str:
    s = e.status()
    lines = [f"<b>{html.escape(s.phase.upper())}</b> {html.escape(s.message)}"]
    if s.protocol is not None:
        lines.append(f"protocol {html.escape(s.protocol)} · subject {html.escape(s.subject or '')} · run {s.run} of "
                     f"{s.runs}" + (f" · {html.escape(s.session_dir)}" if s.session_dir else " · not written"))
    c = s.condition
    if c is not None:
        aids = aids_text(c.predictor, c.filter, c.rate_limit, "no aids")
        lines.append(f"T {c.loop_delay_s:g} s · {aids} · cap {c.max_hz:g} Hz · "
                     f"{c.duration_s:g} s · input {c.input} · attempt {c.attempt}/{c.attempts}")
    if s.phase == "countdown":
        lines.append(f"starting in {s.elapsed_s:.1f} s")
    elif s.phase in ("running", "settling") and c is not None:
        lines.append(f"{s.elapsed_s:.1f} / {c.duration_s:g} s · command {s.command:+.2f}")
    body = "".join(f"<div>{line}</div>" for line in lines)
    return f'<div class="fts-expt-status" data-phase="{s.phase}" style="{_FONT};padding:0 8px">{body}</div>'


def summary_html(rows: Sequence[SummaryRow]) -> str:
    """The session's summary by condition (the kept runs), as ``fts-client experiment report`` prints it."""
    if not rows:
        return f'<div class="fts-expt-summary" style="{_FONT};color:#888;padding:0 8px">no runs kept yet</div>'
    head = ("delay", "aids", "cap Hz", "runs", "RMS cm", "lag-rm cm", "lag s", "m&w", "limit", "bound Hz", "ratings")
    cells = "".join(f"<th style='padding:0 4px;color:#999'>{h}</th>" for h in head)
    out = []
    for r in rows:
        mw = "--" if r.move_and_wait_fraction is None else f"{100 * r.move_and_wait_fraction:.0f}%"
        b = "--" if r.bound_hz is None or not math.isfinite(r.bound_hz) else f"{r.bound_hz:.3f}"
        values = (f"{r.loop_delay_s:g} s", r.aids, f"{r.max_hz:g}", str(r.runs), f"{100 * r.rms_error_m:.2f}",
                  f"{100 * r.lag_removed_error_m:.2f}", f"{r.lag_s:.1f}", mw, f"{100 * r.limit_fraction:.0f}%", b,
                  r.rating_text)
        tds = "".join(f"<td style='padding:0 4px'>{html.escape(v)}</td>" for v in values)
        out.append(f'<tr class="fts-expt-row" data-delay="{r.loop_delay_s:g}" data-predictor="{int(r.predictor)}">'
                   f'{tds}</tr>')
    return (f'<div class="fts-expt-summary" style="{_FONT};padding:0 8px"><div style="color:#888">SUMMARY (kept '
            f'runs)</div><table><tr>{cells}</tr>{"".join(out)}</table></div>')


def _log_x(f: float) -> float:
    lo, hi = (math.log10(v) for v in BOUND_F)
    return 30.0 + (math.log10(f) - lo) / (hi - lo) * (BOUND_W - 40.0)


def bound_svg(runs: Sequence[msg.ExperimentRun], zeta: float, current: msg.ExperimentCondition | None) -> str:
    """MS-04's boundary: the longest stable loop delay against the target frequency for the damping family and the
    protocol's damping (bold), the FILTER's corner dashed (:func:`bound_lines`), the kept runs as points coloured by
    rating, and the current condition ringed. Frequency on a log axis, delay linear from 0."""
    delays = [r.condition.loop_delay_s for r in runs] + ([current.loop_delay_s] if current else [])
    t_max = max(8.0, 1.25 * max(delays, default=0.0))

    def y(t: float) -> float:
        return BOUND_H - 20.0 - min(t, t_max) / t_max * (BOUND_H - 30.0)

    fs = np.geomspace(*BOUND_F, 60)
    parts = []

    names = []
    for i, line in enumerate(bound_lines(fs.tolist(), zeta)):
        points = " ".join(f"{_log_x(f):.1f},{y(t):.1f}" for f, t in zip(fs.tolist(), line.delays_s, strict=True))
        colour = "#ffb000" if line.kind == "filter" else LINE_COLORS[min(i, len(LINE_COLORS) - 1)]
        dash = ' stroke-dasharray="4 3"' if line.kind == "filter" else ""
        parts.append(f'<polyline class="fts-expt-{line.kind}" data-label="{html.escape(line.label)}" '
                     f'points="{points}" fill="none" stroke="{colour}" stroke-width="{2.5 if line.bold else 1.0}"'
                     f'{dash}/>')
        if line.kind == "bound":
            names.append(f"{line.label.removeprefix('zeta ')}" + (" (bold)" if line.bold else ""))
    for r in runs:
        if not r.kept:
            continue
        c = r.condition
        colour = RATING_COLORS.get(r.rating, "#888")
        parts.append(f'<circle class="fts-expt-point" data-rating="{r.rating or ""}" cx="{_log_x(c.max_hz):.1f}" '
                     f'cy="{y(c.loop_delay_s):.1f}" r="4" fill="{colour}"/>')
    if current is not None:
        parts.append(f'<circle class="fts-expt-current" cx="{_log_x(current.max_hz):.1f}" '
                     f'cy="{y(current.loop_delay_s):.1f}" r="7" fill="none" stroke="#fff" stroke-width="1.5"/>')
    ticks = []
    for f in (0.01, 0.03, 0.1, 0.3, 1.0):
        ticks.append(f'<text x="{_log_x(f):.1f}" y="{BOUND_H - 6}" fill="#999" font-size="9" '
                     f'text-anchor="middle">{f:g}</text>')
    for t in (0.0, t_max / 2, t_max):
        ticks.append(f'<text x="2" y="{y(t) + 3:.1f}" fill="#999" font-size="9">{t:g}</text>')
    legend = (f"bound at damping {', '.join(names)} · dashed: FILTER corner · points: kept runs (green S, amber M, "
              "red U) · ring: now")
    return (f'<div class="fts-expt-bound-plot" style="{_FONT};padding:0 8px"><div style="color:#888">MS-04: loop '
            f'delay (s) against target frequency (Hz); stable below the curve</div>'
            f'<svg width="{BOUND_W}" height="{BOUND_H}" style="background:#111">{"".join(parts)}{"".join(ticks)}'
            f'</svg><div style="color:#888">{html.escape(legend)}</div></div>')


def _trace_series() -> tuple[uplot.Series, ...]:
    return (uplot.Series(label="s"), uplot.Series(label="target m", stroke="#ff5ad2", width=1.5),
            uplot.Series(label="tool m", stroke="#3cc8ff", width=1.5))


class ExperimentView:
    """The EXPERIMENT tab's controls and displays (made in the GUI container it is built in).

    Args:
        server: The station's viser server.
        experiment: The feature model.
        post: Queues a page action for the refresh (:meth:`StationModel.post`).
    """

    def __init__(self, server: viser.ViserServer, experiment: Experiment,
                 post: Callable[[Callable[[], Any]], None]) -> None:
        self._e = e = experiment
        self._post = post
        gui = server.gui
        names = e.library() or ["(none)"]
        self.protocol = gui.add_dropdown("Protocol", names, initial_value="quick" if "quick" in names else names[0])
        self.subject = gui.add_text("Subject", initial_value="", hint="names the session's folder")
        self.load = gui.add_button("LOAD", hint="load the protocol for this subject; its first run is set out")
        self.controls = gui.add_button_group("Run", ["START", "ABORT"])
        self.status = gui.add_html(status_html(e))
        self.track = gui.add_html(track_html(None, 0.1, ""))
        self.slider = gui.add_slider("On-screen", min=-1.0, max=1.0, step=0.02, initial_value=0.0, visible=False,
                                     hint="the protocol's on-screen input: velocity along the task's axis")
        self.keys = gui.add_button_group("Keys", ["VEL -", "STOP", "VEL +"], visible=False)
        self.comment = gui.add_text("Comment", initial_value="", hint="goes with the run's rating")
        self.rating = gui.add_button_group("Rate", ["SATISF", "MARGNL", "UNSAT"], visible=False)
        empty = (np.zeros(1), np.zeros(1), np.zeros(1))
        self.trace_plot = gui.add_uplot(empty, _trace_series(), title="last run: target and tool (m)",
                                        scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
                                        height=PLOT_HEIGHT, aspect=2.0, visible=False)
        self.hist_plot = gui.add_uplot((np.zeros(1), np.zeros(1)),
                                       (uplot.Series(label="error m"),
                                        uplot.Series(label="samples", stroke="#ffb000", width=1.5,
                                                     fill="rgba(255,176,0,0.3)")),
                                       title="last run: error histogram (tool - target)",
                                       scales={"x": uplot.Scale(time=False), "y": uplot.Scale(auto=True)},
                                       height=PLOT_HEIGHT, aspect=2.0, visible=False)
        self.summary = gui.add_html(summary_html([]))
        self.bound = gui.add_html(bound_svg([], e.zeta, None))
        self._serial = -1
        self._closed: tuple[int, str | None] | None = None
        self._track_px: int | None = None
        self._track_next = 0.0

        self.load.on_click(lambda _: self._act(lambda: e.load(self.protocol.value, None, self.subject.value)))
        self.controls.on_click(lambda ev: self._act(e.start if ev.target.value == "START" else e.abort))
        steps = {"VEL -": "-", "STOP": "0", "VEL +": "+"}
        self.keys.on_click(lambda ev: self._act(lambda: e.key(steps[ev.target.value])))  # type: ignore[arg-type]
        ratings = {"SATISF": "satisfactory", "MARGNL": "marginal", "UNSAT": "unsatisfactory"}
        self.rating.on_click(lambda ev: self._act(lambda: e.rate(ratings[ev.target.value], self.comment.value)))
        self.comment.on_update(lambda _: post(lambda: setattr(e, "comment", self.comment.value[:500])))
        self.slider.on_update(lambda _: self._slide())

    def _act(self, action: Callable[[], object]) -> None:
        self._post(lambda: self._e.attempt(action))

    def _slide(self) -> None:
        value = float(self.slider.value)

        def apply() -> None:
            if self._e.phase == "running":  # outside a run the slider is put back to zero by the refresh
                try:
                    self._e.set_onscreen(value)
                except ExperimentError:
                    pass

        self._post(apply)

    def refresh(self, text: bool = True) -> None:
        """The tracking display every refresh of a run; the rest on a change, the status also at the text rate."""
        e = self._e
        running = e.phase == "running"
        if running:
            self._refresh_track()
        changed = e.serial != self._serial
        if changed or (text and e.phase in ("countdown", "running", "settling")):
            content = status_html(e)
            if content != self.status.content:
                self.status.content = content
        if not changed:
            return
        self._serial = e.serial
        if not running:
            self._track_px = None
            label = {"countdown": "get ready", "settling": "run over", "rating": "rate the run"}.get(e.phase, "")
            self.track.content = track_html(None, 0.1, label)
        self.slider.visible = e.input == "onscreen"
        self.keys.visible = e.input == "keys"
        if not running and self.slider.value != 0.0:
            self.slider.value = 0.0
        self.rating.visible = e.phase == "rating"
        if e.phase != "rating" and not e.comment and self.comment.value:
            self.comment.value = ""
        closed = e.closed
        key = (closed[0].run, closed[0].rating) if closed is not None else None
        if closed is not None and key != self._closed:
            self._closed = key
            self._draw_run(closed[1])
        current = e.current.condition if e.current is not None and e.phase != "done" else None
        # A key press during a run changes the model too: only a changed table or plot is sent to the page (each
        # page update on a loaded machine delays the operator's next click).
        for handle, content in ((self.summary, summary_html(e.summary())),
                                (self.bound, bound_svg(e.runs(), e.zeta, current))):
            if content != handle.content:
                handle.content = content

    def _refresh_track(self) -> None:
        e, sample = self._e, self._e.last_sample
        if sample is None or sample.wall_time < self._track_next:
            return
        p = e.protocol
        half = 1.5 * p.target.amplitude_m[1] if p is not None else 0.1
        offset = sample.target_seen_m - sample.tool_seen_m
        px = round(offset / half * TRACK_WIDTH_PX / 2)
        if px == self._track_px:
            return  # the same picture: no page update
        self._track_px = px
        self._track_next = sample.wall_time + 1.0 / TRACK_HZ
        self.track.content = track_html(offset, half, f"{sample.t:.0f} s")

    def _draw_run(self, trace: Any) -> None:
        if len(trace) >= 2:
            self.trace_plot.data = (np.asarray(trace.t, dtype=np.float64), np.asarray(trace.target, dtype=np.float64),
                                    np.asarray(trace.tool, dtype=np.float64))
            self.trace_plot.visible = True
        centres, counts = self._e.histogram()
        if len(centres) >= 2:
            # Drawn as steps: each bin's count flat across its width.
            w = centres[1] - centres[0]
            edges = np.append(np.asarray(centres) - w / 2, centres[-1] + w / 2)
            self.hist_plot.data = (np.repeat(edges, 2)[1:-1], np.repeat(np.asarray(counts, dtype=np.float64), 2))
            self.hist_plot.visible = True
