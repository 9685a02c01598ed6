"""Headless chromium on the embedded workstation (``--experiment-dir`` in a temporary folder): a short protocol is
loaded over the bus with the ``experiment`` verb as station afd, then the page runs it as an operator would: the
EXPERIMENT page's START, VEL + and STOP on the PDP, the run ends by itself, SATISF rates it, and the EXPERIMENT tab
shows the run's uPlot and the summary's row; the session's files are on disk (issue 19 items 1-3 and 5)."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments import files
from server.protocol import BusTimeout, Keys, codec
from server.protocol import messages as m
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.pdp_page import click, face, press, wait_state
from tests.test_integration.procs import EMBEDDED, running, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

PROTOCOL = """
name = "browser"
seed = 5
randomise = false
input = "keys"
duration_s = 12.0
countdown_s = 0.5
scored_from_s = 0.5

[target]
max_hz = 0.2
amplitude_m = [0.02, 0.03]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0
"""


@pytest.fixture(scope="module")
def workstation(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    base = tmp_path_factory.mktemp("experiment")
    sessions = base / "sessions"
    args = [*EMBEDDED, "--port", str(port), "--zenoh-listen", endpoint, "--experiment-dir", str(sessions)]
    with running(args, base / "workstation.log"):
        with Client(connect=[endpoint], station="afd", timeout=5.0) as client:
            try:
                client.wait_for_state(timeout=60.0)
            except Exception:
                raise AssertionError(f"workstation did not start:\n{(base / 'workstation.log').read_text()}") from None
            yield f"http://127.0.0.1:{port}", client, sessions


def test_a_practice_run_from_the_page_ends_rated_with_its_plot_and_summary_row(workstation, page,  # noqa: ANN001
                                                                               artifacts) -> None:  # noqa: ANN001
    from playwright.sync_api import expect

    _, client, sessions = workstation
    statuses: list[m.ExperimentStatus] = []
    samples: list[m.ExperimentSample] = []
    keys = Keys()
    client.bus.subscribe(keys.experiment_status("afd"), lambda s: statuses.append(
        codec.decode(m.ExperimentStatus, s.payload)))
    client.bus.subscribe(keys.experiment_sample("afd"), lambda s: samples.append(
        codec.decode(m.ExperimentSample, s.payload)))
    face(page, 0, 0).wait_for(timeout=60000)  # a loaded machine takes a while to serve the first page
    # The robot side refuses a station's verb until that station's panel is on the bus: wait for it.
    wait_for(lambda: _loaded(client), 30.0, "the experiment verb to load the protocol")
    press(page, 2, 4)  # MAIN: EXPMT
    wait_state(page, 0, 0, "unlit")  # START, with a run set out
    press(page, 0, 0)
    wait_for(lambda: bool(statuses) and statuses[-1].phase == "running", 30.0, "the run to start")
    # Pressed as soon as the bus says the run is on: on a loaded machine the page shows it seconds later, and the
    # station re-checks the switch when the press arrives. (At a load of 8 on 2 cores a click once took longer than
    # the run's 12 s to arrive: the run's length is the test's margin for that.)
    press(page, 2, 2)  # VEL +
    wait_for(lambda: any(s.command == 0.5 for s in samples) or statuses[-1].phase != "running", 30.0,
             "the key's command in the samples")
    assert any(s.command == 0.5 for s in samples), f"VEL + came after the run: {statuses[-1].message}"
    # STOP once the display shows the tool moved by the key, so the check below does not race the press.
    wait_for(lambda: max(abs(s.tool_seen_m) for s in samples) > 0.005 or statuses[-1].phase != "running", 30.0,
             "the tool to move on the display")
    press(page, 2, 1)  # STOP
    wait_for(lambda: statuses[-1].phase == "rating", 30.0, "the run to end")
    wait_state(page, 1, 0, "unlit")  # SATISF
    press(page, 1, 0)
    wait_for(lambda: statuses[-1].phase == "done", 15.0, "the rating to end the session")
    assert statuses[-1].results[0].rating == "satisfactory" and statuses[-1].results[0].metrics is not None
    assert max(abs(s.tool_seen_m) for s in samples) > 0.005  # the key moved the tool the display shows

    click(page.get_by_role("tab", name="EXPERIMENT"))
    # 90 s, as for the other page updates of the browser modules: at the end of a full suite on two cores the
    # summary row once took longer than 30 s to show, while the session's own file had it kept and rated.
    plot = page.locator(".uplot", has_text="last run: target and tool")
    expect(plot).to_be_visible(timeout=90000)
    expect(plot.locator("canvas").first).to_be_visible()
    expect(page.locator(".fts-expt-row").first).to_be_visible(timeout=90000)
    expect(page.locator(".fts-expt-row").first).to_contain_text("Sx1")
    page.screenshot(path=str(artifacts / "experiment.png"))

    folder = Path(statuses[-1].session_dir)
    assert folder.parent == sessions
    saved = files.read_session(folder)
    assert [r.rating for r in saved.runs] == ["satisfactory"] and (folder / "run-01.csv").is_file()


def _loaded(client: Client) -> bool:
    try:
        reply = client.request("experiment", codec.dumps({"action": "load", "toml": PROTOCOL, "subject": "b01"}))
    except BusTimeout:
        return False
    return reply.ok
