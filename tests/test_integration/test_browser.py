"""Headless Debian chromium drives the real page of the embedded workstation."""

from __future__ import annotations

import re

import pytest

from tests.test_integration.pdp_page import click, press
from tests.test_integration.procs import wait_for

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]


def test_clicking_estop_in_the_browser_stops_the_robot(workstation, page, artifacts) -> None:
    _, client = workstation
    estop = page.get_by_role("button", name="E-STOP")
    estop.wait_for(state="visible", timeout=30000)
    assert not client.wait_for_state().estop
    click(estop)
    try:
        state = client.wait_until(lambda s: s.estop, timeout=30.0)
        assert state.cw and state.cw[0].id == "estop"
        page.get_by_text(re.compile("EMERGENCY STOP")).first.wait_for(timeout=30000)  # the panel shows it too
        page.wait_for_timeout(1500)  # let the 3-D scene settle for the artefact
        page.screenshot(path=str(artifacts / "workstation_estop.png"))

        click(page.get_by_role("button", name="RESET", exact=True))
        client.wait_until(lambda s: not s.estop, timeout=30.0)
        wait_for(lambda: page.get_by_text(re.compile(r"E-stop:\s*clear")).count() > 0, 10.0, "panel to show clear")
    finally:  # a failure here must not leave the module's workstation stopped: every later test would be refused
        if client.wait_for_state().estop:
            client.cmd("reset")


def wait_page(page, name: str) -> None:  # noqa: ANN001
    page.get_by_text(f"page {name}").first.wait_for(timeout=30000)


def test_paging_through_the_pdps_in_the_browser(workstation, page, artifacts) -> None:
    for row, col, name in ((0, 0, "CAMERA"), (0, 1, "MODE"), (0, 2, "POS CTL"), (0, 3, "LIGHTS")):
        press(page, row, col)
        wait_page(page, name)
        if name == "CAMERA":
            page.screenshot(path=str(artifacts / "pdp_camera_page.png"))
        press(page, 3, 4)  # MAIN, bottom right on every page
        wait_page(page, "MAIN")


def test_routing_a_camera_to_a_secondary_monitor_changes_its_image(workstation, page, artifacts) -> None:
    sec2 = monitor_image(page, 2)
    page.get_by_text("SEC 2 · R WRST").first.wait_for(timeout=20000)
    page.wait_for_timeout(1500)
    before = sec2.screenshot()
    press(page, 0, 0)
    wait_page(page, "CAMERA")
    press(page, 1, 3)  # BAY AFT P
    page.wait_for_function("document.querySelector('.fts-pdp-face[data-row=\"1\"][data-col=\"3\"]')"
                           ".dataset.state === 'latched'", timeout=30000)
    press(page, 2, 2)  # TO SEC2
    page.get_by_text("SEC 2 · AFT P").first.wait_for(timeout=30000)
    page.get_by_text(re.compile(r"SEC 2 · AFT P .*frame age")).first.wait_for(timeout=20000)
    assert monitor_label(page, 2).inner_text() == "AFT P"  # the page's label over the picture moved too
    page.wait_for_timeout(1500)
    after = sec2.screenshot()
    page.screenshot(path=str(artifacts / "routed_bay_aft_port.png"))
    assert image_difference(before, after) > 20.0
    press(page, 3, 4)
    wait_page(page, "MAIN")


def monitor_image(page, index: int):  # noqa: ANN001, ANN201 - playwright types
    return page.locator('img[src^="blob:"]').nth(index)  # primary, SEC 1, SEC 2 in page order


def monitor_label(page, index: int):  # noqa: ANN001, ANN201
    # viser draws an image element's label as the text just above the picture, in the same element.
    return monitor_image(page, index).locator("xpath=../preceding-sibling::*[1]")


