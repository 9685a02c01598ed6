"""A whole station's PROC page on a real ViserServer and a MemoryBus, with the real sim node and the real
procedure service, no browser: REVIEW plays the procedure on the station's own model and moves the green
review phantom, RUN is enabled only after it, and the run, confirmed from the PDP, completes; the step list
beside the primary monitor follows the review and then the run."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from procedures import load_library
from procedures.service import ProcedureService
from server.bridge import SimNode
from server.protocol import Keys, MemoryBus
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import cycle
from workstation_ui.app import Station, StationSettings
from workstation_ui.views.phantoms import REVIEW_COLOR

LIBRARY = load_library()
MAIN_PROC = (2, 1)
REVIEW, RUN, CONFIRM = (2, 0), (2, 1), (2, 4)
SLOT = {name: divmod(i, 5) for i, name in enumerate(LIBRARY)}


@pytest.fixture
def rig(world):
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys(), procedures=tuple(LIBRARY))
    service = ProcedureService(bus, Keys(), LIBRARY).start()
    station = Station(bus, StationSettings(station_id="afd", port=free_port(), review_speed=8.0))
    yield bus, node, station
    station.stop()
    service.stop()
    node.close()


def press(bus: MemoryBus, node: SimNode, station: Station, row: int, col: int) -> dict:
    future = bus.request_async("fts/station/afd/cmd/pdp_press",
                               json.dumps({"station": "afd", "row": row, "col": col}).encode())
    cycle(node, station, n=1)
    return json.loads(future.result(1.0))


def until(node: SimNode, station: Station, predicate, timeout: float, what: str,  # noqa: ANN001
          sim_steps: int = 1) -> None:
    """Lock steps until ``predicate``; ``sim_steps`` robot-side ticks a station cycle where only the robot's motion is
    waited for (a station refresh costs several ticks' time)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for _ in range(sim_steps - 1):
            node.step(0.02)
        cycle(node, station, n=1)
        if predicate():
            return
        time.sleep(0.005)  # the review's and the service's threads get the GIL
    raise AssertionError(f"timed out waiting for {what}")


def test_review_moves_the_review_phantom_and_only_then_run_is_enabled_and_runs(rig) -> None:
    bus, node, station = rig
    m = station.model
    until(node, station, lambda: m.procedures.listing is not None, 5.0, "the procedure listing")
    assert press(bus, node, station, *MAIN_PROC) == {"ok": True, "page": "PROC"}
    assert press(bus, node, station, *SLOT["rms_to_worksite"])["ok"]
    cycle(node, station, n=1)
    assert station.procedure.block.visible, "the selected procedure shows beside the primary monitor"
    assert "RMS fly-to the worksite" in station.procedure.block.content
    reply = press(bus, node, station, *RUN)
    assert not reply["ok"] and "disabled" in reply["error"], "no RUN before a review"

    phantom = station.review_phantom
    assert phantom is not None and not phantom.visible
    assert press(bus, node, station, *REVIEW)["ok"]
    t0 = time.monotonic()
    procs = m.procedures
    until(node, station, lambda: procs.review is not None and procs.review.state == "running", 10.0,
          "the review to play")
    assert phantom.visible, "the review phantom shows while the review plays"
    start = {name: np.array(h.position) for name, h in phantom.handles.items()}
    until(node, station, lambda: not m.procedures.review.busy, 30.0, "the review to end")
    wall = time.monotonic() - t0
    review = m.procedures.review
    assert review.state == "done", review.message
    assert review.message.startswith("review complete: 5 steps, ")
    print(f"review of rms_to_worksite: {review.sim_s:.1f} s in {wall:.2f} s wall ({review.speed:g}x), "
          f"thread busy {station.review.wall_busy_s:.2f} s")
    cycle(node, station, n=2)
    moved = {name: float(np.linalg.norm(np.array(h.position) - start[name])) for name, h in phantom.handles.items()}
    assert max(moved.values()) > 0.3, f"the review phantom flew the RMS down to the worksite (moved {moved})"
    assert {"oru", "oru_spare"} <= set(phantom.handles), "the review phantom carries the ORUs a procedure moves"
    ee = np.array(station.model.state.poses["rms_end_effector"][:3])
    assert np.linalg.norm(ee - [-8.7, 0.0, 0.15]) > 0.3, "the real robot has not moved"
    assert phantom.handles[next(iter(phantom.handles))].color == REVIEW_COLOR
    station._next_text = 0.0
    cycle(node, station, n=1)
    assert "review complete: 5 steps" in station.procedure.block.content
    assert "reviewed: RUN enabled" in station.procedure.block.content
    assert m.panel_state().switches[RUN[0]][RUN[1]].state == "unlit"

    assert press(bus, node, station, *RUN)["ok"]
    until(node, station, lambda: m.state.procedure is not None and m.state.procedure.state == "confirm", 20.0,
          "the run to reach its confirmation point", sim_steps=5)
    assert not phantom.visible and m.procedures.review is None, "the review phantom hides when the real run starts"
    assert m.panel_state().switches[RUN[0]][RUN[1]].state == "latched"
    assert m.panel_state().switches[CONFIRM[0]][CONFIRM[1]].state == "lit"
    station._next_text = 0.0
    cycle(node, station, n=1)
    assert 'data-status="waiting"' in station.procedure.block.content and "◆ CONFIRM" in station.procedure.block.content
    assert press(bus, node, station, *CONFIRM)["ok"]
    until(node, station, lambda: m.state.procedure.state in ("done", "failed"), 30.0, "the run to end", sim_steps=5)
    assert m.state.procedure.state == "done", m.state.procedure.message
    ee = np.array(m.state.poses["rms_end_effector"][:3])
    assert np.linalg.norm(ee - [-8.7, 0.0, 0.15]) < 0.0508
    assert m.panel_state().switches[RUN[0]][RUN[1]].state == "disabled", "a new run needs a new review"
    texts = [e.text for e in m.log]
    assert "PROCEDURE START rms_to_worksite: ok" in texts and "PROCEDURE CONFIRM: ok" in texts
