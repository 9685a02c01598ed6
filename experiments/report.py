"""A session's report (``fts-client experiment report DIR``; docs/experiments.md, "A session's folder and its
report"): the printed table
of its runs, the summary by condition, the MS-04 bound against each loop delay and target frequency, and PNG
figures for a paper.

Read from the session's folder alone (``session.json`` and the ``run-NN.csv`` traces, :mod:`experiments.files`),
so a session is reported the same way on the station that ran it and on a laptop with a copy of the folder.

The figures follow the seed's: ``summary.png`` is its Fig. 5 (loop delay against target frequency, the MS-04
boundary, each kept run marked by its rating), ``tracks.png`` its Fig. 4 (target and tool against time, one panel
per condition), and ``run-NN.png`` one run's traces with its error histogram. matplotlib is imported inside the
functions that draw, so ``fts-client`` and the station stay light until a figure is asked for; the figures are
plain :class:`matplotlib.figure.Figure` objects on the Agg canvas (no pyplot, no global state), so drawing is safe
from any thread.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from experiments import bound, files
from experiments.metrics import Trace, error_histogram
from experiments.summary import SHORT, aids_text, format_rows, summary_rows
from server.protocol import messages as msg

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

DPI = 200
"""Enough for print at the figures' size (7 in wide: a two-column paper's full width)."""
WIDTH_IN = 7.0
RATING_COLOURS = {"satisfactory": "#2ca02c", "marginal": "#ff7f0e", "unsatisfactory": "#d62728", None: "#7f7f7f"}
"""S / M / U as the seed's Fig. 5 tells them apart (unrated runs grey)."""


@dataclass(frozen=True)
class SessionReport:
    """A session's folder as read."""

    folder: Path
    session: files.SessionFile
    traces: dict[int, Trace]
    """By run number; a run whose CSV is missing or broken is not here (the printed report says so)."""


def load(folder: str | Path) -> SessionReport:
    """A session's folder.

    Raises:
        ValueError: For a path that is not a folder, or a folder without a valid ``session.json`` (one the
            report cannot compute with, such as a damping outside 0..1, is named by its field).
    """
    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"{path}: not a session's folder (no such directory)")
    session = files.read_session(path)
    problem = _check(session)
    if problem:
        raise ValueError(f"{path / files.SESSION_FILE}: {problem}")
    return SessionReport(path, session, files.read_traces(path, session))


def _check(s: files.SessionFile) -> str | None:
    """What in a (hand-edited, say) session.json the report could not compute with, naming the field."""
    if not (math.isfinite(s.zeta) and 0.0 <= s.zeta <= 1.0):
        return f"zeta must be within 0..1, got {s.zeta!r}"
    if not (math.isfinite(s.filter_tau_per_round_trip) and s.filter_tau_per_round_trip >= 0.0):
        return f"filter_tau_per_round_trip must be a finite number >= 0, got {s.filter_tau_per_round_trip!r}"
    for i, r in enumerate(s.runs):
        c = r.condition
        if not (math.isfinite(c.loop_delay_s) and c.loop_delay_s >= 0.0):
            return f"runs[{i}].condition.loop_delay_s must be a finite number >= 0, got {c.loop_delay_s!r}"
        if not (math.isfinite(c.max_hz) and c.max_hz > 0.0):
            return f"runs[{i}].condition.max_hz must be a finite number > 0, got {c.max_hz!r}"
    return None


# --- the printed report ------------------------------------------------------------------------------------


def format_report(report: SessionReport) -> str:
    """The session, its runs, the summary by condition and the bound per loop delay, as fixed-width text."""
    s = report.session
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(s.started_wall_time))
    lines = [f"session   {report.folder}",
             f"protocol  {s.protocol}" + (f": {s.description}" if s.description else ""),
             f"subject   {s.subject}    station {s.station}    started {started}",
             f"task      {s.arm} along {s.axis}    damping zeta {s.zeta:g} (the MS-04 bound's)    FILTER tau "
             + (f"{s.filter_tau_per_round_trip:g} x loop delay" if s.filter_tau_per_round_trip > 0 else "off"),
             "", f"runs ({len(s.runs)}; * = kept: each condition's least RMS error, MS-05)", _run_header()]
    lines += [_run_line(r, report.traces) for r in s.runs]
    rows = summary_rows(s.runs)
    lines += ["", "summary by condition (kept runs; means over repeats)"]
    lines += [format_rows(rows)] if rows else ["  no kept run yet"]
    lines += ["", *_bound_lines(s)]
    return "\n".join(lines)


