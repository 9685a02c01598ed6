"""Key expressions of the bus contract (ARCHITECTURE.md section 4; docs/bus.md).

Contract v2 lives directly under the prefix, as v1 did: the shared read keys (``fts/state``, ``fts/info``,
``fts/video/*``, ...) are unchanged, and everything a station sends goes under its own
``<prefix>/station/<id>/...`` (commands ``.../cmd/<verb>``, inputs ``.../input/<device>``, panel, heartbeat),
so the sender's identity is where it speaks, which an ACL can enforce per user. v1's identity-less
``<prefix>/cmd/<verb>`` and ``<prefix>/input/<device>`` are still built here because the robot side still
listens on them, to answer ``estop`` and to refuse everything else with the v2 key to use (docs/bus.md).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

CONTRACT_VERSION = 2
DEFAULT_PREFIX = "fts"

# One chunk of a key: no wildcards, separators or selector characters (Zenoh rejects them anyway,
# but a clear error here beats a ZError from deep inside a session).
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")
ID_PATTERN = r"[A-Za-z0-9_.\-]{1,64}"
"""A station id or an input sample's source id: one key chunk of at most 64 characters (a station's id is a
chunk of its keys; anything else would reach authority messages and logs raw)."""
FULL_SOURCE_ID = re.compile(rf"{ID_PATTERN}/{ID_PATTERN}\Z")
"""A source's full id, ``<station>/<source>`` (docs/bus.md, "Input ownership")."""


def source_id(station: str, source: str) -> str:
    """The full id of a station's input source: ``<station>/<source>`` (``afd/onscreen``)."""
    return f"{station}/{source}"


def station_of_source(source: str) -> str:
    """The station part of a full source id."""
    return source.partition("/")[0]


def check_chunk(chunk: str, what: str = "name") -> str:
    """Returns ``chunk`` if it is a valid single key chunk.

    Raises:
        ValueError: If it is empty or holds ``/``, ``*``, ``$``, ``?``, ``#`` or spaces.
    """
    if not _CHUNK.match(chunk):
        raise ValueError(f"invalid {what} {chunk!r}: use letters, digits, '_', '-' or '.'")
    return chunk


@dataclass(frozen=True)
class Route:
    """Who sent a command or input, and what it is, as read from its key.

    Args:
        station: The sending station (the ``<id>`` of ``<prefix>/station/<id>/...``); None for a v1 key,
            which carries no identity.
        name: The verb of a command key, or the device of an input key (``minimaster/left``).
    """

    station: str | None
    name: str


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

    def station_cmd(self, station_id: str, verb: str) -> str:
        """``<prefix>/station/<id>/cmd/<verb>``: where station ``station_id`` sends ``verb`` (contract v2)."""
        return f"{self.prefix}/station/{check_chunk(station_id, 'station id')}/cmd/{check_chunk(verb, 'verb')}"

    @property
    def station_cmd_any(self) -> str:
        """Every station's every command: what the robot side serves."""
        return f"{self.prefix}/station/*/cmd/*"

    def station_verb_any(self, verb: str) -> str:
        """Every station's ``verb``: what the server of one verb (the procedure service) serves."""
        return f"{self.prefix}/station/*/cmd/{check_chunk(verb, 'verb')}"

    def station_input(self, station_id: str, device: str) -> str:
        """``<prefix>/station/<id>/input/<device>``; ``device`` may have several chunks (``minimaster/left``)."""
        for chunk in device.split("/"):
            check_chunk(chunk, "device")
        return f"{self.prefix}/station/{check_chunk(station_id, 'station id')}/input/{device}"

    @property
    def station_input_any(self) -> str:
        return f"{self.prefix}/station/*/input/**"

    def cmd(self, verb: str) -> str:
        """The v1 command key ``<prefix>/cmd/<verb>``: no identity, so the robot side answers only ``estop``
        on it; send on :meth:`station_cmd`."""
        return f"{self.prefix}/cmd/{check_chunk(verb, 'verb')}"

    @property
    def cmd_any(self) -> str:
        return f"{self.prefix}/cmd/*"

    def input(self, device: str) -> str:
        """The v1 input key ``<prefix>/input/<device>``: no identity, so the robot side drops (and counts)
        what arrives on it; send on :meth:`station_input`."""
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

    def feedback(self, device: str) -> str:
        """``<prefix>/feedback/<device>``: the force reflection for one hand controller (``ForceFeedback``)."""
        for chunk in device.split("/"):
            check_chunk(chunk, "device")
        return f"{self.prefix}/feedback/{device}"

    @property
    def feedback_any(self) -> str:
        return f"{self.prefix}/feedback/**"

    def experiment_status(self, station_id: str) -> str:
        """``<prefix>/station/<id>/experiment``: what the station's delay experiment does (``ExperimentStatus``)."""
        return self.station(station_id, "experiment")

    def experiment_sample(self, station_id: str) -> str:
        """``<prefix>/station/<id>/experiment/sample``: the tracking display during a run (``ExperimentSample``)."""
        return f"{self.station(station_id, 'experiment')}/sample"

    @property
    def procedure_status(self) -> str:
        return f"{self.prefix}/procedure/status"

    @property
    def replay_status(self) -> str:
        """``<prefix>/replay/status``: a recording's player says where it is (``ReplayStatus``)."""
        return f"{self.prefix}/replay/status"

    def recorder_status(self, recorder: str) -> str:
        """``<prefix>/recorder/<id>/status``: what recorder ``<id>`` is doing (``RecordingStatus``)."""
        return f"{self.prefix}/recorder/{check_chunk(recorder, 'recorder id')}/status"

    @property
    def recorder_status_any(self) -> str:
        return f"{self.prefix}/recorder/*/status"

    @property
    def metrics(self) -> str:
        """``<prefix>/metrics``: run metrics (``RunMetrics``), in a recording."""
        return f"{self.prefix}/metrics"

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

    def command_of(self, key: str) -> Route | None:
        """The sender and verb of a command key: ``<prefix>/station/<id>/cmd/<verb>`` (v2) or
        ``<prefix>/cmd/<verb>`` (v1, no sender); None for any other key."""
        return self._route(key, "cmd", single=True)

    def input_of(self, key: str) -> Route | None:
        """The sender and device of an input key: ``<prefix>/station/<id>/input/<device...>`` (v2) or
        ``<prefix>/input/<device...>`` (v1, no sender); None for any other key."""
        return self._route(key, "input", single=False)

    def _route(self, key: str, kind: str, single: bool) -> Route | None:
        v1 = f"{self.prefix}/{kind}/"
        if key.startswith(v1):
            station, name = None, key[len(v1):]
        else:
            head = f"{self.prefix}/station/"
            if not key.startswith(head):
                return None
            station, sep, rest = key[len(head):].partition(f"/{kind}/")
            if not sep or not station or "/" in station:
                return None
            name = rest
        if not name or (single and "/" in name):
            return None
        return Route(station, name)

    def verb_of(self, key: str) -> str:
        """The verb of a command key (v2 or v1), or ``""`` if the key is not a command key."""
        route = self.command_of(key)
        return route.name if route is not None else ""
