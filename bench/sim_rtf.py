"""Real-time factor of the full robot-side tick, and its cost against bare ``mj_step`` on the same model.

The full tick is what the robot side runs: command drain, primitive-level servo slewing for every joint
group, physics, safety checks and state publication (JSON encode + Zenoh put) at 60 Hz. Run:
``python bench/sim_rtf.py [--seconds 20]``.
"""

from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco

from server.bridge import SimNode
from server.protocol.keys import Keys
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from server.sim import SimLoop


def bare_step_seconds(loop: SimLoop, steps: int) -> float:
    m = loop.world.model
    d = mujoco.MjData(m)
    d.qpos[:] = loop.world.data.qpos
    d.ctrl[:] = loop.world.data.ctrl
    d.eq_active[:] = loop.world.data.eq_active  # the same constraints (ORU latches) as the full tick
    mujoco.mj_forward(m, d)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return (time.perf_counter() - t0) / steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds for each measurement")
    parser.add_argument("--tick", type=float, default=0.01, help="robot-side tick, s (the app runs 100 Hz)")
    args = parser.parse_args()

    from _common import peak_rss_mib

    loop = SimLoop()
    steps = int(args.seconds / loop.world.dt)
    bus = ZenohBus(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    node = SimNode(loop, bus, Keys(), state_rate_hz=60.0)
    # Move something so the servos and the safety check do real work.
    for name in ("rms_shoulder_yaw", "fts_left_elbow_pitch", "fts_right_wrist_pitch"):
        j = loop.world.joint(name)
        now = float(loop.world.q()[loop.world.joint_index[name]])
        loop.set_joint_target(name, now + 0.3 * (0.5 * (j.lower + j.upper) - now))
    ticks = int(args.seconds / args.tick)
    t0 = time.perf_counter()
    for _ in range(ticks):
        node.step(args.tick)
    full_wall = time.perf_counter() - t0
    sim_s = ticks * args.tick
    full_per_step = full_wall / (sim_s / loop.world.dt)
    bare = bare_step_seconds(loop, steps)
    node.close()
    bus.close()

    print(f"model: nq={loop.world.model.nq} nv={loop.world.model.nv} nu={loop.world.model.nu} "
          f"ngeom={loop.world.model.ngeom} dt={loop.world.dt * 1000:.1f} ms")
    print(f"bare mj_step:        {bare * 1e6:8.1f} us/step   real-time factor {loop.world.dt / bare:8.1f}")
    print(f"full robot-side tick:{full_per_step * 1e6:8.1f} us/step   real-time factor {sim_s / full_wall:8.1f} "
          f"({node.seq} states published)")
    print(f"ratio full/bare: {full_per_step / bare:.2f}  (budget <= 2.0, ARCHITECTURE.md s.8)")
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
