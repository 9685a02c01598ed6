"""Headless chromium on a replay station (``fts-workstation replay``'s composition, fts_workstation/replay.py):
the timeline shows in the page, scrubbing its slider seeks the player, and the 3-D view's pose changes to the
recorded one (read from the viser scene on the server side); PLAY in the page plays (issue 18 items 2 and 5)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from fts_workstation.replay import ReplaySession, start_replay
from tests.conftest import free_port
from tests.test_integration.conftest import CHROMIUM, CHROMIUM_ARGS
from tests.test_integration.procs import wait_for
from tests.test_recording.test_player import KEYS, RecordedRun, record_run, recorded_state_at

pytestmark = [pytest.mark.browser]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    return record_run(tmp_path_factory.mktemp("browser-replay") / "run.mcap")


@pytest.fixture(scope="module")
def session(recorded: RecordedRun) -> Iterator[ReplaySession]:
    session = start_replay(recorded.recording, port=free_port(), paused=True)
    try:
        yield session
    finally:
        session.stop()


@pytest.fixture(scope="module")
def page(session: ReplaySession):  # noqa: ANN201 - a playwright Page
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.goto(session.station.url, wait_until="load")
        yield page
        browser.close()


def scene_pose(session: ReplaySession) -> dict[str, np.ndarray]:
    handles = session.station.scene.handles
    return {name: np.concatenate([np.asarray(h.position), np.asarray(h.wxyz)]) for name, h in handles.items()}


def shown_seq(session: ReplaySession) -> int | None:
    state = session.station.model.state
    return state.seq if state is not None else None


def position_slider(page, duration_s: float):  # noqa: ANN001, ANN201
    """The timeline's slider: the one whose maximum is the recording's duration."""
    sliders = page.locator('[role="slider"]')
    wait_for(lambda: any(abs(float(sliders.nth(i).get_attribute("aria-valuemax") or -1) - duration_s) < 0.06
                         for i in range(sliders.count())), 30.0, "the timeline's slider")
    for i in range(sliders.count()):
        if abs(float(sliders.nth(i).get_attribute("aria-valuemax") or -1) - duration_s) < 0.06:
            return sliders.nth(i)
    raise AssertionError("no slider with the recording's duration")


def test_scrubbing_the_timeline_changes_the_3d_pose(recorded: RecordedRun, session: ReplaySession, page,  # noqa: ANN001
                                                    artifacts) -> None:  # noqa: ANN001
    page.get_by_text("REPLAY").first.wait_for(timeout=30000)
    duration = recorded.recording.duration_s
    first = recorded.recording.topic(KEYS.state)[0]
    start_seq = recorded_state_at(recorded.recording, (first.log_time_ns - recorded.recording.start_ns) * 1e-9).seq
    wait_for(lambda: shown_seq(session) == start_seq, 30.0, "the station to show the recording's start")
    page.wait_for_timeout(300)  # a few refreshes: the scene has the start's pose
    at_start = scene_pose(session)

    slider = position_slider(page, duration)
    slider.focus()
    slider.press("End")  # the operator drags the handle to the end
    end_seq = recorded_state_at(recorded.recording, duration).seq
    wait_for(lambda: abs(session.player.position_s - duration) < 0.06, 30.0, "the player to seek to the end")
    wait_for(lambda: shown_seq(session) == end_seq, 30.0, "the station to show the recording's end")
    page.wait_for_timeout(300)
    at_end = scene_pose(session)
    moved = [name for name in at_start if not np.allclose(at_start[name], at_end[name], atol=1e-4)]
    assert moved, "scrubbing to the end moved no body of the 3-D view"
    page.screenshot(path=str(artifacts / "replay_scrubbed.png"))

    slider.press("Home")  # and back to the start: the same pose as at first
    wait_for(lambda: shown_seq(session) == start_seq, 30.0, "the station to show the start again")
    page.wait_for_timeout(300)
    again = scene_pose(session)
    assert all(np.allclose(at_start[name], again[name], atol=1e-5) for name in at_start)


def test_play_in_the_page_plays_the_recording(recorded: RecordedRun, session: ReplaySession, page) -> None:  # noqa: ANN001
    assert not session.player.status().playing
    page.get_by_role("button", name="Play").click()
    wait_for(lambda: session.player.status().playing or session.player.finished, 30.0, "the player to play")
    wait_for(lambda: session.player.finished, 60.0, "the replay to reach the end")
    final = recorded.recording.topic(KEYS.state)[-1]
    wait_for(lambda: shown_seq(session) is not None and session.player.position_s >= recorded.recording.duration_s
             - 1e-6, 30.0, "the station at the end")
    assert final.payload  # the last recorded state was there to show
    page.get_by_text("PAUSED").first.wait_for(timeout=30000)  # the page says the replay stopped at its end
