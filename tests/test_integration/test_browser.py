"""Headless Debian chromium drives the real page of the embedded workstation."""

from __future__ import annotations

import re
import shutil

import pytest

from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import running, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def workstation(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    log = tmp_path_factory.mktemp("ws") / "workstation.log"
    with running(["workstation_ui", "--port", str(port), "--zenoh-listen", endpoint], log):
        with Client(connect=[endpoint], timeout=3.0) as client:
            try:
                client.wait_for_state(timeout=60.0)
            except Exception:
                raise AssertionError(f"workstation did not start:\n{log.read_text()}") from None
            yield f"http://127.0.0.1:{port}", client


@pytest.fixture(scope="module")
def page(workstation):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(workstation[0], wait_until="load")
        yield page
        browser.close()


def test_clicking_estop_in_the_browser_stops_the_robot(workstation, page, artifacts) -> None:
    _, client = workstation
    estop = page.get_by_role("button", name="E-STOP")
    estop.wait_for(state="visible", timeout=30000)
    assert not client.wait_for_state().estop
    estop.click()
    state = client.wait_until(lambda s: s.estop, timeout=10.0)
    assert state.cw and state.cw[0].id == "estop"
    page.get_by_text("EMERGENCY STOP").first.wait_for(timeout=10000)  # the panel shows it too
    page.wait_for_timeout(1500)  # let the 3-D scene settle for the artefact
    page.screenshot(path=str(artifacts / "workstation_estop.png"))

    page.get_by_role("button", name="RESET").click()
    client.wait_until(lambda s: not s.estop, timeout=10.0)
    wait_for(lambda: page.get_by_text(re.compile(r"E-stop:\s*clear")).count() > 0, 10.0, "panel to show clear")
