"""Cost of force and torque at run time (issue 17 item 7), and the latency of the force-reflection stream, in one run.

(a) Per tick, on a ``SimNode`` run as the robot side runs it (the state finished and put on the publisher thread,
a feedback round every 10 ms tick), with perf_counter accumulators wrapped around the calls here (the product has
none): the sensors (``ForceSensing.sample``, after every stretch of physics steps), the load limiter
(``ForceLimiter.update`` each primitive period, ``govern`` on every governed joint rate, ``twist`` in the resolved
modes, ``back_off_rates``), the tools' compliance (``Compliance.step``), the wrench in the state
(``ForceControl.state`` and ``compliance_state`` at 60 Hz) and the feedback round (``FeedbackStream.capture`` on the
loop thread; ``emit``, the scaling, encoding and puts, on the publisher thread, shown beside). Scenarios:

- ``cartesian``: both FTS arms in ``cartesian``, THC and RHC streaming to the left one, the RMS in
  ``single_joint`` with its shoulder pitch streamed (``bench/sim_rtf.py``'s heavy case): nothing touches, so the
  limiter only judges;
- ``limiting``: the left arm in ``cartesian`` flown by the THC along its tool's approach axis into a virtual wall 1 cm
  ahead (a spring of 3000 N/m on the hand, ``xfrc_applied``, which the sensor reads like a contact) for 2 s, then
  back out for 1 s, over and over: the load limiter trips, backs off, holds and releases, and its ``twist`` and
  ``govern`` take the push off.

Then ``bench/sim_rtf.py``'s ratio (full tick / bare ``mj_step``, its three scenarios) with force on and with it off,
interleaved. Off is this bench's own monkeypatch, not a product switch: ``ForceSensing.sample``,
``ForceLimiter.update``, ``ForceControl.state`` and ``compliance_state`` do nothing and ``FeedbackStream.due`` is
never true (what is left of force in the tick is its early returns: a call that finds no arm limited).

(b) ``fts/feedback/thc`` from a ``RobotSide`` on a loopback ``ZenohBus`` to a subscriber in another process
(``receive time - wall_time``, one machine, one clock), against a raw zenoh-python put of a payload of the same
size at the same 100 Hz to the same subscriber (``bench/telemetry_latency.py``'s subscriber and raw publisher
settings): median and p95 of each, and their ratio.

Run: ``python bench/force.py [--seconds 10] [--rtf-seconds 20] [--repeats 2] [--latency-seconds 10]``.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import numpy as np
from _common import free_port, peak_rss_mib, percentile
from clearance import cartesian as clearance_cartesian

from server.bridge import SimNode
from server.bridge.feedback import FeedbackStream
from server.protocol import Keys, MemoryBus
from server.sim import SimLoop
from server.sim.force import ForceControl, ForceLimiter, ForceSensing

TICK_S = 0.01
WALL_K_N_M = 3000.0
WALL_AHEAD_M = 0.01


class Timers:
    """perf_counter accumulators (and call counts) wrapped around named calls; beside them the calling thread's CPU
    time (``thread_time``), which on a shared machine is the steadier figure: wall time counts the time the thread
    waited for a core."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.cpu: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, owner: Any, attr: str, name: str) -> None:
        inner: Callable[..., Any] = getattr(owner, attr)
        self.seconds.setdefault(name, 0.0)
        self.cpu.setdefault(name, 0.0)
        self.calls.setdefault(name, 0)
        wall, cpu = time.perf_counter, time.thread_time

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0, c0 = wall(), cpu()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds[name] += wall() - t0
                self.cpu[name] += cpu() - c0
                self.calls[name] += 1

        setattr(owner, attr, timed)


def cartesian(node: SimNode) -> Callable[[int], None]:
    return clearance_cartesian(node.loop)  # bench/clearance.py's heavy scenario, as bench/sim_rtf.py's


def limiting(node: SimNode) -> Callable[[int], None]:
    loop = node.loop
    m, d = loop.world.model, loop.world.data
    loop.set_mode("fts_left", "cartesian")
    loop.set_hand_controller(arm="fts_left", frame="tool")
    loop.tare("fts_left")
    hand = m.body("fts_left_hand").id
    tool = m.site("fts_left_tool").id
    normal = d.site_xmat[tool].reshape(3, 3)[:, 2].copy()  # the approach axis at the start
    wall = float(d.site_xpos[tool] @ normal) + WALL_AHEAD_M

    def stream(tick: int) -> None:
        depth = float(d.site_xpos[tool] @ normal) - wall
        d.xfrc_applied[hand, :3] = -WALL_K_N_M * max(0.0, depth) * normal  # the wall pushes the hand back
        if tick % 2 == 0:
            s = 0.3 if tick % 300 < 200 else -0.3  # 2 s in, 1 s out
            loop.hand_input("thc", np.array([0.0, 0.0, s]))
            loop.hand_input("rhc", np.zeros(3))
    return stream


