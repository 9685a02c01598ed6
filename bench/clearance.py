"""Cost of the clearance queries (issue 16 item 7; server/sim/clearance.py), alone, per update, and as a share of
the FTS's 25 ms and the RMS's 80 ms primitive periods, at poses the arms pass through.

Poses: home, then the arms driven through random joint targets (the sim loop's servos, every pose a real one),
sampled every 25 ms. Per pose: one ClearanceMonitor.update (broad phase on world-aligned boxes, narrow phase by
mj_geomDistance) against the exact answer's cost, every geom pair of every pair of parts through mj_geomDistance
(what the broad phase saves). The issue's goal: under 0.1 of the 25 ms period with both arms moving. The
monitor is not yet run by the sim loop (wiring it into the tick, the state and the rules is issue 16's next
step): this bench is the yardstick for that.
Run: ``python bench/clearance.py [--poses 400]``.
"""

from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from server.sim import SimLoop
from server.sim.clearance import ClearanceMonitor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=400, help="poses sampled every 25 ms of sim time")
    args = parser.parse_args()
    loop = SimLoop()
    w = loop.world
    rng = np.random.default_rng(3)
    monitor = ClearanceMonitor(w)
    update_s, brute_s, narrow = [], [], []
    names, ga, gb, _ = monitor._pairs
    fromto = np.zeros(6)
    for k in range(args.poses):
        if k % 80 == 0:  # a new random target for every joint every 2 s
            for j in w.joints:
                loop.set_joint_target(j.name, j.lower + (j.upper - j.lower) * (0.3 + 0.4 * rng.random()))
        loop.tick(0.025)
        t = time.perf_counter()
        monitor.update(w.data, loop.grasping.held)
        update_s.append(time.perf_counter() - t)
        t = time.perf_counter()
        for a, b in zip(ga.tolist(), gb.tolist(), strict=True):
            mujoco.mj_geomDistance(w.model, w.data, a, b, monitor.range_m, fromto)
        brute_s.append(time.perf_counter() - t)
        narrow.append(min((x.distance_m for x in monitor.approaches), default=monitor.range_m))
    up, br = np.array(update_s) * 1e6, np.array(brute_s) * 1e6
    print(f"ClearanceMonitor over {args.poses} poses: {len(names)} pairs of parts, {len(ga)} geom pairs; "
          f"closest approach {min(narrow):.3f}-{max(narrow):.3f} m")
    print(f"update        median {np.median(up):7.1f} us  p95 {np.percentile(up, 95):7.1f} us  max {up.max():7.1f} us")
    print(f"every pair    median {np.median(br):7.1f} us  (the exact answer without the broad phase; "
          f"{np.median(br) / np.median(up):.1f}x the update)")
    for period in (0.025, 0.08):
        print(f"share of the {period * 1000:.0f} ms period: median {np.median(up) * 1e-6 / period:.4f}, "
              f"p95 {np.percentile(up, 95) * 1e-6 / period:.4f}")
    print("goal (issue 16): under 0.1 of the 25 ms period")


if __name__ == "__main__":
    main()
