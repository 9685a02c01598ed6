"""Fixtures shared by the procedure tests: one world per module (building it costs about a second) and a
local robot side on it, reset for each test."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.sim import SimLoop, World
from tests.test_procedures.harness import ProcedureRobot


@pytest.fixture(scope="module")
def world() -> World:
    return SimLoop().world


@pytest.fixture
def robot(world: World) -> Iterator[ProcedureRobot]:
    r = ProcedureRobot(world)
    yield r
    r.close()
