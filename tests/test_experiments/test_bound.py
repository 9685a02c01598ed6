"""The MS-04 bound (seed eq. 7 / A22) and the FILTER's corner against it, from hand-computed values."""

from __future__ import annotations

import math

import pytest

from experiments import bound
from workstation_ui.model.delay import FILTER_TAU_PER_RTT


def test_the_digest_example_two_seconds_at_half_damping() -> None:
    # arccos(0.5) / (2 sqrt(0.75)) = (pi/3) / 1.7321 = 0.6046 rad/s = 0.09623 Hz
    assert bound.bound_rad_s(2.0, 0.5) == pytest.approx(0.604600, rel=1e-5)
    assert bound.bound_hz(2.0, 0.5) == pytest.approx(0.096225, rel=1e-4)
    assert bound.bound_hz(2.0) == bound.bound_hz(2.0, bound.DEFAULT_ZETA)


@pytest.mark.parametrize("delay", [0.5, 2.0, 4.0, 10.0])
def test_the_family_runs_from_quarter_over_t_to_one_over_two_pi_t(delay: float) -> None:
    assert bound.bound_hz(delay, 0.0) == pytest.approx(0.25 / delay, rel=1e-12)
    assert bound.bound_hz(delay, 1.0) == pytest.approx(1.0 / (2.0 * math.pi * delay), rel=1e-12)
    # zeta = 1 is the limit of the formula, not a jump.
    assert bound.bound_hz(delay, 1.0 - 1e-7) == pytest.approx(bound.bound_hz(delay, 1.0), rel=1e-5)
    values = [bound.bound_hz(delay, z) for z in (0.0, 0.1, 0.5, 0.9, 1.0)]
    assert values == sorted(values, reverse=True)  # more damping, less bandwidth


def test_no_delay_no_bound() -> None:
    assert bound.bound_hz(0.0) == math.inf
    assert bound.delay_bound_s(0.0) == math.inf


@pytest.mark.parametrize("zeta", [0.0, 0.1, 0.5, 0.9, 1.0])
@pytest.mark.parametrize("delay", [0.3, 2.0, 4.0])
def test_delay_bound_is_the_inverse(delay: float, zeta: float) -> None:
    f = bound.bound_hz(delay, zeta)
    assert bound.delay_bound_s(f, zeta) == pytest.approx(delay, rel=1e-12)


def test_the_seed_tracking_frequency() -> None:
    # 0.03 Hz at zeta 0.5: T = 0.6046 / (2 pi 0.03) / ... = (pi/3)/sqrt(0.75) / (2 pi 0.03) = 6.415 s
    assert bound.delay_bound_s(0.03, 0.5) == pytest.approx(6.4150, rel=1e-4)


@pytest.mark.parametrize(("call", "name"), [
    (lambda: bound.bound_hz(-1.0), "loop delay"),
    (lambda: bound.bound_hz(math.nan), "loop delay"),
    (lambda: bound.bound_hz(math.inf), "loop delay"),
    (lambda: bound.bound_hz(2.0, -0.1), "zeta"),
    (lambda: bound.bound_hz(2.0, 1.5), "zeta"),
    (lambda: bound.delay_bound_s(-0.1), "frequency"),
    (lambda: bound.delay_bound_s(math.nan), "frequency"),
    (lambda: bound.delay_bound_s(0.03, 2.0), "zeta"),
])
def test_bad_inputs_are_refused_by_name(call, name: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=name):
        call()


def test_filter_corner_is_point_six_four_over_t() -> None:
    assert bound.filter_corner_hz(2.0, 0.25) == pytest.approx(0.63662 / 2.0, rel=1e-5)
    assert bound.filter_corner_hz(0.0, 0.25) is None
    assert bound.filter_corner_hz(2.0, 0.0) is None


@pytest.mark.parametrize("delay", [0.5, 2.0, 4.0, 8.0])
def test_the_station_filter_corner_is_two_and_a_half_to_four_times_the_bound(delay: float) -> None:
    corner = bound.filter_corner_hz(delay, FILTER_TAU_PER_RTT)
    assert corner is not None
    assert corner / bound.bound_hz(delay, 0.0) == pytest.approx(2.0 / math.pi * 4.0, rel=1e-9)  # 2.55
    assert corner / bound.bound_hz(delay, 1.0) == pytest.approx(4.0, rel=1e-9)
    for zeta in bound.ZETA_FAMILY:
        assert 2.5 < corner / bound.bound_hz(delay, zeta) < 4.0 + 1e-9
        # A first-order filter passes the bound nearly whole: 93 to 97 % of the amplitude (delay.py's docstring).
        gain = 1.0 / math.sqrt(1.0 + (bound.bound_hz(delay, zeta) / corner) ** 2)
        assert 0.93 < gain < 0.97
