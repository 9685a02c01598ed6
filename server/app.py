"""The robot side's runtime: the loop thread, the render thread and their pacing around a :class:`SimNode` on
the simulated link.

It imports no layer above ``server``: services that run beside the node (the procedure service) are built
by the composition root (``fts_workstation/robot.py``) and handed in with :meth:`RobotSide.add_service`.
"""

from __future__ import annotations

import copy
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless, CPU only

from server.bridge.authority import AuthorityConfig  # noqa: E402
from server.bridge.node import SimNode  # noqa: E402
from server.bridge.video import RenderJob, VideoFeed, VideoSettings, encode_jpeg  # noqa: E402
from server.link import LinkedBus, LinkModel, LinkParams  # noqa: E402
from server.protocol.bus import Bus  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from server.sim.cameras import CameraRenderer  # noqa: E402
from server.sim.loop import SimLoop  # noqa: E402
from server.threads import NewestSlot, Periodic  # noqa: E402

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
    """

    tick_hz: float = 100.0
    state_rate_hz: float = 60.0
    max_catch_up_s: float = 0.1
    prefix: str = DEFAULT_PREFIX
    video: VideoSettings = field(default_factory=VideoSettings)
    authority: AuthorityConfig = field(default_factory=AuthorityConfig)
    link: LinkParams = field(default_factory=LinkParams)


RenderSlot = NewestSlot[RenderJob]
"""The handoff between the loop thread and the render thread: a render job not started when a newer one
arrives is replaced and counted, so a slow renderer lowers the frame rate but never delays the sim."""


@dataclass
class RenderStats:
    """What the render thread did, for benches and logs (written by the render thread only)."""

    jobs: int = 0
    frames: int = 0
    render_s: float = 0.0
    encode_s: float = 0.0
    publish_s: float = 0.0
    init_s: float = 0.0
    errors: int = 0

    def as_dict(self, replaced: int) -> dict[str, float | int]:
        """For ``fts/diagnostics`` ``video``: counts, and the render thread's (wall) seconds per stage since
        start (the bench reads it to say where a frame's time goes); ``replaced``: jobs the slot dropped
        unstarted."""
        return {"jobs": self.jobs, "frames": self.frames, "replaced": replaced, "errors": self.errors,
                "render_s": self.render_s, "encode_s": self.encode_s, "publish_s": self.publish_s}


class Service(Protocol):
    """Something that runs beside the robot side and starts and stops with it (the procedure service)."""

    @property
    def running(self) -> bool: ...

    def start(self) -> object: ...

    def stop(self) -> None:
        """Stops it; safe before ``start``."""


class RobotSide:
    """Runs a :class:`SimNode` on a bus in real time on its own thread.

    Args:
        bus: The bus to serve on; the caller owns it and closes it after :meth:`stop`.
        settings: Rates.
        loop: A prepared sim loop (a fresh one by default).
        procedure_names: The procedures ``fts/info`` lists (served by a service added with :meth:`add_service`).
    """

    def __init__(self, bus: Bus, settings: RobotSideSettings | None = None, loop: SimLoop | None = None,
                 procedure_names: tuple[str, ...] = ()) -> None:
        self.settings = settings or RobotSideSettings()
        self.loop = loop or SimLoop()
        self.keys = Keys(self.settings.prefix)
        # Everything the robot side says or hears crosses the link (ARCHITECTURE.md section 7); with an
        # ideal link the wrapper passes calls straight through.
        self.link = LinkModel(self.settings.link)
        self.link_bus = LinkedBus(bus, self.link, video_prefix=f"{self.keys.prefix}/video/")
        self.node = SimNode(self.loop, self.link_bus, self.keys, self.settings.state_rate_hz,
                            video=self.settings.video, authority=self.settings.authority, link=self.link,
                            link_bus=self.link_bus, procedures=tuple(procedure_names), publisher_thread=True,
                            feedback_rate_hz=self.settings.tick_hz)
        self.services: list[Service] = []
        self._stop = threading.Event()
        # Fixed schedule: the mean rate holds, and after a stall the deadlines restart from now (no burst).
        self._ticker = Periodic("robot-side-loop", 1.0 / self.settings.tick_hz, self._tick, fixed_schedule=True,
                                stop_event=self._stop)
        self._render_thread: threading.Thread | None = None
        self.render_stats = RenderStats()
        self._slot = RenderSlot()
        # The render thread gets its own model copy, made here before the loop thread runs: the loop
        # thread keeps rewriting camera and light parameters of the physics model.
        self._render_model = copy.deepcopy(self.loop.world.model) if self.settings.video.enabled else None
        if self._render_model is not None:
            self.node.video.sink = self._slot.put
        self._t_start = self._t_last = 0.0
        self.wall_elapsed = 0.0
        self.sim_elapsed = 0.0
        self.dropped_s = 0.0
        self.node.extra_diagnostics = lambda: {"real_time_factor": self.real_time_factor, "dropped_s": self.dropped_s,
                                               "wall_elapsed_s": self.wall_elapsed,
                                               "video": self.render_stats.as_dict(self._slot.replaced)}

    def add_service(self, service: Service) -> Service:
        """Runs ``service`` with the robot side: started after the loop thread (at once if that already
        runs), stopped before it, in the reverse order of adding."""
        self.services.append(service)
        if self._ticker.running:
            service.start()
        return service

    @property
    def running(self) -> bool:
        return self._ticker.running

    def start(self) -> RobotSide:
        if self._render_model is not None:
            self._render_thread = threading.Thread(target=self._render, name="robot-side-render", daemon=True)
            self._render_thread.start()
        self._t_start = self._t_last = time.monotonic()
        self._ticker.start()
        for service in self.services:
            service.start()
        return self

    def stop(self) -> None:
        for service in reversed(self.services):
            service.stop()
        self._stop.set()
        self._slot.close()
        self._ticker.stop()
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

    def _tick(self) -> None:
        """One tick of the loop thread: the sim advances by the wall time since the last tick, capped after a
        stall (the rest is dropped and counted). A failing tick is logged by :class:`Periodic`, and the loop
        goes on."""
        now = time.monotonic()
        dt = now - self._t_last
        self._t_last = now
        if dt > self.settings.max_catch_up_s:
            self.dropped_s += dt - self.settings.max_catch_up_s
            dt = self.settings.max_catch_up_s
        t0 = self.loop.sim_time
        try:
            self.node.step(dt)
        finally:
            self.sim_elapsed += self.loop.sim_time - t0
            self.wall_elapsed = time.monotonic() - self._t_start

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
        # One image buffer for every frame: it is encoded before the next render overwrites it.
        rgb = np.empty((s.height, s.width, 3), dtype=np.uint8)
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
                        renderer.render(camera, out=rgb)
                        t2 = time.perf_counter()
                        jpeg = encode_jpeg(rgb, s.jpeg_quality)
                        t3 = time.perf_counter()
                        video.publish_frame(camera, jpeg, job.snapshot.time, s.width, s.height)
                        t4 = time.perf_counter()
                    except Exception:  # one bad frame must not end the video
                        stats.errors += 1
                        if stats.errors <= 3:
                            _log.exception("rendering %s failed", camera)
                        continue
                    stats.frames += 1
                    stats.render_s += t2 - t1
                    stats.encode_s += t3 - t2
                    stats.publish_s += t4 - t3
        finally:
            renderer.close()
