"""The scripted operators (experiments/subjects.py) on synthetic errors and on a delayed integrator: the fixed-gain
tracker is proportional, clipped and goes unstable through a long delay; the move-and-wait one moves by what it
sees, waits the display's lag without chasing, and settles; the two keys' levels and presses; the script's rating."""

from __future__ import annotations

import math
from collections import deque

import pytest

from experiments import subjects
from experiments.subjects import SETTLE_S, FixedGain, MoveAndWait, TwoKeys, key_level, key_levels, key_presses
from server.protocol import messages as msg

V_MAX = 0.15
DT = 0.01


def commands(op: subjects.Operator, errors: list[float], dt: float = DT) -> list[float]:
    return [op.command(i * dt, e) for i, e in enumerate(errors)]


def spans(cs: list[float], dt: float = DT) -> list[tuple[float, float, float]]:
    """(start, end, value) of each run of equal commands."""
    out: list[tuple[float, float, float]] = []
    for i, c in enumerate(cs):
        if out and out[-1][2] == c:
            out[-1] = (out[-1][0], (i + 1) * dt, c)
        else:
            out.append((i * dt, (i + 1) * dt, c))
    return out


def closed_loop(op: subjects.Operator, delay_s: float, target_m: float, seconds: float) -> list[tuple[float, float]]:
    """A tool that moves at command x V_MAX (an integrator), shown through ``delay_s``; the target steps to
    ``target_m`` at 0. Returns (tool, command) per step."""
    shown: deque[float] = deque([0.0] * (round(delay_s / DT) + 1))
    tool, out = 0.0, []
    for i in range(round(seconds / DT)):
        c = op.command(i * DT, target_m - shown[0])
        tool += c * V_MAX * DT
        shown.append(tool)
        shown.popleft()
        out.append((tool, c))
    return out


# --- fixed gain -----------------------------------------------------------------------------------------------


def test_fixed_gain_is_proportional_to_what_it_saw_a_reaction_time_ago_and_clipped() -> None:
    op = FixedGain(V_MAX, gain_per_s=1.5, reaction_s=0.3)
    errors = [0.0] * 100 + [0.02] * 100 + [1.0] * 100 + [-1.0] * 100
    cs = commands(op, errors)
    assert cs[129] == 0.0  # the step at 1.0 s is not acted on before 1.3 s
    assert cs[131] == pytest.approx(1.5 * 0.02 / V_MAX)
    assert cs[199] == pytest.approx(0.2)
    assert cs[240] == 1.0 and cs[340] == -1.0  # clipped at full deflection
    assert FixedGain(V_MAX, reaction_s=0.0).command(0.0, -0.003) == pytest.approx(-0.02)


def test_fixed_gain_goes_unstable_through_a_long_delay_and_not_without_one() -> None:
    # An integrator in a loop of gain K and delay T + reaction oscillates with growing amplitude once
    # K (T + reaction) > pi / 2 (1 x 2.3 here, the MS-04 bound's regime), until full deflection bounds it.
    settled = closed_loop(FixedGain(V_MAX), 0.0, 0.05, 30.0)
    assert abs(settled[-1][0] - 0.05) < 1e-3
    unstable = closed_loop(FixedGain(V_MAX), 2.0, 0.05, 60.0)
    swing = [abs(x - 0.05) for x, _ in unstable]
    assert max(swing[-1000:]) > 4 * 0.05  # swinging across the target by more than the step it was to follow
    assert sum(abs(c) >= 0.999 for _, c in unstable[-1000:]) > 100  # swinging from stop to stop


# --- move and wait --------------------------------------------------------------------------------------------


def test_move_and_wait_moves_by_the_error_it_sees_then_waits_the_lag_without_chasing() -> None:
    # The display keeps showing the same 3 cm error (a delayed picture): the operator moves once for the time
    # 3 cm takes at half deflection, lets go, and does not move again until the lag, the tool's coasting and its
    # reaction are over, though the error it sees has not changed.
    op = MoveAndWait(V_MAX, wait_s=2.0, reaction_s=0.3, threshold_m=0.01, level=0.5)
    cs = commands(op, [0.03] * 500)
    s = spans(cs)
    move = 0.03 / (0.5 * V_MAX)  # 0.4 s
    assert s[0] == (0.0, pytest.approx(0.3), 0.0)
    assert s[1][2] == 0.5 and s[1][1] - s[1][0] == pytest.approx(move, abs=DT + 1e-9)
    assert s[2][2] == 0.0 and s[2][1] - s[2][0] == pytest.approx(2.0 + SETTLE_S + 0.3, abs=DT + 1e-9)
    assert s[3][2] == 0.5  # only then a second look, and a second move
    assert op.moves == 2


def test_move_and_wait_leaves_a_small_error_alone_and_moves_toward_the_target() -> None:
    op = MoveAndWait(V_MAX, wait_s=0.0, reaction_s=0.0, threshold_m=0.01)
    assert commands(op, [0.009] * 100) == [0.0] * 100
    assert op.command(1.0, -0.05) == -0.5


