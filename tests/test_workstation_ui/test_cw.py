"""Caution and warning: dead legends, latch until acknowledged, master and audible alarm, history."""

from __future__ import annotations

import pytest

from server.protocol import MemoryBus
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.cw import CautionWarning
from workstation_ui.model.panel_config import load_panel_config
from workstation_ui.model.station import StationModel


@pytest.fixture
def cw() -> CautionWarning:
    return CautionWarning(load_panel_config().annunciators)


def states(cw: CautionWarning) -> dict[str, str]:
    return {k: a.state for k, a in cw.annunciators.items() if a.state != "dead"}


def test_legends_are_dead_until_a_condition_holds(cw: CautionWarning) -> None:
    assert not cw.update([], [], 0.0)
    assert states(cw) == {} and not cw.master_alarm and not cw.audible


def test_a_caution_lights_the_master_alarm_but_only_a_warning_sounds(cw: CautionWarning) -> None:
    cw.update(["joint_near_limit/rms_elbow_pitch"], [], 1.0)
    assert states(cw) == {"joint_near_limit": "alarm"} and cw.master_alarm and not cw.audible
    cw.update(["joint_near_limit/rms_elbow_pitch", "estop"], [], 2.0)
    assert cw.audible
    assert cw.annunciators["joint_near_limit"].sources == ("joint_near_limit/rms_elbow_pitch",)


def test_acknowledge_silences_and_keeps_the_legend_lit_while_the_condition_lasts(cw: CautionWarning) -> None:
    cw.update(["joint_at_limit/fts_left_wrist_pitch"], [], 1.0)
    assert cw.acknowledge(2.0)
    assert states(cw) == {"joint_limit": "active"} and not cw.master_alarm and not cw.audible
    cw.update([], [], 3.0)
    assert states(cw) == {}
    assert not cw.acknowledge(4.0)  # nothing was waiting


def test_a_transient_stays_latched_until_acknowledged(cw: CautionWarning) -> None:
    cw.update(["contact/fts_left_gripper:oru"], [], 1.0)
    cw.update([], [], 1.1)
    assert states(cw) == {"contact": "latched"} and cw.master_alarm
    cw.acknowledge(2.0)
    assert states(cw) == {}


def test_a_new_occurrence_after_acknowledge_alarms_again(cw: CautionWarning) -> None:
    cw.update(["estop"], [], 1.0)
    cw.acknowledge(1.5)
    cw.update([], [], 2.0)
    cw.update(["estop"], [], 3.0)
    assert states(cw) == {"estop": "alarm"} and cw.audible


def test_prefixes_match_whole_ids_not_lookalikes(cw: CautionWarning) -> None:
    cw.update(["estop_test_mode", "joint_at_limitless"], [], 1.0)
    assert states(cw) == {}


def test_history_records_on_off_and_ack_with_times(cw: CautionWarning) -> None:
    cw.update(["joint_near_limit/rms_shoulder_yaw", "estop"], [], 10.0)
    cw.acknowledge(11.0)
    cw.update([], [], 12.0)
    events = [(h.wall_time, h.annunciator, h.event) for h in cw.history]
    assert events == [(10.0, "estop", "on"), (10.0, "joint_near_limit", "on"), (11.0, "estop", "ack"),
                      (11.0, "joint_near_limit", "ack"), (12.0, "estop", "off"), (12.0, "joint_near_limit", "off")]


def test_stale_and_rate_limit_blips_never_trip_the_master_alarm(cw: CautionWarning) -> None:
    """Issue 20's walk-through: 0.1 s blips of TLM STALE, INPUT STALE, CAMERA FEED and RATE LIMIT on a loaded
    machine fired the master alarm again and again. Each must hold 0.5 s before it alarms."""
    blips = (["rate_limit/rms_shoulder_pitch", "input_stale/thc", "camera_feed_lost/fts_head"],
             ["telemetry_stale", "camera_feed_lost"])
    t = 0.0
    for _ in range(20):  # a blip every second, each 0.1 s long (two refreshes of 0.05 s)
        for dt in (0.0, 0.05, 0.1):
            cw.update(*blips, t + dt) if dt < 0.1 else cw.update([], [], t + dt)
        cw.update([], [], t + 0.5)
        t += 1.0
    assert states(cw) == {} and not cw.master_alarm and not cw.history
    assert cw.pending() == {}, "a blip that cleared is forgotten"


def test_a_held_stale_condition_alarms_after_its_minimum_time_and_names_itself(cw: CautionWarning) -> None:
    cw.update([], ["telemetry_stale"], 0.0)
    cw.update([], ["telemetry_stale"], 0.4)
    assert states(cw) == {} and cw.pending() == {"link": ("telemetry_stale",)}
    cw.update([], ["telemetry_stale"], 0.5)
    assert states(cw) == {"link": "alarm"} and cw.master_alarm and cw.audible  # TLM STALE is a warning
    assert cw.master_alarm_reason == "TLM STALE"
    cw.update(["rate_limit/rms_elbow_pitch", "estop"], ["telemetry_stale"], 0.6)
    assert cw.master_alarm_reason == "TLM STALE · E-STOP", "the first to trip first; RATE LIMIT not yet"
    cw.acknowledge(0.7)
    assert cw.master_alarm_reason == "" and states(cw) == {"link": "active", "estop": "active"}


def test_a_taken_condition_clears_only_after_it_has_been_clear_for_a_while(cw: CautionWarning) -> None:
    """Hysteresis: a flapping stale condition stays one event, not an alarm per flap."""
    for t in (0.0, 0.5):
        cw.update([], ["telemetry_stale"], t)
    cw.acknowledge(0.6)
    for t in (0.7, 1.0, 1.4):  # clear for 0.9 s: still held
        cw.update([], [], t)
        assert cw.annunciators["link"].state == "active", t
    cw.update([], ["telemetry_stale"], 1.5)  # back before it let go: no new alarm
    assert cw.annunciators["link"].state == "active" and not cw.master_alarm
    cw.update([], [], 1.6)
    cw.update([], [], 2.6)  # clear for 1 s: let go
    assert states(cw) == {}
    assert [h.event for h in cw.history if h.annunciator == "link"] == ["on", "ack", "off"]


def test_the_station_raises_telemetry_stale_and_camera_feed_lost_itself() -> None:
    clock = Clock()
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock)
    model.apply_state(m.State(seq=1, sim_time=0.0, wall_time=1.0, joints={}, mode={}, estop=False))
    model.update_conditions()
    assert model.cw.annunciators["link"].state == "dead"
    for cam in model.cameras.routed_cameras():
        model.apply_frame(cam, 1, 0.0)
    clock.t += 1.0
    model.update_conditions()
    clock.t += 0.5  # TLM STALE held its minimum time
    model.update_conditions()
    assert model.cw.annunciators["link"].state == "alarm"
    assert model.cw.annunciators["camera"].state == "dead"
    clock.t += 1.0  # 2.5 s without frames on the routed monitors
    model.update_conditions()
    clock.t += 0.5
    model.update_conditions()
    assert model.cw.annunciators["camera"].state == "alarm"
    assert model.cw.master_alarm_reason == "TLM STALE · CAMERA FEED"
    assert model.cw.ack_button() == ("yellow", False)
    model.press(3, 0)  # MAIN page: C&W ACK
    assert not model.cw.master_alarm and model.cw.annunciators["camera"].state == "active"
    assert model.cw.ack_button() == ("gray", True), "nothing to acknowledge: no bright ACK button"
