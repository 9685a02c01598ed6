"""Camera video under load: frames per second per routed camera, the sim's real-time ratio, and the CPU of
the robot side, the station and the browser, at 3 and then 5 routed cameras, in one run.

1. In this process, on an idle renderer, for reference: the render cost of one frame per camera; the JPEG
   encoders on the same 320 x 240 frames at the same quality (Pillow against libjpeg-turbo through
   simplejpeg: ms and bytes); and the station's cost per shown frame (the old burned-in label: decode, draw,
   re-encode, against today's pass-through check).
2. ``python -m fts_workstation sim --video-rate R`` (the robot side) and ``python -m fts_workstation station
   --connect ...`` (one station) as two processes, and one headless Debian chromium (playwright against
   /usr/bin/chromium, never ``playwright install``) on the station's page.
3. "3 routed": the station's own three monitors (its panel.toml defaults). "5 routed": this process also
   publishes a PanelState (station ``bench``) routing two more cameras (``--extra``), twice a second.
4. Over each window: frames per camera heard on ``fts/video/*`` (sequence gaps, latency), the progression
   of ``state.sim_time`` against wall time (the real-time ratio, read from outside), CPU time of each
   process from ``/proc/<pid>/stat`` (chromium's summed over its process tree), the whole machine's busy
   CPU (other work sharing it shows there), and the robot side's render thread per frame (render, encode,
   publish) from ``fts/diagnostics`` ``video``.

Run: ``python bench/cameras.py [--seconds 20] [--warmup 5] [--rate 15] [--extra bay_aft_port,rms_wrist]``.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import os
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import free_port, percentile

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
CLK_TCK = os.sysconf("SC_CLK_TCK")
TARGET_FPS, TARGET_RTF = 15.0, 0.99


# --- 1. in-process reference costs ----------------------------------------------------------------------------


def burn_in_label(jpeg: bytes, label: str):  # noqa: ANN201 - numpy array
    """What the station's monitors did per frame before the label moved to the page (kept here to measure)."""
    import numpy as np
    from PIL import Image, ImageDraw

    img = Image.open(io.BytesIO(jpeg)).convert("RGB")
    draw = ImageDraw.Draw(img)
    draw.rectangle((2, 2, 2 + 7 * len(label) + 8, 16), fill=(0, 0, 0))
    draw.text((6, 4), label, fill=(255, 255, 255))
    return np.asarray(img)


def pillow_jpeg(rgb, quality: int) -> bytes:  # noqa: ANN001
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(rgb).save(out, format="JPEG", quality=quality)
    return out.getvalue()


