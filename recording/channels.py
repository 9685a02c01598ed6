"""Each bus key's MCAP channel: its topic (the key itself), its schema (the contract's JSON Schema from
``server/protocol/schemas/``, named ``fts.<Message>``) and its message encoding (``json``).

A key the contract does not type (a newer robot side's, a script's own) is still recorded, on a channel whose
schema ``fts.Unspecified`` accepts any JSON: a recording never drops what the bus carried.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from recording.model import METRICS_TOPIC_CHUNK, VIDEO_FRAME_SUFFIX
from server.protocol import messages as msg
from server.protocol import verbs
from server.protocol.keys import Keys
from server.protocol.schema import SCHEMA_DIR

UNSPECIFIED = "Unspecified"
_UNSPECIFIED_SCHEMA = json.dumps({
    "$schema": "https://json-schema.org/draft/2020-12/schema", "title": UNSPECIFIED,
    "description": "A bus key the contract does not type: any JSON value, recorded as it was put.",
}).encode()

# Fixed keys under the prefix and the message each carries (the station and video keys are matched below).
_FIXED: dict[str, str] = {
    "state": "State",
    "info": "Info",
    "log/cmd": "CommandLogEntry",
    "procedure/status": "ProcedureStatus",
    METRICS_TOPIC_CHUNK: "RunMetrics",
    "replay/status": "ReplayStatus",
}
_STATION_TOPICS: dict[str, str] = {"panel": "PanelState", "alive": "Heartbeat"}


@dataclass(frozen=True)
class ChannelSpec:
    """One MCAP channel of a bus key.

    Args:
        topic: The bus key.
        message: The contract message it carries (``State``), or ``Unspecified``.
        schema: That message's JSON Schema, as committed.
    """

    topic: str
    message: str
    schema: bytes
    encoding: str = "json"

    @property
    def schema_name(self) -> str:
        return f"fts.{self.message}"


@cache
def schema_bytes(message: str) -> bytes | None:
    """The committed JSON Schema of contract message ``message``, or None if it has none."""
    if message == UNSPECIFIED:
        return _UNSPECIFIED_SCHEMA
    path = Path(SCHEMA_DIR) / f"{message}.json"
    return path.read_bytes() if path.is_file() else None


class ChannelMap:
    """Which contract message each key under one prefix carries."""

    def __init__(self, keys: Keys | None = None) -> None:
        self.keys = keys or Keys()
        self._specs: dict[str, ChannelSpec] = {}

    def message_of(self, key: str) -> str:
        """The contract message on ``key`` (``State``), or ``Unspecified``."""
        head = self.keys.prefix + "/"
        if not key.startswith(head):
            return UNSPECIFIED
        rest = key[len(head):]
        name = _FIXED.get(rest)
        if name is None:
            name = self._variable(rest.split("/"))
        return name if name is not None and schema_bytes(name) is not None else UNSPECIFIED

    def spec(self, key: str) -> ChannelSpec:
        """The channel of ``key`` (cached: a recorder asks once per message)."""
        found = self._specs.get(key)
        if found is None:
            message = self.message_of(key)
            found = self._specs[key] = ChannelSpec(key, message, schema_bytes(message) or _UNSPECIFIED_SCHEMA)
        return found

    def is_video(self, key: str) -> str | None:
        """The camera of a video key ``<prefix>/video/<camera>``, else None."""
        head = f"{self.keys.prefix}/video/"
        if key.startswith(head) and "/" not in key[len(head):]:
            return key[len(head):]
        return None

    def video_frame_topic(self, camera: str) -> str:
        """The channel of a camera's ``VideoFrame`` attachments."""
        return f"{self.keys.video(camera)}/{VIDEO_FRAME_SUFFIX}"

    @staticmethod
    def _variable(chunks: list[str]) -> str | None:
        if chunks[0] == "cmd" and len(chunks) == 2:  # a v1 command (only estop is answered there)
            spec = verbs.VERBS.get(chunks[1])
            return spec.request.__name__ if spec is not None else None
        if chunks[0] == "feedback" and len(chunks) >= 2:
            return "ForceFeedback"
        if chunks[0] == "recorder" and len(chunks) == 3 and chunks[2] == "status":
            return "RecordingStatus"
        if chunks[0] == "video" and len(chunks) == 3 and chunks[2] == VIDEO_FRAME_SUFFIX:
            return "VideoFrame"
        if chunks[0] == "station" and len(chunks) >= 3:
            kind = chunks[2]
            if kind == "cmd" and len(chunks) == 4:
                spec = verbs.VERBS.get(chunks[3])
                return spec.request.__name__ if spec is not None else None
            if kind == "input" and len(chunks) >= 4:
                cls = msg.INPUTS.get("/".join(chunks[3:]))
                return cls.__name__ if cls is not None else None
            if len(chunks) == 3:
                return _STATION_TOPICS.get(kind)
        return None


def is_sticky(topic: str, keys: Keys) -> bool:
    """A topic whose latest message says what a station shows: the state, the info, the procedure status, each
    station's panel and each camera's frames. The recorder re-logs the latest of each at every file's start (so a
    file replays alone), and a player puts them first after a seek (so a station shows that moment at once)."""
    p = keys.prefix
    return (topic in (keys.state, keys.info, keys.procedure_status)
            or (topic.startswith(f"{p}/video/") and topic.count("/") == p.count("/") + 2)
            or (topic.startswith(f"{p}/station/") and topic.endswith("/panel")))
