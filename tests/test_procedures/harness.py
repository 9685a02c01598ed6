"""What only the tests add to the product's local robot side (server/bridge/local.py): a procedure sender
the tests call directly."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

from procedures.service import bus_sender
from server.bridge.local import LocalRobot
from server.protocol import messages as m
from server.sim import World


class ProcedureRobot(LocalRobot):
    """A :class:`LocalRobot` with ``send(verb, body)``: the procedure service's sender, stamped ``station``."""

    def __init__(self, world: World | None = None, station: str = "afd", state_rate_hz: float = 60.0) -> None:
        super().__init__(world, station=station, state_rate_hz=state_rate_hz)
        self._send = bus_sender(self.bus, self.keys, station)

    def send(self, verb: str, body: dict[str, Any]) -> Future[m.Reply]:
        return self._send(verb, body)
