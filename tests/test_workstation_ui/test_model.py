"""StationModel: telemetry reduction, joint readout, operator actions through a MemoryBus."""

from __future__ import annotations

import math

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel
from workstation_ui.views.panel import limit_bar


def state(seq: int, sim_time: float, estop: bool = False, q: float = 0.0, wall_time: float | None = None) -> m.State:
    return m.State(seq=seq, sim_time=sim_time, wall_time=1000.0 + sim_time if wall_time is None else wall_time,
                   joints={"rms_elbow_pitch": m.JointSample(q, 0.1), "fts_left_gripper": m.JointSample(0.02, 0.0)},
                   mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=estop)


INFO = m.Info(version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(),
              joints=(m.JointInfo("rms_elbow_pitch", "rms", "hinge", -2.0, 0.0, 0.1),
                      m.JointInfo("fts_left_gripper", "fts_left", "slide", 0.0, 0.05, 0.05)))


@pytest.fixture
def served():
    """A MemoryBus whose robot side answers every command at once and records what it got."""
    bus = MemoryBus()
    received: list[tuple[str, dict]] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        received.append((Keys().verb_of(req.key), body))
        ok = Keys().verb_of(req.key) != "joint_target" or body["q"] <= 0.0
        req.reply(codec.dumps({"ok": True} if ok else {"ok": False, "error": "outside its limits"}))

    bus.serve("fts/station/*/cmd/*", serve)
    return bus, received


def test_estop_and_reset_send_commands_stamped_with_the_station(served) -> None:
    bus, received = served
    model = StationModel("afd", BusCommandSink(bus))
    assert model.press_estop().result(1.0).ok
    assert model.press_reset().result(1.0).ok
    off = {"rms_brakes": False, "rms_safing": False, "direct_drive_enable": False, "backup_drive_enable": False,
           "fts_power_safe": False, "clearance_inhibit": False}
    assert received == [("estop", {"station": "afd", "discretes": off}),
                        ("reset", {"station": "afd", "discretes": off})]


def test_a_backup_switch_sends_its_discretes_at_once_and_in_every_later_block(served) -> None:
    bus, received = served
    model = StationModel("afd", BusCommandSink(bus))
    model.backup.set("rms_brakes", True)
    model.backup.set("rms_brakes", True)  # no change: nothing sent
    model.press_estop()
    assert [v for v, _ in received] == ["discretes", "estop"]
    assert all(body["discretes"]["rms_brakes"] is True for _, body in received)
    with pytest.raises(KeyError, match="unknown backup switch"):
        model.backup.set("warp_drive", True)


def test_replies_are_logged_only_when_the_station_loop_polls(served) -> None:
    bus, _ = served
    model = StationModel("afd", BusCommandSink(bus))
    model.arms.set_joint_target("rms_elbow_pitch", 0.5).result(1.0)
    assert not model.log  # the reply arrived on the bus thread; nothing changed yet
    model.poll()
    assert len(model.log) == 1 and not model.log[0].ok and "outside its limits" in model.log[0].text


def test_posted_actions_run_in_poll_order(served) -> None:
    bus, received = served
    model = StationModel("afd", BusCommandSink(bus))
    model.post(model.press_estop)
    model.post(model.press_reset)
    assert received == []
    model.poll()
    assert [v for v, _ in received] == ["estop", "reset"]


def test_a_timeout_becomes_a_refused_reply() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus(), timeout=0.1))
    reply = model.press_estop().result(2.0)
    assert not reply.ok and "nothing serves" in (reply.error or "")


def test_state_reduction_keeps_the_newest_and_tracks_age() -> None:
    clock = Clock()
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock)
    assert model.core.telemetry_age() is None and not model.core.link_ok()
    model.apply_state(state(5, 1.0))
    model.apply_state(state(4, 0.9))  # late duplicate: ignored
    assert model.state is not None and model.state.seq == 5
    clock.t += 0.2
    assert model.core.telemetry_age() == pytest.approx(0.2) and model.core.link_ok()
    clock.t += 1.0
    assert not model.core.link_ok()
    model.apply_state(state(1, 0.0, estop=True, wall_time=2000.0))  # restarted: seq back, stamped later
    assert model.state.seq == 1 and model.core.estop_active


def test_joint_rows_use_display_units_and_travel_fraction() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_state(state(1, 0.0, q=-0.5))
    rows = {r.name: r for r in model.link.joint_rows()}
    assert rows["rms_elbow_pitch"].fraction is None  # no info yet
    model.apply_info(INFO)
    rows = {r.name: r for r in model.link.joint_rows()}
    elbow, grip = rows["rms_elbow_pitch"], rows["fts_left_gripper"]
    assert elbow.unit == "deg" and elbow.q == pytest.approx(math.degrees(-0.5))
    assert elbow.fraction == pytest.approx(0.75)
    assert grip.unit == "mm" and grip.q == pytest.approx(20.0) and grip.fraction == pytest.approx(0.4)


def test_limit_bar_marks_joints_near_their_limits() -> None:
    assert limit_bar(0.5) == "▕····●···▏"
    assert limit_bar(0.0) == "▕◆·······▏"
    assert limit_bar(1.0) == "▕·······◆▏"
    assert limit_bar(None) == "?"


def test_info_is_due_again_after_telemetry_returns_from_a_gap_or_a_restart() -> None:
    clock = Clock()
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock)
    assert model.core.info_due  # none yet
    model.apply_state(state(100, 1.0))
    model.apply_info(INFO)
    for seq in range(101, 110):  # a steady stream, 60 Hz
        clock.t += 1 / 60
        model.apply_state(state(seq, seq / 60))
    assert not model.core.info_due and model.core.telemetry_returns == 0
    # A gap beyond the stale time, then the same robot side (seq ran on): it may have restarted meanwhile.
    clock.t += 2.0
    model.update_conditions()  # the refresh runs on while nothing comes
    clock.t += 0.5  # TLM STALE takes its minimum time (workstation_ui/model/cw.py DEBOUNCE)
    model.update_conditions()
    lost = model.health()
    assert not lost["link_ok"] and lost["cw"]["link"] == "alarm" and not lost["info_due"]  # TLM STALE
    model.apply_state(state(300, 5.0))
    assert model.core.info_due and model.core.telemetry_returns == 1
    for seq in range(301, 304):  # fresh telemetry for the hold-off of its hysteresis
        clock.t += 0.5
        model.apply_state(state(seq, seq / 60))
        model.update_conditions()
    assert model.health()["cw"]["link"] == "latched"  # cleared, until acknowledged
    model.apply_info(INFO)  # the old info served until now
    assert not model.core.info_due and model.core.infos_taken == 2
    # A restart with no visible gap (another station's refresh stamped it late): the seq fell.
    clock.t += 0.1
    model.apply_state(state(3, 0.05, wall_time=5000.0))
    assert model.core.info_due and model.core.telemetry_returns == 2 and model.info is INFO
    health = model.health()
    assert health["info_due"] and health["state_seq"] == 3 and health["link_ok"] and health["infos_taken"] == 2
