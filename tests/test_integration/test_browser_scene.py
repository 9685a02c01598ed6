"""Headless chromium on the embedded workstation's 3-D view (issue 20, "Scene and page"): the AFTER screenshots at
the default framing and from each monitor (artifacts/scene/scene-after-*.png; their copies in docs/images/ beside
the BEFORE set), the software-WebGL notice off the view, the View folder's presets moving the browser's camera (the
eye the browser reports back, shown in the folder's line) and HOME bringing it back, and the grid, frame labels and
camera frustums turned on and off. One workstation and one page for the module; every check in one test (page
screenshots take tens of seconds on a loaded machine)."""

from __future__ import annotations

import re

import pytest

from tests.test_integration.pdp_page import click
from tests.test_integration.procs import wait_for
from tests.test_integration.scene_shots import VIEWPORT, save_shots
from workstation_ui.model.features.viewpoints import FOLLOW_RMS_EYE, HOME

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

_EYE = re.compile(r"eye \((-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\) m")


def _line(page) -> str:  # noqa: ANN001 - a playwright Page
    found = page.get_by_text("3-D is software-rendered", exact=False)
    return found.first.inner_text() if found.count() else ""


def _eye_near(page, where: tuple[float, float, float]) -> bool:  # noqa: ANN001
    m = _EYE.search(_line(page))
    return m is not None and all(abs(float(v) - w) <= 0.16 for v, w in zip(m.groups(), where, strict=True))


def _checkbox(page, label: str):  # noqa: ANN001, ANN202
    return page.get_by_role("checkbox", name=label, exact=True)


# Two full-page screenshots and a dozen round trips through a software-rendered page: about a minute on a quiet
# machine, 4-5 minutes measured at a load average of 25-40 (eight developers' test runs on two cores).
@pytest.mark.timeout(600)
def test_scene_screenshots_view_presets_grid_and_labels(workstation, page, artifacts) -> None:
    from playwright.sync_api import expect

    _, client = workstation
    client.wait_for_state(timeout=30.0)
    page.set_viewport_size(VIEWPORT)
    page.set_default_timeout(120000)  # screenshots of a software-rendered page on a loaded machine: 30 s seen
    page.get_by_role("button", name="E-STOP").wait_for(state="visible", timeout=120000)  # 50 s seen under load
    # At the default framing, before any preset moves the camera. Into artifacts/ (a test run must not change the
    # checkout); the docs' copies in docs/images/ are these files, copied when the scene or the layout changes.
    save_shots(page, "after", out=artifacts / "scene")
    # viser's software-WebGL toast is in the page but not over the view.
    assert not page.get_by_text("Software WebGL rendering detected").is_visible()
    wait_for(lambda: _eye_near(page, HOME.position), 60.0, f"the default framing's eye: {_line(page)}")

    click(page.get_by_role("button", name="FOLLOW RMS EE", exact=True))
    ee = client.wait_for_state().poses["rms_end_effector"]
    followed = tuple(p + o for p, o in zip(ee[:3], FOLLOW_RMS_EYE, strict=True))
    wait_for(lambda: "follow rms ee (following)" in _line(page) and _eye_near(page, followed), 60.0,
             f"the browser's camera at the RMS end effector {followed}: {_line(page)}")
    click(page.get_by_role("button", name="HOME", exact=True))
    wait_for(lambda: _eye_near(page, HOME.position), 60.0, f"the camera back home: {_line(page)}")

    # The line counts the scene nodes the view holds (viser draws labels in the canvas, not as page text).
    _checkbox(page, "Frame labels").check(force=True)
    wait_for(lambda: "4 frame labels shown" in _line(page), 60.0, f"frame labels: {_line(page)}")
    _checkbox(page, "Grid (1 m cells, sill height)").check(force=True)
    wait_for(lambda: "grid + 4 frame labels shown" in _line(page), 60.0, f"grid and labels: {_line(page)}")
    # Every camera of fts/info that the scene model has (all of them but the synthetic view), where it points now.
    cameras = [c for c in client.info().cameras if c != "synthetic"]
    _checkbox(page, "Camera frustums").check(force=True)
    wait_for(lambda: f"grid + 4 frame labels + {len(cameras)} camera frustums shown" in _line(page), 60.0,
             f"{len(cameras)} frustums: {_line(page)}")
    click(page.get_by_role("button", name="RESET VIEW", exact=True))  # home, and every overlay off
    wait_for(lambda: "no overlays" in _line(page), 60.0, f"overlays removed: {_line(page)}")
    expect(_checkbox(page, "Frame labels")).not_to_be_checked(timeout=60000)
    expect(_checkbox(page, "Grid (1 m cells, sill height)")).not_to_be_checked(timeout=60000)
    expect(_checkbox(page, "Camera frustums")).not_to_be_checked(timeout=60000)
