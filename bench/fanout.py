"""Telemetry fan-out: ``fts/state`` latency and the sim's real-time ratio with 1, 10, 50 and 200 remote
subscribers, and with 4 workstations attached at once.

For each subscriber count N, two phases run in one go, on loopback TCP, at the same rate and payload size:
1. sim: the robot side (``RobotSide`` on a ``ZenohBus`` listening on a free ``tcp/127.0.0.1`` port, scouting
   off as ``ZenohSettings`` sets it) publishes state at 60 Hz while N subscriber sessions receive it;
2. raw: a plain zenoh-python publisher (same congestion control and express flag as ``ZenohBus``) puts JSON
   payloads of the same size, stamped with ``time.time()``, at 60 Hz to N fresh subscriber sessions.
Subscribers live in other processes: N sessions are spread over min(N, --procs) processes (one process may hold
several sessions, so that 50 subscribers stay affordable on 2 cores). Every session records its receive time
and, after the phase, the latency ``receive time - wall_time`` (one machine, one clock). Per phase it prints
the pooled p50/p99/max over all sessions, samples received against expected (puts x sessions), and the CPU
of the publishing and subscribing processes; per N the ratio sim/raw and the sim's real-time factor
(``RobotSide.real_time_factor``: sim time advanced over wall time while the loop ran). Video is off, so the
robot side does telemetry, physics and safety only.

Stations phase (``--stations 4``): the sim phase with, instead of bare subscribers, that many real
workstations (``workstation_ui.app.Station``: panel model, refresh, input, predictor threads and its viser
server, no browser, video overlay off), one per process, each on its own Zenoh session connected to the
robot side; each process also records the arrival of every ``fts/state`` sample on that station's session,
so latency is measured while the station's threads load its process, from ``STATION_WARMUP_S`` after the
robot side starts (a station's first refresh with telemetry builds its page, about 0.1 s once). Its raw
phase is one plain subscriber in each of as many processes. Per station it prints the predictor's step cost
(the HEALTH row), its re-syncs and its threads' failures. Run:
``python bench/fanout.py [--seconds 5] [--counts 1,10,50,200] [--procs 10] [--stations 4]``.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import queue
import resource
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import free_port, peak_rss_mib, percentile

from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

if TYPE_CHECKING:
    import zenoh

RATE_HZ = 60.0
STATE_KEY = "fts/state"
RAW_KEY = "bench/raw"
SETTLE_S = 1.0  # puts made before a subscription has reached the publisher are lost (STACK-NOTES)
DRAIN_S = 0.5  # lets the last samples land before the subscribers are told to stop
READY_TIMEOUT_S = 60.0
STATION_WARMUP_S = 2.0
"""Not counted in the stations phase: a station's first refresh with telemetry builds its page (about 0.1 s
holding its process's GIL, once), which is attaching, not fan-out."""
RESULT_TIMEOUT_S = 30.0


