"""Command shapers (server/sim/shaping.py) against the seed's equations (SS-02, SS-03, SS-06, SS-07) and on an
ideal mode: every sequence sums to 1, ZV and ZVD zero the seed's Eq. 1 (and Eq. 2) at the design frequency,
EI holds its tolerance there with zeros either side, the digital sequence meets every SS-07 constraint and is
the shortest that does, and a shaped velocity step leaves an oscillator of the design frequency at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from server.sim import shaping as S

F, ZETA = 0.57, 0.02  # Hz: of the order the seed's 22-sample sequence implies (digest SS-07, an inference)


@pytest.mark.parametrize("make", [S.zv, S.zvd, S.ei])
def test_every_shaper_sums_to_one_and_starts_at_zero(make) -> None:  # noqa: ANN001
    shaper = make(F, ZETA)
    assert shaper.amplitudes.sum() == pytest.approx(1.0, abs=1e-12)
    assert shaper.times_s[0] == 0.0 and np.all(np.diff(shaper.times_s) > 0)
    assert np.all(shaper.amplitudes > 0)


def test_zv_solves_eq_1_and_zvd_eq_1_and_eq_2_at_the_design_frequency() -> None:
    zv, zvd = S.zv(F, ZETA), S.zvd(F, ZETA)
    assert max(map(abs, S.constraint_residuals(zv.amplitudes, zv.times_s, F, ZETA, 0))) < 1e-12
    for order in (0, 1):
        assert max(map(abs, S.constraint_residuals(zvd.amplitudes, zvd.times_s, F, ZETA, order))) < 1e-12
    assert zv.residual(F) < 1e-6 and zvd.residual(F) < 1e-6
    # Robustness (SS-03): ZVD's residual is flat at the design frequency, ZV's is not.
    assert zvd.residual(1.1 * F) < 0.5 * zv.residual(1.1 * F)
    assert zvd.duration_s == pytest.approx(2 * zv.duration_s)


def test_ei_holds_its_tolerance_at_the_design_frequency_with_zeros_either_side() -> None:
    ei = S.ei(F, 0.0)
    assert ei.residual(F) == pytest.approx(S.EI_VTOL, abs=1e-9)  # exact undamped
    for lo, hi in ((0.6 * F, F), (F, 1.4 * F)):
        zero = minimize_scalar(lambda f: float(ei.residual(f)), bounds=(lo, hi), method="bounded",
                               options={"xatol": 1e-10})
        assert zero.fun < 1e-6
    span = np.linspace(0.75 * F, 1.25 * F, 101)  # wider insensitivity than ZVD at the same duration
    assert ei.residual(span).max() < S.zvd(F, 0.0).residual(span).max()
    assert S.ei(F, ZETA).residual(F) <= S.EI_VTOL


def test_the_digital_sequence_meets_every_ss07_constraint_and_is_the_shortest() -> None:
    design = S.digital_robust(F, ZETA)
    s = design.shaper
    steps = s.times_s / S.RMS_SERVO_PERIOD_S
    assert np.allclose(steps, np.rint(steps), atol=1e-9), "impulses on the 0.08 s servo samples (SS-06)"
    for order in (0, 1):  # Eq. 1 and Eq. 2
        assert max(map(abs, S.constraint_residuals(s.amplitudes, s.times_s, F, ZETA, order))) < 1e-9
    assert s.amplitudes.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.all(s.amplitudes >= 0) and np.all(s.amplitudes <= 1.0)
    sin3, cos3 = S.constraint_residuals(s.amplitudes, s.times_s, F, ZETA, 2)
    assert max(abs(sin3), abs(cos3)) <= design.eq3 + 1e-9
    assert S._digital_lp(design.periods, F, ZETA, S.RMS_SERVO_PERIOD_S, 1.0, False) is None, \
        "one sample shorter must be infeasible"
    assert s.residual(F) < 1e-6
    # The seed's RMS sequence (SS-07): 22 periods, 1.76 s, five non-zero impulses.
    assert design.periods == 22 and len(s.amplitudes) == 5


def test_a_tighter_limit_lengthens_the_digital_sequence() -> None:
    loose, tight = S.digital_robust(F, ZETA), S.digital_robust(F, ZETA, limit=0.2)
    assert tight.periods > loose.periods and tight.shaper.amplitudes.max() <= 0.2 + 1e-9


def test_digitisation_error_is_ss06s_rule() -> None:
    half_period = 1 / (2 * F * math.sqrt(1 - ZETA**2))
    assert S.digitisation_error(F, ZETA) == pytest.approx(0.08 / (4 * half_period))
    zvd = S.zvd(F, ZETA)
    rounded = zvd.on_grid(0.08)
    assert rounded.amplitudes.sum() == pytest.approx(1.0)
    assert rounded.residual(F) < 2 * S.digitisation_error(F, ZETA)  # rounding costs about what SS-06 says


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_frequencies_are_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="shaper frequency"):
        S.zvd(bad)
    with pytest.raises(ValueError, match="damping ratio"):
        S.zv(F, 1.0)


def oscillator_residual(command: np.ndarray, dt: float, freq_hz: float, zeta: float) -> float:
    """A mode of ``freq_hz`` driven through its base by a velocity command: the amplitude of the deflection
    left once the command has ended (exact discretisation of x'' + 2 zeta w x' + w^2 x = -a_base)."""
    w = 2 * math.pi * freq_hz
    x = v = 0.0
    prev = 0.0
    peak_after = 0.0
    sub = 20
    h = dt / sub
    for k, u in enumerate(np.concatenate([command, np.zeros(int(20 / dt))])):
        accel = (u - prev) / dt
        prev = u
        for _ in range(sub):
            a = -accel - 2 * zeta * w * v - w * w * x
            v += a * h
            x += v * h
        if k >= len(command):
            peak_after = max(peak_after, math.hypot(x, v / w))
    return peak_after


def test_a_shaped_velocity_step_leaves_the_mode_at_rest() -> None:
    dt = S.RMS_SERVO_PERIOD_S
    step = np.concatenate([np.ones(int(3.0 / dt)), np.zeros(int(1.0 / dt))])  # to full rate and back (SS-08)
    unshaped = oscillator_residual(step, dt, F, ZETA)
    for shaper in (S.zvd(F, ZETA), S.digital_robust(F, ZETA).shaper):
        filt = S.ShapedCommand(shaper, dt, channels=1)
        shaped = np.array([filt.step(np.array([u]))[0] for u in step] +
                          [filt.step(np.array([0.0]))[0] for _ in range(int(shaper.duration_s / dt) + 2)])
        assert shaped.sum() * dt == pytest.approx(step.sum() * dt, rel=1e-9)  # the same distance moved
        assert oscillator_residual(shaped, dt, F, ZETA) < unshaped / 10, shaper.name
        assert filt.settled
