"""The fly-to PREVIEW (issue 16 item 5): the RMS's fly-to to the placed target played on the station's model
before it is flown, checking clearance along the whole motion. First the model's logic, pure (PREVIEW next to
FLY TO on POS CTL, what the status line says, FLY TO refused at the station after a refused preview or while
one plays, the preview dropped when the target moves); then real previews on a local robot side seeded from its
telemetry: one that passes with its closest approach outside the rule's stop distance, and two that drive the FTS
into the worksite and are refused naming the pair."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Sequence
from concurrent.futures import Future
from typing import Any

import numpy as np
import pytest
import viser
from viser._gui_handles import GuiEvent

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus
from server.protocol import messages as m
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_procedures.harness import ProcedureRobot
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.app import Station, StationSettings
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.procedures import ReviewStatus
from workstation_ui.model.station import StationModel
from workstation_ui.review import FLY_TO_PREVIEW, ProcedureReview, fly_to_procedure

EE = (-8.0, 0.0, 0.55, 0.7071, 0.0, -0.7071, 0.0)
TARGET = (-8.7, 0.0, 0.15)
DOWN = EE[3:]


class Sink:
    """Answers every command at once and records it."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[m.Reply]:
        self.sent.append((verb, dict(body)))
        future: Future[m.Reply] = Future()
        future.set_result(m.Reply(ok=True))
        return future


class FakePreviewer:
    def __init__(self) -> None:
        self.started: list[tuple[int, tuple[float, ...], tuple[float, ...], m.State]] = []
        self.cancels = 0

    def preview_fly_to(self, review_id: int, position: Sequence[float], wxyz: Sequence[float],
                       state: m.State) -> None:
        self.started.append((review_id, tuple(position), tuple(wxyz), state))

    def cancel(self) -> None:
        self.cancels += 1


@pytest.fixture
def station():
    sink, previewer = Sink(), FakePreviewer()
    model = StationModel("afd", sink, clock=Clock(), previewer=previewer)
    model.page = "POS CTL"
    return model, sink, previewer


def telemetry(model: StationModel, rms: str = "auto_sequence", elbow: float = 0.0,
              fly_to: m.FlyToState | None = None) -> m.State:
    seq = model.state.seq + 1 if model.state else 1
    state = m.State(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq,
                    joints={"rms_elbow_pitch": m.JointSample(elbow, 0.0)},
                    mode={"fts_left": "hold", "fts_right": "hold", "rms": rms}, estop=False,
                    poses={"rms_end_effector": EE}, fly_to=fly_to)
    model.apply_state(state)
    return state


def face(model: StationModel, *legend: str) -> tuple[int, int, str]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend == legend:
                return r, c, faces[r][c].state
    raise AssertionError(f"no switch {legend} on page {model.page}")


def finish(model: StationModel, previewer: FakePreviewer, **result: Any) -> None:
    """The preview thread's report of the latest preview: running, then ``result``."""
    review_id = previewer.started[-1][0]
    model.rms.apply_preview(ReviewStatus(review_id, FLY_TO_PREVIEW, "running", steps=1))
    model.rms.apply_preview(ReviewStatus(review_id, FLY_TO_PREVIEW, steps=1, **result))


PASSED = dict(state="done", message="review complete: 1 steps, 12.6 s", min_clearance_m=0.234,
              min_clearance_pair=("fts_body", "stow_slot"), min_clearance_stop_m=0.1)
REFUSED = dict(state="failed", min_clearance_m=0.099, min_clearance_pair=("fts_right", "worksite"),
               refused="fts_right came 0.099 m from worksite, inside rule payload_worksite's 0.10 m stop distance",
               message="review refused: fts_right came 0.099 m from worksite, inside rule payload_worksite's 0.10 m "
                       "stop distance, at step 1 (Fly to the placed target)")


# --- the model ----------------------------------------------------------------------------------------------


