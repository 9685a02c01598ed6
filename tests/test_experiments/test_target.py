"""The target's motion (MS-05): reproducible from its seed, alternating peaks within the amplitudes, continuous,
still at the start, under a frequency cap that rises from ``start_hz`` to ``max_hz``."""

from __future__ import annotations

import math

import pytest

from experiments.protocol import TargetMotion
from experiments.target import Motion

SPEC = TargetMotion(max_hz=0.05, start_hz=0.01, amplitude_m=(0.04, 0.10), spread=0.3, still_s=2.0)
DURATION = 300.0


def test_the_same_seed_gives_the_same_motion() -> None:
    a, b, c = Motion(SPEC, DURATION, "s/1"), Motion(SPEC, DURATION, "s/1"), Motion(SPEC, DURATION, "s/2")
    ts = [0.5 * k for k in range(601)]
    assert a.positions(ts) == b.positions(ts)
    assert (a.times, a.peaks) == (b.times, b.peaks)
    assert a.positions(ts) != c.positions(ts)


@pytest.mark.parametrize("seed", ["a", "b", 3, 4])
def test_peaks_alternate_with_amplitudes_in_range(seed: str | int) -> None:
    m = Motion(SPEC, DURATION, seed)
    peaks = m.peaks[2:]  # after the start and the end of the still part
    assert len(peaks) >= 5
    lo, hi = SPEC.amplitude_m
    assert all(lo <= abs(p) <= hi for p in peaks)
    assert all(p * q < 0 for p, q in zip(peaks, peaks[1:], strict=False))
    # The amplitudes vary: no fixed peak (or midpoint) the operator could learn.
    assert len({round(abs(p), 6) for p in peaks}) == len(peaks)
    # At each peak the target is there, at rest.
    for t, p in zip(m.times[2:], peaks, strict=True):
        assert m.position(t) == pytest.approx(p, abs=1e-12)
        assert m.position(t - 1e-3) == pytest.approx(p, abs=1e-6)


def test_still_at_the_start_then_moving() -> None:
    m = Motion(SPEC, DURATION, 9)
    assert m.position(-1.0) == 0.0
    assert all(m.position(0.05 * k) == 0.0 for k in range(41))  # 0 .. 2 s
    assert m.position(SPEC.still_s + 1.0) != 0.0


def test_continuous_with_bounded_speed() -> None:
    m = Motion(SPEC, DURATION, 5)
    top = m.peak_speed_m_s()
    # The fastest a half-cosine leg can be: the widest swing at the cap's top.
    assert 0.0 < top <= 2 * SPEC.amplitude_m[1] * math.pi * SPEC.max_hz + 1e-12
    dt = 0.01
    xs = m.positions([dt * k for k in range(int(DURATION / dt) + 1)])
    steps = [abs(b - a) for a, b in zip(xs, xs[1:], strict=False)]
    assert max(steps) <= top * dt * 1.001


def test_frequency_cap_rises_from_start_to_max() -> None:
    m = Motion(SPEC, DURATION, 7)
    assert m.cap_hz(0.0) == pytest.approx(0.01)
    assert m.cap_hz(DURATION / 2) == pytest.approx(0.03)
    assert m.cap_hz(DURATION) == pytest.approx(0.05) == m.cap_hz(2 * DURATION)
    # Each leg: frequency drawn from [(1 - spread) cap, cap] with the cap where the leg starts; the first leg
    # is a quarter cycle (from rest at zero), the others half cycles.
    legs = list(zip(m.times[1:], m.times[2:], m.frequencies_hz, strict=False))
    assert len(legs) == len(m.frequencies_hz)
    for k, (t0, t1, f) in enumerate(legs):
        cap = m.cap_hz(t0)
        assert (1 - SPEC.spread) * cap - 1e-12 <= f <= cap + 1e-12
        assert t1 - t0 == pytest.approx((0.25 if k == 0 else 0.5) / f)
    early = [f for t0, _, f in legs if t0 < DURATION / 3]
    late = [f for t0, _, f in legs if t0 > 2 * DURATION / 3]
    assert max(early) < min(late)
    assert m.times[-1] >= DURATION  # the legs cover the run


def test_a_constant_cap_without_start_hz() -> None:
    spec = TargetMotion(max_hz=0.03, spread=0.0)
    m = Motion(spec, 120.0, 1)
    assert all(f == pytest.approx(0.03) for f in m.frequencies_hz)
    assert m.times[3] - m.times[2] == pytest.approx(1 / 0.06)
