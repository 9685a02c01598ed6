"""A session's summary by condition (delay and compensations), with the ratings: the same rows in the station's
EXPERIMENT page and in ``fts-client experiment report`` (pure: no matplotlib)."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from server.protocol import messages as msg

RATINGS: tuple[msg.Rating, ...] = ("satisfactory", "marginal", "unsatisfactory")
SHORT = {"satisfactory": "S", "marginal": "M", "unsatisfactory": "U"}


def aids_text(predictor: bool, filter: bool, rate_limit: bool, none: str = "none") -> str:
    """The delay compensations on in a condition (MS-06, MS-07): ``predictor + filter``, or ``none``."""
    names = [n for n, on in (("predictor", predictor), ("filter", filter), ("rate limit", rate_limit)) if on]
    return " + ".join(names) or none


@dataclass(frozen=True)
class SummaryRow:
    """One condition (loop delay, aids, frequency cap) over the kept runs of every repeat of it."""

    loop_delay_s: float
    predictor: bool
    filter: bool
    rate_limit: bool
    max_hz: float
    runs: int
    """Kept runs (one per repeat of the condition)."""
    rms_error_m: float
    """Mean over the kept runs."""
    lag_removed_error_m: float
    lag_s: float
    move_and_wait_fraction: float | None
    limit_fraction: float
    ratings: tuple[tuple[str, int], ...]
    """(rating, count) of the kept runs, in :data:`RATINGS` order, zero counts left out."""
    bound_hz: float | None

    @property
    def aids(self) -> str:
        return aids_text(self.predictor, self.filter, self.rate_limit)

    @property
    def rating_text(self) -> str:
        return " ".join(f"{SHORT[r]}x{n}" for r, n in self.ratings) or "--"


def summary_rows(runs: Sequence[msg.ExperimentRun]) -> list[SummaryRow]:
    """The kept runs grouped by condition (delay, aids, cap), sorted by delay then aids."""
    groups: dict[tuple[float, bool, bool, bool, float], list[msg.ExperimentRun]] = {}
    for r in runs:
        if not r.kept or r.metrics is None:
            continue
        c = r.condition
        groups.setdefault((c.loop_delay_s, c.predictor, c.filter, c.rate_limit, c.max_hz), []).append(r)
    rows = []
    for (delay, predictor, filt, rate_limit, max_hz), group in sorted(groups.items()):
        ms = [r.metrics for r in group if r.metrics is not None]
        mw = [m.move_and_wait_fraction for m in ms if m.move_and_wait_fraction is not None]
        counts = Counter(r.rating for r in group if r.rating is not None)
        rows.append(SummaryRow(
            loop_delay_s=delay, predictor=predictor, filter=filt, rate_limit=rate_limit, max_hz=max_hz,
            runs=len(group), rms_error_m=_mean(m.rms_error_m for m in ms),
            lag_removed_error_m=_mean(m.lag_removed_error_m for m in ms), lag_s=_mean(m.lag_s for m in ms),
            move_and_wait_fraction=_mean(mw) if mw else None, limit_fraction=_mean(m.limit_fraction for m in ms),
            ratings=tuple((r, counts[r]) for r in RATINGS if counts[r]), bound_hz=group[0].bound_hz))
    return rows


def format_rows(rows: Sequence[SummaryRow]) -> str:
    """The summary as a fixed-width table (the report prints it; the page shows the same columns)."""
    head = (f"{'delay':>7} {'aids':<22} {'cap':>7} {'runs':>4} {'RMS':>8} {'lag-rm':>8} {'lag':>6} "
            f"{'m&w':>5} {'limit':>6} {'bound':>8}  ratings")
    lines = [head]
    for r in rows:
        mw = "--" if r.move_and_wait_fraction is None else f"{100 * r.move_and_wait_fraction:.0f}%"
        bound = "--" if r.bound_hz is None else f"{r.bound_hz:.3f}"
        lines.append(f"{r.loop_delay_s:>5.1f} s {r.aids:<22} {r.max_hz:>7.3f} {r.runs:>4} "
                     f"{100 * r.rms_error_m:>6.2f}cm {100 * r.lag_removed_error_m:>6.2f}cm {r.lag_s:>5.1f}s "
                     f"{mw:>5} {100 * r.limit_fraction:>5.0f}% {bound:>8}  {r.rating_text}")
    return "\n".join(lines)


def _mean(values: object) -> float:
    xs = [float(v) for v in values]  # type: ignore[attr-defined]
    return sum(xs) / len(xs) if xs else math.nan