def test_move_and_wait_settles_through_a_long_delay_where_fixed_gain_does_not() -> None:
    for delay in (0.0, 2.0, 4.0):
        op = subjects.make_operator("move-and-wait", V_MAX, delay, predictor=False)
        run = closed_loop(op, delay, 0.05, 60.0)
        final = [x for x, _ in run[-500:]]
        assert max(abs(x - 0.05) for x in final) < 0.01 + 0.5 * V_MAX * DT, delay
        overshoot = max(x for x, _ in run) - 0.05
        assert overshoot < 0.01, (delay, overshoot)  # it never chased the stale picture past the target
        assert sum(abs(c) >= 0.999 for _, c in run) == 0


def test_make_operator_waits_the_displays_lag() -> None:
    without = subjects.make_operator("move-and-wait", V_MAX, 4.0, predictor=False)
    with_predictor = subjects.make_operator("move-and-wait", V_MAX, 4.0, predictor=True)
    assert isinstance(without, MoveAndWait) and without.wait_s == 4.0
    assert isinstance(with_predictor, MoveAndWait) and with_predictor.wait_s == 0.0
    assert isinstance(subjects.make_operator("fixed-gain", V_MAX, 4.0, predictor=False), FixedGain)
    with pytest.raises(ValueError, match="operator must be one of"):
        subjects.make_operator("chase", V_MAX, 0.0, predictor=False)  # type: ignore[arg-type]


def test_reset_forgets_what_was_seen_and_the_move_under_way() -> None:
    op = MoveAndWait(V_MAX, wait_s=1.0, reaction_s=0.0)
    assert op.command(0.0, 0.05) == 0.5
    op.reset()
    assert op.phase == "assess" and op.command(0.0, 0.0) == 0.0


# --- the two keys ---------------------------------------------------------------------------------------------


def test_key_levels_and_the_level_nearest_a_command() -> None:
    assert key_levels(0.5) == (-1.0, -0.5, 0.0, 0.5, 1.0)
    assert key_levels(0.3) == (-1.0, -0.9, -0.6, -0.3, 0.0, 0.3, 0.6, 0.9, 1.0)
    assert key_level(0.2, 0.5) == 0.0
    assert key_level(0.25, 0.5) == 0.0  # a tie holds the key back
    assert key_level(0.3, 0.5) == 0.5
    assert key_level(-0.8, 0.5) == -1.0
    assert key_level(5.0, 0.5) == 1.0
    with pytest.raises(ValueError, match="key step"):
        key_levels(0.0)


def test_key_presses_step_to_the_nearest_reachable_level() -> None:
    assert key_presses(0.0, 1.0, 0.5) == ["+", "+"]
    assert key_presses(0.5, -0.5, 0.5) == ["-", "-"]
    assert key_presses(0.5, 0.4, 0.5) == []
    assert key_presses(0.9, 1.0, 0.3) == ["+"]
    assert key_presses(1.0, 0.6, 0.3) == ["-"]  # 0.7 is the nearest the keys reach from the clipped top
    assert key_presses(0.0, 3.0, 0.5) == ["+", "+"]


def test_two_keys_follow_a_move_and_wait_operator() -> None:
    keys = TwoKeys(0.5)
    op = MoveAndWait(V_MAX, wait_s=0.0, reaction_s=0.0)
    presses = [keys.presses(op.command(i * DT, e)) for i, e in enumerate([0.03] * 50)]
    assert presses[0] == ["+"] and keys.level in (0.0, 0.5)
    assert sum(len(p) for p in presses) == 2 * op.moves  # one press to move, one to stop, per move
    keys.sync(-1.0)
    assert keys.presses(0.0) == ["+", "+"] and keys.level == 0.0


# --- the script's rating ----------------------------------------------------------------------------------------


def metrics(rms: float, limit: float = 0.0) -> msg.TrackingMetrics:
    return msg.TrackingMetrics(rms_error_m=rms, lag_removed_error_m=rms / 4, lag_s=1.0, move_and_wait_fraction=0.8,
                               wait_s=8.0, move_s=2.0, limit_s=10 * limit, limit_fraction=limit, scored_s=10.0,
                               samples=300)


def test_rating_rule_of_the_scripted_subject() -> None:
    amplitude = 0.07
    assert subjects.rate_run(metrics(0.01), amplitude)[0] == "satisfactory"
    assert subjects.rate_run(metrics(0.04), amplitude)[0] == "marginal"
    assert subjects.rate_run(metrics(0.07), amplitude)[0] == "unsatisfactory"
    assert subjects.rate_run(metrics(0.01, limit=0.2), amplitude)[0] == "unsatisfactory"
    assert subjects.rate_run(None, amplitude) == ("unsatisfactory", "nothing scored")
    rating, why = subjects.rate_run(metrics(0.04), amplitude)
    assert "RMS 4.0 cm = 0.57 of the target's 7.0 cm" in why


def test_bad_parameters_are_refused_naming_them() -> None:
    with pytest.raises(ValueError, match="v_max_m_s"):
        FixedGain(0.0)
    with pytest.raises(ValueError, match="wait_s"):
        MoveAndWait(V_MAX, wait_s=math.nan)
    with pytest.raises(ValueError, match="level"):
        MoveAndWait(V_MAX, wait_s=0.0, level=1.5)
    with pytest.raises(ValueError, match="reaction_s"):
        FixedGain(V_MAX, reaction_s=-1.0)
