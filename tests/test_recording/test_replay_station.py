"""``fts-workstation replay``: the real Station app on a player (fts_workstation/replay.py), headless: the
timeline shows, a seek changes the 3-D pose to the recorded one, the monitors are routed as the recorded
station's were, a station id that collides is refused, a bad file is one line and exit 2."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fts_workstation.replay import ReplaySession, start_replay
from server.protocol import codec
from server.protocol import messages as msg
from tests.conftest import free_port
from tests.test_integration.procs import wait_for
from tests.test_recording.test_player import KEYS, MONITORS, RecordedRun, record_run, recorded_state_at

RECORDED_SHOWN_S = 20.0
"""How long a test waits for the station's refresh to show something (a bound, not a measured time)."""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    return record_run(tmp_path_factory.mktemp("replay-station") / "run.mcap")


@pytest.fixture(scope="module")
def session(recorded: RecordedRun) -> Iterator[ReplaySession]:
    session = start_replay(recorded.recording, port=free_port(), paused=True)
    try:
        yield session
    finally:
        session.stop()


def wait_until(predicate, what: str) -> None:  # noqa: ANN001
    wait_for(predicate, RECORDED_SHOWN_S, what)


def seek(session: ReplaySession, t: float) -> dict:
    reply = json.loads(session.bus.request(KEYS.station_cmd("replay", "replay"),
                                           codec.dumps({"action": "seek", "t": t}), timeout=2.0))
    assert reply["ok"], reply
    return reply


def scene_pose(session: ReplaySession) -> dict[str, np.ndarray]:
    handles = session.station.scene.handles
    return {name: np.concatenate([np.asarray(h.position), np.asarray(h.wxyz)]) for name, h in handles.items()}


def shown_seq(session: ReplaySession) -> int | None:
    state = session.station.model.state
    return state.seq if state is not None else None


def test_a_seek_shows_the_recorded_pose(recorded: RecordedRun, session: ReplaySession) -> None:
    poses = []
    for t in (0.5, recorded.estop_s + 0.2, 0.5):
        want = recorded_state_at(recorded.recording, t).seq
        seek(session, t)
        wait_until(lambda want=want: shown_seq(session) == want, f"the station to show the state at {t} s")
        time.sleep(0.2)  # a few refreshes, so the scene has the state's pose
        poses.append(scene_pose(session))
    early, late, again = poses
    moved = [name for name in early if not np.allclose(early[name], late[name], atol=1e-4)]
    assert moved, "no body of the 3-D view moved between the two moments"
    # The same moment, the same pose.
    differ = {name: float(np.abs(early[name] - again[name]).max()) for name in early
              if not np.allclose(early[name], again[name], atol=1e-5)}
    assert not differ, differ


def test_the_timeline_shows_with_the_events(recorded: RecordedRun, session: ReplaySession) -> None:
    view = session.station.replay_view
    wait_until(lambda: view.folder.visible, "the timeline to show")
    wait_until(lambda: "REPLAY" in view.title.content, "the timeline's title")
    assert "run.mcap" in view.title.content and "PAUSED" in view.title.content
    assert view.slider.max == pytest.approx(recorded.recording.duration_s)
    assert any("EMERGENCY STOP" in option for option in view.events.options)
    assert any("oru_changeout 2/3" in option for option in view.events.options)


def test_the_monitors_are_routed_as_the_recorded_station_did(session: ReplaySession) -> None:
    model = session.station.model
    wait_until(lambda: model.cameras.monitors == MONITORS, "the monitors to follow station afd")
    assert model.replay.follow == "afd"


def test_the_timeline_plays_and_pauses(recorded: RecordedRun, session: ReplaySession) -> None:
    seek(session, 0.0)
    player = session.player
    reply = json.loads(session.bus.request(KEYS.station_cmd("replay", "replay"),
                                           codec.dumps({"action": "play", "speed": 8}), timeout=2.0))
    assert reply["playing"] is True
    assert player.wait(timeout=RECORDED_SHOWN_S)
    final = codec.decode(msg.State, recorded.recording.topic(KEYS.state)[-1].payload)
    wait_until(lambda: shown_seq(session) == final.seq, "the station to show the last state")


def test_a_recorded_station_id_is_refused(recorded: RecordedRun) -> None:
    with pytest.raises(ValueError, match="--station-id afd: the recording has that station's panel"):
        start_replay(recorded.recording, port=free_port(), station_id="afd")
    with pytest.raises(ValueError, match="--follow-station ssf"):
        start_replay(recorded.recording, port=free_port(), follow_station="ssf")


def test_fts_workstation_replay_refuses_a_bad_file(tmp_path: Path) -> None:
    from tests.test_integration.procs import run_cli

    done = run_cli(["fts_workstation", "replay", str(tmp_path / "missing.mcap")])
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"fts-workstation replay: {tmp_path / 'missing.mcap'}: no such file"]


def test_the_station_logs_no_refusals_by_itself(session: ReplaySession) -> None:
    """The station's own requests (its info; the procedure listing, answered from the recording, see
    test_player) are answered: the operator's log holds no read-only refusal that the operator did not cause."""
    model = session.station.model
    wait_until(lambda: model.info is not None, "the station to have the recording's info")
    time.sleep(0.5)  # some refreshes more, for anything the station would send by itself
    assert [e.text for e in model.log if not e.ok and "read-only" in e.text] == []