def test_preview_sits_next_to_fly_to_and_plays_the_placed_target_from_the_robot_as_it_is(station) -> None:
    model, sink, previewer = station
    fly, preview = face(model, "FLY TO"), face(model, "PREVIEW")
    assert (preview[0], preview[1]) == (fly[0], fly[1] + 1) and preview[2] == "disabled"  # no telemetry yet
    telemetry(model, rms="hold")
    assert face(model, "PREVIEW")[2] == "disabled" and model.rms.fly_to_status() is None
    state = telemetry(model)
    model.rms.set_fly_target(TARGET, DOWN)
    assert model.press(*face(model, "PREVIEW")[:2]) is None
    review_id, position, wxyz, seeded = previewer.started[-1]
    assert position == TARGET and seeded is state
    assert wxyz == pytest.approx(model.rms.fly_target.wxyz)
    assert face(model, "PREVIEW")[2] == "latched" and sink.sent == []  # local: nothing goes to the robot
    assert model.rms.fly_to_status() == "target placed · PREVIEW: playing on the station's model"
    # FLY TO waits for the preview the operator asked for.
    assert model.rms.fly_to_send() is None and sink.sent == []
    assert "still playing" in model.log[-1].text and not model.log[-1].ok
    finish(model, previewer, **PASSED)
    assert model.rms.fly_to_status() == "target placed · PREVIEW: closest 0.23 m FTS BODY - STOW SLOT (stop 0.10 m)"
    assert model.log[-1].text.startswith("PREVIEW: closest 0.23 m") and model.log[-1].ok
    assert face(model, "PREVIEW")[2] == "lit" and model.rms.preview_phantom_wanted()
    model.press(*face(model, "FLY TO")[:2])
    assert sink.sent[-1][0] == "fly_to" and sink.sent[-1][1]["position"] == list(TARGET)
    # Used once: the flight it previewed is under way, so the phantom and the text go.
    assert model.rms.preview is None and not model.rms.preview_phantom_wanted()
    telemetry(model, fly_to=m.FlyToState(TARGET, DOWN, "flying"))
    assert model.rms.fly_to_status() == "flying"


def test_a_refused_preview_refuses_fly_to_at_the_station_until_the_target_moves(station) -> None:
    model, sink, previewer = station
    telemetry(model)
    model.rms.set_fly_target(TARGET, DOWN)
    model.rms.preview_start()
    finish(model, previewer, **REFUSED)
    status = model.rms.fly_to_status()
    assert status == ("target placed · PREVIEW REFUSED: fts_right came 0.099 m from worksite, inside rule "
                      "payload_worksite's 0.10 m stop distance")
    assert face(model, "PREVIEW")[2] == "unlit" and face(model, "FLY TO")[2] == "unlit"  # pressable: it says why
    logged = len(model.log)
    model.press(*face(model, "FLY TO")[:2])
    assert sink.sent == []
    assert len(model.log) == logged + 1 and not model.log[-1].ok
    assert model.log[-1].text == ("FLY_TO: not sent: PREVIEW REFUSED: fts_right came 0.099 m from worksite, inside "
                                  "rule payload_worksite's 0.10 m stop distance")
    model.rms.set_fly_target(TARGET, DOWN)  # the same pose again (a drag's end event) keeps it
    assert model.rms.preview is not None
    model.rms.set_fly_target((-8.7, 0.0, 0.35), DOWN)
    assert model.rms.preview is None and model.rms.fly_to_status() == "target placed"
    assert model.rms.fly_to_send() is not None and sink.sent[-1][1]["position"] == [-8.7, 0.0, 0.35]


def test_without_a_preview_fly_to_is_sent_as_before(station) -> None:
    model, sink, previewer = station
    telemetry(model)
    model.rms.set_fly_target(TARGET, DOWN)
    assert model.rms.fly_to_send() is not None and sink.sent[-1][0] == "fly_to" and previewer.started == []
    noprev = StationModel("afd", Sink(), clock=Clock())
    noprev.page = "POS CTL"
    telemetry(noprev)
    assert face(noprev, "PREVIEW")[2] == "disabled" and face(noprev, "FLY TO")[2] == "unlit"
    noprev.rms.preview_start()
    assert noprev.log[-1].text == "PREVIEW: not started: no preview on this station"


def test_moving_the_target_or_leaving_auto_sequence_cancels_a_playing_preview(station) -> None:
    model, _, previewer = station
    telemetry(model)
    model.rms.set_fly_target(TARGET, DOWN)
    model.rms.preview_start()
    first = previewer.started[-1][0]
    model.rms.set_fly_target((-8.6, 0.0, 0.15), DOWN)
    assert previewer.cancels == 1 and model.rms.preview is None
    model.rms.apply_preview(ReviewStatus(first, FLY_TO_PREVIEW, "done", steps=1))  # too late: not this target's
    assert model.rms.preview is None
    model.rms.preview_start()
    model.rms.preview_start()  # a second press replaces the first; the first one's report is ignored
    assert previewer.started[-1][0] == previewer.started[-2][0] + 1
    model.rms.apply_preview(ReviewStatus(previewer.started[-2][0], FLY_TO_PREVIEW, **REFUSED))
    assert model.rms.preview.busy and model.rms.fly_to_blocked().startswith("the PREVIEW of this target")
    telemetry(model, rms="hold")
    assert previewer.cancels == 2 and model.rms.preview is None and model.rms.fly_to_status() is None


