"""Cost of the FTS primitive level with both arms in Cartesian mode, against its 25 ms period.

One primitive tick of an FTS arm in ``cartesian`` is: shape the hand-controller twist, advance the
commanded pose, one IK QP (mink's problem: frame task, posture task, configuration limits, every other DOF
frozen; solved on the arm's 7 DOF by ``ArmResolver.solve``), scale onto the rate limits and write the
setpoints. Both arms are flown (the left by the hand controllers, the right holding its tool pose), so
each period resolves two arms; the held one, once settled, is not solved again until it is commanded
(``ArmResolver.settled``: its solve would return the same zero rates), so "both" costs about one. The
RMS in ``orbiter_unloaded`` (one more QP every 80 ms) is timed alongside. ``--mink`` also times the
reference, the same step through ``mink.solve_ik`` over all 38 DOF
(what the resolver did before; the tests' ``MinkResolver``), interleaved block by block with the arm-DOF
solve so that both see the same machine load, and prints the ratio.
Run: ``python bench/ik.py [--ticks 2000] [--mink]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import numpy as np

from server.sim import SimLoop

BLOCK = 100  # periods timed in a row before the next arm (or variant) takes over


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


class Variants:
    """Swaps each resolver's ``step`` between the arm-DOF solve and the mink reference."""

    def __init__(self, loop: SimLoop, arms: tuple[str, ...], with_mink: bool) -> None:
        self.loop = loop
        self.names = ("arm-DOF", "mink") if with_mink else ("arm-DOF",)
        self.refs: dict[str, object] = {}
        if with_mink:
            from tests.test_server.test_cartesian_solve import MinkResolver  # noqa: PLC0415 (only with --mink)

            rm, w = loop.rate_modes, loop.world
            for arm in arms:
                self.refs[arm] = MinkResolver(rm.resolvers[arm], w.data.qpos, loop.servos.setpoint)

    def time(self, name: str, arm: str, ticks: int, twist: np.ndarray) -> list[float]:
        resolver = self.loop.rate_modes.resolvers[arm]
        if name == "mink":
            resolver.step = self.refs[arm].step  # type: ignore[attr-defined,method-assign]
        try:
            return time_primitive(self.loop, arm, ticks, twist)
        finally:
            if name == "mink":
                del resolver.step


def ms(xs: list[float], q: float) -> float:
    return float(np.quantile(xs, q)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=2000, help="primitive periods to time")
    parser.add_argument("--mink", action="store_true", help="also time the mink.solve_ik reference, interleaved")
    args = parser.parse_args()

    loop = SimLoop()
    loop.set_mode("fts_right", "cartesian")  # holds its tool pose, still resolved every period
    loop.set_mode("fts_left", "cartesian")  # flown by the hand controllers
    fts = Variants(loop, ("fts_left", "fts_right"), args.mink)
    twist = np.array([0.3, -0.2, 0.2, 0.0, 0.2, 0.1])
    # Interleave the arms as the loop does: each FTS period resolves left, then right.
    left: dict[str, list[float]] = {v: [] for v in fts.names}
    right: dict[str, list[float]] = {v: [] for v in fts.names}
    for _ in range(args.ticks // BLOCK):
        for v in fts.names:
            left[v] += fts.time(v, "fts_left", BLOCK, twist)
            right[v] += fts.time(v, "fts_right", BLOCK, twist)
    both = {v: [a + b for a, b in zip(left[v], right[v], strict=True)] for v in fts.names}
    period = loop.primitive_periods["fts_left"]

    loop.set_mode("fts_left", "hold")
    loop.set_mode("fts_right", "hold")
    loop.set_mode("rms", "orbiter_unloaded")
    rms_variants = Variants(loop, ("rms",), args.mink)
    rms_twist = np.array([0.0, 0.3, 0.3, 0.0, 0.0, 0.2])
    rms: dict[str, list[float]] = {v: [] for v in fts.names}
    for _ in range(max(2, args.ticks // 4 // BLOCK)):
        for v in fts.names:
            rms[v] += rms_variants.time(v, "rms", BLOCK, rms_twist)

    print(f"model: nq={loop.world.model.nq} nv={loop.world.model.nv}; IK: mink's QP on the arm's DOF "
          f"(Cholesky, DAQP when a joint limit binds); {len(both['arm-DOF'])} FTS periods")
    for v in fts.names:
        label = "" if v == "arm-DOF" else "  [mink.solve_ik, all DOF]"
        print(f"one arm, Cartesian:   median {ms(left[v], 0.5):6.3f} ms  p99 {ms(left[v], 0.99):6.3f} ms{label}")
        print(f"both arms, Cartesian: median {ms(both[v], 0.5):6.3f} ms  p99 {ms(both[v], 0.99):6.3f} ms  "
              f"max {max(both[v]) * 1e3:6.3f} ms{label}")
        print(f"ratio to the {period * 1e3:.0f} ms FTS primitive period: median "
              f"{statistics.median(both[v]) / period:.4f}  p99 {float(np.quantile(both[v], 0.99)) / period:.4f}  "
              f"(budget < 1){label}")
        print(f"RMS resolved rate:    median {ms(rms[v], 0.5):6.3f} ms  p99 {ms(rms[v], 0.99):6.3f} ms  "
              f"ratio to its 80 ms period {statistics.median(rms[v]) / loop.primitive_periods['rms']:.4f}{label}")
    if args.mink:
        def speedup(xs: dict[str, list[float]]) -> str:
            return f"{statistics.median(xs['mink']) / statistics.median(xs['arm-DOF']):.1f}x"

        print(f"mink.solve_ik / arm-DOF solve (median step): one arm {speedup(left)}, both arms {speedup(both)}, "
              f"RMS {speedup(rms)}")


if __name__ == "__main__":
    main()
