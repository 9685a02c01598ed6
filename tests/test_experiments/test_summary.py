"""The summary by condition: kept runs grouped by delay and aids, means and rating counts."""

from __future__ import annotations

import math

import pytest

from experiments.summary import format_rows, summary_rows
from server.protocol import messages as msg


def _run(n: int, delay: float, predictor: bool, rms: float | None, rating: msg.Rating | None, kept: bool = True,
         mw: float | None = 0.5, condition: int = 1) -> msg.ExperimentRun:
    cond = msg.ExperimentCondition(condition=condition, attempt=1, attempts=1, loop_delay_s=delay,
                                   predictor=predictor, filter=False, rate_limit=False, max_hz=0.03, duration_s=60.0,
                                   input="keys")
    m = None if rms is None else msg.TrackingMetrics(
        rms_error_m=rms, lag_removed_error_m=rms / 2, lag_s=delay + 0.5, move_and_wait_fraction=mw, wait_s=1.0,
        move_s=1.0, limit_s=0.0, limit_fraction=0.1, scored_s=50.0, samples=100)
    return msg.ExperimentRun(run=n, condition=cond, metrics=m, rating=rating, kept=kept,
                             bound_hz=0.0962 if delay == 2.0 else None)


RUNS = [
    _run(1, 2.0, False, 0.04, "marginal", condition=2),
    _run(2, 0.0, False, 0.01, "satisfactory", condition=1),
    _run(3, 2.0, False, 0.02, "unsatisfactory", condition=3),
    _run(4, 2.0, False, 0.09, "unsatisfactory", kept=False, condition=3),  # a practice run: not counted
    _run(5, 2.0, True, 0.015, "satisfactory", mw=None, condition=4),
    _run(6, 2.0, False, 0.03, "marginal", condition=5),
    _run(7, 4.0, False, None, None, condition=6),  # kept but nothing scored: not counted
]


def test_rows_group_by_condition_with_counts() -> None:
    rows = summary_rows(RUNS)
    assert [(r.loop_delay_s, r.predictor, r.runs) for r in rows] == [(0.0, False, 1), (2.0, False, 3),
                                                                       (2.0, True, 1)]
    plain = rows[1]
    assert plain.rms_error_m == pytest.approx((0.04 + 0.02 + 0.03) / 3)
    assert plain.lag_removed_error_m == pytest.approx(0.015)
    assert plain.lag_s == pytest.approx(2.5)
    assert plain.move_and_wait_fraction == pytest.approx(0.5)
    assert plain.ratings == (("marginal", 2), ("unsatisfactory", 1))
    assert plain.rating_text == "Mx2 Ux1"
    assert plain.bound_hz == 0.0962 and rows[0].bound_hz is None
    assert (rows[2].aids, rows[2].move_and_wait_fraction, rows[2].rating_text) == ("predictor", None, "Sx1")
    assert rows[0].aids == "none"


def test_the_table_shows_each_row() -> None:
    text = format_rows(summary_rows(RUNS))
    lines = text.splitlines()
    assert len(lines) == 4 and "ratings" in lines[0]
    assert "2.0 s none" in lines[2] and "3.00cm" in lines[2] and "Mx2 Ux1" in lines[2] and "0.096" in lines[2]
    assert "predictor" in lines[3] and "--" in lines[3]


def test_no_kept_run_no_rows() -> None:
    assert summary_rows([]) == []
    assert summary_rows([RUNS[3]]) == []
    assert format_rows([]).count("\n") == 0
    assert not math.isnan(summary_rows(RUNS[:1])[0].rms_error_m)
