"""SimNode over a MemoryBus: one reply per command, bad input refused, telemetry rate and seq."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.test_server.conftest import send


@pytest.fixture
def node(world):
    world.reset()
    bus = MemoryBus()
    states: list[m.State] = []
    bus.subscribe("fts/state", lambda s: states.append(codec.decode(m.State, s.payload)))
    n = SimNode(SimLoop(world), bus, Keys(), state_rate_hz=60.0, clock=lambda: 1.7e9)
    n.states = states  # type: ignore[attr-defined]
    yield n
    n.close()


def test_joint_target_is_applied_in_the_next_tick(node: SimNode) -> None:
    j = node.loop.world.joint("rms_wrist_roll")
    reply = send(node, "joint_target", {"joint": j.name, "q": 0.25, "station": "afd"})
    assert reply == {"ok": True, "joint": j.name, "q": 0.25}
    assert node.loop.servos.target[node.loop.world.joint_index[j.name]] == 0.25


@pytest.mark.parametrize(
    ("verb", "payload", "fragment"),
    [
        ("joint_target", b"{not json", "malformed JSON"),
        ("joint_target", {"joint": "rms_knee", "q": 0.0}, "unknown joint 'rms_knee'"),
        ("joint_target", b'{"joint": "rms_wrist_roll", "q": NaN}', "non-finite"),
        ("joint_target", {"joint": "rms_wrist_roll", "q": 99.0}, "outside its limits"),
        ("joint_target", {"joint": "rms_wrist_roll"}, "missing field 'q'"),
        ("joint_target", [1, 2], "must be a JSON object"),
        ("estop", {"force": True}, "unknown field 'force'"),
        ("teleport", {}, "unknown verb 'teleport'"),
    ],
)
def test_bad_commands_get_one_error_reply_and_the_sim_carries_on(node: SimNode, verb: str, payload: object,
                                                                 fragment: str) -> None:
    targets = node.loop.servos.target.copy()
    seq = node.seq
    reply = send(node, verb, payload)
    assert reply["ok"] is False and fragment in reply["error"]
    assert (node.loop.servos.target == targets).all() and not node.loop.estop
    node.step(0.05)
    assert node.seq > seq and sum(node.rejected.values()) == 1


def test_estop_then_motion_is_refused_then_reset_clears(node: SimNode) -> None:
    assert send(node, "estop", {"station": "ssf"}) == {"ok": True, "estop": True}
    node.step(0.05)
    assert node.states[-1].estop and node.states[-1].cw[0].id == "estop"
    reply = send(node, "joint_target", {"joint": "rms_wrist_roll", "q": 0.1})
    assert not reply["ok"] and "emergency stop" in reply["error"]
    assert send(node, "reset", {})["ok"]
    node.step(0.05)
    assert not node.states[-1].estop


def test_state_is_published_at_60_hz_with_every_v1_field(node: SimNode) -> None:
    for _ in range(100):
        node.step(0.01)
    assert 59 <= len(node.states) <= 61
    seqs = [s.seq for s in node.states]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    last = node.states[-1]
    assert set(last.mode) == {"fts_left", "fts_right", "rms"}
    assert {"rms_shoulder_yaw", "fts_right_wrist_yaw", "fts_head_tilt"} <= set(last.joints)
    assert last.wall_time == 1.7e9 and last.authority is None


def test_the_fast_state_encoder_matches_the_state_dataclass(node: SimNode) -> None:
    from server.bridge.mapping import state_message, state_payload

    node.loop.emergency_stop()  # so cw is not empty
    snap = node.loop.snapshot()
    fast = codec.decode(m.State, state_payload(snap, 42, "afd", clock=lambda: 5.0))
    assert fast == state_message(snap, 42, "afd", wall_time=5.0)
    assert fast.cw and fast.joints


@pytest.mark.parametrize("part", ["q", "qd", "poses", "lights", "link"])
def test_the_state_encoder_refuses_a_non_finite_number_anywhere(node: SimNode, part: str) -> None:
    import dataclasses

    from server.bridge.mapping import state_payload
    from server.protocol import ProtocolError

    snap = node.loop.snapshot()
    link = None
    if part in ("q", "qd"):
        bad = getattr(snap, part).copy()
        bad[3] = np.nan
        snap = dataclasses.replace(snap, **{part: bad})
    elif part == "poses":
        snap = dataclasses.replace(snap, poses={**snap.poses, "fts_body": (0.0, np.inf, 0, 1, 0, 0, 0)})
    elif part == "lights":
        snap = dataclasses.replace(snap, light_levels={**snap.light_levels, "bay_flood_fwd_port": np.nan})
    else:
        link = {"delay_up_s": np.inf, "delay_down_s": 0.0, "jitter_s": 0.0, "loss": 0.0, "video_bps": 0.0}
    with pytest.raises(ProtocolError, match="non-finite"):
        state_payload(snap, 1, None, link=link)


def test_info_describes_joints_cameras_and_verbs(node: SimNode) -> None:
    info = codec.decode(m.Info, node.bus.request("fts/info", b""))
    assert info.contract == 2
    assert set(info.verbs) == {"estop", "reset", "joint_target", "camera_ptz", "light", "discretes", "mode",
                               "video_request", "hand_controller", "fly_to", "authority", "link", "move_tool",
                               "grasp", "release", "input_source", "shaping", "tare", "comply"}
    assert set(info.force_sensors) == {"fts_left", "fts_right", "rms"} and info.feedback_rate_hz == 100.0
    assert info.force_sensors["fts_left"].frame == "fts_left_tool"
    assert info.cartesian["rms"].loaded_linear < info.cartesian["rms"].max_linear
    assert len(info.cameras) == 10 and "rms_wrist" in info.cameras
    limits = {j.name: (j.lower, j.upper) for j in info.joints}
    assert limits["rms_elbow_pitch"][0] < limits["rms_elbow_pitch"][1]
    assert info.physics_dt == pytest.approx(0.002)


def test_info_carries_the_scenes_regions_and_they_round_trip_through_the_codec(node: SimNode) -> None:
    payload = node.bus.request("fts/info", b"")
    info = codec.decode(m.Info, payload)
    specs = node.loop.world.regions
    assert specs and len(info.regions) == len(specs)
    for region, spec in zip(info.regions, specs, strict=True):
        assert region == m.Region(spec.name, spec.kind, spec.shape, spec.position, spec.quat, spec.size)
    assert {r.kind for r in info.regions} == {"keep_out", "caution_region"}
    assert codec.decode(m.Info, codec.encode(info)) == info
    raw = json.loads(payload)["regions"][0]
    assert set(raw) == {"name", "kind", "shape", "position", "quat", "size"}


def test_a_flood_is_served_over_several_ticks_without_dropping_replies(node: SimNode) -> None:
    # Three stations at their burst (each within its rate limit): more than one tick's 64 commands.
    futures = [node.bus.request_async(f"fts/station/{s}/cmd/reset", b"{}", 5.0)
               for s in ("afd", "ssf", "ops") for _ in range(25)]
    node.step(0.01)
    assert sum(f.done() for f in futures) == 64
    node.step(0.01)
    assert all(f.done() and json.loads(f.result())["ok"] for f in futures)


def test_discretes_ride_in_any_command_block_and_are_echoed_in_state(node: SimNode) -> None:
    flags = {"rms_brakes": True, "direct_drive_enable": False}
    assert send(node, "reset", {"station": "afd", "discretes": flags})["ok"]
    node.step(0.05)
    assert node.states[-1].discretes == flags
    assert send(node, "discretes", {"discretes": {"rms_brakes": False}}) == {"ok": True,
                                                                           "discretes": {"rms_brakes": False}}
    node.step(0.05)
    assert node.states[-1].discretes == {"rms_brakes": False}


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ({"discretes": {"rms_brakes": 1}}, "expected true or false"),
        ({"discretes": {"RMS BRAKES": True}}, "invalid name"),
        ({"discretes": {f"d{i}": True for i in range(33)}}, "at most 32"),
        ({"discretes": [True]}, "expected an object"),
    ],
)
def test_bad_discretes_refuse_the_command_and_change_nothing(node: SimNode, body: dict, fragment: str) -> None:
    send(node, "discretes", {"discretes": {"rms_safing": True}})
    reply = send(node, "estop", body)
    assert reply["ok"] is False and fragment in reply["error"]
    assert not node.loop.estop and node.discretes == {"rms_safing": True}


def test_mode_changes_are_reported_and_refusals_say_why(node: SimNode) -> None:
    assert send(node, "mode", {"arm": "rms", "mode": "orbiter_loaded"}) == {"ok": True, "arm": "rms",
                                                                             "mode": "orbiter_loaded"}
    node.step(0.05)
    assert node.states[-1].mode["rms"] == "orbiter_loaded"
    for body, fragment in (({"arm": "fts_left", "mode": "flying"}, "has no mode"),
                           ({"arm": "fts_left", "mode": "orbiter_loaded"}, "has no mode"),
                           ({"arm": "left", "mode": "hold"}, "unknown arm")):
        reply = send(node, "mode", body)
        assert reply["ok"] is False and fragment in reply["error"]
    node.step(0.05)
    assert node.states[-1].mode == {"fts_left": "hold", "fts_right": "hold", "rms": "orbiter_loaded"}
    info = codec.decode(m.Info, node.bus.request("fts/info", b""))
    assert info.modes_available == info.modes, "every mode has a controller"


def test_the_contract_and_the_sim_name_the_same_modes() -> None:
    from server.sim import modes

    assert modes.ARMS == m.ARMS and modes.FTS_MODES == m.FTS_MODES and modes.RMS_MODES == m.RMS_MODES
    assert modes.ARM_JOINTS == m.MINIMASTER_JOINTS


def test_contingency_drive_needs_its_enable_switch_in_the_same_command_block(node: SimNode) -> None:
    reply = send(node, "mode", {"arm": "rms", "mode": "direct_drive", "discretes": {"direct_drive_enable": False}})
    assert reply["ok"] is False and "DIRECT DRIVE ENABLE" in reply["error"]
    assert node.loop.modes["rms"] == "hold" and node.discretes == {}, "a refused command changes nothing"
    reply = send(node, "mode", {"arm": "rms", "mode": "backup_drive", "discretes": {"direct_drive_enable": True}})
    assert reply["ok"] is False and "BACKUP DRIVE ENABLE" in reply["error"]
    reply = send(node, "mode", {"arm": "rms", "mode": "direct_drive", "discretes": {"direct_drive_enable": True}})
    assert reply == {"ok": True, "arm": "rms", "mode": "direct_drive"}
    assert node.discretes == {"direct_drive_enable": True}


def test_hand_controller_and_fly_to_verbs_reply_with_what_they_set(node: SimNode) -> None:
    reply = send(node, "hand_controller", {"arm": "fts_right", "frame": "camera", "camera": "fts_head"})
    assert reply == {"ok": True, "arm": "fts_right", "frame": "camera", "camera": "fts_head", "scale": "coarse"}
    reply = send(node, "hand_controller", {"frame": "sideways"})
    assert reply["ok"] is False and "unknown frame" in reply["error"]
    node.step(0.05)
    assert node.states[-1].hc == m.HcState("fts_right", "camera", "fts_head", "coarse")
    ee = node.states[-1].poses["rms_end_effector"]
    reply = send(node, "fly_to", {"position": list(ee[:3]), "quat": list(ee[3:])})
    assert reply["ok"] is False and "auto_sequence" in reply["error"]
    assert send(node, "mode", {"arm": "rms", "mode": "auto_sequence"})["ok"]
    reply = send(node, "fly_to", {"position": [ee[0], ee[1], ee[2] + 0.5], "quat": list(ee[3:])})
    assert reply["ok"] is True and reply["status"] == "flying"
    node.step(0.05)
    assert node.states[-1].fly_to is not None and node.states[-1].fly_to.position[2] == pytest.approx(ee[2] + 0.5)


def test_hand_controller_streams_on_the_bus_drive_the_arm_and_bad_samples_are_counted(node: SimNode) -> None:
    assert send(node, "mode", {"arm": "fts_left", "mode": "cartesian"})["ok"]
    tool0 = node.loop.world.data.site("fts_left_tool").xpos.copy()
    for _ in range(50):
        node.bus.put("fts/station/afd/input/thc", json.dumps({"v": [0.0, 0.0, 0.5]}).encode())
        node.bus.put("fts/station/afd/input/rhc", json.dumps({"w": [0.0, 0.0, 0.0]}).encode())
        node.step(0.02)
    moved = node.loop.world.data.site("fts_left_tool").xpos - tool0
    assert np.linalg.norm(moved) > 0.05, "0.5 deflection for 1 s at 0.15 m/s full scale"
    before = node.rejected["input"]
    for payload in (b'{"v": [2.0, 0.0, 0.0]}', b'{"v": [0.0, 0.0]}', b'{"v": [NaN, 0, 0]}'):
        node.bus.put("fts/station/afd/input/thc", payload)
        node.step(0.02)
    node.bus.put("fts/station/afd/input/rms_joint", json.dumps({"joint": "fts_left_elbow_pitch", "rate": 0.1}).encode())
    node.step(0.02)
    assert node.rejected["input"] == before + 4


def test_move_tool_takes_a_pose_in_a_named_frame_and_grasp_verbs_reply(node: SimNode) -> None:
    assert send(node, "mode", {"arm": "fts_right", "mode": "auto"})["ok"]
    d = node.loop.world.data
    site = d.site("receptacle_target")
    reply = send(node, "move_tool", {"arm": "fts_right", "position": [0.0, 0.0, 0.8], "quat": [1.0, 0.0, 0.0, 0.0],
                                     "frame": "receptacle_target"})
    assert reply["ok"] and reply["status"] == "flying"
    np.testing.assert_allclose(reply["position"], site.xpos + site.xmat.reshape(3, 3) @ [0.0, 0.0, 0.8])
    bad = send(node, "move_tool", {"arm": "fts_right", "position": [0, 0, 0], "quat": [1, 0, 0, 0], "frame": "moon"})
    assert not bad["ok"] and "unknown frame 'moon'" in bad["error"]
    node.step(0.05)
    assert node.states[-1].goals["fts_right"].status == "flying" and node.states[-1].grasped["fts_right"] is None
    far = send(node, "grasp", {"arm": "fts_right", "object": "oru"})
    assert not far["ok"] and "between the fingers" in far["error"]
    assert send(node, "release", {"arm": "fts_right"}) == {"ok": True, "arm": "fts_right", "released": None}


def test_a_publisher_thread_keeps_seq_order_and_stamps_at_publication(world) -> None:
    import threading

    world.reset()
    bus = MemoryBus()
    got: list[tuple[m.State, str]] = []
    bus.subscribe("fts/state", lambda s: got.append((codec.decode(m.State, s.payload),
                                                      threading.current_thread().name)))
    stamps: list[str] = []

    def clock() -> float:
        stamps.append(threading.current_thread().name)
        return 1.7e9 + len(stamps)

    node = SimNode(SimLoop(world), bus, Keys(), state_rate_hz=60.0, clock=clock, publisher_thread=True)
    try:
        for _ in range(50):
            node.step(0.01)
        seq = node.seq
    finally:
        node.close()  # flushes what is queued
    assert [s.seq for s, _ in got] == list(range(1, seq + 1))
    assert {thread for _, thread in got} == {"state-publisher"}
    assert "state-publisher" in stamps, "wall_time is taken on the publisher thread, just before the put"
    walls = [s.wall_time for s, _ in got]
    assert walls == sorted(walls) and len(set(walls)) == len(walls)
    assert got[-1][0].joints and got[-1][0].mode == {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
