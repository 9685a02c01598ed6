"""The target's motion (seed MS-05): side to side along one axis, with random peak amplitudes and a frequency cap
that may rise over the run.

The motion is a chain of half-cycles from one peak to the next, each a half cosine (zero velocity at the peaks,
continuous position and velocity everywhere). Peaks alternate in sign; each one's amplitude is drawn from the
protocol's range, so the midpoint between two peaks moves and the zero crossings are no fixed reference the
operator could wait at (the seed removed that cue). Each half-cycle's frequency is drawn from
``[(1 - spread) cap, cap]`` with the cap at that moment. The same seed gives the same motion, so a run's target
is rebuilt exactly from its session's file.
"""

from __future__ import annotations

import bisect
import math
import random
from collections.abc import Sequence

from experiments.protocol import TargetMotion


class Motion:
    """One run's target position along the task's axis (m, relative to where the run started) against time
    (s since the run started).

    Args:
        spec: The protocol's motion for the run.
        duration_s: The run's length (peaks are laid out to cover it).
        seed: The run's own seed (:attr:`experiments.protocol.PlannedRun.motion_seed`).
    """

    def __init__(self, spec: TargetMotion, duration_s: float, seed: str | int) -> None:
        self.spec = spec
        self.duration_s = duration_s
        rng = random.Random(seed)
        lo, hi = spec.amplitude_m
        t, sign = spec.still_s, 1.0 if rng.random() < 0.5 else -1.0
        times, peaks, freqs = [0.0, t], [0.0, 0.0], []
        # The first leg starts from rest at zero, so it is a quarter of a cycle out to the first peak.
        first = True
        while t < duration_s + 1.0:
            f = self.cap_hz(t) * (1.0 - spec.spread * rng.random())
            t += (0.25 if first else 0.5) / f
            first = False
            times.append(t)
            peaks.append(sign * (lo + (hi - lo) * rng.random()))
            freqs.append(f)
            sign = -sign
        self.times: tuple[float, ...] = tuple(times)
        """The knots: the start, the end of the still part, then each peak's time."""
        self.peaks: tuple[float, ...] = tuple(peaks)
        self.frequencies_hz: tuple[float, ...] = tuple(freqs)
        """Each leg's frequency (Hz) after the still part."""

    def cap_hz(self, t: float) -> float:
        """The frequency cap at ``t``: rising linearly from the spec's ``start_hz`` to ``max_hz`` over the run."""
        a, b = self.spec.first_hz, self.spec.max_hz
        x = min(1.0, max(0.0, t / self.duration_s)) if self.duration_s > 0 else 1.0
        return a + (b - a) * x

    def position(self, t: float) -> float:
        """Where the target is at ``t`` (held at its last knot past the end, at 0 before the start)."""
        times = self.times
        if t <= 0.0:
            return 0.0
        i = bisect.bisect_right(times, t) - 1
        if i >= len(times) - 1:
            return self.peaks[-1]
        t0, t1 = times[i], times[i + 1]
        p0, p1 = self.peaks[i], self.peaks[i + 1]
        return 0.5 * (p0 + p1) + 0.5 * (p0 - p1) * math.cos(math.pi * (t - t0) / (t1 - t0))

    def positions(self, ts: Sequence[float]) -> list[float]:
        return [self.position(t) for t in ts]

    def peak_speed_m_s(self) -> float:
        """The fastest the target moves (m/s): what the controller's authority must exceed (the seed gave its
        operator enough to track every frequency)."""
        best = 0.0
        for i in range(1, len(self.times) - 1):
            dt = self.times[i + 1] - self.times[i]
            best = max(best, 0.5 * abs(self.peaks[i] - self.peaks[i + 1]) * math.pi / dt)
        return best
