"""Robot-side video: which cameras to render, the handoff to the render thread, JPEG frames on the bus.

Only cameras that someone watches are rendered (each costs 5-15 ms of CPU at 320 x 240 on llvmpipe):
the union of the monitors of every station heard from in the last ``panel_ttl_s`` (stations publish
``<prefix>/station/<id>/panel``; seed WH-18: any camera on any of the three monitors, WH-20: the video
distribution unit), plus the cameras of unexpired ``video_request`` commands, for headless clients.

Threads (ARCHITECTURE.md s.2): bus callbacks only enqueue panel samples; the loop thread calls
:meth:`VideoFeed.offer` at the video rate, which routes and hands a :class:`RenderJob` (a copy of what
rendering needs) to the sink the composition root installed; the render thread renders it and calls
:meth:`VideoFeed.publish_frame`, the one method meant for that thread.
"""

from __future__ import annotations

import logging
import queue
import re
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import simplejpeg

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Sample, Subscription
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys
from server.sim.cameras import RenderSnapshot
from server.sim.loop import SimLoop
from server.sim.safety import Caution

_log = logging.getLogger(__name__)

MAX_VIDEO_RATE_HZ = 30.0
MAX_SIDE = 1920


@dataclass(frozen=True)
class VideoSettings:
    """Robot-side video.

    Attributes:
        rate_hz: Frames per second per routed camera, in sim time; 0 turns video off.
        width: Image width, pixels.
        height: Image height, pixels.
        jpeg_quality: JPEG quality (1-95, the libjpeg scale Pillow uses too).
        panel_ttl_s: A station's monitors count for this long after its last panel state.
        feed_lost_s: A routed camera without a frame for this long raises ``camera_feed_lost/<name>``
            (at least two frame periods at low rates).
    """

    rate_hz: float = 15.0
    width: int = 320
    height: int = 240
    jpeg_quality: int = 70
    panel_ttl_s: float = 3.0
    feed_lost_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.rate_hz <= MAX_VIDEO_RATE_HZ:
            raise ValueError(f"video rate {self.rate_hz!r} Hz is outside [0, {MAX_VIDEO_RATE_HZ:g}] (0 = off)")
        if not (16 <= self.width <= MAX_SIDE and 16 <= self.height <= MAX_SIDE):
            raise ValueError(f"video size {self.width}x{self.height} is outside 16..{MAX_SIDE} pixels a side")
        if not 1 <= self.jpeg_quality <= 95:
            raise ValueError(f"JPEG quality {self.jpeg_quality!r} is outside 1..95")

    @property
    def enabled(self) -> bool:
        return self.rate_hz > 0

    @property
    def lost_after_s(self) -> float:
        return max(self.feed_lost_s, 2.0 / self.rate_hz) if self.enabled else self.feed_lost_s


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` to ``(320, 240)``.

    Raises:
        ValueError: For anything else.
    """
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise ValueError(f"video size {text!r} is not WIDTHxHEIGHT, e.g. 320x240")
    return int(match[1]), int(match[2])


JPEG_SUBSAMPLING = "420"
"""Chroma subsampling of the frames: 4:2:0, what Pillow wrote by default (the frames keep their size and look),
and what a browser decodes fastest."""


def encode_jpeg(rgb: np.ndarray, quality: int = 70) -> bytes:
    """JPEG bytes of an (H, W, 3) uint8 RGB image, through libjpeg-turbo (simplejpeg): about 0.2 ms at
    320 x 240, against Pillow's 0.3 for the same bytes (``bench/cameras.py`` measures both on the same frames).

    Raises:
        ValueError: For an image that is not (H, W, 3) uint8, or a quality outside 1..95.
    """
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"image to encode must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    if not 1 <= quality <= 95:
        raise ValueError(f"JPEG quality {quality!r} is outside 1..95")
    # simplejpeg reads the buffer as is: a strided view (a crop, a flip) must be made contiguous first.
    return simplejpeg.encode_jpeg(np.ascontiguousarray(rgb), quality=quality, colorspace="RGB",
                                  colorsubsampling=JPEG_SUBSAMPLING)


class VideoRouter:
    """Pure routing logic: which cameras are wanted at time ``now`` (any monotonic clock, seconds).

    Args:
        cameras: Every camera that can stream, in the order routed sets are returned.
        panel_ttl_s: How long a station's monitors count after its last panel state.
    """

    def __init__(self, cameras: Iterable[str], panel_ttl_s: float = 3.0) -> None:
        self.cameras = tuple(cameras)
        self._known = frozenset(self.cameras)
        self.panel_ttl_s = panel_ttl_s
        self._panels: dict[str, tuple[float, frozenset[str]]] = {}  # station -> (heard at, cameras)
        self._requests: dict[str, float] = {}  # camera -> expires at
        self._since: dict[str, float] = {}  # camera -> routed (continuously) since

    def note_panel(self, station: str, monitors: dict[str, str | None], now: float) -> tuple[str, ...]:
        """Records a station's monitor routing; returns the names it routed that are not cameras (ignored)."""
        wanted = {c for c in monitors.values() if c is not None}
        self._panels[station] = (now, frozenset(wanted & self._known))
        return tuple(sorted(wanted - self._known))

    def request(self, cameras: Iterable[str], ttl_s: float, now: float) -> float:
        """Streams ``cameras`` until ``now + ttl_s`` at least; returns that time.

        Raises:
            ProtocolError: For an unknown camera, no camera, or ``ttl_s`` outside (0, 60].
        """
        names = tuple(cameras)
        if not names:
            raise ProtocolError("video_request needs at least one camera")
        unknown = [c for c in names if c not in self._known]
        if unknown:
            raise ProtocolError(f"unknown camera {unknown[0]!r}; cameras: {', '.join(self.cameras)}")
        if not 0 < ttl_s <= msg.VIDEO_REQUEST_MAX_TTL_S:
            raise ProtocolError(f"ttl_s {ttl_s:g} is outside (0, {msg.VIDEO_REQUEST_MAX_TTL_S:g}] s")
        until = now + ttl_s
        for c in names:
            self._requests[c] = max(self._requests.get(c, until), until)
        return until

    def routed(self, now: float) -> tuple[str, ...]:
        """The cameras wanted now, in camera order; forgets expired panels and requests."""
        self._panels = {s: v for s, v in self._panels.items() if now - v[0] <= self.panel_ttl_s}
        self._requests = {c: t for c, t in self._requests.items() if t > now}
        wanted = set(self._requests)
        for _, cams in self._panels.values():
            wanted |= cams
        self._since = {c: self._since.get(c, now) for c in wanted}
        return tuple(c for c in self.cameras if c in wanted)

    def routed_since(self, camera: str) -> float | None:
        """Since when ``camera`` has been routed without a break (as of the last :meth:`routed`)."""
        return self._since.get(camera)


@dataclass(frozen=True)
class RenderJob:
    """One handoff from the loop thread to the render thread: a scene snapshot and the cameras to draw."""

    seq: int
    snapshot: RenderSnapshot
    cameras: tuple[str, ...]


class VideoFeed:
    """Routing, handoff and frame publication for one robot side.

    Args:
        bus: The bus to publish frames on and hear panel states from.
        keys: Key expressions of the contract.
        settings: Rate, size, quality, timings; with ``rate_hz == 0`` nothing is subscribed or rendered.
        cameras: Every camera that can stream.
        clock: Monotonic clock for routing expiry and feed health.
        wall_clock: Unix clock for the frames' ``wall_time``.
    """

    def __init__(self, bus: Bus, keys: Keys, settings: VideoSettings, cameras: Iterable[str],
                 clock: Callable[[], float] = time.monotonic, wall_clock: Callable[[], float] = time.time) -> None:
        self.bus = bus
        self.keys = keys
        self.settings = settings
        self.router = VideoRouter(cameras, settings.panel_ttl_s)
        self.sink: Callable[[RenderJob], None] | None = None
        """Where :meth:`offer` hands jobs; the composition root sets it to its render thread's slot."""
        self._clock = clock
        self._wall_clock = wall_clock
        self._panels: queue.SimpleQueue[tuple[str, bytes, float]] = queue.SimpleQueue()
        self._lock = threading.Lock()  # guards what the render thread writes: _seq, _last_frame
        self._seq: dict[str, int] = {}
        self._last_frame: dict[str, float] = {}
        self._routed: tuple[str, ...] = ()
        self._job_seq = 0
        self.bad_panels = 0
        self._subs: list[Subscription] = []
        if settings.enabled:
            self._subs.append(bus.subscribe(f"{keys.prefix}/station/*/panel", self._on_panel))

    @property
    def enabled(self) -> bool:
        return self.settings.enabled

    @property
    def routed(self) -> tuple[str, ...]:
        """The routed cameras as of the last :meth:`offer`."""
        return self._routed

    def _on_panel(self, sample: Sample) -> None:
        # Bus thread: only store it; the loop thread decodes and routes (ARCHITECTURE.md s.2).
        self._panels.put((sample.key, sample.payload, self._clock()))

    def _drain_panels(self) -> None:
        head = f"{self.keys.prefix}/station/"
        while True:
            try:
                key, payload, heard = self._panels.get_nowait()
            except queue.Empty:
                return
            station = key[len(head):].split("/", 1)[0] if key.startswith(head) else key
            try:
                panel = codec.decode(msg.PanelState, payload)
            except ProtocolError as exc:
                self.bad_panels += 1
                _log.info("ignored a bad panel state on %s: %s", key, exc)
                continue
            unknown = self.router.note_panel(station, panel.monitors, heard)
            if unknown:
                _log.debug("station %s routes unknown cameras %s", station, unknown)

    def offer(self, loop: SimLoop) -> RenderJob | None:
        """Loop thread, at the video rate: routes, and hands the sink a snapshot if any camera is wanted."""
        self._drain_panels()
        self._routed = self.router.routed(self._clock())
        if not self._routed or self.sink is None:
            return None
        self._job_seq += 1
        job = RenderJob(self._job_seq, loop.render_snapshot(), self._routed)
        self.sink(job)
        return job

    def request(self, cmd: msg.VideoRequest) -> dict:
        """Loop thread: the ``video_request`` verb; returns the reply data.

        Raises:
            ProtocolError: If video is off, or for a bad camera or ttl.
        """
        if not self.enabled:
            raise ProtocolError("video is off on this robot side (started with --video-rate 0)")
        self.router.request(cmd.cameras, cmd.ttl_s, self._clock())
        s = self.settings
        return {"cameras": list(cmd.cameras), "ttl_s": cmd.ttl_s, "rate_hz": s.rate_hz, "width": s.width,
                "height": s.height}

    def publish_frame(self, camera: str, jpeg: bytes, sim_time: float, width: int, height: int) -> int:
        """Render thread: puts one JPEG on ``<prefix>/video/<camera>``; returns its ``seq``."""
        with self._lock:
            seq = self._seq.get(camera, 0) + 1
            self._seq[camera] = seq
        attachment = codec.encode(msg.VideoFrame(seq=seq, sim_time=sim_time, camera=camera, width=width,
                                                 height=height, wall_time=self._wall_clock()))
        self.bus.put(self.keys.video(camera), jpeg, attachment=attachment)
        with self._lock:
            self._last_frame[camera] = self._clock()
        return seq

    def frames_sent(self, camera: str) -> int:
        with self._lock:
            return self._seq.get(camera, 0)

    def cautions(self) -> tuple[Caution, ...]:
        """Loop thread: a ``camera_feed_lost/<name>`` caution for each routed camera that has had no frame
        for longer than ``lost_after_s`` (counted from when it was routed, so a new route gets time)."""
        if not self._routed:
            return ()
        now = self._clock()
        limit = self.settings.lost_after_s
        with self._lock:
            last = dict(self._last_frame)
        out = []
        for cam in self._routed:
            since = self.router.routed_since(cam)
            fresh = max(last.get(cam, -float("inf")), since if since is not None else now)
            if now - fresh > limit:
                out.append(Caution(f"camera_feed_lost/{cam}", "caution", f"{cam.upper()} FEED LOST"))
        return tuple(out)

    def info(self) -> msg.VideoInfo:
        s = self.settings
        return msg.VideoInfo(rate_hz=s.rate_hz, width=s.width, height=s.height, format="jpeg",
                             cameras=self.router.cameras, panel_ttl_s=s.panel_ttl_s,
                             request_max_ttl_s=msg.VIDEO_REQUEST_MAX_TTL_S)

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
        self._subs.clear()
