"""A recording read back as the bus messages it holds (docs/recording.md, "Reading a recording").

A file closed properly is read through its summary (the mcap library's seeking reader). A file whose writer
died (a crash, a kill, a full disk) has no summary and ends inside a chunk: it is read from the start, record by
record, up to the last whole chunk, and :attr:`Recording.truncated` says so. That is what "a crash loses at most
the last chunk" means in practice.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from recording.model import DERIVED_PREFIX, VIDEO_FRAME_SUFFIX, BusMessage

_COMPRESSED_IMAGE = "foxglove.CompressedImage"


class _CameraImages(DecoderFactory):
    """Decodes a camera's ``foxglove.CompressedImage`` (to take its JPEG back out); every other channel comes
    back as its bytes, since the bus's JSON is decoded by whoever uses it and the derived messages are
    replayed as encoded."""

    def __init__(self) -> None:
        self._protobuf = ProtobufDecoderFactory()

    def decoder_for(self, message_encoding: str, schema: Any) -> Any:
        if schema is not None and schema.name == _COMPRESSED_IMAGE:
            return self._protobuf.decoder_for(message_encoding, schema)
        return bytes


def _factories() -> list[DecoderFactory]:
    return [_CameraImages()]


class RecordingError(Exception):
    """A file that is not a recording, or cannot be read at all."""


@dataclass
class ChannelInfo:
    """One channel of a recording: its topic, schema name and encodings, and how many messages it holds."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    schema: bytes = b""
    count: int = 0


@dataclass
class Recording:
    """The messages of one or more MCAP files, in log-time order.

    Attributes:
        messages: Every message, bus messages as they were put (a video frame with its JPEG payload and its
            ``VideoFrame`` attachment), derived Foxglove messages as encoded (their ``topic`` starts with
            ``foxglove/``).
        channels: Per topic, its schema and message count.
        metadata: The files' MCAP metadata records by name (the last file's wins).
        files: The files read.
        truncated: The files that ended without a summary (their writer died) and were read up to their last
            whole chunk.
    """

    messages: list[BusMessage] = field(default_factory=list)
    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    truncated: list[Path] = field(default_factory=list)

    @property
    def start_ns(self) -> int:
        return self.messages[0].log_time_ns if self.messages else 0

    @property
    def end_ns(self) -> int:
        return self.messages[-1].log_time_ns if self.messages else 0

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, topic: str) -> list[BusMessage]:
        """The messages on one topic, in order."""
        return [m for m in self.messages if m.topic == topic]

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        return {topic: info.count for topic, info in self.channels.items()}


def recording_files(path: Path | str) -> list[Path]:
    """``path`` itself, or a directory's ``*.mcap`` files in name order (a rotated recording's files sort in
    the order they were written).

    Raises:
        RecordingError: If there is no such file, or the directory holds none.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise RecordingError(f"{path}: no .mcap files in this directory")
        return files
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    return [path]


def open_recording(paths: Path | str | Iterable[Path | str], topics: Iterable[str] | None = None) -> Recording:
    """Reads one file, a directory of rotated files or a list of files into one :class:`Recording`.

    Args:
        paths: A file, a directory, or several of either.
        topics: Only these topics (and, for a video topic, its frame channel); None for all.

    Raises:
        RecordingError: Naming the file, if one is not an MCAP file at all.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    files = [f for p in paths for f in recording_files(p)]
    wanted = None if topics is None else set(topics)
    if wanted is not None:
        wanted |= {f"{t}/{VIDEO_FRAME_SUFFIX}" for t in list(wanted)}
    out = Recording(files=files)
    for path in files:
        _read_file(path, out, wanted)
    out.messages.sort(key=lambda m: m.log_time_ns)  # stable: one file's equal times keep their order
    return out


def _read_file(path: Path, out: Recording, wanted: set[str] | None) -> None:
    with open(path, "rb") as f:
        magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise RecordingError(f"{path}: not an MCAP file")
        f.seek(0)
        try:
            reader = make_reader(f, decoder_factories=_factories())
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            out.metadata.update({m.name: dict(m.metadata) for m in reader.iter_metadata()})
            _collect(reader.iter_decoded_messages(log_time_order=False), out, wanted)
            return
        except (McapError, ValueError, EOFError, OSError):
            pass  # no summary or a broken one: the writer did not finish; read what it did write
        f.seek(0)
        out.truncated.append(path)
        reader = NonSeekingReader(f, decoder_factories=_factories())
        try:
            _collect(reader.iter_decoded_messages(log_time_order=False), out, wanted)
        except (McapError, ValueError, EOFError, OSError):
            pass  # the chunk being written when the writer died


def _collect(items: Iterator[tuple[Any, Any, Any, Any]], out: Recording, wanted: set[str] | None) -> None:
    pending_frames: dict[str, bytes] = {}
    for schema, channel, message, decoded in items:
        topic = channel.topic
        if wanted is not None and topic not in wanted:
            continue
        info = out.channels.get(topic)
        if info is None:
            info = out.channels[topic] = ChannelInfo(
                topic, schema.name if schema else "", schema.encoding if schema else "", channel.message_encoding,
                bytes(schema.data) if schema else b"")
        info.count += 1
        if topic.endswith("/" + VIDEO_FRAME_SUFFIX):
            pending_frames[topic[: -len(VIDEO_FRAME_SUFFIX) - 1]] = bytes(message.data)
            continue
        if schema is not None and schema.name == _COMPRESSED_IMAGE and topic.split("/", 1)[0] != DERIVED_PREFIX:
            # A camera's frame: back to the bus's JPEG payload and VideoFrame attachment.
            frame = pending_frames.pop(topic, None)
            out.messages.append(BusMessage(message.log_time, topic, bytes(decoded.data), frame))
            continue
        out.messages.append(BusMessage(message.log_time, topic, bytes(message.data)))
