"""Cost of the full robot-side tick against bare ``mj_step`` on the same model, in three scenarios, one run.

The full tick is what the robot side runs: input and command drain, the primitive level for every joint
group (position servos, or rate resolution through the IK), physics, safety checks and state publication
(snapshot, the state Struct, JSON encode and Zenoh put) at 60 Hz. Scenarios, each full then bare on the
same model and state:

- ``hold``: nothing commanded;
- ``servo moves``: three joints slewing to new targets (the scenario of issue 8);
- ``heavy``: both FTS arms in ``cartesian`` (resolved rate through the IK every 25 ms period), THC and RHC
  streaming at 50 Hz to the left arm, the RMS in ``single_joint`` with ``rms_joint`` streaming.

Per scenario: bare and full us per physics step, their ratio, and the share of the full tick spent in
``mj_step``, publishing (the loop thread's half, the input-ownership status included; the publisher thread's
work is shown beside), the primitives, the IK and the input drain (decoding and input ownership), measured
with perf_counter accumulators wrapped around those calls here (the product has none on its hot path); "rest"
is everything else the tick does (command drain, authority, the tick's own scheduling, camera slewing, video
offers). Budgets
(docs/architecture.md, "Sim time and pacing"): ratio <= 1.5 in hold and servo moves, <= 2.0 in heavy.
Run: ``python bench/sim_rtf.py [--seconds 20] [--profile heavy]``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from typing import Any

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
import numpy as np

from server.bridge import SimNode
from server.protocol.bus import Bus, Sample
from server.protocol.keys import Keys
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from server.sim import SimLoop

BUDGETS = {"hold": 1.5, "servo moves": 1.5, "heavy": 2.0}
INPUT_HZ = 50.0
BLOCK_TICKS = 10
"""Full ticks between bare replays: 0.1 s of sim time, so each pair sees the same machine load (the host's
other tenants come and go within a second); the first full tick after a replay pays for its cache misses."""


class Replay:
    """Bare ``mj_step`` on exactly the states the full tick stepped from, paired block by block with it.

    Wrapped around the loop's ``_advance``, it records the integration state (``mjSTATE_INTEGRATION``:
    positions, velocities, controls, constraint activations, warm start) before each call; :meth:`run` then
    steps a separate ``MjData`` from each recorded state the same number of steps, timed alone. The bare
    figure is then the same physics work (a moving arm's contacts and solver iterations included) at nearly
    the same moments, so the ratio is the tick's own cost, not a difference of trajectories or of machine
    load between two runs minutes apart.
    """

    SPEC = mujoco.mjtState.mjSTATE_INTEGRATION

    def __init__(self, loop: SimLoop) -> None:
        self.model = loop.world.model
        self.scratch = mujoco.MjData(self.model)
        self.size = mujoco.mj_stateSize(self.model, self.SPEC)
        self.states: list[tuple[Any, int]] = []
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        self.steps = 0
        self.recording_seconds = 0.0  # spent inside the full tick recording states: taken off its time
        inner = loop._advance
        data = loop.world.data
        clock = time.perf_counter

        def recorded(steps: int) -> None:
            t0 = clock()
            state = np.empty(self.size)
            mujoco.mj_getState(self.model, data, state, self.SPEC)
            self.states.append((state, steps))
            self.recording_seconds += clock() - t0
            inner(steps)

        loop._advance = recorded  # type: ignore[method-assign]

    def run(self) -> None:
        """Steps every state recorded since the last call, bare; the recording's own cost is not timed."""
        m, d, spec = self.model, self.scratch, self.SPEC
        clock, cpu = time.perf_counter, time.thread_time
        for state, steps in self.states:
            mujoco.mj_setState(m, d, state, spec)
            t0, c0 = clock(), cpu()
            mujoco.mj_step(m, d, nstep=steps)
            self.seconds += clock() - t0
            self.cpu_seconds += cpu() - c0
            self.steps += steps
        self.states.clear()


class Timers:
    """perf_counter accumulators wrapped around named calls of one loop and node."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    def wrap(self, owner: Any, attr: str, name: str, clock: Callable[[], float] = time.perf_counter) -> None:
        inner: Callable[..., Any] = getattr(owner, attr)
        self.seconds.setdefault(name, 0.0)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[name] += clock() - t0

        setattr(owner, attr, timed)


def setup_hold(node: SimNode) -> Callable[[int], None]:
    return lambda tick: None


def setup_servo_moves(node: SimNode) -> Callable[[int], None]:
    loop = node.loop
    for name in ("rms_shoulder_yaw", "fts_left_elbow_pitch", "fts_right_wrist_pitch"):
        j = loop.world.joint(name)
        now = float(loop.world.q()[loop.world.joint_index[name]])
        loop.set_joint_target(name, now + 0.3 * (0.5 * (j.lower + j.upper) - now))
    return lambda tick: None


def setup_heavy(node: SimNode, tick_s: float) -> Callable[[int], None]:
    for body in ({"arm": "fts_left", "mode": "cartesian"}, {"arm": "fts_right", "mode": "cartesian"},
                 {"arm": "rms", "mode": "single_joint"}, {"arm": "fts_left", "frame": "tool"}):
        verb = "hand_controller" if "frame" in body else "mode"
        reply = node.handle(node.keys.station_cmd("afd", verb), json.dumps(body).encode())
        assert reply.ok, reply.error
    every = max(1, round(1.0 / (INPUT_HZ * tick_s)))
    keys = node.keys

    def stream(tick: int) -> None:
        # As a station's inputs arrive from the bus: handed to the node's subscriber callback, decoded and
        # applied on the loop thread in the next tick (the delivery itself is the bus's thread, not the tick).
        if tick % every:
            return
        s = 0.4 if (tick // 200) % 2 == 0 else -0.4  # back and forth every 2 s, so the arms keep moving
        node._on_input(Sample(keys.station_input("afd", "thc"), json.dumps({"v": [0.0, s, 0.5 * s]}).encode()))
        node._on_input(Sample(keys.station_input("afd", "rhc"), json.dumps({"w": [0.2 * s, 0.0, 0.0]}).encode()))
        node._on_input(Sample(keys.station_input("afd", "rms_joint"),
                              json.dumps({"joint": "rms_shoulder_pitch", "rate": 0.005 * s}).encode()))

    return stream


def run_scenario(name: str, bus: Bus, seconds: float, tick_s: float, profile: bool,
                 paced: bool = True) -> dict[str, float]:
    loop = SimLoop()
    # As the robot side runs it (server/app.py): the state is finished, encoded and put on a publisher thread.
    node = SimNode(loop, bus, Keys(), state_rate_hz=60.0, publisher_thread=True)
    stream = {"hold": lambda: setup_hold(node), "servo moves": lambda: setup_servo_moves(node),
              "heavy": lambda: setup_heavy(node, tick_s)}[name]()
    timers = Timers()
    timers.wrap(loop, "_advance", "mj_step")
    timers.wrap(node, "publish_state", "publish")
    # Its CPU time: waiting for the GIL while this thread waits for it between ticks is not its work.
    timers.wrap(node, "_emit", "publisher thread", clock=time.thread_time)
    timers.wrap(loop.servos, "primitive", "primitive")
    timers.wrap(node, "_drain_inputs", "inputs")  # decoding and input ownership (issue 14)
    timers.wrap(loop.rate_modes, "step", "rate modes")
    for arm, resolver in loop.rate_modes.resolvers.items():
        timers.wrap(resolver, "step", "ik")
    replay = Replay(loop)  # outside the timers: its recording is not part of the measured tick
    ticks = int(seconds / tick_s)
    profiler = None
    if profile:
        import cProfile

        profiler = cProfile.Profile()
    full_wall = full_cpu = 0.0
    block_ratios: list[float] = []
    for block in range(0, ticks, BLOCK_TICKS):
        wall_before, recording_before, bare_before = full_wall, replay.recording_seconds, replay.seconds
        if profiler is not None:
            profiler.enable()
        for i in range(block, min(ticks, block + BLOCK_TICKS)):
            stream(i)  # untimed: in the app the bus's threads deliver inputs; decoding them is in the tick
            t0, c0 = time.perf_counter(), time.thread_time()
            node.step(tick_s)
            full_wall += time.perf_counter() - t0
            full_cpu += time.thread_time() - c0
            if paced:
                # Untimed, as the paced robot side's sleep between ticks is: the publisher thread finishes the
                # state it was just handed. Back to back, its hold on the GIL would stall every return of this
                # thread from mj_step (which releases the GIL) for up to the switch interval, a convoy the
                # paced loop (0.5 ms of work in each 10 ms period) does not have; `--back-to-back` shows it.
                node.drain()
        if profiler is not None:
            profiler.disable()
        node.drain()  # the publisher thread done with this block's states before the bare replay has the cores
        replay.run()
        block_full = full_wall - wall_before - (replay.recording_seconds - recording_before)
        block_ratios.append(block_full / (replay.seconds - bare_before))
    if profiler is not None:
        import pstats

        print(f"--- profile of the full tick, {name} (cumulative) ---")
        pstats.Stats(profiler).sort_stats("tottime").print_stats(int(os.environ.get("PROFILE_ROWS", "18")))
    steps = replay.steps
    published = node.seq
    node.close()
    bare, bare_cpu = replay.seconds / steps, replay.cpu_seconds / steps
    full_wall -= replay.recording_seconds
    full_cpu -= replay.recording_seconds  # a CPU-bound copy: its wall time is its CPU time
    t = timers.seconds
    rate_modes_own = t["rate modes"] - t["ik"]  # rate resolution around the IK: twists, limits, servo drive
    shares = {"mj_step": t["mj_step"], "publish": t["publish"], "primitive": t["primitive"] + rate_modes_own,
              "ik": t["ik"], "inputs": t["inputs"]}
    shares["rest"] = full_wall - sum(shares.values())
    block_ratios.sort()
    return {"bare": bare, "full": full_wall / steps, "ratio": block_ratios[len(block_ratios) // 2],
            "ratio_min": block_ratios[0], "ratio_max": block_ratios[-1], "rtf": ticks * tick_s / full_wall,
            "published": published,
            "cpu_ratio": full_cpu / steps / bare_cpu, "share_publisher_thread": t["publisher thread"] / full_wall,
            **{f"share_{k}": v / full_wall for k, v in shares.items()},
            "model": f"nq={loop.world.model.nq} nv={loop.world.model.nv} nu={loop.world.model.nu} "
                     f"ngeom={loop.world.model.ngeom} dt={loop.world.dt * 1000:.1f} ms"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds of each full measurement")
    parser.add_argument("--tick", type=float, default=0.01, help="robot-side tick, s (the app runs 100 Hz)")
    parser.add_argument("--profile", choices=sorted(BUDGETS), help="also print a cProfile of that scenario "
                                                                   "(its timings then include the profiler)")
    parser.add_argument("--back-to-back", action="store_true",
                        help="do not let the publisher thread finish between ticks (see run_scenario)")
    args = parser.parse_args()

    from _common import peak_rss_mib

    bus = ZenohBus(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    results = {}
    try:
        for name in BUDGETS:
            results[name] = run_scenario(name, bus, args.seconds, args.tick, args.profile == name,
                                         not args.back_to_back)
    finally:
        bus.close()
    print(f"model: {results['hold']['model']}; {args.seconds:.0f} sim s per scenario, tick {args.tick * 1000:.0f} ms, "
          f"state at 60 Hz on a ZenohBus")
    print(f"{'scenario':<12} {'bare us/step':>12} {'full us/step':>12} {'ratio':>6} {'blocks':>11} {'budget':>6} "
          f"{'CPU ratio':>9} {'/in-tick':>8} {'RTF':>6}   share of the full tick: mj_step / publish / primitive / "
          "IK / inputs / rest   (publisher thread)")
    for name, r in results.items():
        verdict = "ok" if r["ratio"] <= BUDGETS[name] else "OVER"
        shares = " / ".join(f"{100 * r[f'share_{k}']:4.1f}%" for k in ("mj_step", "publish", "primitive", "ik",
                                                                      "inputs", "rest"))
        print(f"{name:<12} {r['bare'] * 1e6:12.1f} {r['full'] * 1e6:12.1f} {r['ratio']:6.2f} "
              f"{r['ratio_min']:5.2f}-{r['ratio_max']:<5.2f} {BUDGETS[name]:6.1f} {r['cpu_ratio']:9.2f} "
              f"{1 / r['share_mj_step']:8.2f} {r['rtf']:6.1f}   {shares}   "
              f"({100 * r['share_publisher_thread']:4.1f}%)  "
              f"{verdict}")
    print("ratio: full / bare wall time per physics step, the median of the 1 s blocks (each block's full ticks\n"
          "against the bare replay of the same states right after them; blocks: their lowest and highest);\n"
          "us/step: over the whole run; CPU ratio: loop-thread CPU time, full / bare;\n/in-tick: full / the "
          "mj_step time inside it (blind to what the tick costs mj_step in cache misses);\npublish: the loop "
          "thread's half (capture, hand-off); publisher thread: finishing, encoding and putting the state, on the "
          "other core,\nas a share of the full tick's wall time. Not in the full tick: the bench's own recording "
          "of states\nfor the replay (timed and taken off), and waiting for the publisher thread between ticks")
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
