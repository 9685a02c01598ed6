"""The MS-05 metrics on synthetic traces whose values are worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments import metrics
from experiments.metrics import Trace
from server.protocol import messages as msg


def _trace(t: np.ndarray, target: np.ndarray, tool: np.ndarray, command: np.ndarray | None = None) -> Trace:
    tr = Trace()
    cmd = np.zeros_like(t) if command is None else command
    for row in zip(t.tolist(), target.tolist(), tool.tolist(), cmd.tolist(), strict=True):
        tr.append(*row)
    return tr


def _sine(amplitude: float, f: float, shift_s: float = 0.0, end_s: float = 60.0, dt: float = 1 / 30) -> Trace:
    t = np.arange(0.0, end_s + 1e-9, dt)
    target = amplitude * np.sin(2 * np.pi * f * t)
    tool = amplitude * np.sin(2 * np.pi * f * (t - shift_s))
    return _trace(t, target, tool)


def test_a_constant_offset() -> None:
    tr = _sine(0.05, 0.1)
    offset = _trace(np.asarray(tr.t), np.asarray(tr.target), np.asarray(tr.target) + 0.012)
    assert metrics.rms_error(offset) == pytest.approx(0.012, rel=1e-9)
    # Over whole cycles (10 .. 50 s at 0.1 Hz) no lag beats none: a lag only adds the target's own change.
    lagged, lag = metrics.lag_removed_error(offset, 2.0, start_s=10.0, end_s=50.0)
    assert (lagged, lag) == (pytest.approx(0.012, rel=1e-6), 0.0)


def test_a_sine_against_a_shifted_sine() -> None:
    a, f, tau = 0.05, 0.1, 1.0
    tr = _sine(a, f, shift_s=tau)
    # tool - target = -2A sin(pi f tau) cos(2 pi f (t - tau/2)): RMS 2A sin(pi f tau) / sqrt 2 over whole cycles.
    expected = 2 * a * math.sin(math.pi * f * tau) / math.sqrt(2)
    assert expected == pytest.approx(0.021850, rel=1e-4)
    assert metrics.rms_error(tr, 10.0, 50.0) == pytest.approx(expected, rel=2e-3)
    lagged, lag = metrics.lag_removed_error(tr, loop_delay_s=0.5, start_s=10.0, end_s=50.0)
    assert lag == pytest.approx(tau, abs=metrics.GRID_S / 2)
    assert lagged < 1e-4  # only the 30 Hz samples' linear interpolation is left
    m = metrics.tracking_metrics(tr, 0.5, 10.0, 50.0)
    assert m is not None
    assert (m.rms_error_m, m.lag_removed_error_m, m.lag_s) == (
        pytest.approx(expected, rel=2e-3), pytest.approx(lagged), pytest.approx(lag))
    assert m.scored_s == pytest.approx(40.0, abs=1 / 30)


def test_the_lag_search_stops_at_twice_the_loop_delay_plus_the_margin() -> None:
    tr = _sine(0.05, 0.02, shift_s=6.0, end_s=200.0)
    _, lag = metrics.lag_removed_error(tr, loop_delay_s=1.0, start_s=20.0)
    assert lag == pytest.approx(2 * 1.0 + metrics.LAG_MARGIN_S)  # the shift is beyond the search: its edge wins
    _, lag = metrics.lag_removed_error(tr, loop_delay_s=4.0, start_s=20.0)
    assert lag == pytest.approx(6.0, abs=metrics.GRID_S / 2)


def test_irregular_sampling_weighs_time_not_samples() -> None:
    # Error 0 for 10 s sampled at 100 Hz, then 0.02 m for 10 s sampled at 1 Hz: per unit time the RMS is
    # 0.02 sqrt(1/2); per sample it would be about 0.02 sqrt(11 / 1011).
    dense = np.arange(0.0, 10.0 - 1e-9, 0.01)
    sparse = np.arange(10.0, 20.0 + 1e-9, 1.0)
    t = np.concatenate([dense, sparse])
    target = np.zeros_like(t)
    tool = np.where(t >= 10.0, 0.02, 0.0)
    tr = _trace(t, target, tool)
    assert metrics.rms_error(tr) == pytest.approx(0.02 * math.sqrt(0.5), rel=5e-3)
    # The same for the time at the limit: each sample's command holds until the next one.
    command = np.where(t >= 10.0, 1.0, 0.5)
    at, fraction = metrics.time_at_limit(_trace(t, target, tool, command))
    assert (at, fraction) == (pytest.approx(10.0), pytest.approx(0.5))


# A command pattern (one sample a second): move 1 s, rest 2 s, full deflection 1 s, rest 2 s to the end.
PATTERN_T = np.arange(7.0)
PATTERN_CMD = np.array([0.5, 0.0, 0.01, 1.0, 0.0, 0.0, 0.0])


def _pattern() -> Trace:
    return _trace(PATTERN_T, np.zeros(7), np.zeros(7), PATTERN_CMD)


def test_move_and_wait_counts_rest_between_moves_only() -> None:
    # Moving: 0-1 s and 3-4 s. The rest 1-3 s ends in a move (waiting, 0.01 is inside the deadband); the
    # trailing rest 4-6 s ends in none, so it is not waiting.
    fraction, wait, move = metrics.move_and_wait(_pattern())
    assert (fraction, wait, move) == (pytest.approx(0.5), pytest.approx(2.0), pytest.approx(2.0))


def test_move_and_wait_within_a_window() -> None:
    # From 2 s: the rest 2-3 s, then the move 3-4 s.
    fraction, wait, move = metrics.move_and_wait(_pattern(), start_s=2.0)
    assert (fraction, wait, move) == (pytest.approx(0.5), pytest.approx(1.0), pytest.approx(1.0))
    # Up to 3.5 s: the move is cut at the window's end.
    fraction, wait, move = metrics.move_and_wait(_pattern(), end_s=3.5)
    assert (wait, move) == (pytest.approx(2.0), pytest.approx(1.5))
    assert fraction == pytest.approx(2.0 / 3.5)


def test_a_continuous_tracker_never_waits_and_no_motion_has_no_fraction() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    assert metrics.move_and_wait(_trace(t, t * 0, t * 0, np.full_like(t, -0.3))) == (0.0, 0.0, pytest.approx(9.9))
    assert metrics.move_and_wait(_trace(t, t * 0, t * 0)) == (None, 0.0, 0.0)
    assert metrics.move_and_wait(Trace()) == (None, 0.0, 0.0)


def test_time_at_the_limit() -> None:
    at, fraction = metrics.time_at_limit(_pattern())
    assert (at, fraction) == (pytest.approx(1.0), pytest.approx(1.0 / 6.0))
    negative = _trace(PATTERN_T, np.zeros(7), np.zeros(7), -PATTERN_CMD)
    assert metrics.time_at_limit(negative) == (pytest.approx(1.0), pytest.approx(1.0 / 6.0))
    assert metrics.time_at_limit(Trace()) == (0.0, 0.0)


def test_too_few_samples_score_nothing() -> None:
    one = _trace(np.array([0.0]), np.array([0.0]), np.array([0.1]))
    assert math.isnan(metrics.rms_error(one))
    assert all(math.isnan(v) for v in metrics.lag_removed_error(one, 1.0))
    assert metrics.tracking_metrics(one, 1.0) is None
    assert metrics.tracking_metrics(_sine(0.05, 0.1, end_s=5.0), 1.0, start_s=10.0) is None


def test_the_error_histogram() -> None:
    t = np.arange(10.0)
    tool = np.array([-0.02, -0.02, 0.0, 0.0, 0.0, 0.0, 0.01, 0.02, 0.02, 0.5])
    centres, counts = metrics.error_histogram(_trace(t, np.zeros(10), tool), start_s=1.0, bins=5, half_width_m=0.025)
    assert centres == pytest.approx([-0.02, -0.01, 0.0, 0.01, 0.02])
    # From 1 s: one -0.02, four 0.0, one 0.01, two 0.02 and 0.5 clipped into the top bin.
    assert counts == [1, 0, 4, 1, 3]
    assert metrics.error_histogram(Trace()) == ([], [])
    centres, counts = metrics.error_histogram(_trace(t, np.zeros(10), tool))
    assert len(centres) == len(counts) == 21 and sum(counts) == 10 and max(centres) < 0.5


def _run(n: int, rms: float | None, aborted: bool = False) -> msg.ExperimentRun:
    cond = msg.ExperimentCondition(condition=1, attempt=n, attempts=3, loop_delay_s=2.0, predictor=False,
                                   filter=False, rate_limit=False, max_hz=0.03, duration_s=60.0, input="keys")
    m = None if rms is None else msg.TrackingMetrics(
        rms_error_m=rms, lag_removed_error_m=rms, lag_s=0.0, move_and_wait_fraction=None, wait_s=0.0,
        move_s=0.0, limit_s=0.0, limit_fraction=0.0, scored_s=50.0, samples=100)
    return msg.ExperimentRun(run=n, condition=cond, metrics=m, aborted=aborted)


def test_the_best_attempt_is_the_least_rms_of_the_scored_ones() -> None:
    assert metrics.best_attempt([_run(1, 0.03), _run(2, 0.01), _run(3, 0.02)]) == 1
    assert metrics.best_attempt([_run(1, 0.03), _run(2, None), _run(3, 0.001, aborted=True)]) == 0
    assert metrics.best_attempt([_run(1, None)]) is None
    assert metrics.best_attempt([]) is None
