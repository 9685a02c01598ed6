"""A robot side inside the caller's process, stepped by hand: the robot side's own code (a :class:`SimLoop`
under a :class:`SimNode` on a :class:`MemoryBus`) on a manual clock, reached through the bus contract
exactly as a remote client reaches the real one.

Faster than real time and deterministic, it is where a procedure's graphical review plays
(``workstation_ui/review.py``) and where the procedure tests run every procedure to completion
(``tests/test_procedures``): one copy of the wiring for both.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from server.bridge.node import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as msg
from server.protocol.client import Client
from server.protocol.poses import poses_rp
from server.sim import SimLoop, World

FIRST_STEP_S = 0.02
"""The step taken on construction, so the first state is published before anyone asks for it."""


class Ticked(Protocol):
    """Anything advanced on each new state until it finishes (a procedure runner, say)."""

    @property
    def finished(self) -> bool: ...

    def tick(self, state: msg.State) -> None: ...


class LocalRobot:
    """A robot side in this process on a manual clock ``t`` (seconds), stepped by :meth:`step`.

    Args:
        world: A world to reuse (reset first; building one costs about a second); a fresh one by default.
            Ignored when ``loop`` is given.
        station: The station id of :attr:`client`.
        state_rate_hz: Telemetry rate in sim time.
        loop: A prepared sim loop, used as it is (say, seeded from telemetry); it is not reset.
        first_step_s: The step taken on construction (the clock stays at 0 through it).
    """

    def __init__(self, world: World | None = None, station: str = "afd", state_rate_hz: float = 60.0,
                 loop: SimLoop | None = None, first_step_s: float = FIRST_STEP_S) -> None:
        if loop is None:
            if world is not None:
                world.reset()
            loop = SimLoop(world)
        self.t = 0.0
        self.station = station
        self.keys = Keys()
        self.bus = MemoryBus()
        self.node = SimNode(loop, self.bus, self.keys, state_rate_hz=state_rate_hz, monotonic=lambda: self.t)
        self.client = Client(bus=self.bus, prefix=self.keys.prefix, station=station, timeout=5.0)
        self._sites: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
        self.node.step(first_step_s)

    @property
    def loop(self) -> SimLoop:
        return self.node.loop

    @property
    def state(self) -> msg.State:
        """The latest state the node published (there is one from construction on)."""
        state = self.client.latest_state
        if state is None:
            raise RuntimeError("the local robot side has published no state")
        return state

    def info(self) -> msg.Info:
        return codec.decode(msg.Info, self.bus.request(self.keys.info, b""))

    @property
    def sites(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """World poses (R, p) of the scene's sites, from ``fts/info`` (asked once)."""
        if self._sites is None:
            self._sites = poses_rp(self.info().sites)
        return self._sites

    def step(self, dt: float) -> msg.State:
        """Advances the clock and the robot side by ``dt`` s; returns the latest state."""
        self.t += dt
        self.node.step(dt)
        return self.state

    def run(self, ticked: Ticked, max_sim_s: float, dt: float = 0.02, each: Callable[[], None] | None = None) -> float:
        """Steps the robot and ``ticked`` until it finishes or ``max_sim_s`` of sim time has passed, then one
        more step (so the state shows the last command); returns the sim seconds it took."""
        start = self.loop.sim_time
        while not ticked.finished and self.loop.sim_time - start < max_sim_s:
            ticked.tick(self.step(dt))
            if each is not None:
                each()
        self.node.step(dt)
        return self.loop.sim_time - start

    def close(self) -> None:
        self.client.close()
        self.node.close()
        self.bus.close()