def test_each_monitor_label_is_drawn_by_the_page_above_its_picture_and_follows_a_reroute(workstation, page,
                                                                                        artifacts) -> None:
    from playwright.sync_api import expect

    expect(monitor_label(page, 0)).to_have_text("HEAD", timeout=30000)
    sec1, label = monitor_image(page, 1), monitor_label(page, 1)
    expect(label).to_have_text("L WRST", timeout=30000)
    expect(label).to_be_visible()
    press(page, 0, 0)
    wait_page(page, "CAMERA")
    press(page, 1, 0)  # RMS WRIST
    page.wait_for_function("document.querySelector('.fts-pdp-face[data-row=\"1\"][data-col=\"0\"]')"
                           ".dataset.state === 'latched'", timeout=30000)
    press(page, 2, 1)  # TO SEC1
    expect(label).to_have_text("RMS WR", timeout=30000)
    expect(label).to_be_visible()
    box, picture = label.bounding_box(), sec1.bounding_box()
    assert box is not None and picture is not None
    assert box["height"] > 5 and box["y"] + box["height"] <= picture["y"] + 2, (box, picture)  # right above it
    assert box["x"] < picture["x"] + picture["width"] and picture["x"] < box["x"] + box["width"]
    page.get_by_text(re.compile(r"SEC 1 · RMS WR .*frame age")).first.wait_for(timeout=20000)
    page.screenshot(path=str(artifacts / "monitor_label_rerouted.png"))
    press(page, 0, 1)  # L WRST back on SEC 1, as the other tests expect
    page.wait_for_function("document.querySelector('.fts-pdp-face[data-row=\"0\"][data-col=\"1\"]')"
                           ".dataset.state === 'latched'", timeout=30000)
    press(page, 2, 1)
    expect(label).to_have_text("L WRST", timeout=30000)
    press(page, 3, 4)
    wait_page(page, "MAIN")


def test_a_joint_at_its_limit_lights_the_annunciator_until_acknowledged(workstation, page, artifacts) -> None:
    _, client = workstation
    info = {j.name: j for j in client.info().joints}
    wrist = info["fts_right_wrist_pitch"]
    client.cmd("joint_target", joint=wrist.name, q=wrist.upper)
    client.wait_until(lambda s: any(a.id == f"joint_at_limit/{wrist.name}" for a in s.cw), timeout=30.0)
    legend = page.locator('.fts-cw[data-id="joint_limit"]')
    page.wait_for_function("document.querySelector('.fts-cw[data-id=\"joint_limit\"]').dataset.state === 'alarm'",
                           timeout=30000)
    assert page.locator(".fts-master-alarm").get_attribute("data-state") == "on"
    assert page.locator("audio.fts-audible-alarm").count() == 1
    page.screenshot(path=str(artifacts / "cw_joint_limit_alarm.png"))
    click(page.get_by_role("button", name="C&W ACK"))
    page.wait_for_function("document.querySelector('.fts-cw[data-id=\"joint_limit\"]').dataset.state === 'active'",
                           timeout=30000)
    assert page.locator(".fts-master-alarm").get_attribute("data-state") == "off"
    assert page.locator("audio.fts-audible-alarm").count() == 0
    assert legend.get_attribute("data-state") == "active"  # still lit: the joint is still at its limit
    client.cmd("joint_target", joint=wrist.name, q=0.5 * (wrist.lower + wrist.upper))


def image_difference(a: bytes, b: bytes) -> float:
    import io

    import numpy as np
    from PIL import Image

    ia = np.asarray(Image.open(io.BytesIO(a)).convert("L"), dtype=float)
    ib = np.asarray(Image.open(io.BytesIO(b)).convert("L").resize(ia.shape[::-1]), dtype=float)
    return float(np.mean(np.abs(ia - ib)))


def test_the_pos_ctl_page_shows_a_driver_on_the_bus_owning_the_thc(workstation, page, artifacts) -> None:
    import threading

    from server.protocol import codec
    from server.protocol import messages as msg

    _, client = workstation
    client.cmd("mode", arm="fts_left", mode="cartesian")  # the station's gizmo streams thc and rhc now
    press(page, 0, 2)
    wait_page(page, "POS CTL")
    owner = page.locator(".fts-input-sources tr", has_text="thc").first.locator("td").nth(1)
    owner.wait_for(timeout=30000)
    wait_for(lambda: owner.inner_text() == "afd/onscreen", 30.0, "the screen to own thc")
    sample = codec.encode(msg.TranslationInput((0.0, 0.0, 0.0), station="afd", source="testdrv"))
    stop = threading.Event()

    def drive() -> None:  # a device driver under the station's name, at 50 Hz, from another session
        while not stop.wait(0.02):
            client.bus.put("fts/station/afd/input/thc", sample)

    driver = threading.Thread(target=drive, name="testdrv", daemon=True)
    driver.start()
    try:
        # The screen yields to the driver it hears; once it has been quiet for the stale time the robot side
        # hands thc over, and the page shows who drives it.
        wait_for(lambda: owner.inner_text() == "afd/testdrv", 30.0, "the page to show afd/testdrv owning thc")
        state = client.wait_until(lambda s: s.inputs["thc"].source == "afd/testdrv", timeout=30.0)
        assert state.inputs["rhc"].source == "afd/onscreen"  # per device: the gizmo keeps rhc
        page.screenshot(path=str(artifacts / "input_sources_driver.png"))
    finally:
        stop.set()
        driver.join()
        client.cmd("mode", arm="fts_left", mode="hold")
    press(page, 3, 4)
    wait_page(page, "MAIN")
