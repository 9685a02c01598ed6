"""Composition root of the robot side: the only place with threads, pacing and bus sessions."""

from __future__ import annotations

import argparse
import copy
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless, CPU only

from procedures import load_library  # noqa: E402
from procedures.service import LocalLink, ProcedureService  # noqa: E402
from server.bridge.authority import AuthorityConfig  # noqa: E402
from server.bridge.node import SimNode  # noqa: E402
from server.bridge.video import RenderJob, VideoFeed, VideoSettings, encode_jpeg, parse_size  # noqa: E402
from server.link import LinkedBus, LinkModel, LinkParams  # noqa: E402
from server.protocol.bus import Bus  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from server.sim.cameras import CameraRenderer  # noqa: E402
from server.sim.loop import SimLoop  # noqa: E402

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSideSettings:
    """Rates of the robot side.

    Attributes:
        tick_hz: Wall-clock rate of the loop thread; each tick advances the sim by the wall time passed.
        state_rate_hz: Telemetry rate (>= 50 Hz by contract).
        max_catch_up_s: After a stall longer than this, the sim drops the lost time instead of racing.
        video: Camera video (rate 0 turns it off: no render thread, no EGL context).
        authority: Command-authority rules and timeouts.
        link: The simulated space-ground link at start-up (``link`` changes it at run time).
        procedures: Run the procedure service (``fts/cmd/procedure``).
    """

    tick_hz: float = 100.0
    state_rate_hz: float = 60.0
    max_catch_up_s: float = 0.1
    prefix: str = DEFAULT_PREFIX
    video: VideoSettings = field(default_factory=VideoSettings)
    authority: AuthorityConfig = field(default_factory=AuthorityConfig)
    link: LinkParams = field(default_factory=LinkParams)
    procedures: bool = True


class RenderSlot:
    """The handoff between the loop thread and the render thread: holds the newest job only.

    A job the render thread has not started when a newer one arrives is replaced (and counted), so a slow
    renderer lowers the frame rate but never delays the sim or queues stale frames.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._job: RenderJob | None = None
        self._closed = False
        self.replaced = 0

    def put(self, job: RenderJob) -> None:
        with self._cond:
            if self._job is not None:
                self.replaced += 1
            self._job = job
            self._cond.notify()

    def take(self, timeout: float) -> RenderJob | None:
        """The newest job, waiting up to ``timeout`` s; None on timeout or once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._job is not None or self._closed, timeout)
            job, self._job = self._job, None
            return None if self._closed else job

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass
class RenderStats:
    """What the render thread did, for benches and logs (written by the render thread only)."""

    jobs: int = 0
    frames: int = 0
    render_s: float = 0.0
    encode_s: float = 0.0
    init_s: float = 0.0
    errors: int = 0


