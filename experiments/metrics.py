"""The metrics of one tracking run (seed MS-05; docs/experiments.md, "Metrics").

A run's :class:`Trace` holds, per sample, the time since the run started, the target and the tool along the task's
axis (where they really were at that instant, not as shown), and the command then (-1..1 of full deflection).
Over its scored part (from the protocol's ``scored_from_s`` to the run's end):

- **RMS error**: tool - target at the same instant, on a uniform grid (:data:`GRID_S`) linearly interpolated
  from the samples, so an irregular refresh weighs every moment alike.
- **Lag-removed error**: the least RMS of tool(t) - target(t - lag) over lags from 0 to twice the loop delay plus
  :data:`LAG_MARGIN_S`, and that lag. No display beats causality (MS-02): the loop delay is the least lag there
  can be, and a good tracker's lag is that delay plus its own reaction; a move-and-wait operator's is up to
  about one loop delay more (it waits a loop delay between moves). The error left is what the operator's loop
  adds. The target before the run's start is where it started (it was still).
- **Move-and-wait fraction**: as the run metrics define it (``recording/metrics.py``): the command holds from one
  sample to the next; time with it above the deadband is moving, time at rest that ends in a move is waiting,
  and the fraction is waiting / (waiting + moving). A continuous tracker scores near 0, the seed's move-and-wait
  operator near 1.
- **Time at the controller's limit**: the command at full deflection (:data:`LIMIT`), in seconds and as a
  fraction of the scored time: a loop that has gone unstable swings from stop to stop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from server.protocol import messages as msg

GRID_S = 0.02
"""The uniform grid the errors are taken on (s): finer than the station's 30 Hz refresh."""
LAG_MARGIN_S = 3.0
"""Lags searched beyond twice the loop delay (s): a person's reaction and the display's own lag fit well inside."""
DEADBAND = 0.02
"""A command this small (fraction of full deflection) is at rest: the hand controllers' deadband."""
LIMIT = 0.999
"""A command at least this large (fraction of full deflection) is at the controller's limit."""


@dataclass
class Trace:
    """One run's samples, in time order (every list the same length)."""

    t: list[float] = field(default_factory=list)
    """Seconds since the run started."""
    target: list[float] = field(default_factory=list)
    tool: list[float] = field(default_factory=list)
    command: list[float] = field(default_factory=list)
    target_seen: list[float] = field(default_factory=list)
    """The target as the display showed it (delayed by the downlink)."""
    tool_seen: list[float] = field(default_factory=list)
    """The tool as the display showed it (delayed, or the predictor's phantom)."""

    def __len__(self) -> int:
        return len(self.t)

    def append(self, t: float, target: float, tool: float, command: float, target_seen: float = math.nan,
               tool_seen: float = math.nan) -> None:
        self.t.append(t)
        self.target.append(target)
        self.tool.append(tool)
        self.command.append(command)
        self.target_seen.append(target_seen)
        self.tool_seen.append(tool_seen)


def _window(trace: Trace, start_s: float, end_s: float | None) -> np.ndarray:
    t = np.asarray(trace.t, dtype=float)
    keep = t >= start_s - 1e-12
    if end_s is not None:
        keep &= t <= end_s + 1e-12
    return keep


def _grid(t: np.ndarray) -> np.ndarray:
    n = int(math.floor((t[-1] - t[0]) / GRID_S + 1e-9)) + 1
    return t[0] + GRID_S * np.arange(n)


def rms_error(trace: Trace, start_s: float = 0.0, end_s: float | None = None) -> float:
    """RMS of tool - target over ``[start_s, end_s]`` (m); nan with fewer than two samples there."""
    keep = _window(trace, start_s, end_s)
    t = np.asarray(trace.t, dtype=float)[keep]
    if len(t) < 2:
        return math.nan
    g = _grid(t)
    e = np.interp(g, t, np.asarray(trace.tool)[keep]) - np.interp(g, t, np.asarray(trace.target)[keep])
    return float(np.sqrt(np.mean(e * e)))


