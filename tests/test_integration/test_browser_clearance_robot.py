"""Headless chromium on the embedded workstation: the clearance readout shows what the real robot side measures,
and the RMS driven from the page at a keep-out region lights PROXIMITY (issue 16 item 6). Apart from
test_browser_clearance.py, whose page is on a station fed by the test: one playwright per module."""

from __future__ import annotations

import re

import pytest

from tests.test_integration.pdp_page import press, wait_state

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]


def test_the_embedded_workstation_shows_the_robot_sides_own_clearance(workstation, page, artifacts) -> None:
    """The same readout from the real robot side's ``State.clearance`` as the station's model makes of it."""
    from playwright.sync_api import expect

    from server.protocol import MemoryBus
    from workstation_ui.model.commands import BusCommandSink
    from workstation_ui.model.station import StationModel

    _, client = workstation
    assert client.wait_for_state().clearance is not None, "the robot side publishes its clearance"
    probe = StationModel("probe", BusCommandSink(MemoryBus()))
    probe.apply_state(client.wait_for_state())  # the arms are at rest: the page shows the same numbers
    for row in probe.clearance.readout().rows:
        expect(page.locator(f'.fts-clearance-row[data-arm="{row.arm}"]')).to_contain_text(row.text, timeout=30000)
    page.screenshot(path=str(artifacts / "clearance_readout_robot.png"))


def test_the_rms_driven_at_a_keep_out_region_from_the_page_lights_proximity(workstation, page, artifacts) -> None:
    """The RMS's shoulder pitch driven up from the RMS JNT page carries the FTS body toward the overhead keep-out
    box (robots/orbiter_payload_bay/regions.toml; tests/test_server/test_avoidance.py drives the same): the rules
    slow it from 5 ft, and the page shows PROXIMITY and the FTS row in caution naming the region."""
    from playwright.sync_api import expect

    _, client = workstation
    assert client.wait_for_state().clearance is not None, "the robot side publishes its clearance"
    press(page, 0, 4)  # MAIN: RMS JNT
    page.get_by_text("page RMS JNT").first.wait_for(timeout=30000)
    press(page, 3, 0)  # SINGLE JOINT
    client.wait_until(lambda s: s.mode["rms"] == "single_joint", timeout=30.0)
    press(page, 0, 1)  # SHLDR PITCH
    wait_state(page, 0, 1, "latched")
    wait_state(page, 2, 2, "unlit")
    press(page, 2, 2)  # DRIVE +
    try:
        state = client.wait_until(lambda s: any(a.id == "proximity/fts_body/overhead_stay_out" for a in s.cw),
                                  timeout=90.0)
        assert state.clearance is not None and state.clearance.scale["rms"] < 1.0
        page.wait_for_function("document.querySelector('.fts-cw[data-id=\"proximity\"]').dataset.state === 'alarm'",
                               timeout=30000)
        fts = page.locator('.fts-clearance-row[data-arm="fts"]')
        expect(fts).to_contain_text("BODY-OVERHEAD STAY OUT", timeout=30000)
        # The level, like the text, is waited for: the flexible booms' tip rebounds as the rules slow the drive, and
        # on a loaded machine a stale-telemetry pause zeroes the page's drive for a moment, so the body can step back
        # out past 5 ft (level clear, the pair still named) after PROXIMITY lit; the drive then carries it in again.
        expect(fts).to_have_attribute("data-level", re.compile("caution|warning"), timeout=30000)
        expect(page.locator('.fts-clearance-row[data-arm="rms"]')).to_contain_text("SLOW", timeout=30000)
        page.screenshot(path=str(artifacts / "clearance_proximity_robot.png"))
    finally:
        press(page, 2, 1)  # STOP
        press(page, 3, 3)  # RMS HOLD
        press(page, 3, 4)  # MAIN