class RobotSide:
    """Runs a :class:`SimNode` on a bus in real time on its own thread.

    Args:
        bus: The bus to serve on; the caller owns it and closes it after :meth:`stop`.
        settings: Rates.
        loop: A prepared sim loop (a fresh one by default).
    """

    def __init__(self, bus: Bus, settings: RobotSideSettings | None = None, loop: SimLoop | None = None) -> None:
        self.settings = settings or RobotSideSettings()
        self.loop = loop or SimLoop()
        keys = Keys(self.settings.prefix)
        # Everything the robot side says or hears crosses the link (ARCHITECTURE.md section 7); with an
        # ideal link the wrapper passes calls straight through.
        self.link = LinkModel(self.settings.link)
        self.link_bus = LinkedBus(bus, self.link, video_prefix=f"{keys.prefix}/video/")
        library = load_library() if self.settings.procedures else {}
        self.node = SimNode(self.loop, self.link_bus, keys, self.settings.state_rate_hz,
                            video=self.settings.video, authority=self.settings.authority, link=self.link,
                            link_bus=self.link_bus, procedures=tuple(library))
        # The procedure executive sits on the robot's side of the link (local autonomy, seed MS-08): it
        # commands the node directly, authority and refusals included, while stations reach the service
        # itself (its verb and status) through the link like everything else.
        self.procedures = ProcedureService(
            self.link_bus, keys, library,
            local=LocalLink(self.node.submit, self.node.add_state_listener, self.node.set_procedure_status),
        ) if self.settings.procedures else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._render_thread: threading.Thread | None = None
        self.render_stats = RenderStats()
        self._slot = RenderSlot()
        # The render thread gets its own model copy, made here before the loop thread runs: the loop
        # thread keeps rewriting camera and light parameters of the physics model.
        self._render_model = copy.deepcopy(self.loop.world.model) if self.settings.video.enabled else None
        if self._render_model is not None:
            self.node.video.sink = self._slot.put
        self.wall_elapsed = 0.0
        self.sim_elapsed = 0.0
        self.dropped_s = 0.0
        self.node.extra_diagnostics = lambda: {"real_time_factor": self.real_time_factor, "dropped_s": self.dropped_s,
                                               "wall_elapsed_s": self.wall_elapsed}

    def start(self) -> RobotSide:
        if self._render_model is not None:
            self._render_thread = threading.Thread(target=self._render, name="robot-side-render", daemon=True)
            self._render_thread.start()
        self._thread = threading.Thread(target=self._run, name="robot-side", daemon=True)
        self._thread.start()
        if self.procedures is not None:
            self.procedures.start()
        return self

    def stop(self) -> None:
        if self.procedures is not None and self.procedures._thread.is_alive():
            self.procedures.stop()
        self._stop.set()
        self._slot.close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._render_thread is not None:
            self._render_thread.join(timeout=5.0)
        self.node.close()
        self.link_bus.close()

    def __enter__(self) -> RobotSide:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def real_time_factor(self) -> float:
        return self.sim_elapsed / self.wall_elapsed if self.wall_elapsed > 0 else 0.0

    def _run(self) -> None:
        period = 1.0 / self.settings.tick_hz
        start = last = time.monotonic()
        next_wake = start + period
        while not self._stop.is_set():
            now = time.monotonic()
            dt = now - last
            last = now
            if dt > self.settings.max_catch_up_s:
                self.dropped_s += dt - self.settings.max_catch_up_s
                dt = self.settings.max_catch_up_s
            t0 = self.loop.sim_time
            try:
                self.node.step(dt)
            except Exception:  # the loop must outlive any bug in one tick; it is logged, never silent
                _log.exception("robot-side tick failed")
            self.sim_elapsed += self.loop.sim_time - t0
            self.wall_elapsed = time.monotonic() - start
            # Pace with sleep, never a busy wait: a spinning thread starves Zenoh's callback threads
            # of the GIL (STACK-NOTES, Zenoh GIL pitfall).
            next_wake += period
            delay = next_wake - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_wake = time.monotonic()


    def _render(self) -> None:
        """The render thread: the only thread that touches the renderer (EGL binds it to its creator), and
        it never touches the physics MjData: it draws the snapshots the loop thread hands over."""
        assert self._render_model is not None
        video: VideoFeed = self.node.video
        s = self.settings.video
        stats = self.render_stats
        t0 = time.perf_counter()
        try:
            renderer = CameraRenderer(self._render_model, s.width, s.height)
        except Exception:  # no EGL, say: the sim runs on, and routed cameras report camera_feed_lost
            _log.exception("cannot create the offscreen renderer; video is off")
            return
        stats.init_s = time.perf_counter() - t0
        _log.info("renderer ready in %.0f ms: %dx%d at %g Hz per routed camera", 1e3 * stats.init_s, s.width,
                  s.height, s.rate_hz)
        try:
            while not self._stop.is_set():
                job = self._slot.take(timeout=0.25)
                if job is None:
                    continue
                stats.jobs += 1
                renderer.load(job.snapshot)
                for camera in job.cameras:
                    if self._stop.is_set():
                        break
                    try:
                        t1 = time.perf_counter()
                        rgb = renderer.render(camera)
                        t2 = time.perf_counter()
                        jpeg = encode_jpeg(rgb, s.jpeg_quality)
                        t3 = time.perf_counter()
                        video.publish_frame(camera, jpeg, job.snapshot.time, s.width, s.height)
                    except Exception:  # one bad frame must not end the video
                        stats.errors += 1
                        if stats.errors <= 3:
                            _log.exception("rendering %s failed", camera)
                        continue
                    stats.frames += 1
                    stats.render_s += t2 - t1
                    stats.encode_s += t3 - t2
        finally:
            renderer.close()