def lag_removed_error(trace: Trace, loop_delay_s: float, start_s: float = 0.0,
                      end_s: float | None = None) -> tuple[float, float]:
    """(least RMS of tool(t) - target(t - lag), that lag) over lags 0 .. 2 ``loop_delay_s`` + :data:`LAG_MARGIN_S`
    on the :data:`GRID_S` grid; (nan, nan) with fewer than two samples in the window."""
    keep = _window(trace, start_s, end_s)
    t_all = np.asarray(trace.t, dtype=float)
    t = t_all[keep]
    if len(t) < 2:
        return math.nan, math.nan
    g = _grid(t)
    tool = np.interp(g, t, np.asarray(trace.tool)[keep])
    target_t, target_x = t_all, np.asarray(trace.target, dtype=float)
    lags = GRID_S * np.arange(int(round((2.0 * loop_delay_s + LAG_MARGIN_S) / GRID_S)) + 1)
    best = (math.inf, 0.0)
    for lag in lags:
        # np.interp holds the first sample before the trace: the target was still where the run started.
        e = tool - np.interp(g - lag, target_t, target_x)
        rms = float(np.sqrt(np.mean(e * e)))
        if rms < best[0] - 1e-15:
            best = (rms, float(lag))
    return best


def _holds(trace: Trace, start_s: float, end_s: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Each sample's command and how long it holds (to the next sample, cut at the window's end)."""
    t = np.asarray(trace.t, dtype=float)
    c = np.asarray(trace.command, dtype=float)
    end = t[-1] if end_s is None else min(end_s, t[-1]) if len(t) else 0.0
    nxt = np.minimum(np.append(t[1:], t[-1]) if len(t) else t, end)
    start = np.maximum(t, start_s)
    dt = np.clip(nxt - start, 0.0, None)
    keep = t <= end + 1e-12
    return c[keep], dt[keep]


def move_and_wait(trace: Trace, start_s: float = 0.0, end_s: float | None = None,
                  deadband: float = DEADBAND) -> tuple[float | None, float, float]:
    """(fraction, wait_s, move_s): waiting is rest that ends in a move; None as the fraction without a move."""
    if not len(trace):
        return None, 0.0, 0.0
    commands, holds = _holds(trace, start_s, end_s)
    wait = move = pending = 0.0
    for c, dt in zip(commands.tolist(), holds.tolist(), strict=True):
        if abs(c) > deadband:
            wait += pending
            pending = 0.0
            move += dt
        else:
            pending += dt
    used = wait + move
    return (wait / used if used > 0.0 else None), wait, move


def time_at_limit(trace: Trace, start_s: float = 0.0, end_s: float | None = None,
                  limit: float = LIMIT) -> tuple[float, float]:
    """(seconds, fraction of the scored time) with the command at full deflection."""
    if not len(trace):
        return 0.0, 0.0
    commands, holds = _holds(trace, start_s, end_s)
    total = float(holds.sum())
    at = float(holds[np.abs(commands) >= limit].sum())
    return at, (at / total if total > 0.0 else 0.0)


def tracking_metrics(trace: Trace, loop_delay_s: float, start_s: float = 0.0,
                     end_s: float | None = None) -> msg.TrackingMetrics | None:
    """Every metric of one run over ``[start_s, end_s]``; None with fewer than two samples there."""
    rms = rms_error(trace, start_s, end_s)
    if math.isnan(rms):
        return None
    lagged, lag = lag_removed_error(trace, loop_delay_s, start_s, end_s)
    fraction, wait, move = move_and_wait(trace, start_s, end_s)
    limit_s, limit_fraction = time_at_limit(trace, start_s, end_s)
    keep = _window(trace, start_s, end_s)
    t = np.asarray(trace.t, dtype=float)[keep]
    return msg.TrackingMetrics(rms_error_m=rms, lag_removed_error_m=lagged, lag_s=lag,
                               move_and_wait_fraction=fraction, wait_s=wait, move_s=move, limit_s=limit_s,
                               limit_fraction=limit_fraction, scored_s=float(t[-1] - t[0]), samples=int(len(t)))


def error_histogram(trace: Trace, start_s: float = 0.0, bins: int = 21,
                    half_width_m: float | None = None) -> tuple[list[float], list[int]]:
    """(bin centres, counts) of tool - target over the scored part, symmetric about zero (the page's and the
    report's histogram); the half width defaults to the largest error."""
    keep = _window(trace, start_s, None)
    e = (np.asarray(trace.tool, dtype=float) - np.asarray(trace.target, dtype=float))[keep]
    if not len(e):
        return [], []
    w = half_width_m if half_width_m is not None else max(float(np.max(np.abs(e))), 1e-6)
    counts, edges = np.histogram(np.clip(e, -w, w), bins=bins, range=(-w, w))
    return (0.5 * (edges[:-1] + edges[1:])).tolist(), counts.astype(int).tolist()


def best_attempt(runs: Sequence[msg.ExperimentRun]) -> int | None:
    """The index (into ``runs``) of the least RMS error among runs with metrics; None if none has any."""
    scored = [(r.metrics.rms_error_m, i) for i, r in enumerate(runs) if r.metrics is not None and not r.aborted]
    return min(scored)[1] if scored else None
