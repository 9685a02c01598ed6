"""Headless chromium on the embedded workstation: the clearance readout shows what the real robot side measures
(issue 16 item 6). Apart from test_browser_clearance.py, whose page is on a station fed by the test: one
playwright per module."""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]


def test_the_embedded_workstation_shows_the_robot_sides_own_clearance(workstation, page, artifacts) -> None:
    """The same readout from the real robot side, once it fills ``State.clearance`` (issue 16 items 1-2: until
    then it skips). PROXIMITY from a real approach is left to a test that knows where the rules' distances
    are (the robot side's, issue 16 item 6)."""
    from playwright.sync_api import expect

    from server.protocol import MemoryBus
    from workstation_ui.model.commands import BusCommandSink
    from workstation_ui.model.station import StationModel

    _, client = workstation
    state = client.wait_for_state()
    if state.clearance is None:
        pytest.skip("the robot side does not fill State.clearance yet (issue 16 items 1-2)")
    probe = StationModel("probe", BusCommandSink(MemoryBus()))
    probe.apply_state(client.wait_for_state())  # the arms are at rest: the page shows the same numbers
    for row in probe.clearance.readout().rows:
        expect(page.locator(f'.fts-clearance-row[data-arm="{row.arm}"]')).to_contain_text(row.text, timeout=30000)
    page.screenshot(path=str(artifacts / "clearance_readout_robot.png"))
