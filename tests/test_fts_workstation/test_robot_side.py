"""The robot side in process: services handed to ``RobotSide`` start and stop with it, its loop thread paces
itself on wall time, and the composition root's robot side serves the procedure library."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from fts_workstation.robot import build_robot_side
from procedures import load_library
from server.app import RobotSide, RobotSideSettings
from server.bridge.video import VideoSettings
from server.protocol import MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop

pytestmark = pytest.mark.solo  # the loop thread keeping wall time (tests/conftest.py)

NO_VIDEO = RobotSideSettings(video=VideoSettings(rate_hz=0.0))


class RecordingService:
    def __init__(self, name: str, events: list[str]) -> None:
        self.name = name
        self.events = events
        self._running = False

    @property
    def running(self) -> bool:
        return self._running

    def start(self) -> RecordingService:
        self._running = True
        self.events.append(f"start {self.name}")
        return self

    def stop(self) -> None:
        self._running = False
        self.events.append(f"stop {self.name}")


@pytest.fixture(scope="module")
def world():  # noqa: ANN201
    return SimLoop().world


@pytest.fixture
def bus() -> Iterator[MemoryBus]:
    b = MemoryBus()
    yield b
    b.close()


def fresh_loop(world) -> SimLoop:  # noqa: ANN001
    world.reset()
    return SimLoop(world)


def test_services_start_after_the_loop_and_stop_before_it_in_reverse_order(world, bus: MemoryBus) -> None:  # noqa: ANN001
    events: list[str] = []
    side = RobotSide(bus, NO_VIDEO, fresh_loop(world))
    a, b = side.add_service(RecordingService("a", events)), side.add_service(RecordingService("b", events))
    assert not a.running and not side.running, "nothing runs before start"
    side.start()
    try:
        assert side.running and a.running and b.running
        assert events == ["start a", "start b"]
        late = side.add_service(RecordingService("late", events))
        assert late.running, "a service added to a running robot side starts at once"
    finally:
        side.stop()
    assert events[3:] == ["stop late", "stop b", "stop a"]
    assert not side.running and not a.running and not late.running


def test_the_loop_thread_is_named_and_keeps_sim_time_with_wall_time(world, bus: MemoryBus) -> None:  # noqa: ANN001
    side = RobotSide(bus, NO_VIDEO, fresh_loop(world)).start()
    try:
        assert "robot-side-loop" in {t.name for t in threading.enumerate()}
        time.sleep(1.0)
        assert side.real_time_factor == pytest.approx(1.0, abs=0.1)
        assert side.wall_elapsed > 0.9 and side.dropped_s < 0.1
    finally:
        side.stop()
    assert "robot-side-loop" not in {t.name for t in threading.enumerate()}


def test_a_stall_longer_than_the_catch_up_is_dropped_and_counted(world, bus: MemoryBus) -> None:  # noqa: ANN001
    side = RobotSide(bus, NO_VIDEO, fresh_loop(world))
    side._t_start = side._t_last = time.monotonic() - 0.5  # as if the last tick were 0.5 s ago
    t0 = side.loop.sim_time
    side._tick()
    assert side.loop.sim_time - t0 == pytest.approx(NO_VIDEO.max_catch_up_s, abs=0.01)
    assert side.dropped_s == pytest.approx(0.5 - NO_VIDEO.max_catch_up_s, abs=0.05)
    side.stop()


def test_the_composition_roots_robot_side_serves_the_procedure_library(world, bus: MemoryBus) -> None:  # noqa: ANN001
    side = build_robot_side(bus, NO_VIDEO, fresh_loop(world))
    (service,) = side.services
    assert not service.running
    with side:
        assert service.running
        info = codec.decode(m.Info, bus.request("fts/info", b"", timeout=5.0))
        assert set(info.procedures) == set(load_library())
        listing = codec.loads(bus.request("fts/station/afd/cmd/procedure", b'{"action": "list"}', timeout=5.0))
        assert listing["ok"] and {p["name"] for p in listing["procedures"]} == set(load_library())
    assert not service.running


def test_a_robot_side_without_procedures_lists_none_and_runs_no_service(world, bus: MemoryBus) -> None:  # noqa: ANN001
    side = build_robot_side(bus, NO_VIDEO, fresh_loop(world), procedures=False)
    assert side.services == []
    with side:
        assert codec.decode(m.Info, bus.request("fts/info", b"", timeout=5.0)).procedures == ()