def _run_header() -> str:
    return (f"{'run':>3} {'cond':>4} {'att':>5} {'kept':>4} {'delay':>7} {'aids':<22} {'cap':>6} {'RMS':>8} "
            f"{'lag-rm':>8} {'lag':>6} {'m&w':>5} {'limit':>6}  rating / comment")


def _run_line(r: msg.ExperimentRun, traces: dict[int, Trace]) -> str:
    c = r.condition
    head = (f"{r.run:>3} {c.condition:>4} {f'{c.attempt}/{c.attempts}':>5} {'*' if r.kept else '':>4} "
            f"{c.loop_delay_s:>5.1f} s {_aids(c):<22} {c.max_hz:>6.3f} ")
    m = r.metrics
    if r.aborted:
        body = f"{'aborted':>8}" + (f"  ({r.comment})" if r.comment else "")
        return head + body
    if m is None:
        body = f"{'--':>8} nothing scored"
    else:
        mw = "--" if m.move_and_wait_fraction is None else f"{100 * m.move_and_wait_fraction:.0f}%"
        body = (f"{100 * m.rms_error_m:>6.2f}cm {100 * m.lag_removed_error_m:>6.2f}cm {m.lag_s:>5.1f}s {mw:>5} "
                f"{100 * m.limit_fraction:>5.0f}%")
    rating = r.rating or "unrated"
    body += f"  {rating}" + (f": {r.comment!r}" if r.comment else "")
    if r.csv is not None and r.run not in traces:
        body += f"  [trace {r.csv} missing or unreadable]"
    return head + body


def _aids(c: msg.ExperimentCondition) -> str:
    return aids_text(c.predictor, c.filter, c.rate_limit)


def _bound_lines(s: files.SessionFile) -> list[str]:
    """Per loop delay and target cap: the bound at the session's zeta and at the family's ends, the FILTER's
    corner against it, and whether the cap lies inside the stable region (the seed's Fig. 5 read as a table)."""
    pairs = sorted({(r.condition.loop_delay_s, r.condition.max_hz) for r in s.runs})
    out = [f"stability bound (MS-04, experiments/bound.py) per loop delay T, in Hz: at the session's zeta {s.zeta:g},",
           "at zeta -> 0 (pi / 2T rad/s) and zeta = 1 (1 / T rad/s); the FILTER's corner 1 / (2 pi tau) and its",
           "ratio to the bound; the target's frequency cap and its ratio to the bound (stable below 1x)",
           f"{'T':>7} {f'z={s.zeta:g}':>8} {'z->0':>8} {'z=1':>8} {'FILTER':>8} {'/bound':>7} {'cap':>7} "
           f"{'/bound':>7}  the cap"]
    if not pairs:
        return [*out, "  no run yet"]
    for delay, cap in pairs:
        if delay <= 0.0:
            out.append(f"{delay:>5.1f} s {'--':>8} {'--':>8} {'--':>8} {'--':>8} {'--':>7} {cap:>7.3f} {'--':>7}  "
                       "no delay: no bound")
            continue
        b = bound.bound_hz(delay, s.zeta)
        corner = bound.filter_corner_hz(delay, s.filter_tau_per_round_trip)
        corner_text = "--" if corner is None else f"{corner:.4f}"
        ratio_text = "--" if corner is None else f"{corner / b:.1f}x"
        where = "inside the stable region" if cap < b else "OUTSIDE the stable region"
        out.append(f"{delay:>5.1f} s {b:>8.4f} {bound.bound_hz(delay, 0.0):>8.4f} {bound.bound_hz(delay, 1.0):>8.4f} "
                   f"{corner_text:>8} {ratio_text:>7} {cap:>7.3f} {cap / b:>6.2f}x  {where} (stable up to "
                   f"T = {bound.delay_bound_s(cap, s.zeta):.1f} s at this cap)")
    return out


# --- the figures -------------------------------------------------------------------------------------------


def write_figures(report: SessionReport, out: Path | None = None) -> list[Path]:
    """Draws the session's PNGs into ``out`` (default the session's folder): ``summary.png`` first, then
    ``tracks.png`` (if a kept run has a trace), then ``run-NN.png`` for each run with a trace. Returns their
    paths in that order.

    Raises:
        ValueError: If ``out`` cannot be made or written to.
    """
    target = Path(out) if out is not None else report.folder
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{target}: cannot write the figures there ({exc.strerror or exc})") from None
    written = [_save(summary_figure(report), target / "summary.png")]
    tracks = tracks_figure(report)
    if tracks is not None:
        written.append(_save(tracks, target / "tracks.png"))
    for r in report.session.runs:
        trace = _trace_of(report, r)
        if trace is not None:
            written.append(_save(run_figure(r, trace), target / f"run-{r.run:02d}.png"))
    return written


