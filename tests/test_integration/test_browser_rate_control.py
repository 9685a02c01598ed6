"""Headless chromium on the embedded workstation: the RMS JNT page drives an RMS joint, and the on-screen
hand controller shows in a hand-controller mode."""

from __future__ import annotations

import pytest

from tests.test_integration.pdp_page import press, wait_state

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]


def test_the_rms_jnt_page_drives_the_elbow_and_stops_it(workstation, page, artifacts) -> None:
    _, client = workstation
    press(page, 0, 4)  # MAIN: RMS JNT
    page.get_by_text("page RMS JNT").first.wait_for(timeout=30000)
    press(page, 3, 0)  # SINGLE JOINT
    client.wait_until(lambda s: s.mode["rms"] == "single_joint", timeout=30.0)
    press(page, 0, 2)  # ELBOW PITCH
    wait_state(page, 0, 2, "latched")
    wait_state(page, 2, 2, "unlit")  # DRIVE + is enabled once a joint is selected in single joint
    press(page, 2, 2)
    wait_state(page, 2, 2, "latched")
    client.wait_until(lambda s: s.joints["rms_elbow_pitch"].qd > 0.01, timeout=30.0)
    press(page, 2, 1)  # STOP
    wait_state(page, 2, 2, "unlit")
    client.wait_until(lambda s: abs(s.joints["rms_elbow_pitch"].qd) < 1e-3, timeout=30.0)
    page.screenshot(path=str(artifacts / "pdp_rms_jnt_page.png"))
    press(page, 3, 3)  # RMS HOLD
    client.wait_until(lambda s: s.mode["rms"] == "hold", timeout=30.0)
    press(page, 3, 4)
    page.get_by_text("page MAIN").first.wait_for(timeout=30000)


def test_the_hand_controller_status_follows_a_cartesian_mode(workstation, page, artifacts) -> None:
    _, client = workstation
    client.cmd("mode", arm="fts_left", mode="cartesian")
    # In the mode but untouched: "centred", not "flying" (issue 20; flying only while deflected).
    page.get_by_text("fts_left · tool · coarse (centred)").first.wait_for(timeout=30000)
    page.wait_for_timeout(1000)  # the gizmo is drawn by three.js: give it a frame or two for the artefact
    page.screenshot(path=str(artifacts / "hand_controller_gizmo.png"))
    client.cmd("mode", arm="fts_left", mode="hold")
    page.get_by_text("fts_left · tool · coarse (idle)").first.wait_for(timeout=30000)
