"""The robot side in its own process under abuse, in one run: idle, a fuzz over every key, a 1 kHz input flood
and a 200 Hz command flood (issue 13 item 7).

Per phase: the state rate against the configured 60 Hz and the ``seq`` gaps, the real-time factor (sim time
over wall time, from the states' own ``sim_time``), and E-STOP command-to-state latency p50 / p99 / max (an
``estop`` from the measuring station, then the first state showing it; then ``reset``), plus the robot side's
RSS before and after. The abuse comes from separate processes (this file re-invoked as ``--flooder KIND``),
so the measuring client's own timing is not behind the flood's GIL:

- ``fuzz``: at least 10,000 messages over every key: every robot verb on a station's own key and on the v1
  key, every input device, the panel and heartbeat topics, with the hostile values of tests/hostile.py
  (numbers too large for a float, 1 MB strings, deep nesting, unicode) put in each field in turn;
- ``inputs``: 1 kHz hand-controller and RMS joint samples with garbage mixed in, from station ``ssf``;
- ``commands``: 200 Hz ``joint_target`` from station ``ssf`` (the intake rate-limits it).

Targets (docs/bus.md, "Command intake"): state within 5 % of configured and no seq gap in every phase, real
time >= 0.99, E-STOP p99 under two state periods (33 ms). Run on an otherwise idle machine:
``python bench/robustness.py [--seconds 10]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import free_port, percentile

ROOT = Path(__file__).resolve().parent.parent
STATE_HZ = 60.0
FLOODERS = ("fuzz", "inputs", "commands")


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


# --- the flooders (separate processes) --------------------------------------------------------------------


def fuzz_messages() -> tuple[list[tuple[str, str, bytes]], list[tuple[str, str, bytes]]]:
    """(kind, key, payload) for every hostile value in every field of every verb, device and station topic,
    on the keys of station ``ssf`` and the v1 keys; the 1 MB string once per key (first), not in every field of
    every round, so the phase measures the robot side and not loopback's bandwidth."""
    sys.path.insert(0, str(ROOT))
    from server.protocol.keys import Keys
    from tests import hostile

    keys = Keys()
    raws = [raw for _, raw in (*hostile.NUMBERS, *hostile.OTHERS)]
    out: list[tuple[str, str, bytes]] = []
    for verb, body in hostile.VALID.items():
        path = next(iter(hostile.leaves(body)))[0]
        out.append(("query", keys.station_cmd("ssf", verb), hostile.with_raw(body, path, hostile.MEGABYTE)))
    for device, body in hostile.VALID_INPUTS.items():
        path = next(iter(hostile.leaves(body)))[0]
        out.append(("put", keys.station_input("ssf", device), hostile.with_raw(body, path, hostile.MEGABYTE)))
    once = len(out)
    for verb, valid in hostile.VALID.items():
        body = {**valid, "station": "ssf"} if "station" in valid else valid
        for path, _ in hostile.leaves(body):
            for raw in raws:
                payload = hostile.with_raw(body, path, raw)
                out.append(("query", keys.station_cmd("ssf", verb), payload))
                out.append(("query", keys.cmd(verb), payload))
    for device, valid in hostile.VALID_INPUTS.items():
        body = {**valid, "station": "ssf"}
        for path, _ in hostile.leaves(body):
            for raw in raws:
                payload = hostile.with_raw(body, path, raw)
                out.append(("put", keys.station_input("ssf", device), payload))
                out.append(("put", keys.input(device), payload))
    panel = {**hostile.VALID_PANEL, "station": "ssf"}
    for path, _ in hostile.leaves(panel):
        for raw in raws:
            out.append(("put", keys.station("ssf", "panel"), hostile.with_raw(panel, path, raw)))
            out.append(("put", keys.station("ssf", "alive"), hostile.with_raw({"station": "ssf"}, ("station",),
                                                                              raw)))
    out += [("put", keys.station_input("ssf", "no_such_device"), b"{}"), ("query", keys.station_cmd("ssf", "x"), b"{")]
    return out[:once], out[once:]


