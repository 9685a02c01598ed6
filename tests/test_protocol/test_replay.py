"""Recorded input files: validation on load, replay with the recorded timing, record then replay."""

from __future__ import annotations

import json
import threading

import pytest

from server.protocol import MemoryBus, ProtocolError
from server.protocol.replay import InputEvent, parse_recording, record, replay

MASTER = {"q": [0, 0, 0, 0.5, 0, 0, 0], "freeze": False, "grip": None}


def line(t: float, device: str = "minimaster/left", payload: object = MASTER) -> str:
    return json.dumps({"t": t, "device": device, "payload": payload})


def test_a_recording_parses_into_timed_events() -> None:
    events = parse_recording([line(0.0), "", line(0.5, "thc", {"v": [0.1, 0, 0]})])
    assert events == [InputEvent(0.0, "minimaster/left", MASTER), InputEvent(0.5, "thc", {"v": [0.1, 0, 0]})]


@pytest.mark.parametrize(
    ("lines", "fragment"),
    [
        (["{oops"], "rec:1: malformed JSON"),
        ([line(0.0), line(-1.0)], "rec:2: t=-1.0 goes back in time"),
        ([line(0.0, payload={"q": [0] * 6})], "rec:1: MinimasterInput.q: expected 7 items"),
        ([line(0.0, device="mini master")], "rec:1: invalid device"),
        ([json.dumps({"t": 0, "device": "thc"})], 'rec:1: each line is'),
        ([line(float("nan"))], "rec:1: non-finite"),
    ],
)
def test_a_bad_recording_fails_on_load_naming_the_line(lines: list[str], fragment: str) -> None:
    with pytest.raises(ProtocolError, match=fragment):
        parse_recording(lines, "rec")


class FakeTime:
    def __init__(self) -> None:
        self.now = 0.0

    def clock(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += dt


def test_replay_publishes_each_event_at_its_time_scaled_by_speed() -> None:
    bus, fake = MemoryBus(), FakeTime()
    sent: list[tuple[float, str]] = []
    bus.subscribe("fts/station/*/input/**", lambda s: sent.append((fake.now, s.key)))
    events = parse_recording([line(0.0), line(0.2), line(1.0, "rhc", {"w": [0, 0, 1]})])
    assert replay(bus, events, speed=2.0, sleep=fake.sleep, clock=fake.clock) == 3
    head = "fts/station/afd/input"
    assert sent == [(0.0, f"{head}/minimaster/left"), (0.1, f"{head}/minimaster/left"), (0.5, f"{head}/rhc")]
    with pytest.raises(ValueError):
        replay(bus, events, speed=0.0)


def test_what_is_recorded_replays_the_same_samples(tmp_path) -> None:
    bus = MemoryBus()
    path = tmp_path / "session.jsonl"

    def operator() -> None:
        for i in range(5):
            bus.put("fts/station/afd/input/minimaster/right",
                    json.dumps({**MASTER, "q": [i, 0, 0, 0, 0, 0, 0]}).encode())
        bus.put("fts/station/afd/input/thc", b"not json")  # unreplayable: skipped

    threading.Timer(0.1, operator).start()
    assert record(bus, path, 0.4) == 5
    events = parse_recording(path.read_text().splitlines())
    assert [e.payload["q"][0] for e in events] == [0, 1, 2, 3, 4] and {e.device for e in events} == {
        "minimaster/right"}