def build_parser() -> argparse.ArgumentParser:
    from server.protocol.zenoh_bus import DEFAULT_ENDPOINT, add_zenoh_arguments

    parser = argparse.ArgumentParser(prog="fts-workstation sim", description="Run the robot side only.")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix (default %(default)s)")
    parser.add_argument("--state-rate", type=float, default=60.0, help="telemetry rate in Hz")
    defaults = VideoSettings()
    parser.add_argument("--video-rate", type=float, default=defaults.rate_hz,
                        help="frames per second per routed camera; 0 turns video off (default %(default)s)")
    parser.add_argument("--video-size", default=f"{defaults.width}x{defaults.height}", metavar="WxH",
                        help="video image size (default %(default)s)")
    parser.add_argument("--video-quality", type=int, default=defaults.jpeg_quality,
                        help="JPEG quality 1-95 (default %(default)s)")
    add_authority_arguments(parser)
    add_link_arguments(parser)
    add_zenoh_arguments(parser, default_listen=(DEFAULT_ENDPOINT,))
    return parser


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("space-ground link (fts/cmd/link changes it at run time)")
    group.add_argument("--delay", type=float, default=None, metavar="S", help="one-way delay each way, s (0..10)")
    group.add_argument("--delay-up", type=float, default=None, metavar="S", help="uplink delay, s (overrides --delay)")
    group.add_argument("--delay-down", type=float, default=None, metavar="S",
                       help="downlink delay, s (overrides --delay)")
    group.add_argument("--jitter", type=float, default=0.0, metavar="S", help="added uniform 0..S per message")
    group.add_argument("--loss", type=float, default=0.0, metavar="P", help="message loss probability [0, 1)")
    group.add_argument("--video-bps", type=float, default=0.0, metavar="BPS", help="video bandwidth cap (0: none)")


def link_from_args(args: argparse.Namespace) -> LinkParams:
    """Raises LinkError for out-of-range values."""
    both = args.delay or 0.0
    up = args.delay_up if args.delay_up is not None else both
    down = args.delay_down if args.delay_down is not None else both
    return LinkParams(up, down, args.jitter, args.loss, args.video_bps).validated()


def add_authority_arguments(parser: argparse.ArgumentParser) -> None:
    d = AuthorityConfig()
    group = parser.add_argument_group("command authority")
    group.add_argument("--require-authority", action="store_true",
                       help="refuse every command (but estop) while no station holds authority")
    group.add_argument("--takeover-timeout", type=float, default=d.takeover_timeout_s, metavar="S",
                       help="an unanswered takeover succeeds after S seconds (default %(default)s)")
    group.add_argument("--holder-timeout", type=float, default=d.holder_timeout_s, metavar="S",
                       help="a holder silent for S seconds loses authority and the arms hold (default %(default)s)")


def authority_from_args(args: argparse.Namespace) -> AuthorityConfig:
    return AuthorityConfig(takeover_timeout_s=args.takeover_timeout, holder_timeout_s=args.holder_timeout,
                           required=args.require_authority)


def wait_for_signal() -> None:
    """Blocks until SIGINT or SIGTERM."""
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()


def main(argv: list[str] | None = None) -> int:
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        width, height = parse_size(args.video_size)
        video = VideoSettings(rate_hz=args.video_rate, width=width, height=height, jpeg_quality=args.video_quality)
        link = link_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    bus = ZenohBus(settings_from_args(args))
    side = RobotSide(bus, RobotSideSettings(state_rate_hz=args.state_rate, prefix=args.prefix,
                                            video=video, authority=authority_from_args(args),
                                            link=link)).start()
    _log.info("robot side running; zenoh listen=%s connect=%s", bus.settings.listen, bus.settings.connect)
    try:
        wait_for_signal()
    finally:
        side.stop()
        bus.close()
    return 0
