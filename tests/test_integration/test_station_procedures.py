"""Procedures from the station's PROC page with the robot side in another process (it hosts the procedure
service), over real Zenoh: a script presses PROC, a procedure, REVIEW (played on the station's own model,
faster than real time; seed WH: "graphics generated review of task sequences"), RUN (refused before the
review) and CONFIRM through ``fts/cmd/pdp_press``, and ``fts/state`` ``procedure`` reaches ``done``."""

from __future__ import annotations

import json
import time

import pytest

from server.protocol.client import Client
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.conftest import free_port
from tests.test_integration.procs import sim_process, wait_for
from workstation_ui.app import Station, StationSettings

pytestmark = pytest.mark.zenoh

MAIN_PROC = (2, 1)
REVIEW, RUN, CONFIRM, MAIN = (2, 0), (2, 1), (2, 4), (3, 4)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    station_ep = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path_factory.mktemp("sim") / "sim.log"
    with sim_process(log, "--video-rate", "0") as (endpoint, _):
        # The station listens too, so the script's client reaches its pdp_press queryable (peers do not route).
        bus = ZenohBus(ZenohSettings(connect=(endpoint,), listen=(station_ep,)))
        station = Station(bus, StationSettings(station_id="afd", port=free_port())).start()
        try:
            # The PDP presses go on station afd's own key, so the script speaks as afd.
            with Client(connect=[endpoint, station_ep], timeout=5.0, station="afd") as client:
                try:
                    wait_for(lambda: station.model.procedures.listing is not None, 60.0, "the procedure listing")
                    # The client's own session must have heard the robot side too: a get sent before its
                    # queryables are known ends at once with no reply (as procs.robot_side waits).
                    client.wait_for_state(timeout=60.0)
                except (AssertionError, TimeoutError):
                    raise AssertionError(f"sim did not start:\n{log.read_text()}") from None
                yield station, client
        finally:
            station.stop()
            bus.close()


def press(client: Client, row: int, col: int) -> dict:
    reply = client.request("pdp_press", json.dumps({"station": "afd", "row": row, "col": col}).encode())
    return {"ok": reply.ok, **({"error": reply.error} if not reply.ok else reply.data)}


def test_proc_review_run_confirm_from_the_pdp_runs_the_procedure_to_done(rig) -> None:
    station, client = rig
    m = station.model
    names = client.info().procedures
    slot = divmod(names.index("camera_survey"), 5)
    assert press(client, *MAIN_PROC) == {"ok": True, "page": "PROC"}
    assert press(client, *slot)["ok"]
    reply = press(client, *RUN)
    assert not reply["ok"] and "disabled" in reply["error"], "RUN needs a review first"

    t0 = time.monotonic()
    assert press(client, *REVIEW)["ok"]
    wait_for(lambda: m.procedures.review is not None and not m.procedures.review.busy, 30.0, "the review to end")
    review = m.procedures.review
    print(f"review of camera_survey: {review.sim_s:.1f} s of review time in {time.monotonic() - t0:.2f} s "
          f"({review.speed:g}x; thread busy {station.review.wall_busy_s:.2f} s)")
    assert review.state == "done" and review.message.startswith("review complete: 5 steps"), review.message
    assert station.review_phantom is not None and station.review_phantom.visible
    assert client.wait_for_state().procedure is None or client.wait_for_state().procedure.state != "running", \
        "the review ran on the station, not on the robot"

    t0 = time.monotonic()
    assert press(client, *RUN)["ok"]
    state = client.wait_until(lambda s: s.procedure is not None and s.procedure.state == "confirm", timeout=30.0)
    assert state.procedure.name == "camera_survey" and state.procedure.step_title == "Operator inspection"
    wait_for(lambda: m.panel_state().switches[CONFIRM[0]][CONFIRM[1]].state == "lit", 5.0, "CONFIRM to light")
    assert not station.review_phantom.visible, "the review phantom hides once the real run starts"
    assert m.procedures.display().steps[4].status == "waiting"
    assert press(client, *CONFIRM)["ok"]
    state = client.wait_until(lambda s: s.procedure is not None and s.procedure.state in ("done", "failed"),
                              timeout=30.0)
    print(f"run of camera_survey: {time.monotonic() - t0:.2f} s wall, confirmed once")
    assert state.procedure.state == "done", state.procedure.message
    assert state.procedure.progress == 1.0 and state.cameras["bay_aft_port"].fovy == pytest.approx(25.0, abs=0.5)
    wait_for(lambda: m.state.procedure is not None and m.state.procedure.state == "done", 5.0, "the station to see it")
    assert m.procedures.display().done and m.panel_state().switches[RUN[0]][RUN[1]].state == "disabled"
    assert press(client, *MAIN) == {"ok": True, "page": "MAIN"}
    assert m.panel_state().switches[MAIN_PROC[0]][MAIN_PROC[1]].legend == ("PROC", "DONE")