def cpu_seconds(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def layout(sessions: int, max_procs: int) -> list[int]:
    """Sessions per process: ``sessions`` spread as evenly as possible over min(sessions, max_procs)."""
    procs = max(1, min(sessions, max_procs))
    base, extra = divmod(sessions, procs)
    return [base + (1 if i < extra else 0) for i in range(procs)]


# --- subscriber process ---------------------------------------------------------------------------------------


def subscriber(endpoint: str, key: str, sessions: int) -> None:
    """Child process: ``sessions`` sessions, each connected to ``endpoint`` only, listening nowhere."""
    import zenoh

    zenoh.init_log_from_env_or("error")
    received: list[list[tuple[float, bytes]]] = [[] for _ in range(sessions)]
    opened: list[zenoh.Session] = []

    def recorder(into: list[tuple[float, bytes]]) -> Callable[[zenoh.Sample], None]:
        # Decoding waits until the phase is over: the sessions of one process share the GIL, and a JSON
        # parse per sample in the callback would delay the sibling sessions' callbacks for the same sample.
        def on_sample(sample: zenoh.Sample) -> None:
            into.append((time.time(), sample.payload.to_bytes()))

        return on_sample

    try:
        for into in received:
            session = zenoh.open(ZenohSettings(connect=(endpoint,)).to_config())
            opened.append(session)
            session.declare_subscriber(key, recorder(into))
        print("ready", flush=True)
        cpu0, t0 = cpu_seconds(resource.RUSAGE_SELF), time.monotonic()
        sys.stdin.readline()  # "stop" from the parent, or EOF if it died: either way, wrap up
        cpu, wall = cpu_seconds(resource.RUSAGE_SELF) - cpu0, time.monotonic() - t0
    finally:
        # An open session keeps a zenoh-python process from exiting.
        for session in opened:
            session.close()
    latencies = [[now - json.loads(payload)["wall_time"] for now, payload in into] for into in received]
    print(json.dumps({"sessions": latencies, "cpu_s": cpu, "wall_s": wall, "peak_rss_mib": peak_rss_mib()}),
          flush=True)


def station_process(endpoint: str, key: str, port: int, station_id: str) -> None:
    """Child process: one workstation on its own session connected to ``endpoint``, and a recorder of the
    arrival of every sample on ``key`` on that same session."""
    import zenoh

    from server.protocol.bus import Sample
    from workstation_ui.app import Station, StationSettings

    zenoh.init_log_from_env_or("error")
    # stdout is the protocol with the parent; viser prints its banner there, so the station gets stderr.
    protocol, sys.stdout = sys.stdout, sys.stderr
    received: list[tuple[float, bytes]] = []

    def on_sample(sample: Sample) -> None:
        received.append((time.time(), sample.payload))

    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    station = Station(bus, StationSettings(station_id=station_id, port=port, video_overlay=False))
    try:
        recorder = bus.subscribe(key, on_sample)
        station.start()
        gc.freeze()  # as fts_workstation.cli does once a station is up (freeze_heap)
        print("ready", file=protocol, flush=True)
        cpu0, t0 = cpu_seconds(resource.RUSAGE_SELF), time.monotonic()
        words = sys.stdin.readline().split()  # "stop <measure_from>", or EOF if the parent died
        measure_from = float(words[1]) if len(words) > 1 else -math.inf
        cpu, wall = cpu_seconds(resource.RUSAGE_SELF) - cpu0, time.monotonic() - t0
        recorder.close()
        cost = station.predict_cost
        extra = {"station": station_id, "predict_mean_ms": cost.mean_s * 1e3, "predict_max_ms": cost.max_s * 1e3,
                 "predict_steps": cost.count, "resyncs": station.predictor.resyncs,
                 "loop_failures": sum(loop.failures for loop in station.loops), "bad_states": station.bad_states,
                 "state_seen": station.model.state is not None}
    finally:
        station.stop()
        bus.close()
    stamped = [(now, json.loads(payload)["wall_time"]) for now, payload in received]
    latencies = [[now - stamp for now, stamp in stamped if stamp >= measure_from]]
    print(json.dumps({"sessions": latencies, "cpu_s": cpu, "wall_s": wall, "peak_rss_mib": peak_rss_mib(),
                      "stations": [extra]}), file=protocol, flush=True)


class Child:
    """One subscriber (or station) process, with its stdout read on a thread so that every wait has a
    timeout."""

    def __init__(self, argv: list[str], sessions: int) -> None:
        self.sessions = sessions
        self.proc = subprocess.Popen([sys.executable, __file__, *argv],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._pump, name=f"fanout-child-{self.proc.pid}", daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def line(self, deadline: float) -> str:
        try:
            line = self._lines.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            raise TimeoutError(f"subscriber process {self.proc.pid} said nothing in time") from None
        if line is None:
            raise RuntimeError(f"subscriber process {self.proc.pid} exited (code {self.proc.wait()})")
        return line.strip()

    def signal_stop(self, measure_from: float = -math.inf) -> None:
        """Tells the process to wrap up, counting (a station process) only samples stamped from
        ``measure_from`` (unix time) on."""
        if self.proc.stdin is None or self.proc.stdin.closed:
            return
        try:
            self.proc.stdin.write(f"stop {measure_from!r}\n")
            self.proc.stdin.close()
        except (BrokenPipeError, OSError):  # already gone; reap() collects it
            pass

    def reap(self, timeout: float = 5.0) -> None:
        self.signal_stop()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def subscriber_argv(endpoint: str, key: str, per_proc: list[int]) -> list[tuple[list[str], int]]:
    return [(["--sub", endpoint, key, str(n)], n) for n in per_proc]


def station_argv(endpoint: str, key: str, stations: int) -> list[tuple[list[str], int]]:
    return [(["--station", endpoint, key, str(free_port()), f"bench{i}"], 1) for i in range(stations)]


@contextmanager
def subscribers(argvs: list[tuple[list[str], int]]) -> Iterator[list[Child]]:
    """Starts the subscriber (or station) processes and waits until each has declared all its sessions'
    subscribers."""
    children: list[Child] = []
    try:
        for argv, n in argvs:
            children.append(Child(argv, n))
        deadline = time.monotonic() + READY_TIMEOUT_S
        for child in children:
            line = child.line(deadline)
            if line != "ready":
                raise RuntimeError(f"subscriber process {child.proc.pid} said {line!r} instead of 'ready'")
        yield children
    finally:
        for child in children:
            child.signal_stop()
        for child in children:
            child.reap()


def collect(children: list[Child], measure_from: float = -math.inf) -> tuple[list[list[float]], float, float,
                                                                            list[dict]]:
    """Stops the subscribers; returns per-session latencies (s), their CPU (core-seconds), max peak RSS and
    what station processes report of their stations (counted from ``measure_from`` on)."""
    for child in children:
        child.signal_stop(measure_from)
    deadline = time.monotonic() + RESULT_TIMEOUT_S
    sessions: list[list[float]] = []
    stations: list[dict] = []
    cpu = rss = 0.0
    for child in children:
        result = json.loads(child.line(deadline))
        sessions.extend(result["sessions"])
        stations.extend(result.get("stations", []))
        cpu += result["cpu_s"]
        rss = max(rss, result["peak_rss_mib"])
    return sessions, cpu, rss, stations


# --- phases ---------------------------------------------------------------------------------------------------


@dataclass
class Phase:
    name: str
    sessions: list[list[float]]  # latency per received sample (s), per session
    puts: int
    payload_bytes: int
    wall_s: float  # publishing window
    pub_cpu_s: float
    sub_cpu_s: float
    sub_rss_mib: float
    stations: list[dict] = field(default_factory=list)  # what each station process reported

    @property
    def received(self) -> int:
        return sum(len(s) for s in self.sessions)

    @property
    def expected(self) -> int:
        return self.puts * len(self.sessions)

    @property
    def lossy_sessions(self) -> int:
        return sum(1 for s in self.sessions if len(s) < self.puts)

    def ms(self) -> list[float]:
        return [v * 1e3 for s in self.sessions for v in s]

    def p(self, q: float) -> float:
        return percentile(self.ms(), q)

    def worst_session_p99(self) -> float:
        return max((percentile([v * 1e3 for v in s], 99) for s in self.sessions if s), default=float("nan"))


@dataclass
class SimRun:
    phase: Phase
    real_time_factor: float
    sim_s: float
    loop_wall_s: float
    dropped_s: float


class CountingBus(ZenohBus):
    """A ZenohBus that counts and sizes the state puts, so the raw phase can match rate and size."""

    def __init__(self, settings: ZenohSettings, key: str, stamps: bool = False) -> None:
        super().__init__(settings)
        self.key = key
        self.sizes: list[int] = []
        self.stamps: list[float] | None = [] if stamps else None
        """Each state's ``wall_time``, when a phase counts only from some instant on."""

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        if key == self.key:
            self.sizes.append(len(payload))
            if self.stamps is not None:
                self.stamps.append(json.loads(payload)["wall_time"])
        super().put(key, payload, attachment)


def sim_phase(argvs: Callable[[str], list[tuple[list[str], int]]], seconds: float,
              name: str = "sim fts/state", warmup_s: float = 0.0) -> SimRun:
    """The robot side publishing to the processes ``argvs(endpoint)`` describes; with ``warmup_s``, what
    its first ``warmup_s`` of publishing does is not counted (station processes only)."""
    from fts_workstation.robot import build_robot_side
    from server.app import RobotSideSettings
    from server.bridge.video import VideoSettings

    endpoint = free_endpoint()
    bus = CountingBus(ZenohSettings(listen=(endpoint,)), STATE_KEY, stamps=warmup_s > 0)
    try:
        # Video off: a render thread would spend its first second bringing up EGL/llvmpipe on the 2 cores
        # that the fan-out is being measured on, and with no station routing cameras it renders nothing.
        side = build_robot_side(bus, RobotSideSettings(state_rate_hz=RATE_HZ, video=VideoSettings(rate_hz=0.0)))
        assert side.node.keys.state == STATE_KEY
        with subscribers(argvs(endpoint)) as children:
            time.sleep(SETTLE_S)
            side.start()
            try:
                time.sleep(warmup_s)
                measure_from = time.time() if warmup_s > 0 else -math.inf
                cpu0, t0 = cpu_seconds(resource.RUSAGE_SELF), time.monotonic()
                time.sleep(seconds)
            finally:
                side.stop()
            wall, pub_cpu = time.monotonic() - t0, cpu_seconds(resource.RUSAGE_SELF) - cpu0
            time.sleep(DRAIN_S)
            sessions, sub_cpu, rss, stations = collect(children, measure_from)
    finally:
        bus.close()
    size = int(sum(bus.sizes) / max(1, len(bus.sizes)))
    puts = len(bus.sizes) if bus.stamps is None else sum(1 for stamp in bus.stamps if stamp >= measure_from)
    phase = Phase(name, sessions, puts, size, wall, pub_cpu, sub_cpu, rss, stations)
    return SimRun(phase, side.real_time_factor, side.sim_elapsed, side.wall_elapsed, side.dropped_s)


def raw_phase(per_proc: list[int], seconds: float, size: int) -> Phase:
    import zenoh

    endpoint = free_endpoint()
    session = zenoh.open(ZenohSettings(listen=(endpoint,)).to_config())
    try:
        pub = session.declare_publisher(RAW_KEY, congestion_control=zenoh.CongestionControl.DROP, express=True)
        overhead = len(raw_payload(time.time(), ""))
        pad = "x" * max(0, size - overhead)
        with subscribers(subscriber_argv(endpoint, RAW_KEY, per_proc)) as children:
            time.sleep(SETTLE_S)
            stop = threading.Event()
            sizes: list[int] = []

            def publish() -> None:
                # Paced with Event.wait like the robot-side loop: a busy wait would starve Zenoh's threads.
                next_t = time.monotonic()
                while not stop.is_set():
                    body = raw_payload(time.time(), pad)
                    pub.put(body)
                    sizes.append(len(body))
                    next_t += 1.0 / RATE_HZ
                    stop.wait(max(0.0, next_t - time.monotonic()))

            cpu0, t0 = cpu_seconds(resource.RUSAGE_SELF), time.monotonic()
            thread = threading.Thread(target=publish, name="fanout-raw-publisher", daemon=True)
            thread.start()
            try:
                time.sleep(seconds)
            finally:
                stop.set()
                thread.join(timeout=5.0)
            wall, pub_cpu = time.monotonic() - t0, cpu_seconds(resource.RUSAGE_SELF) - cpu0
            time.sleep(DRAIN_S)
            sessions, sub_cpu, rss, _ = collect(children)
        pub.undeclare()
    finally:
        session.close()
    avg = int(sum(sizes) / max(1, len(sizes)))
    return Phase("raw zenoh put", sessions, len(sizes), avg, wall, pub_cpu, sub_cpu, rss)


def raw_payload(stamp: float, pad: str) -> bytes:
    return json.dumps({"wall_time": stamp, "pad": pad}, separators=(",", ":")).encode()


# --- report ---------------------------------------------------------------------------------------------------


def print_phase(phase: Phase) -> None:
    lost = phase.expected - phase.received
    print(f"  {phase.name:<14} recv {phase.received:6d}/{phase.expected:<6d} lost {lost:4d} "
          f"(sessions short: {phase.lossy_sessions})  p50 {phase.p(50):7.3f} ms  p99 {phase.p(99):7.3f} ms  "
          f"max {max(phase.ms(), default=float('nan')):7.3f} ms  worst-session p99 {phase.worst_session_p99():7.3f} ms")
    print(f"  {'':<14} {phase.puts} puts of {phase.payload_bytes} B in {phase.wall_s:.2f} s "
          f"({phase.puts / phase.wall_s:.1f} Hz); CPU: publisher process {phase.pub_cpu_s / phase.wall_s:.2f} cores, "
          f"subscriber processes {phase.sub_cpu_s:.2f} core-s in all (peak RSS {phase.sub_rss_mib:.0f} MiB each)")


def ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("nan")


def print_stations(phase: Phase) -> None:
    for st in phase.stations:
        print(f"  station {st['station']}: predictor step {st['predict_mean_ms']:.2f} ms mean, "
              f"{st['predict_max_ms']:.1f} ms max ({st['predict_steps']} steps, {st['resyncs']} re-syncs); "
              f"thread failures {st['loop_failures']}, bad states {st['bad_states']}, "
              f"telemetry {'seen' if st['state_seen'] else 'NOT SEEN'}")


def compare(sim: SimRun, raw: Phase) -> None:
    print(f"  ratio sim/raw: p50 {ratio(sim.phase.p(50), raw.p(50)):.2f}  "
          f"p99 {ratio(sim.phase.p(99), raw.p(99)):.2f}  (budget <= 1.5, ARCHITECTURE.md s.8)")
    print(f"  sim real-time factor {sim.real_time_factor:.3f} (sim {sim.sim_s:.3f} s over loop wall "
          f"{sim.loop_wall_s:.3f} s, {sim.dropped_s:.3f} s dropped by catch-up); load avg "
          f"{os.getloadavg()[0]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=5.0, help="publishing time per phase, s")
    parser.add_argument("--counts", default="1,10,50,200", help="subscriber session counts, comma-separated")
    parser.add_argument("--procs", type=int, default=10, help="at most this many subscriber processes")
    parser.add_argument("--stations", type=int, default=4, help="workstations attached at once (0: no phase)")
    parser.add_argument("--sub", nargs=3, metavar=("ENDPOINT", "KEY", "SESSIONS"), help=argparse.SUPPRESS)
    parser.add_argument("--station", nargs=4, metavar=("ENDPOINT", "KEY", "PORT", "ID"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.sub:
        subscriber(args.sub[0], args.sub[1], int(args.sub[2]))
        return
    if args.station:
        station_process(args.station[0], args.station[1], int(args.station[2]), args.station[3])
        return
    counts = [int(c) for c in args.counts.split(",") if c.strip()]
    if min(counts, default=1) < 1 or not (counts or args.stations) or args.procs < 1 or args.seconds <= 0 \
            or args.stations < 0:
        parser.error("--counts must be positive integers, --procs >= 1, --stations >= 0 and --seconds > 0")

    print(f"fts/state fan-out on tcp/127.0.0.1 (peer mode, scouting off), {RATE_HZ:.0f} Hz, "
          f"{args.seconds:g} s per phase, {os.cpu_count()} cores")
    print(f"layout: N subscriber sessions spread over min(N, {args.procs}) processes (--procs {args.procs})")
    rows: list[tuple[str, int, SimRun, Phase]] = []
    for n in counts:
        per_proc = layout(n, args.procs)
        print(f"\nN = {n}: {n} subscriber session(s) in {len(per_proc)} process(es), "
              f"sessions per process {'/'.join(map(str, per_proc))}")
        sim = sim_phase(lambda endpoint, per_proc=per_proc: subscriber_argv(endpoint, STATE_KEY, per_proc),
                        args.seconds)
        print_phase(sim.phase)
        raw = raw_phase(per_proc, args.seconds, sim.phase.payload_bytes)
        print_phase(raw)
        compare(sim, raw)
        rows.append((str(n), len(per_proc), sim, raw))
    if args.stations:
        k = args.stations
        print(f"\n{k} stations attached at once: one workstation (panel model, refresh, inputs, predictor, "
              f"viser; no browser) per process, latency recorded on each station's session from "
              f"{STATION_WARMUP_S:g} s after the robot side starts")
        sim = sim_phase(lambda endpoint: station_argv(endpoint, STATE_KEY, k), args.seconds, "sim, stations",
                        warmup_s=STATION_WARMUP_S)
        print_phase(sim.phase)
        print_stations(sim.phase)
        raw = raw_phase(layout(k, k), args.seconds, sim.phase.payload_bytes)
        print_phase(raw)
        compare(sim, raw)
        rows.append((f"{k} st", k, sim, raw))

    print("\nsummary (ms; lost = expected - received over all sessions; N st: that many stations)")
    print(f"{'N':>5} {'procs':>5}  {'sim p50':>8} {'sim p99':>8} {'raw p50':>8} {'raw p99':>8}  "
          f"{'p50 x':>6} {'p99 x':>6}  {'sim lost':>11} {'raw lost':>11}  {'RTF':>6}")
    for n, procs, sim, raw in rows:
        s = sim.phase
        print(f"{n:>5} {procs:5d}  {s.p(50):8.3f} {s.p(99):8.3f} {raw.p(50):8.3f} {raw.p(99):8.3f}  "
              f"{ratio(s.p(50), raw.p(50)):6.2f} {ratio(s.p(99), raw.p(99)):6.2f}  "
              f"{s.expected - s.received:5d}/{s.expected:<5d} {raw.expected - raw.received:5d}/{raw.expected:<5d}  "
              f"{sim.real_time_factor:6.3f}")
    print(f"peak RSS: bench process {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