def flooder(kind: str, endpoint: str, seconds: float) -> None:
    from server.protocol.keys import Keys
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    keys = Keys()
    sent = 0
    pending: list[object] = []
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    try:
        if kind == "fuzz":
            first, rounds = fuzz_messages()
            period = seconds / max(10_000, len(first) + len(rounds)) * 0.9  # at least 10,000 in the phase
            for how, key, payload in itertools.chain(first, itertools.cycle(rounds)):
                if time.monotonic() >= end:
                    break
                if how == "put":
                    bus.put(key, payload)
                else:
                    pending.append(bus.request_async(key, payload, 2.0))
                    pending = pending[-500:]
                sent += 1
                next_t += period
                if (delay := next_t - time.monotonic()) > 0:
                    time.sleep(delay)
        elif kind == "inputs":
            junk = [b"{oops", b'{"v": [NaN, 0, 0]}', b'{"v": [5, 0, 0]}', b"\xff" * 64, b"[" * 5000]
            while time.monotonic() < end:
                bus.put(keys.station_input("ssf", "thc"), json.dumps({"v": [0.0, 0.0, 0.1]}).encode())
                bus.put(keys.station_input("ssf", "rhc"), junk[sent % len(junk)])
                bus.put(keys.station_input("ssf", "rms_joint"),
                        json.dumps({"joint": "rms_wrist_roll", "rate": 0.0}).encode())
                sent += 3
                next_t += 0.001
                if (delay := next_t - time.monotonic()) > 0:
                    time.sleep(delay)
        elif kind == "commands":
            while time.monotonic() < end:
                body = {"joint": "fts_head_pan", "q": 0.001 * (sent % 100)}
                pending.append(bus.request_async(keys.station_cmd("ssf", "joint_target"), json.dumps(body).encode(),
                                                 2.0))
                pending = pending[-500:]
                sent += 1
                next_t += 0.005
                if (delay := next_t - time.monotonic()) > 0:
                    time.sleep(delay)
        print(json.dumps({"kind": kind, "sent": sent}), flush=True)
    finally:
        bus.close()


# --- the measurement (this process) ---------------------------------------------------------------------


@dataclass
class Phase:
    name: str
    states: list[tuple[int, float, float]] = field(default_factory=list)  # seq, sim_time, received (monotonic)
    estop_ms: list[float] = field(default_factory=list)
    reply_ms: list[float] = field(default_factory=list)
    sent: int = 0
    rss_after: float = float("nan")

    def report(self) -> dict[str, float]:
        seqs = [s for s, _, _ in self.states]
        gaps = sum(1 for a, b in itertools.pairwise(seqs) if b != a + 1)
        missing = sum(b - a - 1 for a, b in itertools.pairwise(seqs) if b > a + 1)
        wall = self.states[-1][2] - self.states[0][2]
        sim = self.states[-1][1] - self.states[0][1]
        return {"rate_hz": (len(seqs) - 1) / wall, "gaps": gaps, "missing": missing, "rtf": sim / wall,
                "estop_p50": percentile(self.estop_ms, 50), "estop_p99": percentile(self.estop_ms, 99),
                "estop_max": max(self.estop_ms, default=float("nan")), "estops": len(self.estop_ms),
                "reply_p99": percentile(self.reply_ms, 99), "sent": self.sent}


