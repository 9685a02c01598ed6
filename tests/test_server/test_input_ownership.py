"""One owner per input device (issue 14): the rules on their own (server/bridge/inputs.py), then through the
node: two sources on one device, hand-over after the owner goes quiet, the holder's source winning, refusal
counts in ``fts/state`` ``inputs``, the bumpless hand-over of a mini-master, the ``input_source`` selection and
the command-log entry of every hand-over."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.bridge import SimNode
from server.bridge.inputs import MAX_SOURCES, OTHER, InputOwnership
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.test_server.conftest import send

KEYS = Keys()
ARM = "fts_left"
ELBOW = 3  # fts_left_elbow_pitch in a master sample
STALE = 0.2


def ownership(holder: str | None = None) -> InputOwnership:
    return InputOwnership({"thc": STALE, "minimaster/left": STALE},
                          may_input=lambda station: holder is None or station == holder)


# --- the rules --------------------------------------------------------------------------------------------


def test_the_first_source_owns_an_idle_device_and_the_second_is_refused_and_counted() -> None:
    own = ownership()
    first = own.offer("thc", "afd", "afd/onscreen", 1, 0.0)
    assert first.apply and first.change is not None and first.change.reason == "idle"
    assert not first.change.rebase  # nobody flew it before: nothing to re-index against
    for i in range(1, 6):
        assert own.offer("thc", "afd", "afd/onscreen", 1, 0.02 * i).apply
        refused = own.offer("thc", "ops", "ops/replay", 3, 0.02 * i)
        assert not refused.apply and refused.refusal == "not_owner"
    status = own.status(0.1)["thc"]
    assert status["source"] == "afd/onscreen" and status["refused"] == {"ops/replay": 15}
    assert set(status["heard"]) == {"afd/onscreen", "ops/replay"}
    assert own.owner("minimaster/left") is None  # ownership is per device


def test_a_quiet_owner_hands_the_device_over_after_the_stale_time() -> None:
    own = ownership()
    own.offer("thc", "afd", "afd/onscreen", 1, 0.0)
    # A waiting source takes over at 3/4 of the stale time: before the sim holds the arm for a stale stream.
    assert not own.offer("thc", "ops", "ops/replay", 1, 0.7 * STALE).apply  # not quiet yet
    took = own.offer("thc", "ops", "ops/replay", 1, 0.8 * STALE)
    assert took.apply and took.change is not None and took.change.reason == "quiet"
    assert took.change.previous == "afd/onscreen" and took.change.rebase
    assert not own.offer("thc", "afd", "afd/onscreen", 1, STALE).apply  # the old owner is refused now


def test_expire_releases_a_quiet_owner_and_the_next_source_rebases_against_it() -> None:
    own = ownership()
    own.offer("minimaster/left", "afd", "afd/onscreen", 1, 0.0)
    assert own.expire(0.1) == []
    [released] = own.expire(STALE + 0.05)
    assert released.owner is None and released.previous == "afd/onscreen" and own.owner("minimaster/left") is None
    assert own.owned == 0  # the count expire's fast path trusts
    took = own.offer("minimaster/left", "afd", "afd/gamepad", 1, 1.0)
    assert took.change is not None and took.change.reason == "idle" and took.change.rebase
    back = ownership()
    back.offer("thc", "afd", "afd/onscreen", 1, 0.0)
    back.expire(1.0)
    again = back.offer("thc", "afd", "afd/onscreen", 1, 2.0)  # the same source resuming: no re-index
    assert again.apply and again.change is not None and not again.change.rebase


def test_the_authority_holders_sources_win() -> None:
    holder: list[str | None] = [None]
    own = InputOwnership({"thc": STALE}, may_input=lambda station: holder[0] is None or station == holder[0])
    assert own.offer("thc", "ops", "ops/replay", 1, 0.0).apply  # nobody holds authority: first come
    holder[0] = "afd"
    refused = own.offer("thc", "ops", "ops/replay", 1, 0.02)
    assert not refused.apply and refused.refusal == "no_authority"
    took = own.offer("thc", "afd", "afd/onscreen", 1, 0.03)  # the owner lost authority: no need to wait
    assert took.apply and took.change is not None and took.change.reason == "authority"
    assert own.status(0.03)["thc"]["refused"] == {"ops/replay": 1}


def test_a_selection_lets_only_that_source_drive_even_another_stations() -> None:
    own = ownership(holder="afd")
    own.offer("thc", "afd", "afd/onscreen", 1, 0.0)
    [released] = own.select("ops/drv", ("thc",))  # the holder hands the device to a driver of another station
    assert released.owner is None and released.reason == "selected"
    refused = own.offer("thc", "afd", "afd/onscreen", 1, 0.01)
    assert not refused.apply and refused.refusal == "not_selected"
    took = own.offer("thc", "ops", "ops/drv", 1, 0.02)
    assert took.apply and took.change is not None and took.change.reason == "selected" and took.change.rebase
    assert own.selected() == {"thc": "ops/drv", "minimaster/left": None}
    own.clear_selection()
    assert own.selected()["thc"] is None
    assert not own.offer("thc", "ops", "ops/drv", 1, 0.03).apply  # first come again: ops may not drive
    with pytest.raises(KeyError, match="unknown input device 'gamepad'"):
        own.select("afd/onscreen", ("gamepad",))


def test_sources_are_bounded_so_a_hostile_stream_cannot_grow_the_state() -> None:
    own = ownership()
    own.offer("thc", "afd", "afd/onscreen", 1, 0.0)
    for i in range(3 * MAX_SOURCES):
        assert not own.offer("thc", "bad", f"bad/s{i}", 1, 0.001 * i).apply
    status = own.status(0.05)["thc"]
    assert len(status["heard"]) <= MAX_SOURCES and len(status["refused"]) <= MAX_SOURCES + 1
    assert sum(status["refused"].values()) == 3 * MAX_SOURCES and status["refused"][OTHER] > 0
    assert status["source"] == "afd/onscreen"


def test_the_rate_and_age_are_measured() -> None:
    own = ownership()
    for i in range(101):
        own.offer("thc", "afd", "afd/onscreen", 1, 0.02 * i)  # 50 Hz for 2 s
    status = own.status(2.05)["thc"]
    assert status["rate_hz"] == pytest.approx(50.0, rel=0.05)
    assert status["age_s"] == pytest.approx(0.05, abs=1e-6)
    assert own.status(3.5)["thc"]["rate_hz"] == 0.0  # quiet for over a second


# --- through the node ---------------------------------------------------------------------------------------


@pytest.fixture
def node(world):
    world.reset()
    n = SimNode(SimLoop(world), MemoryBus(), KEYS)
    yield n
    n.close()


def master_sample(q: np.ndarray, source: str) -> bytes:
    return codec.encode(m.MinimasterInput(q=tuple(float(v) for v in q), source=source))


def slave(node: SimNode) -> np.ndarray:
    return node.loop.world.q()[node.loop._arm_joints[ARM]].copy()


def state(node: SimNode) -> m.State:
    heard: list[bytes] = []
    sub = node.bus.subscribe(KEYS.state, lambda s: heard.append(s.payload))
    node.publish_state()
    sub.close()
    return codec.decode(m.State, heard[-1])


def test_two_masters_on_one_arm_only_the_owner_flies_it_and_the_hand_over_is_bumpless(node: SimNode) -> None:
    log: list[dict] = []
    node.bus.subscribe(KEYS.command_log, lambda s: log.append(json.loads(s.payload)))
    assert send(node, "mode", {"arm": ARM, "mode": "teleop", "station": "afd"})["ok"]
    home = slave(node)
    ours, theirs = home.copy(), home.copy()
    theirs[ELBOW] += 0.3  # a second master far from the arm: flying it would jump the elbow
    key = KEYS.station_input("afd", "minimaster/left")
    for i in range(100):
        ours[ELBOW] = home[ELBOW] + 0.1 * min(1.0, i / 50)
        node.bus.put(key, master_sample(ours, "onscreen"))
        node.bus.put(KEYS.station_input("ops", "minimaster/left"), master_sample(theirs, "replay"))
        node.step(0.01)
    assert slave(node)[ELBOW] == pytest.approx(ours[ELBOW], abs=0.01)  # followed ours, not theirs
    status = state(node).inputs["minimaster/left"]
    assert status.source == "afd/onscreen" and status.refused == {"ops/replay": 100}
    assert node.rejected["input_not_owner"] == 100
    # Ours stops; theirs takes the device after the stale time and re-indexes: the arm does not jump 0.2 rad.
    at_hand_over = slave(node)
    stale = []
    for _ in range(60):
        node.bus.put(KEYS.station_input("ops", "minimaster/left"), master_sample(theirs, "replay"))
        node.step(0.01)
        stale.append(node.loop.teleop[ARM].stale)
    assert np.max(np.abs(slave(node) - at_hand_over)) < 0.01
    assert not any(stale), "the waiting source takes over before the arm holds for a stale stream"
    assert state(node).inputs["minimaster/left"].source == "ops/replay"
    for i in range(150):  # and it follows theirs from there
        theirs[ELBOW] += 0.001 if i < 100 else 0.0
        node.bus.put(KEYS.station_input("ops", "minimaster/left"), master_sample(theirs, "replay"))
        node.step(0.01)
    assert slave(node)[ELBOW] == pytest.approx(at_hand_over[ELBOW] + 0.1, abs=0.01)
    changes = [e["args"] for e in log if e["verb"] == "input_owner"]
    assert [(c["from"], c["to"], c["reason"]) for c in changes] == [
        (None, "afd/onscreen", "idle"), ("afd/onscreen", "ops/replay", "quiet")]
    assert "ops/replay drives it" in changes[-1]["event"]


def test_two_sources_of_one_station_share_a_key_without_losing_the_owners_samples(node: SimNode) -> None:
    assert send(node, "mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})["ok"]
    key = KEYS.station_input("afd", "rms_joint")
    for _ in range(50):  # both in the same tick, the other source's sample always last
        node.bus.put(key, codec.encode(m.RmsJointInput(joint="rms_wrist_roll", rate=0.05, source="gamepad")))
        node.bus.put(key, codec.encode(m.RmsJointInput(joint="rms_wrist_roll", rate=-0.05, source="onscreen")))
        node.step(0.02)
    status = state(node).inputs["rms_joint"]
    assert status.source == "afd/gamepad" and status.refused == {"afd/onscreen": 50}
    assert node.loop.world.qd()[node.loop.world.joint_index["rms_wrist_roll"]] > 0.01


def test_the_holders_source_wins_over_another_stations(node: SimNode) -> None:
    assert send(node, "mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})["ok"]
    other = codec.encode(m.RmsJointInput(joint="rms_wrist_roll", rate=-0.05, source="replay"))
    mine = codec.encode(m.RmsJointInput(joint="rms_wrist_roll", rate=0.05, source="onscreen"))
    for _ in range(10):
        node.bus.put(KEYS.station_input("ops", "rms_joint"), other)  # first come: ops owns it
        node.step(0.02)
    assert state(node).inputs["rms_joint"].source == "ops/replay"
    assert send(node, "authority", {"action": "request", "station": "afd"})["ok"]
    for _ in range(50):
        node.bus.put(KEYS.station_input("ops", "rms_joint"), other)
        node.bus.put(KEYS.station_input("afd", "rms_joint"), mine)
        node.step(0.02)
    status = state(node).inputs["rms_joint"]
    assert status.source == "afd/onscreen" and status.refused["ops/replay"] == 50
    assert node.loop.world.qd()[node.loop.world.joint_index["rms_wrist_roll"]] > 0.01


def test_input_source_selects_a_source_and_refuses_bad_ones(node: SimNode) -> None:
    reply = send(node, "input_source", {"source": "afd/spacemouse", "devices": ["thc", "rhc"], "station": "afd"})
    assert reply["ok"] and reply["selected"]["thc"] == "afd/spacemouse" and reply["selected"]["rms_joint"] is None
    assert send(node, "mode", {"arm": ARM, "mode": "cartesian", "station": "afd"})["ok"]
    for _ in range(10):
        node.bus.put(KEYS.station_input("afd", "thc"), codec.encode(m.TranslationInput(v=(0.0, 0.0, 1.0),
                                                                                    source="onscreen")))
        node.step(0.02)
    status = state(node).inputs["thc"]
    assert status.selected == "afd/spacemouse" and status.source is None and status.refused == {"afd/onscreen": 10}
    assert node.loop.rate_modes.inputs["thc"].value is None  # nothing reached the arm
    bad = send(node, "input_source", {"source": "spacemouse", "station": "afd"})
    assert not bad["ok"] and "full source id STATION/SOURCE" in bad["error"]
    bad = send(node, "input_source", {"source": "afd/x", "devices": ["gamepad"], "station": "afd"})
    assert not bad["ok"] and "unknown input device 'gamepad'" in bad["error"]
    assert state(node).inputs["thc"].selected == "afd/spacemouse"  # a refused command changed nothing
    assert send(node, "authority", {"action": "request", "station": "ssf"})["ok"]
    assert state(node).inputs["thc"].selected is None  # a new holder starts from first come
    refused = send(node, "input_source", {"source": "afd/onscreen", "station": "afd"})
    assert not refused["ok"] and "does not hold command authority" in refused["error"]


def test_every_device_is_reported_idle_before_anyone_streams(node: SimNode) -> None:
    inputs = state(node).inputs
    assert set(inputs) == set(m.INPUTS)
    assert all(s.source is None and s.age_s is None and not s.refused for s in inputs.values())


def test_a_sample_without_a_source_is_the_stations_default_source(node: SimNode) -> None:
    assert send(node, "mode", {"arm": ARM, "mode": "cartesian", "station": "afd"})["ok"]
    node.bus.put(KEYS.station_input("afd", "thc"), b'{"v": [0.0, 0.0, 0.5]}')
    node.step(0.01)
    assert state(node).inputs["thc"].source == "afd/default"
    node.bus.put(KEYS.station_input("afd", "thc"), b'{"v": [0.0, 0.0, 0.5], "source": "a/b"}')
    node.step(0.01)
    assert node.rejected["input"] == 1  # a source that is not one key chunk: refused as malformed
