"""The procedure service's life cycle: ``running`` says whether its thread is alive, and ``stop`` is safe
before ``start`` and twice."""

from __future__ import annotations

import pytest

from procedures.service import ProcedureService
from server.protocol import BusTimeout, Keys, MemoryBus, codec


@pytest.fixture
def bus():  # noqa: ANN201
    b = MemoryBus()
    yield b
    b.close()


def test_running_follows_start_and_stop(bus: MemoryBus) -> None:
    service = ProcedureService(bus, Keys())
    assert not service.running
    service.start()
    try:
        assert service.running
        reply = codec.loads(bus.request("fts/station/afd/cmd/procedure", b'{"action": "status"}', timeout=5.0))
        assert reply == {"ok": True, "status": None}
    finally:
        service.stop()
    assert not service.running


def test_stop_before_start_and_twice_is_safe_and_closes_the_verb(bus: MemoryBus) -> None:
    service = ProcedureService(bus, Keys())
    service.stop()
    service.stop()
    assert not service.running
    with pytest.raises(BusTimeout, match="nothing serves it"):
        bus.request("fts/station/afd/cmd/procedure", b'{"action": "status"}', timeout=0.2)


def test_the_sender_is_the_station_of_the_key(bus: MemoryBus) -> None:
    service = ProcedureService(bus, Keys(), library={})
    service.start()
    try:
        reply = codec.loads(bus.request("fts/station/ssf/cmd/procedure",
                                        b'{"action": "abort", "station": "afd"}', timeout=5.0))
        assert reply == {"ok": False, "error": "station 'afd' in the payload is not the sending station 'ssf' "
                                               "(the key fts/station/ssf/cmd/procedure)"}
        with pytest.raises(BusTimeout, match="nothing serves it"):  # v1: not served at all
            bus.request("fts/cmd/procedure", b'{"action": "status"}', timeout=0.2)
    finally:
        service.stop()