def run(name: str, setup: Callable[[SimNode], Callable[[int], None]], seconds: float) -> None:
    loop = SimLoop()
    node = SimNode(loop, MemoryBus(), Keys(), state_rate_hz=60.0, publisher_thread=True)
    force = loop.force
    timers = Timers()
    timers.wrap(force.sensing, "sample", "sensors")
    for attr in ("update", "govern", "twist", "back_off_rates"):
        timers.wrap(force.limiter, attr, f"limiter.{attr}")
    timers.wrap(force.compliance, "step", "compliance")
    timers.wrap(force, "state", "state report")
    timers.wrap(force, "compliance_state", "state report")
    timers.wrap(node.feedback, "capture", "feedback capture")
    timers.wrap(node.feedback, "emit", "feedback emit")  # on the publisher thread: its CPU is what counts
    stream = setup(node)
    ticks = round(seconds / TICK_S)
    full = full_cpu = 0.0
    limited_ticks = 0
    tripped = 0
    was = False
    for tick in range(ticks):
        stream(tick)  # untimed: in the app the bus's threads deliver the inputs
        t0, c0 = time.perf_counter(), time.thread_time()
        node.step(TICK_S)
        full += time.perf_counter() - t0
        full_cpu += time.thread_time() - c0
        node.drain()  # untimed, as the paced robot side's sleep between ticks is
        now = force.limiter.limiting("fts_left")
        limited_ticks += now
        tripped += now and not was
        was = now
    node.close()
    t, c, n = timers.seconds, timers.cpu, timers.calls
    parts = ("sensors", "limiter.update", "limiter.govern", "limiter.twist", "limiter.back_off_rates", "compliance",
             "state report", "feedback capture")
    print(f"{name}: {ticks} ticks of {TICK_S * 1e3:.0f} ms, full tick {full / ticks * 1e6:.0f} us wall, "
          f"{full_cpu / ticks * 1e6:.0f} us CPU on average; left arm limiting {limited_ticks * TICK_S:.1f} s of "
          f"{seconds:.0f} s, tripped {tripped} times")
    print(f"  {'':<26} {'wall us/tick':>12} {'share':>7} {'CPU us/tick':>12} {'share':>7} {'calls/tick':>10} "
          f"{'CPU us/call':>11}")

    def row(label: str, wall_s: float, cpu_s: float, calls: int | None) -> None:
        per_call = f"{cpu_s / max(calls, 1) * 1e6:11.1f}" if calls is not None else ""
        per_tick = f"{calls / ticks:10.2f}" if calls is not None else f"{'':>10}"
        print(f"  {label:<26} {wall_s / ticks * 1e6:12.1f} {wall_s / full:7.2%} {cpu_s / ticks * 1e6:12.1f} "
              f"{cpu_s / full_cpu:7.2%} {per_tick} {per_call}")

    for label in parts:
        row(label, t[label], c[label], n[label])
    limiter = [k for k in parts if k.startswith("limiter.")]
    row("the limiter, all of it", sum(t[k] for k in limiter), sum(c[k] for k in limiter), None)
    row("force on the loop thread", sum(t[k] for k in parts), sum(c[k] for k in parts), None)
    row("feedback emit (publisher)", t["feedback emit"], c["feedback emit"], n["feedback emit"])
    print("  (shares: of the loop thread's full tick; the emit runs on the publisher thread, beside it)")


@contextlib.contextmanager
def force_off() -> Iterator[None]:
    """Force and torque out of the tick, for this bench only (see the module docstring)."""
    saved = [(ForceSensing, "sample"), (ForceLimiter, "update"), (ForceControl, "state"),
             (ForceControl, "compliance_state"), (FeedbackStream, "due")]
    originals = [(cls, attr, getattr(cls, attr)) for cls, attr in saved]
    ForceSensing.sample = lambda self, data: None  # type: ignore[method-assign]
    ForceLimiter.update = lambda self, arms: None  # type: ignore[method-assign]
    ForceControl.state = lambda self: {}  # type: ignore[method-assign]
    ForceControl.compliance_state = lambda self: {}  # type: ignore[method-assign]
    FeedbackStream.due = lambda self: False  # type: ignore[method-assign]
    try:
        yield
    finally:
        for cls, attr, value in originals:
            setattr(cls, attr, value)


