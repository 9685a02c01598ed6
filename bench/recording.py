"""What recording costs the robot side: real-time ratio, telemetry latency and CPU with ``--record`` on against
off, and the file size per minute with and without video, in one run.

The robot side (``RobotSide`` on a ``ZenohBus``, video at its default rate) runs for the whole bench with a
station's panel routing three cameras to its monitors, as ``fts-workstation --record`` runs it: the recorder
on the robot side's own session. Phases of ``--phase`` seconds alternate off / on (video) / off / on (no
video), ``--pairs`` times, so each "on" is measured next to an "off" under the same machine load. Per phase:

- real time: sim seconds advanced / wall seconds (``RobotSide.sim_elapsed`` and ``wall_elapsed``);
- latency: ``fts/state`` from its ``wall_time`` to a subscriber in another process (as
  bench/telemetry_latency.py measures it), p50 and p99 of the phase;
- CPU: the recorder thread's CPU seconds against the loop thread's (``/proc/self/task/<tid>/stat``), and the
  whole process's CPU per wall second (the recorder's bus callbacks run on Zenoh's threads);
- the file's bytes per minute of the phase.

The ratios printed are medians over the pairs (on / off). Goal (issue 18): real time >= 0.99 with recording
and latency within 1.1x; printed, never asserted. Run: ``python bench/recording.py [--pairs 3] [--phase 6]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import free_port, peak_rss_mib, percentile

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def subscriber(endpoint: str) -> None:
    """The latency subscriber (another process): one ``receive_time latency`` line per state to stdout, in
    batches."""
    import zenoh

    from server.protocol.zenoh_bus import ZenohSettings

    lines: list[str] = []
    lock = threading.Lock()
    session = zenoh.open(ZenohSettings(connect=(endpoint,)).to_config())

    def on_sample(sample: zenoh.Sample) -> None:
        now = time.time()
        stamp = json.loads(sample.payload.to_bytes())["wall_time"]
        with lock:
            lines.append(f"{now:.6f} {now - stamp:.6f}")

    session.declare_subscriber("fts/state", on_sample)
    print("ready", flush=True)
    try:
        while sys.stdin.readline().strip() != "stop":
            pass
    finally:
        session.close()
        with lock:
            sys.stdout.write("\n".join(lines) + "\nend\n")
            sys.stdout.flush()


def thread_cpu(native_id: int | None) -> float:
    """CPU seconds (user + system) of one thread of this process, 0 if it is gone."""
    if native_id is None:
        return 0.0
    try:
        fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS  # utime, stime (fields 14 and 15 of stat)


def thread_named(name: str) -> threading.Thread:
    return next(t for t in threading.enumerate() if t.name == name)


class NoMetrics:
    """Until the run metrics land (recording.metrics.RunMetrics): a recorder without them."""

    def feed(self, message: object) -> None:
        return None

    def report(self) -> None:
        return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pairs", type=int, default=3, help="off/on cycles (default %(default)s)")
    parser.add_argument("--phase", type=float, default=6.0, help="seconds per phase (default %(default)s)")
    parser.add_argument("--sub", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.sub:
        subscriber(args.sub)
        return

    import recording.metrics
    from fts_workstation.robot import build_robot_side
    from recording.recorder import Recorder, RecordSettings
    from server.app import RobotSideSettings
    from server.protocol import codec
    from server.protocol import messages as m
    from server.protocol.keys import Keys
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    derived = importlib.util.find_spec("recording.foxglove") is not None
    has_metrics = hasattr(recording.metrics, "RunMetrics")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys()
    bus = ZenohBus(ZenohSettings(listen=(endpoint,)))
    side = build_robot_side(bus, RobotSideSettings()).start()
    video = side.settings.video
    cameras = list(codec.decode(m.Info, bus.request(keys.info, b"", timeout=10.0)).video.cameras)[:3]
    stop_panel = threading.Event()

    def panel_loop() -> None:
        seq = 0
        routing = dict(zip(("primary", "secondary_1", "secondary_2"), cameras, strict=False))
        while not stop_panel.is_set():
            seq += 1
            bus.put(keys.station("bench", "panel"), codec.encode(m.PanelState(
                station="bench", page="MAIN", switches=(), monitors=routing, master_alarm=False, seq=seq,
                wall_time=time.time())))
            stop_panel.wait(0.5)

    panel = threading.Thread(target=panel_loop, daemon=True)
    panel.start()
    sub = subprocess.Popen([sys.executable, __file__, "--sub", endpoint], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    assert sub.stdout is not None and sub.stdin is not None
    assert sub.stdout.readline().strip() == "ready"
    time.sleep(3.0)  # the subscription reaches the robot side, the renderer warms up
    loop_thread = thread_named("robot-side-loop")
    kinds = ["off", "video", "off", "no video"]
    phases: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="fts-bench-rec-") as tmp:
        for pair in range(args.pairs):
            for kind in kinds:
                rec = None
                if kind != "off":
                    rec = Recorder(bus, keys, record=RecordSettings(
                        directory=Path(tmp), stem=f"fts-{pair}-{kind.replace(' ', '')}", video=kind == "video",
                        derived=derived), metrics=None if has_metrics else NoMetrics()).start()
                rec_tid = rec._thread.native_id if rec is not None and rec._thread is not None else None
                t0, w0 = time.time(), time.monotonic()
                sim0, wall0 = side.sim_elapsed, side.wall_elapsed
                loop0, rec0, proc0 = thread_cpu(loop_thread.native_id), thread_cpu(rec_tid), sum(os.times()[:2])
                time.sleep(args.phase)
                sim1, wall1 = side.sim_elapsed, side.wall_elapsed
                loop1, rec1, proc1 = thread_cpu(loop_thread.native_id), thread_cpu(rec_tid), sum(os.times()[:2])
                t1, w1 = time.time(), time.monotonic()
                phase = {"kind": kind, "t0": t0, "t1": t1, "rtf": (sim1 - sim0) / (wall1 - wall0),
                         "loop_cpu": loop1 - loop0, "rec_cpu": rec1 - rec0, "proc_cpu": (proc1 - proc0) / (w1 - w0)}
                if rec is not None:
                    status = rec.stop()
                    phase["bytes_per_min"] = sum(f.stat().st_size for f in status.files) / (w1 - w0) * 60.0
                    phase["messages"] = status.messages
                    phase["dropped"] = status.dropped
                    phase["error"] = status.error
                phases.append(phase)
    sub.stdin.write("stop\n")
    sub.stdin.flush()
    samples: list[tuple[float, float]] = []
    for line in sub.stdout:
        if line.strip() == "end":
            break
        if line.strip():
            t, lat = line.split()
            samples.append((float(t), float(lat)))
    sub.wait(timeout=30)
    stop_panel.set()
    panel.join(timeout=5)
    side.stop()
    bus.close()

    for phase in phases:
        lat = [lat * 1000 for t, lat in samples if phase["t0"] <= t < phase["t1"]]
        phase["n"], phase["p50"], phase["p99"] = len(lat), percentile(lat, 50), percentile(lat, 99)

    print(f"robot side on a ZenohBus ({endpoint}), video {video.rate_hz:g} Hz {video.width}x{video.height} on "
          f"{len(cameras)} cameras ({', '.join(cameras)}), {args.pairs} x (off / video / off / no video) of "
          f"{args.phase:g} s; derived Foxglove messages {'on' if derived else 'off (recording.foxglove absent)'}, "
          f"run metrics {'on' if has_metrics else 'off (recording.metrics.RunMetrics absent)'}")
    print(f"{'phase':<9} {'real time':>9} {'p50 ms':>7} {'p99 ms':>7} {'n':>5} {'loop CPU s':>10} {'rec CPU s':>9} "
          f"{'rec/loop':>8} {'proc CPU':>8} {'MiB/min':>8} {'msgs':>6}")
    for phase in phases:
        rec_share = phase["rec_cpu"] / phase["loop_cpu"] if phase["loop_cpu"] > 0 else float("nan")
        size = f"{phase['bytes_per_min'] / 2**20:8.2f}" if "bytes_per_min" in phase else f"{'-':>8}"
        print(f"{phase['kind']:<9} {phase['rtf']:9.4f} {phase['p50']:7.3f} {phase['p99']:7.3f} {phase['n']:5d} "
              f"{phase['loop_cpu']:10.2f} {phase['rec_cpu']:9.2f} {rec_share:8.2f} {phase['proc_cpu']:8.2f} {size} "
              f"{phase.get('messages', '-'):>6}" + (f"  ERROR {phase['error']}" if phase.get("error") else "")
              + (f"  dropped {phase['dropped']}" if phase.get("dropped") else ""))

    def ratios(kind: str, key: str) -> float:
        # Each "on" against the "off" just before it: the same minute of machine load.
        pairs = [(phases[i][key], phases[i - 1][key]) for i in range(1, len(phases)) if phases[i]["kind"] == kind]
        return statistics.median(on / off for on, off in pairs if off > 0)

    for kind in ("video", "no video"):
        on = [p for p in phases if p["kind"] == kind]
        print(f"recording ({kind}) / off, median of {len(on)} pairs: real time {ratios(kind, 'rtf'):.4f}x "
              f"(on: min {min(p['rtf'] for p in on):.4f}; goal >= 0.99), latency p50 {ratios(kind, 'p50'):.3f}x "
              f"p99 {ratios(kind, 'p99'):.3f}x (goal <= 1.1), process CPU {ratios(kind, 'proc_cpu'):.2f}x; "
              f"recorder thread {statistics.median(p['rec_cpu'] / p['loop_cpu'] for p in on):.2f}x the loop "
              f"thread's CPU; file {statistics.median(p['bytes_per_min'] for p in on) / 2**20:.2f} MiB/min")
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
