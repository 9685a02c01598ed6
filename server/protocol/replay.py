"""Recorded hand-controller input: a JSON-lines file of timed samples, replayed onto a station's input keys
(``fts/station/<id>/input/*``).

One line per sample: ``{"t": SECONDS, "device": "minimaster/left", "payload": {...}}``, ``t`` from the
start of the recording and never decreasing. Known devices (``messages.INPUTS``) have their payload
validated on load, so a bad file fails before anything is sent. Used by tests and by
``fts-client replay FILE`` / ``fts-client record FILE``.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Sample
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys


@dataclass(frozen=True)
class InputEvent:
    t: float
    device: str
    payload: dict[str, Any]


def parse_recording(lines: Iterable[str], source: str = "recording") -> list[InputEvent]:
    """Parses and validates a recording.

    Raises:
        ProtocolError: Naming the line and the problem.
    """
    events: list[InputEvent] = []
    keys = Keys()
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        where = f"{source}:{number}"
        try:
            obj = codec.loads(line)
            if not isinstance(obj, dict) or set(obj) != {"t", "device", "payload"}:
                raise ProtocolError('each line is {"t": s, "device": name, "payload": {...}}')
            t = codec.from_data(float, obj["t"])
            device = codec.from_data(str, obj["device"])
            keys.input(device)  # a valid key chunk sequence
            payload = obj["payload"]
            if device in msg.INPUTS:
                codec.from_data(msg.INPUTS[device], payload)
            elif not isinstance(payload, dict):
                raise ProtocolError("payload must be an object")
        except (ProtocolError, ValueError) as exc:
            raise ProtocolError(f"{where}: {exc}") from None
        if events and t < events[-1].t:
            raise ProtocolError(f"{where}: t={t} goes back in time (previous {events[-1].t})")
        if t < 0:
            raise ProtocolError(f"{where}: t must be >= 0")
        events.append(InputEvent(t, device, payload))
    return events


def check_source(source: str) -> str:
    """``source`` if it is a source id (one key chunk: letters, digits, ``_``, ``-``, ``.``).

    Raises:
        ProtocolError: Naming it.
    """
    try:
        return codec.from_data(msg.SourceId, source)
    except ProtocolError:
        raise ProtocolError(f"source {source[:70]!r}: use 1-64 letters, digits, '_', '-' or '.'") from None


def load_recording(path: Path | str) -> list[InputEvent]:
    with open(path, encoding="utf-8") as f:
        return parse_recording(f, str(path))


def replay(bus: Bus, events: list[InputEvent], keys: Keys | None = None, speed: float = 1.0,
           sleep: Callable[[float], None] = time.sleep, clock: Callable[[], float] = time.monotonic,
           station: str = "afd", source: str = "replay") -> int:
    """Publishes every event at its time (scaled by ``1/speed``) on ``station``'s input keys, as that
    station's ``source`` (a recorded payload's ``station`` is dropped, since the key says who sends, and its
    ``source`` replaced: the robot side lets one source drive a device, so a replay must not pass for the
    on-screen control it was recorded from); returns how many were sent."""
    if not speed > 0:
        raise ValueError(f"speed must be > 0, got {speed!r}")
    check_source(source)
    keys = keys or Keys()
    start = clock()
    for event in events:
        delay = start + event.t / speed - clock()
        if delay > 0:
            sleep(delay)
        payload = {k: v for k, v in event.payload.items() if k != "station"}
        payload["source"] = source
        bus.put(keys.station_input(station, event.device), codec.dumps(payload))
    return len(events)


def record(bus: Bus, path: Path | str, seconds: float, keys: Keys | None = None,
           clock: Callable[[], float] = time.monotonic) -> int:
    """Writes every input sample heard for ``seconds`` (``fts/station/*/input/**``, any station) to
    ``path``; returns the count."""
    keys = keys or Keys()
    lines: list[str] = []
    lock = threading.Lock()
    start = clock()

    def on_sample(sample: Sample) -> None:
        route = keys.input_of(sample.key)
        if route is None:
            return
        try:
            payload = codec.loads(sample.payload)
        except ProtocolError:
            return  # not a sample anyone could replay
        with lock:
            lines.append(json.dumps({"t": round(clock() - start, 6), "device": route.name,
                                     "payload": payload}))

    sub = bus.subscribe(keys.station_input_any, on_sample)
    try:
        time.sleep(seconds)
    finally:
        sub.close()
    with lock:
        Path(path).write_text("".join(line + "\n" for line in lines), encoding="utf-8")
        return len(lines)