def test_a_refusal_from_a_robot_that_has_since_moved_is_stale(station) -> None:
    model, sink, previewer = station
    telemetry(model)
    model.rms.set_fly_target(TARGET, DOWN)
    model.rms.preview_start()
    finish(model, previewer, **REFUSED)
    assert model.rms.fly_to_blocked() is not None
    telemetry(model, elbow=0.1)  # another station flew it meanwhile
    assert "(stale: rms_elbow_pitch moved 5.7 deg; PREVIEW again)" in model.rms.fly_to_status()
    assert model.rms.fly_to_blocked() is None and model.rms.fly_to_send() is not None and sink.sent
    # A preview that failed otherwise (the RMS cannot get there) says so and does not hold FLY TO back.
    model.rms.preview_start()
    finish(model, previewer, state="failed",
           message="review failed at step 1 of 1: Fly to the placed target: the RMS cannot get there (stalled)")
    assert model.rms.preview_text() == "PREVIEW FAILED: Fly to the placed target: the RMS cannot get there (stalled)"
    assert model.rms.fly_to_blocked() is None


def test_a_target_the_previewer_refuses_starts_nothing_and_says_why(station) -> None:
    model, _, previewer = station
    telemetry(model)

    def refuse(*args: Any) -> None:
        raise ValueError("fly-to preview: position must be 3 finite numbers, got [1e400, 0, 0]")

    previewer.preview_fly_to = refuse  # type: ignore[method-assign]
    model.rms.preview_start()
    assert model.rms.preview is None and model.rms.fly_to_blocked() is None
    assert model.log[-1].text == ("PREVIEW: not started: fly-to preview: position must be 3 finite numbers, got "
                                  "[1e400, 0, 0]") and not model.log[-1].ok


def test_the_preview_procedure_is_the_runners_fly_to_step_and_bad_targets_are_refused() -> None:
    proc = fly_to_procedure(TARGET, DOWN, "auto_sequence")
    assert [s.verb for _, s in proc.steps] == ["fly_to"]
    assert proc.steps[0][1].args == {"position": list(TARGET), "quat": list(DOWN)}
    assert [s.verb for _, s in fly_to_procedure(TARGET, DOWN, "hold").steps] == ["mode", "fly_to"]
    with pytest.raises(ValueError, match="position must be 3 finite numbers"):
        fly_to_procedure((0.0, float("nan"), 0.0), DOWN, None)
    with pytest.raises(ValueError, match="quat must be 4 finite numbers"):
        fly_to_procedure(TARGET, (0.0, 0.0, 0.0, 0.0), None)


# --- real previews on a local robot side ------------------------------------------------------------------


@pytest.fixture
def robot(world):
    r = ProcedureRobot(world)
    r.send("mode", {"arm": "rms", "mode": "auto_sequence"})
    for _ in range(5):
        r.step(0.02)
    assert r.state.mode["rms"] == "auto_sequence"
    yield r
    r.close()


@pytest.fixture
def previewer():
    rev = ProcedureReview(speed=20.0, name="preview")
    yield rev
    rev.close()


def play(model: StationModel, previewer: ProcedureReview, timeout: float = 20.0) -> ReviewStatus:
    """PREVIEW pressed on the model, the refresh's apply_preview until the preview thread is done."""
    model.press(*face(model, "PREVIEW")[:2])
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        model.rms.apply_preview(previewer.status())
        if model.rms.preview is not None and not model.rms.preview.busy:
            return model.rms.preview
        time.sleep(0.02)
    raise AssertionError(f"preview still {previewer.status()} after {timeout} s")


def seeded_model(robot: ProcedureRobot, previewer: ProcedureReview) -> tuple[StationModel, Sink]:
    sink = Sink()
    model = StationModel("afd", sink, previewer=previewer)
    model.page = "POS CTL"
    model.apply_state(robot.state)
    return model, sink


def test_a_fly_to_to_the_worksite_previews_clear_of_every_stop_distance(robot, previewer) -> None:
    model, sink = seeded_model(robot, previewer)
    ee = robot.state.poses["rms_end_effector"]
    model.rms.set_fly_target(TARGET, ee[3:])  # rms_to_worksite's fly-to
    status = play(model, previewer)
    assert status.state == "done", status.message
    assert status.min_clearance_m is not None and status.min_clearance_stop_m is not None
    assert status.min_clearance_m > status.min_clearance_stop_m
    assert status.refused == "" and status.sim_s > 5.0  # the whole motion, not its first instant
    text = model.rms.preview_text()
    assert text is not None and text.startswith(f"PREVIEW: closest {status.min_clearance_m:.2f} m ")
    serial, q, _ = previewer.pose()
    assert serial > 3 and abs(q["rms_shoulder_pitch"] - robot.state.joints["rms_shoulder_pitch"].q) > 0.01
    assert robot.state.fly_to is None, "the preview moved the station's model, not the robot"
    model.press(*face(model, "FLY TO")[:2])
    assert sink.sent[-1][0] == "fly_to"
    print(f"{text}; {status.sim_s:.1f} s previewed in {status.wall_s:.2f} s")


