"""The station's voice feature on a manual clock: a sentence sends what the PDP key sends, through the station's
own path (its id, its discretes), a motion waits for "execute", station functions run in the station's features,
and the ``say`` verb answers as the command line does."""

from __future__ import annotations

import json
from concurrent.futures import Future
from typing import Any

from server.protocol import messages as m
from tests.test_voice.helpers import info, state
from workstation_ui.model.station import StationModel


class Sink:
    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[m.Reply]:
        self.sent.append((verb, body))
        f: Future[m.Reply] = Future()
        f.set_result(m.Reply(ok=False, error="station ssf does not hold command authority; afd does")
                     if verb == "light" else m.Reply(ok=True))
        return f


def station() -> tuple[StationModel, Sink, list[float]]:
    now = [100.0]
    sink = Sink()
    model = StationModel("afd", sink, clock=lambda: now[0], wall_clock=lambda: now[0])
    model.apply_info(info())
    model.apply_state(state(wall_time=now[0]), received_at=now[0], received_wall=now[0])
    sink.sent.clear()  # the procedure listing asked for on info
    return model, sink, now


def cycle(model: StationModel) -> None:
    model.poll()
    model.tick()


def test_a_sentence_sends_what_the_key_sends_through_the_stations_path() -> None:
    model, sink, now = station()
    model.core.discretes["rms_brakes"] = True  # the backup switches' flags ride along (seed WH-28)
    run = model.voice.hear("freeze left")
    cycle(model)
    assert [(v, {k: b[k] for k in ("arm", "mode", "station")}) for v, b in sink.sent] == [
        ("mode", {"arm": "fts_left", "mode": "hold", "station": "afd"})]
    assert sink.sent[0][1]["discretes"]["rms_brakes"] is True
    assert run.state == "done" and run.replies[-1].spoken == "freeze acknowledged"
    assert any("VOICE: freeze left arm: freeze acknowledged" in e.text for e in model.log)
    assert model.voice.to_speak[-1][1] == "freeze acknowledged"


def test_a_motion_waits_for_execute_then_runs() -> None:
    model, sink, now = station()
    echo = model.voice.hear("close right hand")
    assert echo.state == "echo" and sink.sent == []
    assert model.voice.pending_text() == "close right hand: say execute (10 s)"
    now[0] += 3.0
    run = model.voice.hear("execute")
    cycle(model)
    assert [v for v, _ in sink.sent] == ["joint_target"] and sink.sent[0][1]["q"] == 0.0
    assert run.state == "done" and run.meaning == "close right hand"
    assert [s.spoken for s in run.replies] == ["closing hand"]
    cycle(model)
    assert echo.state == "done"


def test_the_wait_times_out_and_stop_acts_at_once() -> None:
    model, sink, now = station()
    model.voice.hear("flex left elbow 5 degrees")
    now[0] += 10.0
    cycle(model)
    assert model.voice.confirmation.pending is None and sink.sent == []
    assert model.voice.to_speak[-1][1] == "command cancelled"
    model.voice.hear("close hand")
    stop = model.voice.hear("all stop")
    assert [v for v, _ in sink.sent] == ["estop"] and model.voice.confirmation.pending is None
    model.apply_state(state(estop=True, seq=2, wall_time=now[0]), received_at=now[0], received_wall=now[0])
    cycle(model)
    assert stop.state == "done" and stop.replies[-1].spoken == "all stop"  # its own E-STOP does not cancel it


def test_station_functions_run_in_the_stations_features() -> None:
    model, sink, now = station()
    model.voice.hear("camera two bay aft port")
    assert model.cameras.monitors["secondary_1"] == "bay_aft_port" and sink.sent == []
    model.voice.hear("select procedure camera survey")
    assert model.procedures.selected == "camera_survey"
    run = model.voice.hear("run procedure oru changeout")
    execute = model.voice.hear("execute")
    cycle(model)
    assert sink.sent == [] and execute.state == "failed"  # the PROC page's rule: review first
    assert "say 'review procedure' first" in execute.replies[-1].text
    assert run.state == "done"


