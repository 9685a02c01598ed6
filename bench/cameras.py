"""Robot-side camera video under load: frames per second per routed camera and the sim's real-time ratio.

One run, the embedded default as an operator uses it (ARCHITECTURE.md s.8: "the embedded default holds
real time on 2 cores with 3 camera streams and one browser"):

1. in this process, the cost of one frame per camera (render + JPEG) on an idle renderer, for reference;
2. ``python -m fts_workstation --port P --zenoh-listen tcp/127.0.0.1:Q`` (sim + station) in a subprocess;
3. one headless Debian chromium (playwright, never ``playwright install``) loads the station page;
4. this process publishes a PanelState (station ``bench``) routing three cameras, twice a second, and
   subscribes to ``fts/video/*`` and ``fts/state`` over Zenoh;
5. over the measurement window it counts frames per camera and compares the progression of
   ``state.sim_time`` with wall time (the sim's real-time ratio, read from outside).

The station in the subprocess routes its own monitors too (its panel.toml defaults), so the streams are
the union of its monitors and ours; every camera that streams is reported. Run:
``python bench/cameras.py [--seconds 20] [--cameras fts_head,bay_aft_port,rms_wrist]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import peak_rss_mib, percentile

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def frame_costs(width: int, height: int, frames: int = 20) -> dict[str, tuple[float, float]]:
    """Median render and JPEG ms per camera, in this process, nothing else running."""
    import numpy as np

    from server.bridge.video import encode_jpeg
    from server.sim import SimLoop
    from server.sim.cameras import CameraRenderer

    loop = SimLoop()
    out = {}
    with CameraRenderer(copy.deepcopy(loop.world.model), width, height) as r:
        r.load(loop.render_snapshot())
        for camera in loop.world.cameras:
            r.render(camera)  # first frame of a camera builds caches
            render, jpeg = [], []
            for _ in range(frames):
                t0 = time.perf_counter()
                rgb = r.render(camera)
                t1 = time.perf_counter()
                encode_jpeg(rgb, 70)
                jpeg.append(time.perf_counter() - t1)
                render.append(t1 - t0)
            out[camera] = (1e3 * float(np.median(render)), 1e3 * float(np.median(jpeg)))
    return out


def proc_status(pid: int, field: str) -> float:
    """A ``/proc/<pid>/status`` memory field in MiB (0 if the process is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except OSError:
        return 0.0


def chromium_pids() -> list[int]:
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if "chromium" in (p / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace"):
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="measurement window, s")
    parser.add_argument("--warmup", type=float, default=5.0, help="s of streaming before the window")
    parser.add_argument("--cameras", default="fts_head,bay_aft_port,rms_wrist", help="cameras this bench routes")
    parser.add_argument("--no-browser", action="store_true", help="skip the headless chromium")
    args = parser.parse_args()
    cameras = [c.strip() for c in args.cameras.split(",") if c.strip()]

    costs = frame_costs(320, 240)
    print("idle frame cost at 320x240 (median ms, render + JPEG q70, one thread, shadows off):")
    for camera, (render, jpeg) in costs.items():
        print(f"  {camera:16s} render {render:5.1f}  jpeg {jpeg:4.1f}")

    from playwright.sync_api import sync_playwright

    from server.protocol import codec
    from server.protocol import messages as m
    from server.protocol.bus import Sample
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    endpoint, web = f"tcp/127.0.0.1:{free_port()}", free_port()
    (ROOT / "artifacts").mkdir(exist_ok=True)
    log = open(ROOT / "artifacts" / "bench_cameras_workstation.log", "wb")  # noqa: SIM115
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    ws = subprocess.Popen([sys.executable, "-m", "fts_workstation", "--port", str(web), "--zenoh-listen", endpoint],
                          cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    lock = threading.Lock()
    frames: dict[str, list[tuple[float, int, float]]] = {}  # camera -> (received, seq, latency)
    states: list[tuple[float, float]] = []  # (received wall, sim_time)

    def on_frame(sample: Sample) -> None:
        now = time.time()
        meta = codec.decode(m.VideoFrame, sample.attachment or b"{}")
        with lock:
            frames.setdefault(meta.camera, []).append((now, meta.seq, now - meta.wall_time))

    def on_state(sample: Sample) -> None:
        now = time.time()
        sim_time = codec.loads(sample.payload)["sim_time"]
        with lock:
            states.append((now, sim_time))

    stop = threading.Event()

    def publish_panel() -> None:
        seq = 0
        routing = dict(zip(m.MONITORS, cameras + [None] * 3, strict=False))
        while not stop.is_set():
            seq += 1
            bus.put("fts/station/bench/panel", codec.encode(m.PanelState(
                station="bench", page="MAIN", switches=(), monitors=routing, master_alarm=False, seq=seq,
                wall_time=time.time())))
            stop.wait(0.5)

    try:
        bus.subscribe("fts/state", on_state)
        deadline = time.monotonic() + 60
        while not states and time.monotonic() < deadline:
            time.sleep(0.1)
        if not states:
            raise SystemExit(f"the workstation did not start; see {log.name}")
        with sync_playwright() as p:
            browser = None
            if not args.no_browser:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(f"http://127.0.0.1:{web}", wait_until="load")
                page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=60000)
            bus.subscribe("fts/video/*", on_frame)
            threading.Thread(target=publish_panel, daemon=True).start()
            time.sleep(args.warmup)
            with lock:
                frames.clear()
                states.clear()
            cpu0, t0 = cpu_seconds(ws.pid), time.monotonic()
            chrome0 = {pid: cpu_seconds(pid) for pid in chromium_pids()}
            time.sleep(args.seconds)
            cpu1, t1 = cpu_seconds(ws.pid), time.monotonic()
            chrome_cpu = sum(cpu_seconds(pid) - c for pid, c in chrome0.items())
            chrome_rss = sum(proc_status(pid, "VmRSS") for pid in chromium_pids())
            with lock:
                got = {c: list(v) for c, v in frames.items()}
                st = list(states)
            if browser is not None:
                browser.close()
        stop.set()
    finally:
        ws_peak = proc_status(ws.pid, "VmHWM")
        bus.close()
        ws.terminate()
        try:
            ws.wait(timeout=10)
        except subprocess.TimeoutExpired:
            ws.kill()
        log.close()

    window = t1 - t0
    print(f"\nembedded workstation + {'no browser' if args.no_browser else '1 headless chromium'}, "
          f"{os.cpu_count()} cores, window {window:.1f} s; this bench routes {', '.join(cameras)}")
    print(f"streams: {len(got)} ({', '.join(sorted(got))})")
    for camera, rows in sorted(got.items()):
        seqs = [r[1] for r in rows]
        lat = [r[2] * 1e3 for r in rows]
        gaps = sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b != a + 1)
        print(f"  {camera:16s} {len(rows) / window:5.1f} fps  (seq gaps {gaps}; latency p50 {percentile(lat, 50):.0f} "
              f"ms, p95 {percentile(lat, 95):.0f} ms)")
    if len(st) >= 2:
        ratio = (st[-1][1] - st[0][1]) / (st[-1][0] - st[0][0])
        print(f"sim real-time ratio (state.sim_time / wall time): {ratio:.3f}  ({len(st) / window:.0f} states/s)")
    print(f"workstation process CPU: {(cpu1 - cpu0) / window:.2f} cores; chromium CPU: {chrome_cpu / window:.2f} cores")
    print(f"peak RSS: workstation {ws_peak:.0f} MiB; chromium (sum, now) {chrome_rss:.0f} MiB; "
          f"this bench {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