def _trace_of(report: SessionReport, r: msg.ExperimentRun) -> Trace | None:
    """The run's trace if it left one worth drawing: an aborted attempt shares its run number with the attempt
    that replaced it, but left no CSV of its own."""
    trace = report.traces.get(r.run) if r.csv is not None and not r.aborted else None
    return trace if trace is not None and len(trace) >= 2 else None


def _save(fig: Figure, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=DPI)
    except OSError as exc:
        raise ValueError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    return path


def summary_figure(report: SessionReport) -> Figure:
    """The seed's Fig. 5: loop delay against target frequency, the MS-04 boundary for :data:`bound.ZETA_FAMILY`
    and the session's zeta (stable below it), the FILTER's corner, and each kept run at (its cap, its delay),
    coloured by rating, round without the predictor and triangular with it."""
    import numpy as np
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    s = report.session
    kept = [r for r in s.runs if r.kept]
    caps = [r.condition.max_hz for r in s.runs] or [0.03]
    delays = [r.condition.loop_delay_s for r in s.runs] or [4.0]
    f_max = max(0.1, 2.0 * max(caps))
    t_max = max(5.0, 1.5 * max(delays))
    f = np.linspace(f_max / 400.0, f_max, 400)

    fig = Figure(figsize=(WIDTH_IN, 4.2), layout="constrained")
    ax = fig.subplots()
    zetas = sorted({*bound.ZETA_FAMILY, s.zeta})
    for n, z in enumerate(zetas):
        mine = math.isclose(z, s.zeta)
        t_b = np.array([bound.delay_bound_s(float(x), z) for x in f])
        ax.plot(f, t_b, color="black" if mine else f"C{n}", linewidth=2.0 if mine else 1.0,
                linestyle="-" if mine else "--", label=f"MS-04 boundary, zeta {z:g}" + (" (session)" if mine else ""))
        if mine:
            ax.fill_between(f, 0.0, np.minimum(t_b, t_max), color="0.85", alpha=0.5, linewidth=0,
                            label=f"stable at zeta {z:g}")
    tau = s.filter_tau_per_round_trip
    if tau > 0.0:
        ax.plot(f, [bound.filter_delay_s(float(x), tau) for x in f], color="#9467bd", linestyle=":", linewidth=1.5,
                label=f"FILTER corner (tau = {tau:g} T)")
    seen: dict[tuple[float, float], int] = {}
    for r in kept:
        c = r.condition
        # Repeats of one point are spread sideways so each rating stays visible.
        k = seen.get((c.max_hz, c.loop_delay_s), 0)
        seen[(c.max_hz, c.loop_delay_s)] = k + 1
        ax.plot(c.max_hz * (1.0 + 0.04 * k), c.loop_delay_s, marker="^" if c.predictor else "o", markersize=8,
                linestyle="none", color=RATING_COLOURS.get(r.rating, RATING_COLOURS[None]), markeredgecolor="black",
                markeredgewidth=0.6)
    handles, labels = ax.get_legend_handles_labels()
    for rating, colour in RATING_COLOURS.items():
        handles.append(Line2D([], [], marker="o", linestyle="none", color=colour, markeredgecolor="black",
                              markeredgewidth=0.6))
        labels.append(f"{SHORT[rating]}: {rating}" if rating else "unrated")
    for predictor in (False, True):
        handles.append(Line2D([], [], marker="^" if predictor else "o", linestyle="none", color="white",
                              markeredgecolor="black"))
        labels.append("with predictor" if predictor else "without predictor")
    ax.legend(handles, labels, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_xlim(0.0, f_max)
    # A little below zero so the runs at no delay show whole.
    ax.set_ylim(-0.03 * t_max, t_max)
    ax.set_xlabel("target frequency cap (Hz)")
    ax.set_ylabel("loop delay T (s)")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{s.protocol}, subject {s.subject}: kept runs against the MS-04 stability bound\n"
                 "(stable below the boundary; cf. seed Fig. 5)", fontsize="medium")
    return fig


