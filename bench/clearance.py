"""Cost of clearance at run time (issue 16 item 7): the distance queries (server/sim/clearance.py), the rules that
act on them (server/sim/avoidance.py) and their report to the state, per primitive period, alone and as a share of
the FTS's 25 ms and the RMS's 80 ms periods, in one run.

Scenarios, each on a fresh SimLoop run as the robot side runs it (the loop measures before the arms' primitives
every period anything may move, the rules judge every commanded rate, the state is captured at 60 Hz):

- ``cartesian``: both FTS arms in ``cartesian`` (the left flown by the THC and RHC back and forth, the right
  holding its tool pose, resolved every 25 ms), the RMS in ``single_joint`` with its shoulder pitch streamed: the
  issue's case, goal under 0.1 of the 25 ms period;
- ``random``: every joint slewing to random targets at its full rate (the arms sweep the bay: the worst case for
  the temporal coherence, which reruns the broad phase once anything has moved 2 cm).

Per scenario: the median and p95 cost of one measurement (ClearanceMonitor.update), of the rules per period (every
ClearanceGovernor.govern call of the period) and of one report, on the loop thread (ClearanceGovernor.report_later,
in SimLoop.capture) and where the state publisher finishes it (PendingReport.finish, in Capture.state), their shares,
how many updates needed the broad phase, and the cost of the exact answer without any of it (every geom pair through
mj_geomDistance) for scale. The full tick's share is in ``bench/sim_rtf.py``. Run: ``python bench/clearance.py
[--seconds 10]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from server.sim import SimLoop
from server.sim.clearance import REPORTED_PAIRS

TICK_S = 0.01


def cartesian(loop: SimLoop) -> Callable[[int], None]:
    loop.set_mode("fts_left", "cartesian")
    loop.set_mode("fts_right", "cartesian")
    loop.set_mode("rms", "single_joint")
    loop.set_hand_controller(arm="fts_left", frame="tool")

    def stream(tick: int) -> None:
        if tick % 2:
            return
        s = 0.4 if (tick // 200) % 2 == 0 else -0.4  # back and forth every 2 s
        loop.hand_input("thc", np.array([0.0, s, 0.5 * s]))
        loop.hand_input("rhc", np.array([0.2 * s, 0.0, 0.0]))
        loop.hand_input("rms_joint", np.array([0.005 * s]), "rms_shoulder_pitch")
    return stream


def random_targets(loop: SimLoop) -> Callable[[int], None]:
    rng = np.random.default_rng(3)
    w = loop.world

    def stream(tick: int) -> None:
        if tick % 200 == 0:  # new targets every 2 s
            for j in w.joints:
                loop.set_joint_target(j.name, j.lower + (j.upper - j.lower) * (0.3 + 0.4 * rng.random()))
    return stream


def run(name: str, setup: Callable[[SimLoop], Callable[[int], None]], seconds: float) -> None:
    loop = SimLoop()
    monitor, rules = loop.clearance, loop.avoidance
    update_s: list[float] = []
    govern_s: list[float] = []
    report_s: list[float] = []
    finish_s: list[float] = []
    period_govern = [0.0]
    update, govern, report = monitor.update, rules.govern, rules.report_later

    def timed_update(*args: object) -> None:
        t = time.perf_counter()
        update(*args)  # type: ignore[arg-type]
        update_s.append(time.perf_counter() - t)
        if period_govern[0]:
            govern_s.append(period_govern[0])
        period_govern[0] = 0.0

    def timed_govern(*args: object) -> np.ndarray:
        t = time.perf_counter()
        out = govern(*args)  # type: ignore[arg-type]
        period_govern[0] += time.perf_counter() - t
        return out

    def timed_report(*args: object) -> object:
        t = time.perf_counter()
        out = report(*args)  # type: ignore[arg-type]
        report_s.append(time.perf_counter() - t)
        return out

    monitor.update = timed_update  # type: ignore[method-assign]
    rules.govern = timed_govern  # type: ignore[method-assign]
    rules.report_later = timed_report  # type: ignore[method-assign]
    stream = setup(loop)
    every_state = round(1.0 / (60.0 * TICK_S)) or 1
    for tick in range(round(seconds / TICK_S)):
        stream(tick)
        loop.tick(TICK_S)
        if tick % every_state == 0:
            pending = loop.capture().clearance
            t = time.perf_counter()
            pending.finish()  # as the state publisher does (a report made again for a capture whose key changed)
            finish_s.append(time.perf_counter() - t)
    # The exact answer without the broad phase or the coherence, at the last pose, for scale.
    names, ga, gb, _ = monitor._pairs
    fromto = np.zeros(6)
    t = time.perf_counter()
    for a, b in zip(ga.tolist(), gb.tolist(), strict=True):
        mujoco.mj_geomDistance(loop.world.model, loop.world.data, a, b, monitor.range_m, fromto)
    brute = time.perf_counter() - t
    up, gv, rp, fn = (np.array(x) * 1e6 for x in (update_s, govern_s or [0.0], report_s, finish_s))
    print(f"{name}: {len(update_s)} measurements in {seconds:.0f} sim s, {monitor.full_updates} with the broad phase; "
          f"{len(names)} pairs of parts, {len(ga)} geom pairs; closest now "
          f"{monitor.approaches[0].distance_m if monitor.approaches else monitor.range_m:.3f} m; "
          f"{REPORTED_PAIRS} reported")
    for label, v in (("measure (update)", up), ("rules per period", gv), ("report, loop (60 Hz)", rp),
                     ("report, publisher", fn)):
        print(f"  {label:<20} median {np.median(v):7.1f} us  p95 {np.percentile(v, 95):7.1f} us  "
              f"mean {np.mean(v):7.1f} us")
    per_period = np.median(up) + np.median(gv)
    print(f"  measure + rules: {per_period:.1f} us a period = {per_period * 1e-6 / 0.025:.4f} of 25 ms, "
          f"{per_period * 1e-6 / 0.08:.4f} of 80 ms (goal: under 0.1 of 25 ms)")
    print(f"  every geom pair exactly, no broad phase: {brute * 1e6:.0f} us "
          f"({brute * 1e6 / max(np.median(up), 1e-9):.1f}x the measurement)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="sim seconds per scenario")
    args = parser.parse_args()
    run("cartesian", cartesian, args.seconds)
    run("random", random_targets, args.seconds)


if __name__ == "__main__":
    main()
