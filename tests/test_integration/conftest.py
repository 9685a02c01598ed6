"""Fixtures of the headless-chromium tests: the embedded workstation in another process and one page
on it (Debian's /usr/bin/chromium; never `playwright install`)."""

from __future__ import annotations

import shutil

import pytest

from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import EMBEDDED, running

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def workstation(tmp_path_factory):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    log = tmp_path_factory.mktemp("ws") / "workstation.log"
    with running([*EMBEDDED, "--port", str(port), "--zenoh-listen", endpoint], log):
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
