"""Key expressions of the bus contract (ARCHITECTURE.md section 4; docs/bus.md).

Contract v1 lives directly under the prefix (``fts/state``); a future v2 would live beside it under
``<prefix>/v2/...`` so that old clients keep working while new ones move.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

CONTRACT_VERSION = 1
DEFAULT_PREFIX = "fts"

# One chunk of a key: no wildcards, separators or selector characters (Zenoh rejects them anyway,
# but a clear error here beats a ZError from deep inside a session).
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_chunk(chunk: str, what: str = "name") -> str:
    """Returns ``chunk`` if it is a valid single key chunk.

    Raises:
        ValueError: If it is empty or holds ``/``, ``*``, ``$``, ``?``, ``#`` or spaces.
    """
    if not _CHUNK.match(chunk):
        raise ValueError(f"invalid {what} {chunk!r}: use letters, digits, '_', '-' or '.'")
    return chunk


def versioned_prefix(prefix: str = DEFAULT_PREFIX, version: int = CONTRACT_VERSION) -> str:
    """The key prefix of contract ``version``: v1 is the bare prefix, v2 and later ``<prefix>/v<N>``."""
    if version < 1:
        raise ValueError(f"contract versions start at 1, got {version}")
    return prefix if version == 1 else f"{prefix}/v{version}"


@dataclass(frozen=True)
class Keys:
    """Builds the contract's key expressions under one prefix."""

    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        for chunk in self.prefix.split("/"):
            check_chunk(chunk, "key prefix chunk")

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def info(self) -> str:
        return f"{self.prefix}/info"

    def cmd(self, verb: str) -> str:
        return f"{self.prefix}/cmd/{check_chunk(verb, 'verb')}"

    @property
    def cmd_any(self) -> str:
        return f"{self.prefix}/cmd/*"

    def input(self, device: str) -> str:
        """``device`` may have several chunks, e.g. ``minimaster/left``."""
        for chunk in device.split("/"):
            check_chunk(chunk, "device")
        return f"{self.prefix}/input/{device}"

    @property
    def input_any(self) -> str:
        return f"{self.prefix}/input/**"

    def video(self, camera: str) -> str:
        return f"{self.prefix}/video/{check_chunk(camera, 'camera')}"

    @property
    def video_any(self) -> str:
        return f"{self.prefix}/video/*"

    def station_any(self, topic: str) -> str:
        return f"{self.prefix}/station/*/{check_chunk(topic, 'topic')}"

    def station(self, station_id: str, topic: str) -> str:
        return f"{self.prefix}/station/{check_chunk(station_id, 'station id')}/{check_chunk(topic, 'topic')}"

    @property
    def procedure_status(self) -> str:
        return f"{self.prefix}/procedure/status"

    @property
    def diagnostics(self) -> str:
        return f"{self.prefix}/diagnostics"

    @property
    def command_log(self) -> str:
        return f"{self.prefix}/log/cmd"

    def station_of(self, key: str) -> str:
        """The station id of a ``<prefix>/station/<id>/...`` key, or ``""``."""
        head = f"{self.prefix}/station/"
        return key[len(head):].split("/", 1)[0] if key.startswith(head) else ""

    def verb_of(self, key: str) -> str:
        """The verb of a ``<prefix>/cmd/<verb>`` key, or ``""`` if the key is not a command key."""
        head = f"{self.prefix}/cmd/"
        return key[len(head) :] if key.startswith(head) else ""