def measure(phase: Phase, client, seconds: float) -> None:  # noqa: ANN001
    """Records every state into ``phase`` and probes E-STOP twice a second for ``seconds``."""
    lock = threading.Lock()
    waiting: dict[str, object] = {}
    event = threading.Event()

    def on_state(state) -> None:  # noqa: ANN001
        now = time.monotonic()
        with lock:
            phase.states.append((state.seq, state.sim_time, now))
            want = waiting.get("estop")
            if want is not None and state.estop == want and state.seq > waiting["after_seq"]:
                waiting["seen_at"] = now
                event.set()

    sub = client.on_state(on_state)
    end = time.monotonic() + seconds
    try:
        while time.monotonic() < end - 0.5:
            time.sleep(0.25)
            for want, verb in ((True, "estop"), (False, "reset")):
                with lock:
                    last = phase.states[-1][0] if phase.states else 0
                    waiting.update(estop=want, after_seq=last)
                    waiting.pop("seen_at", None)
                    event.clear()
                t0 = time.monotonic()
                reply = client.cmd(verb, timeout=2.0)
                t_reply = time.monotonic()
                if not event.wait(2.0):
                    raise SystemExit(f"{verb}: no state with estop={want} within 2 s in phase {phase.name}")
                if want:
                    assert reply.get("estop") is True, reply
                    phase.estop_ms.append((float(waiting["seen_at"]) - t0) * 1000.0)  # type: ignore[arg-type]
                    phase.reply_ms.append((t_reply - t0) * 1000.0)
                with lock:
                    waiting.pop("estop", None)
        time.sleep(max(0.0, end - time.monotonic()))
    finally:
        sub.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each phase")
    parser.add_argument("--flooder", choices=FLOODERS, help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.flooder:
        flooder(args.flooder, args.connect, args.seconds)
        return

    from server.protocol.client import Client

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    robot = subprocess.Popen([sys.executable, "-m", "fts_workstation", "sim", "--zenoh-listen", endpoint,
                              "--video-rate", "0"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.STDOUT)
    phases: list[Phase] = []
    try:
        with Client(connect=[endpoint], station="afd", timeout=2.0) as client:
            client.wait_for_state(timeout=60.0)
            client.authority("request")  # the measuring station holds authority: its reset is obeyed
            time.sleep(2.0)  # past start-up
            rss_before = rss_mib(robot.pid)
            for name in ("idle", *FLOODERS):
                phase = Phase(name)
                flood = None
                if name != "idle":
                    flood = subprocess.Popen([sys.executable, __file__, "--flooder", name, "--connect", endpoint,
                                              "--seconds", str(args.seconds + 1.0)], cwd=ROOT, env=env,
                                             stdout=subprocess.PIPE, text=True)
                    time.sleep(0.5)  # the flooder's session up and sending
                try:
                    measure(phase, client, args.seconds)
                finally:
                    if flood is not None:
                        out, _ = flood.communicate(timeout=60)
                        phase.sent = json.loads(out.strip().splitlines()[-1])["sent"] if out.strip() else -1
                phase.rss_after = rss_mib(robot.pid)
                phases.append(phase)
                assert robot.poll() is None, f"the robot side died in phase {name}"
            rss_after = rss_mib(robot.pid)
            diagnostics = client.diagnostics()
    finally:
        robot.terminate()
        try:
            robot.wait(timeout=10)
        except subprocess.TimeoutExpired:
            robot.kill()

    print(f"robot side in its own process, state at {STATE_HZ:.0f} Hz, {args.seconds:.0f} s a phase; E-STOP probed "
          "twice a second by the authority holder (afd), abuse from station ssf in a process of its own")
    print(f"{'phase':<9} {'sent':>7} {'state Hz':>8} {'gaps':>4} {'lost':>4} {'RTF':>6} {'E-STOP ms p50':>13} "
          f"{'p99':>6} {'max':>6} {'n':>3} {'reply p99':>9} {'RSS MiB':>7}  verdict")
    budget_ms = 2000.0 / STATE_HZ
    for phase in phases:
        r = phase.report()
        ok = (abs(r["rate_hz"] - STATE_HZ) <= 0.05 * STATE_HZ and r["gaps"] == 0 and r["rtf"] >= 0.99
              and r["estop_p99"] < budget_ms)
        print(f"{phase.name:<9} {r['sent']:>7} {r['rate_hz']:8.1f} {r['gaps']:4d} {r['missing']:4d} {r['rtf']:6.3f} "
              f"{r['estop_p50']:13.1f} {r['estop_p99']:6.1f} {r['estop_max']:6.1f} {r['estops']:3d} "
              f"{r['reply_p99']:9.1f} {phase.rss_after:7.0f}  {'ok' if ok else 'MISSED'}")
    print(f"targets: state within 5 % of {STATE_HZ:.0f} Hz, no seq gap, RTF >= 0.99, E-STOP p99 < {budget_ms:.1f} ms "
          "(two state periods)")
    print(f"robot side RSS: {rss_before:.0f} MiB before the abuse, {rss_after:.0f} MiB after")
    rejected = diagnostics.get("rejected", {})
    top = sorted(rejected.items(), key=lambda kv: -kv[1])[:8]
    print("refused and counted by the robot side: " + ", ".join(f"{k} {v}" for k, v in top))
    lanes = diagnostics.get("intake", {}).get("stations", {})
    print("intake: " + ", ".join(f"{s}: accepted {v['accepted']}, rate limited {v['rate_limited']}, queue full "
                                 f"{v['queue_full']}" for s, v in lanes.items()))


if __name__ == "__main__":
    main()
