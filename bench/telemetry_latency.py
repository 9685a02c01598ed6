"""Latency of ``fts/state`` from sim publication to a subscriber in another process, against raw zenoh.

Both phases use the same loopback endpoint, the same rate and the same payload size, in one run:
1. the robot side (``RobotSide`` on a ``ZenohBus``) publishes state at 60 Hz; the subscriber process
   measures ``receive time - state.wall_time`` (one machine, one clock);
2. a raw zenoh-python publisher puts payloads of the same size stamped with ``time.time()``.
Run: ``python bench/telemetry_latency.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

import _common  # noqa: F401
from _common import free_port, peak_rss_mib, percentile


def subscriber(endpoint: str, key: str, count: int, timeout: float) -> None:
    import zenoh

    from server.protocol.zenoh_bus import ZenohSettings

    lat: list[float] = []
    session = zenoh.open(ZenohSettings(connect=(endpoint,)).to_config())

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.time()
        stamp = json.loads(sample.payload.to_bytes())["wall_time"]
        lat.append(now - stamp)

    session.declare_subscriber(key, on_sample)
    print("ready", flush=True)
    deadline = time.monotonic() + timeout
    while len(lat) < count and time.monotonic() < deadline:
        time.sleep(0.05)
    session.close()
    print(json.dumps({"latencies": lat[:count], "peak_rss_mib": peak_rss_mib()}), flush=True)


def run_phase(endpoint: str, key: str, count: int, publish) -> dict:  # noqa: ANN001
    proc = subprocess.Popen([sys.executable, __file__, "--sub", endpoint, key, str(count)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    stop = publish()
    out, _ = proc.communicate(timeout=120)
    stop()
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--sub", nargs=3, metavar=("ENDPOINT", "KEY", "COUNT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.sub:
        subscriber(args.sub[0], args.sub[1], int(args.sub[2]), timeout=args.seconds * 3 + 30)
        return

    import threading

    import zenoh

    from fts_workstation.robot import build_robot_side
    from server.app import RobotSideSettings
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rate = 60.0
    count = int(args.seconds * rate)

    bus = ZenohBus(ZenohSettings(listen=(endpoint,)))
    side = build_robot_side(bus, RobotSideSettings(state_rate_hz=rate))
    sizes: list[int] = []
    bus_put = bus.put
    bus.put = lambda key, payload, attachment=None: (sizes.append(len(payload)), bus_put(key, payload, attachment))[1]  # type: ignore[method-assign]

    def start_sim():
        time.sleep(0.5)  # let the subscription propagate (STACK-NOTES: early puts can be lost)
        side.start()
        return side.stop

    sim = run_phase(endpoint, "fts/state", count, start_sim)
    rtf = side.real_time_factor
    bus.close()
    size = int(sum(sizes) / max(1, len(sizes)))

    session = zenoh.open(ZenohSettings(listen=(endpoint,)).to_config())
    pub = session.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.DROP, express=True)
    stop_raw = threading.Event()

    def raw_loop() -> None:
        pad = "x" * max(0, size - 40)  # same wire size as a state message
        next_t = time.monotonic()
        while not stop_raw.is_set():
            body = json.dumps({"wall_time": time.time(), "pad": pad})
            pub.put(body.encode())
            next_t += 1.0 / rate
            stop_raw.wait(max(0.0, next_t - time.monotonic()))

    def start_raw():
        time.sleep(0.5)
        t = threading.Thread(target=raw_loop, daemon=True)
        t.start()
        return lambda: (stop_raw.set(), t.join())

    raw = run_phase(endpoint, "bench/raw", count, start_raw)
    session.close()

    def summary(name: str, r: dict) -> tuple[float, float]:
        lat = [v * 1000 for v in r["latencies"]]
        p50, p99 = percentile(lat, 50), percentile(lat, 99)
        print(f"{name:<28} n={len(lat):5d}  p50 {p50:7.3f} ms  p99 {p99:7.3f} ms  max {max(lat):7.3f} ms  "
              f"(subscriber peak RSS {r['peak_rss_mib']:.0f} MiB)")
        return p50, p99

    print(f"endpoint {endpoint}, {rate:.0f} Hz, payload ~{size} B, {args.seconds:.0f} s per phase")
    s50, s99 = summary("fts/state (sim -> sub)", sim)
    r50, r99 = summary("raw zenoh-python put", raw)
    print(f"ratio sim/raw: p50 {s50 / r50:.2f}  p99 {s99 / r99:.2f}  (budget <= 1.5, ARCHITECTURE.md s.8)")
    print(f"sim real-time factor during phase 1: {rtf:.3f}")
    print(f"peak RSS: bench process {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