def test_a_refusal_from_the_robot_side_is_said_in_the_seeds_style() -> None:
    model, sink, now = station()
    run = model.voice.hear("lights worksite bright")
    cycle(model)
    assert run.state == "failed" and run.replies[-1].spoken == "command refused: no authority"


def test_the_say_verb_answers_as_the_command_line_does() -> None:
    model, sink, now = station()
    key = "fts/station/afd/cmd/say"
    echo = model.voice.reply(key, json.dumps({"text": "flex right elbow 10 degrees"}).encode())
    assert echo["ok"] and echo["state"] == "echo" and echo["pending"].startswith("flex right elbow 10 degrees")
    go = model.voice.reply(key, b'{"text": "execute"}')
    assert go["ok"] and go["state"] in ("running", "done")
    cycle(model)
    later = model.voice.reply(key, json.dumps({"run": go["run"]}).encode())
    assert later["finished"] and later["replies"][-1].endswith("moving")
    refused = model.voice.reply(key, b'{"text": "flex the banana"}')
    assert not refused["ok"] and "'the' is not a word" in refused["error"]
    assert not model.voice.reply(key, b'{"text": "stop", "station": "ssf"}')["ok"]
    assert not model.voice.reply(key, b'{}')["ok"]
    assert [v for v, _ in sink.sent] == ["joint_target"]


def test_preview_shows_the_meaning_before_it_is_sent() -> None:
    model, sink, now = station()
    assert model.voice.preview("flex right elbow 10 degrees") == "flex right elbow 10 degrees (waits for execute)"
    assert model.voice.preview("camera two").startswith("next: ")
    assert model.voice.preview("dance").startswith("refused: 'dance' is not a word")
    assert sink.sent == []


def test_every_reply_is_also_put_on_the_command_log_for_the_other_stations() -> None:
    now = [100.0]
    sink, put = Sink(), []
    model = StationModel("afd", sink, clock=lambda: now[0], wall_clock=lambda: now[0], publish_log=put.append)
    model.apply_info(info())
    model.apply_state(state(wall_time=now[0], sim_time=7.5), received_at=now[0], received_wall=now[0])
    model.voice.hear("freeze left")
    cycle(model)  # its reply comes with the robot side's
    model.voice.hear("flex the banana")
    assert [(e.verb, e.station, e.ok, e.args["heard"], e.args["reply"]) for e in put] == [
        ("voice", "afd", True, "freeze left", "freeze left arm: freeze acknowledged"),
        ("voice", "afd", False, "flex the banana", put[1].args["reply"])]
    assert put[1].error == put[1].args["reply"] and "'the' is not a word" in put[1].error
    assert [e.seq for e in put] == [1, 2] and put[0].sim_time == 7.5 and put[0].wall_time == 100.0
    assert put[0].args["spoken"] == "freeze acknowledged"
    # A cooperative station shows it as a voice line, from afd; afd itself has it from its own note already.
    other = StationModel("ssf", Sink(), clock=lambda: now[0], wall_clock=lambda: now[0])
    other.apply_command_log(put[0])
    assert other.log[0].text == 'VOICE "freeze left": freeze left arm: freeze acknowledged'
    assert other.log[0].origin == "afd"
    lines = len(model.log)
    model.apply_command_log(put[0])
    assert len(model.log) == lines


def test_a_failing_command_log_port_leaves_the_reply_in_the_station() -> None:
    def broken(entry: m.CommandLogEntry) -> None:
        raise RuntimeError("bus closed")

    model = StationModel("afd", Sink(), publish_log=broken)
    model.apply_info(info())
    model.apply_state(state())
    run = model.voice.hear("freeze left")
    cycle(model)
    assert run.replies and any("VOICE: " in e.text for e in model.log)
