"""The procedure service in the robot-side process, driven from another process over Zenoh:
``fts-client run-procedure`` and ``fts/cmd/procedure``, status in ``fts/state``."""

from __future__ import annotations

import json

import pytest

from tests.test_integration.procs import robot_side, run_cli

pytestmark = pytest.mark.zenoh


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "0", timeout=5.0) as (ep, client, _):
        yield ep, client

def test_run_procedure_runs_it_to_completion_and_state_reports_it(sim) -> None:
    endpoint, client = sim
    assert "camera_survey" in client.info().procedures
    out = run_cli(["server.protocol.cli", "--connect", endpoint, "--station", "afd", "run-procedure",
                   "camera_survey", "--yes", "--max-seconds", "60"], timeout=90)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "confirm" in out.stdout and "done" in out.stdout
    state = client.wait_until(lambda s: s.procedure is not None and s.procedure.state == "done", timeout=5.0)
    assert state.procedure.name == "camera_survey" and state.procedure.progress == 1.0
    assert state.cameras["bay_aft_port"].fovy == pytest.approx(25.0, abs=0.5)


def test_the_service_lists_and_refuses_clearly(sim) -> None:
    endpoint, client = sim
    listing = run_cli(["server.protocol.cli", "--connect", endpoint, "run-procedure", "--list"])
    assert listing.returncode == 0 and "oru_changeout: ORU changeout" in listing.stdout
    reply = client.request("procedure", json.dumps({"action": "start", "name": "make_tea"}).encode())
    assert not reply.ok and "unknown procedure 'make_tea'" in reply.error
    reply = client.request("procedure", json.dumps({"action": "pause"}).encode())
    assert not reply.ok and "no procedure is running" in reply.error
    reply = client.request("procedure", json.dumps({"action": "fly"}).encode())
    assert not reply.ok
