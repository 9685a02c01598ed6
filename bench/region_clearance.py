"""How close the robots come to each keep-out and caution region (robots/orbiter_payload_bay/regions.toml) in the
library's procedures: each procedure runs from home on a local robot side (as tests/test_procedures runs them,
confirmations given), and after every 20 ms step ``mujoco.mj_geomDistance`` measures each region's geom against
every collision geom of the RMS, the FTS (body, head, arms) and the ORUs. Prints the minimum per region and
procedure, the part and where, and each region's distance at home. The regions are meant to stay at least 1 m
from all of it (regions.toml); this is the check.
Run: ``python bench/region_clearance.py [--procedures oru_changeout ...]``.
"""

from __future__ import annotations

import argparse

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from procedures import Runner, load_library
from procedures.service import bus_sender
from server.bridge.local import LocalRobot
from server.sim import World
from server.sim.clearance import PARTS

DISTMAX_M = 30.0


class Meter:
    """The distance from each region geom to the nearest robot collision geom, and which part that is."""

    def __init__(self, world: World) -> None:
        m = world.model
        self.model, self.data = m, world.data
        self.regions = {r.name: world.region_geoms[r.name] for r in world.regions}
        self.robot: list[tuple[int, str]] = []
        for g in range(m.ngeom):
            if not (m.geom_contype[g] or m.geom_conaffinity[g]):
                continue
            body = m.body(int(m.geom_bodyid[g])).name
            part = next((p for p, prefixes in PARTS.items() if body.startswith(prefixes)), None)
            if part is None and body.startswith("oru"):
                part = body  # an ORU a hand may carry
            if part is not None:
                self.robot.append((g, part))
        self.best: dict[str, tuple[float, str, tuple[float, ...]]] = {}
        self._fromto = np.zeros(6)

    def reset(self) -> None:
        self.best = {}

    def measure(self) -> dict[str, tuple[float, str, tuple[float, ...]]]:
        """This instant's minimum per region (distance, part, the point on the part); also kept in ``best``."""
        now = {}
        for name, rg in self.regions.items():
            for g, part in self.robot:
                d = mujoco.mj_geomDistance(self.model, self.data, rg, g, DISTMAX_M, self._fromto)
                if name not in now or d < now[name][0]:
                    now[name] = (d, part, tuple(np.round(self._fromto[3:], 2).tolist()))
            if name not in self.best or now[name][0] < self.best[name][0]:
                self.best[name] = now[name]
        return now


def run(world: World, meter: Meter, name: str, max_sim_s: float = 400.0) -> float:
    """Runs procedure ``name`` from home to its end, measuring after every step; returns the sim seconds."""
    robot = LocalRobot(world)
    try:
        send = bus_sender(robot.bus, robot.keys, robot.station)
        r = Runner(load_library()[name], send, robot.sites, clock=lambda: robot.t)
        r.start(robot.state)
        meter.reset()
        meter.measure()

        def each() -> None:
            if r.status.state == "confirm":
                r.confirm()
            meter.measure()

        sim_s = robot.run(r, max_sim_s, each=each)
        if r.status.state != "done":
            raise RuntimeError(f"{name} ended {r.status.state}: {r.status.message}")
        return sim_s
    finally:
        robot.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--procedures", nargs="*", default=None, help="procedure names (default: the library)")
    args = parser.parse_args()
    world = World()
    meter = Meter(world)
    names = args.procedures or sorted(load_library())
    overall: dict[str, tuple[float, str, str]] = {}
    home = meter.measure()
    print("at home:")
    for region, (d, part, point) in home.items():
        print(f"  {region:28s} {d:6.3f} m  to {part} at {point}")
    for name in names:
        sim_s = run(world, meter, name)
        print(f"{name} ({sim_s:.0f} s of sim time):")
        for region, (d, part, point) in meter.best.items():
            print(f"  {region:28s} {d:6.3f} m  to {part} at {point}")
            if region not in overall or d < overall[region][0]:
                overall[region] = (d, part, name)
    print("minimum over every procedure and home:")
    for region, (d, part, name) in overall.items():
        d_home = home[region][0]
        worst = (d, part, name) if d < d_home else (d_home, home[region][1], "home")
        print(f"  {region:28s} {worst[0]:6.3f} m  ({worst[1]}, {worst[2]})")


if __name__ == "__main__":
    main()
