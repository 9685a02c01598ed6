"""Bus to MCAP, and the live Foxglove WebSocket server (docs/recording.md).

A :class:`Recorder` is a bus client like any other: it subscribes to everything under the prefix, serves (and
declines) every station's commands so it sees them, and asks for ``<prefix>/info``. Its callbacks only stamp and
queue what they hear; one thread (``recorder``) writes it all through foxglove-sdk's context, to which the MCAP
file and the WebSocket server are both sinks, so a file and a live Foxglove see the same channels:

- every bus key on a channel of its own (:mod:`recording.channels`, the contract's JSON Schema attached), a
  camera's frames as ``foxglove.CompressedImage`` with their ``VideoFrame`` on ``<key>/frame``;
- the Foxglove messages derived from the state (:mod:`recording.foxglove`): transforms, scene, joints, C&W;
- the run metrics (:mod:`recording.metrics`) when a procedure run ends and when a file closes.

Files rotate by size or age; every file starts with the latest info, state, panels, procedure status, camera
frames and the scene, so each one replays alone. A write that fails (a full disk, a directory gone) stops the
file with the reason in :attr:`Recorder.status` and the log; the bus, the sim and the live server carry on.
"""

from __future__ import annotations

import datetime
import logging
import queue
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, BinaryIO

import foxglove
import foxglove.channels
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import CompressedImage, Timestamp

from recording.channels import ChannelMap, is_sticky
from recording.metrics import RunMetrics, flat_metadata
from recording.model import METRICS_METADATA, SCENE_TOPIC, VIDEO_FRAME_SUFFIX, BusMessage
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Request, Sample, Subscription
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys, check_chunk

_log = logging.getLogger(__name__)

MIB = 1024 * 1024
INFO_RETRY_S = 2.0
STATUS_PERIOD_S = 1.0
"""How often the recorder puts its ``RecordingStatus`` on ``<prefix>/recorder/<id>/status`` (and at once when it
fails or stops), so a station shows that the session is recorded."""
INFO_REFRESH_S = 10.0
"""How often the recorder asks for ``<prefix>/info`` again (a new one is recorded only if it changed)."""
WRITE_PERIOD_S = 0.02
"""How often the writer thread takes what is queued."""
MAX_QUEUED = 20_000
"""Messages waiting for the writer beyond which new ones are dropped (and counted in ``dropped``): a writer
that cannot keep up (a slow disk) must cost the process a bounded amount of memory, never the bus."""


class RecorderError(Exception):
    """The recording cannot start: the directory or file cannot be written, or the Foxglove port is taken (the
    reason is in the text)."""


@dataclass(frozen=True)
class RecordSettings:
    """Where and how to record.

    Args:
        directory: Record into this directory, a new file ``<stem>-<date>-<time>-<NNN>.mcap`` per rotation.
        path: Record into this one file instead (``fts-client record --mcap FILE``); a rotation adds ``-NNN``
            before the suffix.
        stem: The file names' first part (the role and station: ``fts-afd``).
        max_bytes: Start a new file once this many bytes are written (None: no limit).
        max_seconds: Start a new file once a file is this old (None: no limit).
        chunk_bytes: The MCAP chunk size (uncompressed): a crash loses at most the chunk being written.
        video: Record the camera frames.
        derived: Record the Foxglove messages derived from the state.
    """

    directory: Path | None = None
    path: Path | None = None
    stem: str = "fts"
    max_bytes: int | None = 512 * MIB
    max_seconds: float | None = 600.0
    chunk_bytes: int = 1 * MIB
    video: bool = True
    derived: bool = True

    def __post_init__(self) -> None:
        for name in ("directory", "path"):  # a str from a script is as good as a Path
            value = getattr(self, name)
            if value is not None and not isinstance(value, Path):
                object.__setattr__(self, name, Path(value))
        if (self.directory is None) == (self.path is None):
            raise ValueError("record to a directory or to a file, one of the two")
        if self.max_bytes is not None and self.max_bytes < 64 * 1024:
            raise ValueError(f"max_bytes {self.max_bytes}: at least 64 KiB")
        if self.max_seconds is not None and not self.max_seconds >= 1.0:
            raise ValueError(f"max_seconds {self.max_seconds}: at least 1 s")


@dataclass
class RecorderStatus:
    """What the recorder has done so far (a copy; :meth:`Recorder.status`)."""

    recording: bool = False
    path: Path | None = None
    files: list[Path] = field(default_factory=list)
    bytes: int = 0
    messages: int = 0
    dropped: int = 0
    error: str | None = None
    live_port: int | None = None
    counts: dict[str, int] = field(default_factory=dict)


