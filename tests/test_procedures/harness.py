"""A robot side in this process (SimNode on a MemoryBus, stepped by hand) for running procedures faster
than real time, exactly through the bus contract."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any

from procedures.runner import Runner
from procedures.service import bus_sender
from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.client import Client
from server.protocol.poses import poses_rp
from server.sim import SimLoop


class LocalRobot:
    def __init__(self, world=None, station: str = "afd", state_rate_hz: float = 60.0) -> None:  # noqa: ANN001
        if world is not None:
            world.reset()
        self.t = 0.0
        self.bus = MemoryBus()
        self.node = SimNode(SimLoop(world), self.bus, Keys(), state_rate_hz=state_rate_hz, monotonic=lambda: self.t)
        self.client = Client(bus=self.bus, station=station, timeout=5.0)
        self.station = station
        self._send = bus_sender(self.bus, Keys(), station)
        self.node.step(0.02)
        info = codec.decode(m.Info, self.bus.request("fts/info", b""))
        self.sites = poses_rp(info.sites)

    def send(self, verb: str, body: dict[str, Any]) -> Future[m.Reply]:
        return self._send(verb, body)

    @property
    def state(self) -> m.State:
        state = self.client.latest_state
        assert state is not None
        return state

    def run(self, runner: Runner, max_sim_s: float, dt: float = 0.02, each=None) -> float:  # noqa: ANN001
        """Steps the robot and the runner until the run finishes; returns the sim seconds it took."""
        start = self.node.loop.sim_time
        while not runner.finished and self.node.loop.sim_time - start < max_sim_s:
            self.t += dt
            self.node.step(dt)
            runner.tick(self.state)
            if each is not None:
                each()
        self.node.step(dt)
        return self.node.loop.sim_time - start

    def close(self) -> None:
        self.client.close()
        self.node.close()