def median_ms(fn, repeats: int) -> float:  # noqa: ANN001
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * sorted(times)[len(times) // 2]


def reference_costs(width: int, height: int, quality: int, frames: int = 20) -> None:
    """Prints render ms per camera, the two encoders on the same frames, and the station's per-frame cost."""
    import numpy as np
    from viser._image_encoding import cv2_imencode_with_fallback

    from server.bridge.video import encode_jpeg
    from server.sim import SimLoop
    from server.sim.cameras import CameraRenderer
    from workstation_ui.views.monitors import is_complete_jpeg

    loop = SimLoop()
    images = {}
    print(f"idle reference at {width}x{height}, one thread (median ms; shadows off):")
    with CameraRenderer(copy.deepcopy(loop.world.model), width, height) as r:
        r.load(loop.render_snapshot())
        out = np.empty((height, width, 3), dtype=np.uint8)
        for camera in loop.world.cameras:
            r.render(camera, out=out)  # the first frame of a camera builds caches
            ms = median_ms(lambda c=camera: r.render(c, out=out), frames)
            images[camera] = out.copy()
            print(f"  render {camera:16s} {ms:5.1f}")
    # Interleaved, so both encoders see the same machine load; medians over every frame and repeat.
    pil_t, turbo_t = [], []
    for _ in range(frames):
        for im in images.values():
            pil_t.append(median_ms(lambda im=im: pillow_jpeg(im, quality), 1))
            turbo_t.append(median_ms(lambda im=im: encode_jpeg(im, quality), 1))
    pil, turbo = sorted(pil_t)[len(pil_t) // 2], sorted(turbo_t)[len(turbo_t) // 2]
    n = len(images)
    pil_b = sum(len(pillow_jpeg(im, quality)) for im in images.values()) / n
    turbo_b = sum(len(encode_jpeg(im, quality)) for im in images.values()) / n
    from PIL import features

    print(f"JPEG q{quality}, 4:2:0, on the same {n} frames, interleaved (median ms, mean bytes):")
    pillow_name = f"Pillow (its own libjpeg-turbo {features.version_feature('libjpeg_turbo')})"
    print(f"  {pillow_name:40s} {pil:5.2f} ms  {pil_b / 1e3:5.1f} kB")
    print(f"  {'simplejpeg (libjpeg-turbo; used)':40s} {turbo:5.2f} ms  {turbo_b / 1e3:5.1f} kB   "
          f"({pil / max(turbo, 1e-9):.1f}x faster)")
    jpegs = [encode_jpeg(im, quality) for im in images.values()]
    burn = [median_ms(lambda j=j: cv2_imencode_with_fallback("jpeg", burn_in_label(j, "AFT P"), 80, "rgb"), frames)
            for j in jpegs]
    check = [median_ms(lambda j=j: is_complete_jpeg(j), frames) for j in jpegs]
    print("station, per frame and monitor shown:")
    print(f"  label burned in (decode, draw, viser re-encode q80)  {sum(burn) / n:5.2f} ms")
    print(f"  label drawn by the page (JPEG check, bytes as sent)  {sum(check) / n:6.3f} ms")


# --- 2-4. the processes under load -----------------------------------------------------------------------------


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return 0.0


def process_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, executable name) of every process."""
    out = {}
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            exe = (p / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        out[int(p.name)] = (ppid, exe)
    return out


def chromium_tree(root: int) -> list[int]:
    """The chromium processes descended from ``root`` (this bench): the browser and all its children."""
    table = process_table()
    children: dict[int, list[int]] = {}
    for pid, (ppid, _) in table.items():
        children.setdefault(ppid, []).append(pid)
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        for child in children.get(pid, []):
            todo.append(child)
            if "chrom" in Path(table[child][1]).name:
                out.append(child)
    return out


def machine_busy() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine since boot, from /proc/stat."""
    values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = values[3] + values[4]  # idle + iowait
    return (sum(values) - idle) / CLK_TCK, sum(values) / CLK_TCK


@dataclass
class Cpu:
    robot: float
    station: float
    browser: dict[int, float]
    bench: float
    machine: tuple[float, float]

    @classmethod
    def read(cls, robot: int, station: int) -> Cpu:
        return cls(cpu_seconds(robot), cpu_seconds(station), {p: cpu_seconds(p) for p in chromium_tree(os.getpid())},
                   time.process_time(), machine_busy())


class Listener:
    """Frames and states heard over Zenoh (bus threads append, the main thread reads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.frames: dict[str, list[tuple[float, int, float]]] = {}  # camera -> (received, seq, latency)
        self.states: list[tuple[float, float]] = []  # (received wall, sim_time)

    def on_frame(self, sample) -> None:  # noqa: ANN001
        now = time.time()
        meta = json.loads(sample.attachment or b"{}")
        with self.lock:
            self.frames.setdefault(meta["camera"], []).append((now, meta["seq"], now - meta["wall_time"]))

    def on_state(self, sample) -> None:  # noqa: ANN001
        now = time.time()
        with self.lock:
            self.states.append((now, json.loads(sample.payload)["sim_time"]))

    def take(self) -> tuple[dict[str, list[tuple[float, int, float]]], list[tuple[float, float]]]:
        with self.lock:
            frames, states = self.frames, self.states
            self.frames, self.states = {}, []
        return frames, states


def video_stats(bus) -> dict:  # noqa: ANN001
    try:
        return json.loads(bus.request("fts/diagnostics", b"", 5.0)).get("video", {})
    except Exception:  # an old robot side without it, or a slow reply: the breakdown is left out
        return {}


def measure(name: str, bus, listener: Listener, robot: int, station: int,  # noqa: ANN001
            seconds: float) -> tuple[dict[str, float], float]:
    """One window: prints the streams, the real-time factor, CPU and the render thread's breakdown; returns
    frames/s by camera and the real-time factor."""
    listener.take()
    v0, c0, t0 = video_stats(bus), Cpu.read(robot, station), time.monotonic()
    time.sleep(seconds)
    v1, c1, t1 = video_stats(bus), Cpu.read(robot, station), time.monotonic()
    frames, states = listener.take()
    window = t1 - t0
    load = os.getloadavg()
    print(f"\n{name}: window {window:.1f} s, load average {load[0]:.2f} {load[1]:.2f}; "
          f"streams: {len(frames)} ({', '.join(sorted(frames))})")
    fps = {}
    for camera, rows in sorted(frames.items()):
        seqs = [r[1] for r in rows]
        lat = [r[2] * 1e3 for r in rows]
        gaps = sum(1 for a, b in zip(seqs, seqs[1:], strict=False) if b != a + 1)
        fps[camera] = len(rows) / window
        print(f"  {camera:16s} {fps[camera]:5.1f} fps  (seq gaps {gaps}; latency p50 {percentile(lat, 50):.0f} ms, "
              f"p95 {percentile(lat, 95):.0f} ms)")
    rtf = float("nan")
    if len(states) >= 2:
        rtf = (states[-1][1] - states[0][1]) / (states[-1][0] - states[0][0])
    print(f"  real-time factor (state.sim_time / wall time): {rtf:.3f}  ({len(states) / window:.0f} states/s)")
    browser = sum(c1.browser.get(p, 0.0) - c0.browser.get(p, 0.0) for p in c1.browser)
    ours = (c1.robot - c0.robot) + (c1.station - c0.station) + browser + (c1.bench - c0.bench)
    busy = (c1.machine[0] - c0.machine[0]) / window
    robot_cpu, station_cpu = (c1.robot - c0.robot) / window, (c1.station - c0.station) / window
    print(f"  CPU (cores): robot side {robot_cpu:.2f}, station {station_cpu:.2f}, "
          f"browser {browser / window:.2f} ({len(c1.browser)} processes), bench {(c1.bench - c0.bench) / window:.2f}; "
          f"machine busy {busy:.2f} of {os.cpu_count()} (other work {max(0.0, busy - ours / window):.2f})")
    if v0 and v1:
        n = v1["frames"] - v0["frames"]
        per = {k: 1e3 * (v1[k] - v0[k]) / max(n, 1) for k in ("render_s", "encode_s", "publish_s")}
        print(f"  render thread per frame: render {per['render_s']:.1f} ms, encode {per['encode_s']:.2f} ms, "
              f"publish {per['publish_s']:.2f} ms; {n / window:.1f} frames/s, busy "
              f"{sum(per.values()) * n / window / 1e3:.2f} of its thread; jobs replaced unstarted "
              f"{v1['replaced'] - v0['replaced']} of {v1['jobs'] - v0['jobs'] + v1['replaced'] - v0['replaced']}")
    return fps, rtf


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=20.0, help="measurement window per scenario, s")
    parser.add_argument("--warmup", type=float, default=5.0, help="s of streaming before each window")
    parser.add_argument("--rate", type=float, default=15.0, help="--video-rate of the robot side, Hz")
    parser.add_argument("--extra", default="bay_aft_port,rms_wrist",
                        help="cameras this bench routes on top of the station's three for the 5-routed scenario")
    parser.add_argument("--no-browser", action="store_true", help="skip the headless chromium")
    parser.add_argument("--no-reference", action="store_true", help="skip the in-process reference costs")
    args = parser.parse_args()
    extra = [c.strip() for c in args.extra.split(",") if c.strip()]
    if not args.no_reference:
        reference_costs(320, 240, 70)

    from playwright.sync_api import sync_playwright

    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    endpoint, web = f"tcp/127.0.0.1:{free_port()}", free_port()
    logs = ROOT / "artifacts"
    logs.mkdir(exist_ok=True)
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1",
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    procs: list[subprocess.Popen] = []

    def start(args_: list[str], log: str) -> subprocess.Popen:
        with open(logs / log, "wb") as out:
            proc = subprocess.Popen([sys.executable, "-m", "fts_workstation", *args_], cwd=ROOT, env=env, stdout=out,
                                    stderr=subprocess.STDOUT)
        procs.append(proc)
        return proc

    robot = start(["sim", "--zenoh-listen", endpoint, "--video-rate", f"{args.rate:g}"], "bench_cameras_sim.log")
    station = start(["station", "--port", str(web), "--connect", endpoint], "bench_cameras_station.log")
    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    listener = Listener()
    stop = threading.Event()

    def publish_panel() -> None:
        seq = 0
        routing = dict(zip(("primary", "secondary_1", "secondary_2"), [*extra, None, None, None], strict=False))
        while not stop.is_set():
            seq += 1
            bus.put("fts/station/bench/panel", json.dumps({
                "station": "bench", "page": "MAIN", "switches": [], "monitors": routing, "master_alarm": False,
                "seq": seq, "wall_time": time.time()}).encode())
            stop.wait(0.5)

    try:
        bus.subscribe("fts/state", listener.on_state)
        deadline = time.monotonic() + 60
        while not listener.states and time.monotonic() < deadline:
            time.sleep(0.1)
        if not listener.states:
            raise SystemExit(f"the robot side did not start; see {logs / 'bench_cameras_sim.log'}")
        with sync_playwright() as p:
            browser = None
            if not args.no_browser:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
                page = browser.new_page(viewport={"width": 1400, "height": 900})
                page.goto(f"http://127.0.0.1:{web}", wait_until="load", timeout=60000)
                page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=60000)
            bus.subscribe("fts/video/*", listener.on_frame)
            print(f"\nrobot side (sim, --video-rate {args.rate:g}) and station as two processes, "
                  f"{'no browser' if args.no_browser else '1 headless chromium on the station page'}, "
                  f"{os.cpu_count()} cores")
            results = {}
            time.sleep(args.warmup)
            results[3] = measure("3 routed (the station's monitors)", bus, listener, robot.pid, station.pid,
                                 args.seconds)
            threading.Thread(target=publish_panel, daemon=True).start()
            time.sleep(args.warmup)
            results[5] = measure(f"{3 + len(extra)} routed (+ {', '.join(extra)} from a second panel)", bus, listener,
                                 robot.pid, station.pid, args.seconds)
            if browser is not None:
                browser.close()
        stop.set()
    finally:
        stop.set()
        bus.close()
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    fps, rtf = results[3]
    # One frame short over the window is a boundary effect of counting, not a missed frame.
    met = len(fps) >= 3 and min(fps.values()) >= TARGET_FPS - 1.0 / args.seconds and rtf >= TARGET_RTF
    print(f"\ntarget (3 routed, >= {TARGET_FPS:g} frames/s each, real time >= {TARGET_RTF}): "
          f"{'met' if met else 'NOT met'} (slowest {min(fps.values(), default=0.0):.1f} fps, real time {rtf:.3f})")


if __name__ == "__main__":
    main()