class _GuardedFile:
    """The MCAP file as foxglove-sdk writes it, keeping the first OSError: the SDK reports a failed write only by
    logging it, so this is how the recorder learns that the disk is full."""

    def __init__(self, path: Path, exclusive: bool) -> None:
        self.path = path
        self.error: OSError | None = None
        self.written = 0
        """The file's size so far: the furthest byte written (the SDK seeks back to fill in each chunk's
        header, so the bytes handed over add up to more than the file holds)."""
        # Unbuffered: the SDK hands over whole chunks, and a chunk it has written must be on the OS's side
        # when the process is killed, not in a Python buffer (a crash loses at most the chunk being filled).
        # Exclusive for a directory's generated names, never to overwrite another recorder's file; a file
        # the user named is theirs to overwrite.
        self._f: BinaryIO = open(path, "xb" if exclusive else "wb", buffering=0)  # noqa: SIM115 - close()

    def write(self, data: bytes) -> int:
        try:
            n = self._f.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise
        end = self._f.tell()
        if end > self.written:
            self.written = end
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        try:
            return self._f.seek(offset, whence)
        except OSError as exc:
            self.error = self.error or exc
            raise

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            self.error = self.error or exc
            raise

    def close(self) -> None:
        try:
            self._f.close()
        except OSError as exc:
            self.error = self.error or exc


Deriver = Any
"""A :class:`recording.foxglove.FoxgloveDeriver`; typed loosely so a recorder without derived messages does not
import MuJoCo."""

MetricsSink = Any
"""A :class:`recording.metrics.RunMetrics`."""