@pytest.mark.parametrize(("position", "parts", "obj", "rule"), [
    # 0.3 m below receptacle_target: the FTS body or the RMS wrist carrying it is the first to reach the ORU
    ((-10.0, 0.3, -0.879), ("fts_body", "rms_wrist"), "oru", "payload_worksite"),
    ((-8.0, 0.0, -0.5), ("fts_right",), "worksite", "payload_worksite"),  # down to z = -0.5 over the worksite
])
def test_a_fly_to_into_the_worksite_previews_refused_naming_the_pair(robot, previewer, position, parts, obj,
                                                                    rule) -> None:
    model, sink = seeded_model(robot, previewer)
    model.rms.set_fly_target(position, robot.state.poses["rms_end_effector"][3:])
    status = play(model, previewer)
    assert status.state == "failed" and status.refused, status.message
    assert any(p in status.refused for p in parts) and f"from {obj}" in status.refused, status.refused
    assert f"rule {rule}" in status.refused or "blocked" in status.refused, status.refused
    assert model.rms.preview_text() == f"PREVIEW REFUSED: {status.refused}"
    model.press(*face(model, "FLY TO")[:2])
    assert sink.sent == [] and model.log[-1].text == f"FLY_TO: not sent: PREVIEW REFUSED: {status.refused}"
    print(f"{model.rms.preview_text()}; {status.sim_s:.1f} s previewed in {status.wall_s:.2f} s")


# --- a whole station ----------------------------------------------------------------------------------------


@pytest.fixture
def rig(world):
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    station = Station(bus, StationSettings(station_id="afd", port=free_port(), review_speed=8.0))
    cycle(node, station, n=1)
    yield bus, node, station
    station.stop()
    node.close()


def test_a_station_previews_on_the_green_phantom_then_flies_what_it_previewed(rig) -> None:
    bus, node, station = rig
    model = station.model

    def cmd(verb: str, body: dict) -> dict:
        future = bus.request_async(f"fts/station/afd/cmd/{verb}", json.dumps(body).encode(), timeout=2.0)
        cycle(node, station, n=3)
        return json.loads(future.result(1.0))

    assert cmd("mode", {"arm": "rms", "mode": "auto_sequence"})["ok"]
    assert not station.panel.preview.disabled
    target = station.fly_to.handle
    target.position = TARGET
    for cb in target._impl_aux.update_cb:  # the operator's drag, as viser runs it
        asyncio.run(cb(viser.TransformControlsEvent(client=None, client_id=None, target=target, phase="end")))
    cycle(node, station, n=1)
    assert model.rms.fly_target.position == pytest.approx(TARGET)
    phantom = station.review_phantom
    assert phantom is not None and not phantom.visible
    assert cmd("pdp_press", {"station": "afd", "row": 0, "col": 2})["page"] == "POS CTL"  # MAIN: POS CTL
    row, col, _ = face(model, "PREVIEW")
    assert cmd("pdp_press", {"station": "afd", "row": row, "col": col})["ok"]
    start = {name: np.array(h.position) for name, h in phantom.handles.items()}
    deadline = time.monotonic() + 20.0
    while (model.rms.preview is None or model.rms.preview.busy) and time.monotonic() < deadline:
        cycle(node, station, n=1)
        time.sleep(0.005)  # the preview thread gets the GIL
    status = model.rms.preview
    assert status is not None and status.state == "done", status
    cycle(node, station, n=2)
    assert phantom.visible, "the green phantom shows the previewed motion"
    moved = max(float(np.linalg.norm(np.array(h.position) - start[n])) for n, h in phantom.handles.items())
    assert moved > 0.3, "it flew the RMS down to the target"
    assert "PREVIEW: closest" in station.panel.status.content
    assert np.linalg.norm(np.array(model.state.poses["rms_end_effector"][:3]) - TARGET) > 0.3, "the robot waited"
    for cb in station.panel.fly_to._impl.update_cb:  # the FLY TO button
        cb(GuiEvent(client=None, client_id=None, target=station.panel.fly_to))
    cycle(node, station, n=3)
    assert model.state.fly_to is not None and model.state.fly_to.position == pytest.approx(TARGET)
    assert not phantom.visible, "the phantom hides once the flight it previewed is under way"
