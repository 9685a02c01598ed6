"""Headless chromium on the embedded workstation: a procedure run's summary reaches the page as the run ends,
unasked (issue 18 item 4, "shown in the page at the end of a run and procedure"): a notification with its
steps, and the Run metrics folder's title. The run is the library's camera survey, started and confirmed over
the bus by the test's client. One playwright per module."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]


def test_a_procedure_runs_summary_appears_in_the_page_when_it_ends(workstation, page, artifacts) -> None:
    from playwright.sync_api import expect

    _, client = workstation
    client.wait_for_state(timeout=30.0)
    folder = page.get_by_text("Run metrics", exact=False).first
    expect(folder).to_be_visible(timeout=30000)
    client.cmd("procedure", action="start", name="camera_survey")
    client.wait_until(lambda s: s.procedure is not None and s.procedure.state == "confirm", timeout=120.0)
    client.cmd("procedure", action="confirm")
    client.wait_until(lambda s: s.procedure is not None and s.procedure.state == "done", timeout=60.0)
    notice = page.get_by_text("Procedure run ended")
    expect(notice).to_be_visible(timeout=30000)
    expect(page.get_by_text("procedure camera_survey: completed in", exact=False).first).to_be_visible(timeout=30000)
    expect(page.get_by_text("Operator inspection", exact=False).first).to_be_visible(timeout=30000)
    expect(page.get_by_text("Run metrics: camera_survey: completed in", exact=False)).to_be_visible(timeout=30000)
    page.screenshot(path=str(artifacts / "metrics-summary.png"))
