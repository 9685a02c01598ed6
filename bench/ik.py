"""Cost of the FTS primitive level with both arms in Cartesian mode, against its 25 ms period.

One primitive tick of an FTS arm in ``cartesian`` is: shape the hand-controller twist, advance the
commanded pose, one mink QP (frame task, posture task, configuration limits, every other DOF frozen),
scale onto the rate limits and write the setpoints. Both arms are flown (the left by the hand
controllers, the right holding its tool pose), so each period resolves two arms. The RMS in
``orbiter_unloaded`` (one more QP every 80 ms) is timed alongside. Run: ``python bench/ik.py [--ticks 2000]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import numpy as np

from server.sim import SimLoop


def time_primitive(loop: SimLoop, arm: str, ticks: int, twist: np.ndarray) -> list[float]:
    """Wall seconds of ``ticks`` calls of the arm's primitive step, on a moving arm."""
    rm = loop.rate_modes
    period = loop.primitive_periods[arm]
    out = []
    for _ in range(ticks):
        rm.offer("thc", twist[:3], loop.sim_time)
        rm.offer("rhc", twist[3:], loop.sim_time)
        t0 = time.perf_counter()
        rm.step(arm, loop.modes[arm], period, loop.sim_time)
        out.append(time.perf_counter() - t0)
        loop.world.data.time += period  # the inputs stay live; physics is not what is timed here
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=2000, help="primitive periods to time")
    args = parser.parse_args()

    loop = SimLoop()
    loop.set_mode("fts_right", "cartesian")  # holds its tool pose, still resolved every period
    loop.set_mode("fts_left", "cartesian")  # flown by the hand controllers
    twist = np.array([0.3, -0.2, 0.2, 0.0, 0.2, 0.1])
    # Interleave the arms as the loop does: each FTS period resolves left, then right.
    left, right = [], []
    for _ in range(args.ticks // 100):
        left += time_primitive(loop, "fts_left", 100, twist)
        right += time_primitive(loop, "fts_right", 100, twist)
    both = [a + b for a, b in zip(left, right, strict=True)]
    period = loop.primitive_periods["fts_left"]

    loop.set_mode("fts_left", "hold")
    loop.set_mode("fts_right", "hold")
    loop.set_mode("rms", "orbiter_unloaded")
    rms = time_primitive(loop, "rms", max(200, args.ticks // 4), np.array([0.0, 0.3, 0.3, 0.0, 0.0, 0.2]))

    def ms(xs: list[float], q: float) -> float:
        return float(np.quantile(xs, q)) * 1e3

    print(f"model: nq={loop.world.model.nq} nv={loop.world.model.nv}; solver daqp; {len(both)} FTS periods")
    print(f"one arm, Cartesian:   median {ms(left, 0.5):6.3f} ms  p99 {ms(left, 0.99):6.3f} ms")
    print(f"both arms, Cartesian: median {ms(both, 0.5):6.3f} ms  p99 {ms(both, 0.99):6.3f} ms  "
          f"max {max(both) * 1e3:6.3f} ms")
    print(f"ratio to the {period * 1e3:.0f} ms FTS primitive period: median {statistics.median(both) / period:.4f}  "
          f"p99 {float(np.quantile(both, 0.99)) / period:.4f}  (budget < 1)")
    print(f"RMS resolved rate:    median {ms(rms, 0.5):6.3f} ms  p99 {ms(rms, 0.99):6.3f} ms  "
          f"ratio to its 80 ms period {statistics.median(rms) / loop.primitive_periods['rms']:.4f}")


if __name__ == "__main__":
    main()
