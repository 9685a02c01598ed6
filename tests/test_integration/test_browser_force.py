"""Headless chromium on the embedded workstation: the FORCE tab's bars move while the left tool is pressed on the
worksite by a guarded move (issue 17 item 6, "a browser test sees the force bars move during a seat"). The motion
is the one tests/test_server/test_force.py's ``to_worksite`` and ``pressed`` run on the sim, sent over the bus
through the test's client. One playwright per module."""

from __future__ import annotations

import re

import pytest

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

WORKSITE_EE = (-8.7, 0.0, 0.15)
"""Where the RMS carries the FTS for the worksite (procedures/library/rms_to_worksite.toml)."""
ABOVE = (-10.45, -0.3, -0.48)
"""The left tool over the bare worksite panel."""
DOWN = (0.0, 0.0, 1.0, 0.0)
"""The tool pointing down: the rotation with columns (-1, 0, 0), (0, 1, 0), (0, 0, -1), as (w, x, y, z)."""
CONTACT_N = 10.0
FZ_BAR = '.fts-force-bar[data-sensor="fts_left"][data-axis="Fz"]'


def open_tab(page, title: str) -> None:  # noqa: ANN001 - playwright types
    """Selects a primary-display tab. A playwright click on the dock's (draggable) tabs timed out here after the
    click was dispatched, so the pointer and mouse events a click makes are dispatched on the tab itself, and the
    tab's own ``aria-selected`` says it took."""
    tab = page.locator(f'[role=tab][title="{title}"]')
    tab.wait_for(timeout=30000)
    tab.evaluate("t => { for (const type of ['pointerdown', 'mousedown', 'pointerup', 'mouseup', 'click']) "
                 "t.dispatchEvent(new MouseEvent(type, {bubbles: true})); }")
    page.wait_for_function(f"document.querySelector('[role=tab][title=\"{title}\"]')"
                           f".getAttribute('aria-selected') === 'true'", timeout=30000)


def _fz_value(page) -> float | None:  # noqa: ANN001
    raw = page.locator(FZ_BAR).get_attribute("data-value", timeout=30000)
    return float(raw) if raw else None


def test_the_force_bars_move_while_the_left_tool_presses_on_the_worksite(workstation, page, artifacts) -> None:
    from playwright.sync_api import expect

    _, client = workstation
    state = client.wait_for_state(timeout=30.0)
    assert "fts_left" in state.wrench, "the robot side publishes the wrist sensor's wrench"
    open_tab(page, "FORCE")  # the tab's content is mounted only while it is selected
    bar = page.locator(FZ_BAR)
    expect(bar).to_be_visible(timeout=30000)
    # fts/feedback/<device> reaches the page: the THC's stream is live (zeros while it flies nothing).
    expect(page.locator('.fts-feedback[data-device="thc"]')).to_have_attribute("data-live", "1", timeout=30000)

    # The hands may touch the worksite: clearance would stop them short of it (this is about the forces).
    client.cmd("discretes", discretes={"clearance_inhibit": True})
    client.cmd("mode", arm="rms", mode="auto_sequence")
    ee = client.wait_for_state().poses["rms_end_effector"]
    client.cmd("fly_to", position=list(WORKSITE_EE), quat=list(ee[3:]))
    client.wait_until(lambda s: s.fly_to is not None and s.fly_to.status == "arrived", timeout=180.0)
    client.cmd("mode", arm="rms", mode="hold")
    client.cmd("mode", arm="fts_left", mode="auto")
    client.cmd("move_tool", arm="fts_left", position=list(ABOVE), quat=list(DOWN))
    client.wait_until(lambda s: "fts_left" in s.goals and s.goals["fts_left"].status == "arrived", timeout=120.0)
    client.cmd("tare", sensor="fts_left")  # as pressed does: the push is what the bar shows, not the power-up zero
    client.wait_until(lambda s: abs(s.wrench["fts_left"].force[2]) < 1.0, timeout=30.0)
    page.wait_for_function(f"Math.abs(parseFloat(document.querySelector('{FZ_BAR}').dataset.value)) < 1.0",
                           timeout=30000)
    before = _fz_value(page)
    assert before is not None and abs(before) < 1.0

    client.cmd("move_tool", arm="fts_left", position=[ABOVE[0], ABOVE[1], -0.68], quat=list(DOWN),
               until_contact=CONTACT_N, max_speed=0.02)
    touched = client.wait_until(lambda s: s.goals["fts_left"].status == "contact", timeout=120.0)
    assert touched.wrench["fts_left"].force[2] < -0.5 * CONTACT_N, "the panel pushes back along minus tool z"
    # Then 1.5 cm on into the panel, as pressed does: the guarded move's stop relaxes, this press stays (about 20 N
    # through the FTS's servos and the flexible RMS under it, under the 67 N load limit).
    p = touched.poses["fts_left_tool"]
    client.cmd("move_tool", arm="fts_left", position=[p[0], p[1], p[2] - 0.015], quat=list(DOWN), max_speed=0.01)
    client.wait_until(lambda s: s.wrench["fts_left"].force[2] < -1.5 * CONTACT_N, timeout=60.0)
    # The page's bar: its value moved from ~0 to the push, and its text shows the force in newtons.
    page.wait_for_function(f"parseFloat(document.querySelector('{FZ_BAR}').dataset.value) < {-CONTACT_N}",
                           timeout=30000)
    after = _fz_value(page)
    assert after is not None and after < before - CONTACT_N
    expect(bar.locator(".fts-force-text")).to_have_text(re.compile(r"^-\d+\.\d N$"), timeout=30000)
    shown = float(bar.locator(".fts-force-text").inner_text().split()[0])
    assert shown < -0.5 * CONTACT_N
    fill = bar.locator(".fts-force-fill").get_attribute("style") or ""
    assert re.search(r"width:(?!0\.00%)\d+\.\d+%", fill), f"the bar's fill has a width: {fill}"
    expect(page.locator('.fts-force-sensor[data-sensor="fts_left"]')).to_have_attribute("data-live", "1")
    page.screenshot(path=str(artifacts / "force_bars_pressed.png"))