def tracks_figure(report: SessionReport) -> Figure | None:
    """The seed's Fig. 4: for each condition its kept run's target and tool against time, stacked in the order
    of the summary (delay, then aids); None if no kept run has a trace."""
    from matplotlib.figure import Figure

    kept = [r for r in report.session.runs if r.kept and _trace_of(report, r) is not None]
    if not kept:
        return None
    kept.sort(key=lambda r: (r.condition.loop_delay_s, r.condition.predictor, r.condition.filter,
                             r.condition.rate_limit, r.condition.condition))
    fig = Figure(figsize=(WIDTH_IN, 1.0 + 1.8 * len(kept)), layout="constrained")
    # One scale for every panel, so the conditions' errors compare by eye as in the seed's figure.
    axes = fig.subplots(len(kept), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    for ax, r in zip(axes, kept, strict=True):
        trace = report.traces[r.run]
        _positions(ax, trace, r)
        ax.set_title(_run_title(r), fontsize="small", loc="left")
    axes[0].legend(fontsize="small", loc="lower left", bbox_to_anchor=(0.0, 1.25), ncol=3, frameon=False)
    axes[-1].set_xlabel("time since the run started (s)")
    fig.suptitle(f"{report.session.protocol}, subject {report.session.subject}: target and tool of each condition's "
                 "kept run (cf. seed Fig. 4)", fontsize="medium")
    return fig


def run_figure(r: msg.ExperimentRun, trace: Trace) -> Figure:
    """One run: target, tool and command against time (the command on its own axis), and the histogram of
    tool - target over the scored part."""
    import numpy as np
    from matplotlib.figure import Figure

    fig = Figure(figsize=(WIDTH_IN, 3.8), layout="constrained")
    left, right = fig.subplots(1, 2, width_ratios=(3, 1))
    _positions(left, trace, r)
    cmd = left.twinx()
    cmd.step(trace.t, trace.command, where="post", color="0.5", linewidth=0.8, label="command")
    cmd.set_ylim(-1.1, 1.1)
    cmd.set_ylabel("command (fraction of full deflection)")
    lines, labels = left.get_legend_handles_labels()
    more, more_labels = cmd.get_legend_handles_labels()
    fig.legend(lines + more, labels + more_labels, fontsize="small", loc="outside lower center", ncol=4,
               frameon=False)
    left.set_xlabel("time since the run started (s)")
    centres, counts = error_histogram(trace, _scored_from(r, trace))
    if centres:
        width = (centres[1] - centres[0]) if len(centres) > 1 else 0.01
        right.bar(100 * np.asarray(centres), counts, width=100 * width, color="C0", edgecolor="black",
                  linewidth=0.4)
    right.axvline(0.0, color="black", linewidth=0.8)
    right.set_xlabel("tool - target (cm)")
    right.set_ylabel("samples")
    right.set_title("error, scored part", fontsize="small")
    fig.suptitle(_run_title(r, wrap=True), fontsize="medium")
    return fig


def _positions(ax: Axes, trace: Trace, r: msg.ExperimentRun) -> None:
    import numpy as np

    ax.plot(trace.t, 100 * np.asarray(trace.target), color="C3", linewidth=1.2, label="target")
    ax.plot(trace.t, 100 * np.asarray(trace.tool), color="C0", linewidth=1.2, label="tool")
    start = _scored_from(r, trace)
    if start > trace.t[0]:
        ax.axvline(start, color="0.4", linestyle=":", linewidth=1.0, label="scored from")
    ax.set_ylabel("position (cm)")
    ax.grid(True, alpha=0.3)


def _scored_from(r: msg.ExperimentRun, trace: Trace) -> float:
    """Where the run's scored part began: its metrics cover the last ``scored_s`` of the trace."""
    if r.metrics is None or not len(trace):
        return trace.t[0] if len(trace) else 0.0
    return max(trace.t[0], trace.t[-1] - r.metrics.scored_s)


def _run_title(r: msg.ExperimentRun, wrap: bool = False) -> str:
    c = r.condition
    m = r.metrics
    scored = "nothing scored" if m is None else (f"RMS {100 * m.rms_error_m:.1f} cm, lag-removed "
                                                f"{100 * m.lag_removed_error_m:.1f} cm at {m.lag_s:.1f} s")
    return (f"run {r.run}: T {c.loop_delay_s:g} s, {_aids(c)}, cap {c.max_hz:g} Hz, attempt {c.attempt}/"
            f"{c.attempts}{chr(10) if wrap else '; '}{scored}; {r.rating or 'unrated'}")

