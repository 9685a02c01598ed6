"""Shared fixtures of the workstation tests: a manual clock, the sim world, and one step of a station's
threads (``cycle``), for tests that drive a :class:`Station` without starting it."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import viser

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus
from server.sim import SimLoop
from server.sim.world import World
from tests.conftest import free_port
from workstation_ui.app import Station, StationSettings


class Clock:
    """A clock the test sets (``t``, seconds); pass it where a model takes ``clock`` or ``wall_clock``."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock() -> Clock:
    return Clock()


@pytest.fixture(scope="module")
def world() -> World:
    """One sim world per test module (building it takes a while); tests that step it call ``world.reset()``."""
    return SimLoop().world


def cycle(node: SimNode, *stations: Station, n: int = 2, predict: bool = False) -> None:
    """``n`` lock steps of the robot side and of each station's threads: refresh, input, and with ``predict``
    the predictor (``Station.start()`` is not called, so nothing else runs them)."""
    for _ in range(n):
        node.step(0.02)
        for station in stations:
            station.refresh_once()
            station.stream_once()
            if predict:
                station.predict_once()


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    """A real viser server on a free loopback port, for the views' tests."""
    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    assert srv.get_port() > 0
    yield srv
    srv.stop()


@pytest.fixture
def rig(world: World) -> Iterator[tuple[MemoryBus, SimNode, Station]]:
    """The real sim node and a station ``afd`` on one memory bus, the station's first panel already heard (the
    robot side knows afd is on the bus). Stepped by the test with :func:`cycle`."""
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    station = Station(bus, StationSettings(station_id="afd", port=free_port()))
    cycle(node, station, n=1)
    yield bus, node, station
    station.stop()
    node.close()