def rtf_on_off(seconds: float, repeats: int) -> None:
    import sim_rtf

    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    bus = ZenohBus(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    ratios: dict[str, dict[str, list[float]]] = {s: {"on": [], "off": []} for s in sim_rtf.BUDGETS}
    try:
        for _ in range(repeats):
            for scenario in sim_rtf.BUDGETS:
                ratios[scenario]["on"].append(sim_rtf.run_scenario(scenario, bus, seconds, TICK_S, False)["ratio"])
                with force_off():
                    ratios[scenario]["off"].append(
                        sim_rtf.run_scenario(scenario, bus, seconds, TICK_S, False)["ratio"])
    finally:
        bus.close()
    print(f"bench/sim_rtf.py ratio (full tick / bare mj_step, median of its 0.1 s blocks), {seconds:.0f} sim s a run, "
          f"force on and off interleaved, {repeats} of each:")
    print(f"  {'scenario':<12} {'on':>6} {'off':>6} {'on/off':>7} {'on - off':>8} {'budget':>6}   runs on | off")
    for scenario, r in ratios.items():
        on, off = statistics.median(r["on"]), statistics.median(r["off"])
        runs = " ".join(f"{x:.2f}" for x in r["on"]) + " | " + " ".join(f"{x:.2f}" for x in r["off"])
        print(f"  {scenario:<12} {on:6.2f} {off:6.2f} {on / off:7.3f} {on - off:+8.3f} "
              f"{sim_rtf.BUDGETS[scenario]:6.1f}   {runs}")


def latency(seconds: float) -> None:
    import zenoh
    from telemetry_latency import run_phase

    from fts_workstation.robot import build_robot_side
    from server.app import RobotSideSettings
    from server.bridge.video import VideoSettings
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rate = 100.0
    count = int(seconds * rate)
    key = "fts/feedback/thc"

    bus = ZenohBus(ZenohSettings(listen=(endpoint,)))
    side = build_robot_side(bus, RobotSideSettings(video=VideoSettings(rate_hz=0.0)), procedures=False)
    # The hand controllers fly the left arm, so the THC reflects it every round (idle, it gets zeros every 0.1 s).
    side.loop.set_mode("fts_left", "cartesian")
    sizes: list[int] = []
    bus_put = bus.put

    def counted_put(k: str, payload: bytes, attachment: bytes | None = None) -> None:
        if k == key:
            sizes.append(len(payload))
        bus_put(k, payload, attachment)

    bus.put = counted_put  # type: ignore[method-assign]

    def start_sim() -> Callable[[], None]:
        time.sleep(0.5)  # let the subscription propagate (early puts can be lost)
        side.start()
        return side.stop

    sim = run_phase(endpoint, key, count, start_sim)
    rtf = side.real_time_factor
    bus.close()
    size = round(sum(sizes) / max(1, len(sizes)))

    session = zenoh.open(ZenohSettings(listen=(endpoint,)).to_config())
    # As ZenohBus puts telemetry (server/protocol/zenoh_bus.py).
    pub = session.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.DROP, express=True)
    stop_raw = threading.Event()

    def raw_loop() -> None:
        import json

        pad = "x" * max(0, size - 40)  # the same wire size as a feedback message
        next_t = time.monotonic()
        while not stop_raw.is_set():
            pub.put(json.dumps({"wall_time": time.time(), "pad": pad}).encode())
            next_t += 1.0 / rate
            stop_raw.wait(max(0.0, next_t - time.monotonic()))

    def start_raw() -> Callable[[], None]:
        time.sleep(0.5)
        t = threading.Thread(target=raw_loop, daemon=True)
        t.start()
        return lambda: (stop_raw.set(), t.join())

    raw = run_phase(endpoint, "bench/raw", count, start_raw)
    session.close()

    def summary(name: str, r: dict[str, Any]) -> tuple[float, float]:
        lat = [v * 1000 for v in r["latencies"]]
        p50, p95 = percentile(lat, 50), percentile(lat, 95)
        print(f"  {name:<30} n={len(lat):5d}  median {p50:7.3f} ms  p95 {p95:7.3f} ms  max {max(lat):7.3f} ms")
        return p50, p95

    print(f"feedback latency: endpoint {endpoint}, {rate:.0f} Hz, payload ~{size} B, {seconds:.0f} s per phase, "
          "subscriber in another process")
    s50, s95 = summary("fts/feedback/thc (sim -> sub)", sim)
    r50, r95 = summary("raw zenoh-python put", raw)
    print(f"  ratio sim/raw: median {s50 / r50:.2f}  p95 {s95 / r95:.2f}; sim real-time factor {rtf:.3f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="sim seconds of each cost scenario")
    parser.add_argument("--rtf-seconds", type=float, default=20.0, help="sim seconds of each sim_rtf run (0: skip)")
    parser.add_argument("--repeats", type=int, default=2, help="sim_rtf runs with force on, and off, per scenario")
    parser.add_argument("--latency-seconds", type=float, default=10.0, help="seconds per latency phase (0: skip)")
    args = parser.parse_args()
    run("cartesian", cartesian, args.seconds)
    run("limiting", limiting, args.seconds)
    if args.rtf_seconds > 0:
        rtf_on_off(args.rtf_seconds, args.repeats)
    if args.latency_seconds > 0:
        latency(args.latency_seconds)
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