class Recorder:
    """Records the bus under one prefix to MCAP and/or serves it live to Foxglove.

    Args:
        bus: The bus to listen on.
        keys: Its key prefix.
        record: Where to record; None for the live server only.
        foxglove_port: Serve the channels live on ``ws://127.0.0.1:PORT`` (0: any free port); None: no server.
        deriver: Derives the Foxglove transforms, scene, joints and C&W from the state; None builds the
            default one from the scene model if anything is derived.
        metrics: Accumulates the run metrics; None builds the default one.
        clock_ns: The log clock (unix ns).
        recorder_id: Its id on ``<prefix>/recorder/<id>/status``; None: the files' stem (a directory's) or the
            file's name (``fts-client record --mcap FILE``), ``foxglove`` for a live server alone.
    """

    def __init__(self, bus: Bus, keys: Keys | None = None, *, record: RecordSettings | None = None,
                 foxglove_port: int | None = None, deriver: Deriver | None = None, metrics: MetricsSink | None = None,
                 clock_ns: Callable[[], int] = time.time_ns, recorder_id: str | None = None) -> None:
        if record is None and foxglove_port is None:
            raise ValueError("nothing to do: give a recording, a Foxglove port or both")
        self.recorder_id = check_chunk(recorder_id or _default_id(record), "recorder id")
        self._status_key = (keys or Keys()).recorder_status(self.recorder_id)
        self._status_sent = 0.0
        self._status_due = threading.Event()
        self.bus = bus
        self.keys = keys or Keys()
        self.settings = record
        self._clock_ns = clock_ns
        self._map = ChannelMap(self.keys)
        self._queue: queue.SimpleQueue[BusMessage | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._status = RecorderStatus()
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._sticky: dict[str, BusMessage] = {}
        self._file: _GuardedFile | None = None
        self._writer: Any = None
        self._file_index = 0
        self._file_started = 0.0
        self._subs: list[Subscription] = []
        self._thread: threading.Thread | None = None
        self._server: Any = None
        self._foxglove_port = foxglove_port
        self._resend_scene = threading.Event()
        self._info_payload: bytes | None = None
        self._info_asked = 0.0
        self._derive_wanted = record.derived if record is not None else True
        self._deriver = deriver
        self._metrics = metrics
        self._stopping = False
        self._closed_bytes = 0
        self._last_log_ns = 0
        self._floor_ns = 0

    # -- lifecycle ---------------------------------------------------------------------------------------

    def start(self) -> Recorder:
        """Opens the first file, starts the live server and subscribes.

        Raises:
            RecorderError: If the directory or file cannot be written, or the Foxglove port cannot be bound,
                naming it and why.
        """
        if self._deriver is None and self._derive_wanted:
            from recording.foxglove import FoxgloveDeriver

            self._deriver = FoxgloveDeriver()
        if self._metrics is None:
            self._metrics = RunMetrics(self.keys)
        if self.settings is not None:
            self._open_next()
        if self._foxglove_port is not None:
            try:
                # Loopback only: the WebSocket server has no authentication, and it would show anyone the robot.
                self._server = foxglove.start_server(
                    name="FTS Orbiter Workstation", host="127.0.0.1", port=self._foxglove_port,
                    context=self._context, server_listener=_Listener(self._resend_scene))
            except RuntimeError as exc:  # the SDK's FoxgloveError: the port is taken
                self._close_file(final=True)
                raise RecorderError(f"cannot serve Foxglove on 127.0.0.1:{self._foxglove_port}: {exc}") from None
            with self._lock:
                self._status.live_port = int(self._server.port)
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()
        p = self.keys.prefix
        self._subs = [self.bus.subscribe(f"{p}/**", self._on_sample),
                      self.bus.serve(self.keys.station_cmd_any, self._on_request),
                      self.bus.serve(self.keys.cmd_any, self._on_request)]  # the v1 keys: an e-stop from a v1 client
        self._ask_info()
        return self

    def stop(self) -> RecorderStatus:
        """Writes what is queued, the run's metrics and the file's summary; stops the server. Idempotent."""
        if self._stopping:
            return self.status()
        self._stopping = True
        for sub in self._subs:
            sub.close()
        self._subs = []
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=30.0)
        self._close_file(final=True)
        if self._server is not None:
            self._server.stop()
            self._server = None
        with self._lock:
            self._status.recording = False
        self._publish_status()
        return self.status()

    def __enter__(self) -> Recorder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def status(self) -> RecorderStatus:
        with self._lock:
            s = self._status
            return replace(s, files=list(s.files), counts=dict(s.counts))

    def status_message(self) -> msg.RecordingStatus:
        """The status as the contract puts it on ``<prefix>/recorder/<id>/status``."""
        s = self.status()
        return msg.RecordingStatus(recorder=self.recorder_id, recording=s.recording,
                                   path=str(s.path) if s.path is not None else None, files=len(s.files),
                                   bytes=s.bytes, messages=s.messages, dropped=s.dropped, error=s.error,
                                   live_port=s.live_port, wall_time=self._clock_ns() * 1e-9)

    def _publish_status(self) -> None:
        try:
            self.bus.put(self._status_key, codec.encode(self.status_message()))
        except Exception:  # a closing bus: the status is a courtesy, the recording goes on
            _log.debug("putting %s failed", self._status_key, exc_info=True)

    @property
    def live_port(self) -> int | None:
        return self._status.live_port

    # -- bus callbacks (bus threads: stamp and queue only) -------------------------------------------------

    def _on_sample(self, sample: Sample) -> None:
        self._enqueue(BusMessage(self._clock_ns(), sample.key, sample.payload, sample.attachment))

    def _on_request(self, request: Request) -> None:
        try:
            self._enqueue(BusMessage(self._clock_ns(), request.key, request.payload))
        finally:
            request.decline()  # the addressee answers; the recorder only listens

    def _enqueue(self, m: BusMessage) -> None:
        if self._queue.qsize() >= MAX_QUEUED:
            with self._lock:
                self._status.dropped += 1
            return
        self._queue.put(m)

    def _ask_info(self) -> None:
        self._info_asked = time.monotonic()

        def done(future: Any) -> None:
            try:
                payload = future.result()
            except Exception:
                return  # asked again later
            self._enqueue(BusMessage(self._clock_ns(), self.keys.info, payload))

        try:
            self.bus.request_async(self.keys.info, b"", timeout=INFO_RETRY_S).add_done_callback(done)
        except Exception:
            _log.debug("asking for %s failed", self.keys.info, exc_info=True)

    # -- the writer thread -------------------------------------------------------------------------------

    def _run(self) -> None:
        # Woken on a clock, not by each message: woken by a put, this thread would take the GIL while the
        # putting thread (the robot side's state publisher, in the same process) is still sending, and every
        # state would leave later (bench/recording.py: telemetry p50 1.46x with the deriver's millisecond per
        # state). Between messages it lets a waiting thread have the GIL at once.
        while True:
            time.sleep(WRITE_PERIOD_S)
            while True:
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:
                    return
                try:
                    self._write(item)
                except Exception:  # a bug here must not end the recording of everything after it
                    _log.exception("recorder: writing %s failed", item.topic)
                time.sleep(0)
            try:
                self._housekeeping()
            except Exception:
                _log.exception("recorder: housekeeping failed")

    def _housekeeping(self) -> None:
        now = time.monotonic()
        if self._status_due.is_set() or now - self._status_sent >= STATUS_PERIOD_S:
            self._status_due.clear()
            self._status_sent = now
            self._publish_status()
        if now - self._info_asked > (INFO_RETRY_S if self._info_payload is None else INFO_REFRESH_S):
            self._ask_info()
        if self._resend_scene.is_set():
            self._resend_scene.clear()
            self._log_derived(self._scene(), self._clock_ns())
        s = self.settings
        if s is not None and self._file is not None:
            too_big = s.max_bytes is not None and self._file.written >= s.max_bytes
            too_old = s.max_seconds is not None and now - self._file_started >= s.max_seconds
            if too_big or too_old:
                self._close_file(final=False)
                self._open_next()

    def _write(self, m: BusMessage) -> None:
        if m.log_time_ns < self._floor_ns:  # stamped a hair before the file's opening messages, by another thread
            m = replace(m, log_time_ns=self._floor_ns)
        topic = m.topic
        self._last_log_ns = m.log_time_ns
        if topic == self.keys.info:
            if m.payload == self._info_payload:
                return
            self._info_payload = m.payload
        camera = self._map.is_video(topic)
        if camera is not None and self.settings is not None and not self.settings.video and self._server is None:
            return
        if is_sticky(topic, self.keys):
            self._sticky[topic] = m
        self._log_bus(m, camera)
        if self._metrics is not None:
            report = self._metrics.feed(m)
            if report is not None:
                self._log_metrics(report, m.log_time_ns)
        if self._deriver is not None:
            if topic == self.keys.state:
                try:
                    state = codec.decode(msg.State, m.payload)
                except ProtocolError:
                    return
                self._log_derived(self._deriver.state(state, m.log_time_ns), m.log_time_ns)
            elif topic == self.keys.info:
                self._log_derived(self._scene(), m.log_time_ns)

    def _scene(self) -> list[tuple[str, Any]]:
        if self._deriver is None:
            return []
        info = None
        if self._info_payload is not None:
            try:
                info = codec.decode(msg.Info, self._info_payload)
            except ProtocolError:
                info = None
        return self._deriver.scene(info, self._clock_ns())

    def _log_bus(self, m: BusMessage, camera: str | None) -> None:
        if camera is not None:
            frame_topic = self._map.video_frame_topic(camera)
            if m.attachment is not None:
                self._channel_json(frame_topic).log(m.attachment, log_time=m.log_time_ns)
            image = CompressedImage(timestamp=_stamp(m.log_time_ns), frame_id=camera, data=m.payload, format="jpeg")
            self._channel_typed(m.topic, image).log(image, log_time=m.log_time_ns)
        else:
            self._channel_json(m.topic).log(m.payload, log_time=m.log_time_ns)
        self._count(m.topic, len(m.payload))

    def _log_metrics(self, report: Any, log_time_ns: int) -> None:
        if report is None:  # nothing measured yet
            return
        topic = f"{self.keys.prefix}/metrics"
        payload = codec.encode(report)
        self._channel_json(topic).log(payload, log_time=log_time_ns)
        self._count(topic, len(payload))

    def _log_derived(self, items: list[tuple[str, Any]], log_time_ns: int) -> None:
        for topic, message in items:
            channel = self._channel_typed(topic, message)
            if channel.has_sinks():
                channel.log(message, log_time=log_time_ns)
                self._count(topic, 0)

    def _count(self, topic: str, size: int) -> None:
        with self._lock:
            self._status.messages += 1
            self._status.counts[topic] = self._status.counts.get(topic, 0) + 1
            self._status.bytes = self._closed_bytes + (self._file.written if self._file is not None else 0)
        f = self._file
        if f is not None and f.error is not None:
            self._fail(f.error)

    def _channel_json(self, topic: str) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            spec = self._map.spec(topic)
            channel = self._channels[topic] = foxglove.Channel(
                topic, schema=foxglove.Schema(name=spec.schema_name, encoding="jsonschema", data=spec.schema),
                message_encoding=spec.encoding, context=self._context)
        return channel

    def _channel_typed(self, topic: str, message: Any) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            cls = getattr(foxglove.channels, f"{type(message).__name__}Channel")
            channel = self._channels[topic] = cls(topic, context=self._context)
        return channel

    # -- files -------------------------------------------------------------------------------------------

    def _next_path(self) -> Path:
        s = self.settings
        assert s is not None
        self._file_index += 1
        if s.path is not None:
            if self._file_index == 1:
                return s.path
            return s.path.with_name(f"{s.path.stem}-{self._file_index:03d}{s.path.suffix or '.mcap'}")
        assert s.directory is not None
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        return s.directory / f"{s.stem}-{stamp}-{self._file_index:03d}.mcap"

    def _open_next(self) -> None:
        s = self.settings
        assert s is not None
        path = self._next_path()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            guarded = _GuardedFile(path, exclusive=s.path is None)
        except OSError as exc:
            message = f"cannot record to {path}: {exc.strerror or exc}"
            if self._file_index == 1:
                raise RecorderError(message) from None
            self._fail(exc, message)
            return
        options = MCAPWriteOptions(chunk_size=s.chunk_bytes, compression=MCAPCompression.Zstd,
                                   profile="fts", compression_threads=0)
        filter_video = None if s.video else self._not_video
        self._writer = foxglove.open_mcap(guarded, context=self._context, writer_options=options,
                                          channel_filter=filter_video)
        self._file = guarded
        self._file_started = time.monotonic()
        with self._lock:
            self._status.recording = True
            self._status.path = path
            self._status.files.append(path)
        _log.info("recording to %s", path)
        # At the last message's log time, not now: what is still queued was stamped before now and would sort
        # ahead of the file's opening info and state (a reader orders by log time).
        now = self._floor_ns = self._last_log_ns or self._clock_ns()
        for m in list(self._sticky.values()):
            self._log_bus(BusMessage(now, m.topic, m.payload, m.attachment), self._map.is_video(m.topic))
        self._log_derived(self._scene(), now)

    def _not_video(self, channel: Any) -> bool:
        """The file's channel filter without video: neither the images nor their ``VideoFrame`` channels."""
        topic = channel.topic
        if topic.endswith("/" + VIDEO_FRAME_SUFFIX):
            topic = topic[: -len(VIDEO_FRAME_SUFFIX) - 1]
        return self._map.is_video(topic) is None

    def _close_file(self, final: bool) -> None:
        writer, guarded = self._writer, self._file
        if writer is None or guarded is None:
            return
        if guarded.error is None and self._metrics is not None:
            try:
                report = self._metrics.report()
                if report is not None:
                    self._log_metrics(report, self._clock_ns())
                    writer.write_metadata(METRICS_METADATA, flat_metadata(report))
            except Exception:
                _log.exception("recorder: writing the run metrics failed")
        self._writer = self._file = None
        try:
            writer.close()
        except Exception as exc:  # foxglove raises RuntimeError once a write has failed
            if guarded.error is None:
                _log.error("recorder: closing %s failed: %s", guarded.path, exc)
        guarded.close()
        with self._lock:
            self._closed_bytes += guarded.written
            self._status.bytes = self._closed_bytes
            if final:
                self._status.recording = False

    def _fail(self, exc: OSError, message: str | None = None) -> None:
        guarded = self._file
        text = message or f"recording stopped: {guarded.path if guarded else '?'}: {exc.strerror or exc}"
        with self._lock:
            if self._status.error is None:
                self._status.error = text
                _log.error("%s (the sim carries on; nothing more is written)", text)
            self._status.recording = False
        self._status_due.set()
        writer = self._writer
        self._writer = self._file = None
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass  # the SDK refuses to finish a file whose write failed; what was written stays readable
        if guarded is not None:
            guarded.close()
            self._closed_bytes += guarded.written
        self.settings = None  # no more files: a full disk stays full


def _default_id(record: RecordSettings | None) -> str:
    if record is None:
        return "foxglove"
    name = record.stem if record.path is None else Path(record.path).stem
    return re.sub(r"[^A-Za-z0-9_.\-]", "_", name)[:64] or "fts"


def _stamp(log_time_ns: int) -> Timestamp:
    return Timestamp(sec=log_time_ns // 1_000_000_000, nsec=log_time_ns % 1_000_000_000)


class _Listener:
    """Re-sends the scene when a Foxglove client subscribes to it: the WebSocket server keeps no latest message,
    and the scene is sent only once and on change."""

    def __init__(self, resend: threading.Event) -> None:
        self._resend = resend

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic == SCENE_TOPIC:
            self._resend.set()
