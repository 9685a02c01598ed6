"""Shared fixtures and helpers of the robot-side tests: one world per module, a fresh loop on it, a manual
clock, and sending one command to a node over its bus."""

from __future__ import annotations

import json

import pytest

from server.bridge import SimNode
from server.sim import SimLoop
from server.sim.world import World


class ManualClock:
    """A clock that stands still until a test moves it (``clock.t += dt``): authority timeouts, video routing
    and feed health are driven without sleeping."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def world() -> World:
    """One world per test module: loading the scene costs far more than resetting it."""
    return SimLoop().world


@pytest.fixture
def loop(world: World) -> SimLoop:
    """A fresh loop on the module's world, reset to the home keyframe."""
    world.reset()
    return SimLoop(world)


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


def cmd_key(verb: str, body: object = None) -> str:
    """The v2 key a command goes on: the station its body names (as the station that stamps it sends it),
    else ``anon``, a station that holds nothing (what an unstamped v1 command was)."""
    station = body.get("station") if isinstance(body, dict) else None
    return f"fts/station/{station if isinstance(station, str) else 'anon'}/cmd/{verb}"


def send(node: SimNode, verb: str, body: object) -> dict:
    """Sends one command (a JSON-able body, or raw payload bytes) over the node's bus, steps the node once and
    returns the decoded reply; nothing may be applied on the bus thread before the step."""
    payload = body if isinstance(body, bytes) else json.dumps(body).encode()
    future = node.bus.request_async(cmd_key(verb, body), payload, timeout=2.0)
    assert not future.done()  # nothing is applied on the bus thread
    node.step(0.01)
    return json.loads(future.result(1.0))
