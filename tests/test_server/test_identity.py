"""A station's identity is the key it speaks on (bus contract v2): the robot side takes the sender from
``fts/station/<id>/...``, refuses and counts a payload ``station`` that names another, answers only
``estop`` on the identity-less v1 ``fts/cmd/<verb>`` and drops (and counts) v1 ``fts/input/**``."""

from __future__ import annotations

import json

import pytest

from server.bridge import SimNode
from server.bridge.authority import AuthorityConfig
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.keys import Route
from server.sim import SimLoop
from tests.test_server.conftest import ManualClock

KEYS = Keys()
JOINT = "rms_wrist_roll"


@pytest.mark.parametrize(("key", "route"), [
    ("fts/station/afd/cmd/joint_target", Route("afd", "joint_target")),
    ("fts/cmd/estop", Route(None, "estop")),
    ("fts/station/afd/cmd/a/b", None),  # a verb is one chunk
    ("fts/station//cmd/estop", None),
    ("fts/station/afd/panel", None),
    ("fts/station/afd/input/thc", None),
    ("fts/state", None),
    ("fts/stationx/afd/cmd/estop", None),
])
def test_the_sender_and_verb_of_a_command_key(key: str, route: Route | None) -> None:
    assert KEYS.command_of(key) == route
    assert KEYS.verb_of(key) == (route.name if route else "")


@pytest.mark.parametrize(("key", "route"), [
    ("fts/station/ssf/input/minimaster/left", Route("ssf", "minimaster/left")),
    ("fts/station/ssf/input/thc", Route("ssf", "thc")),
    ("fts/input/rms_joint", Route(None, "rms_joint")),
    ("fts/station/ssf/input/", None),
    ("fts/station/ssf/cmd/mode", None),
])
def test_the_sender_and_device_of_an_input_key(key: str, route: Route | None) -> None:
    assert KEYS.input_of(key) == route


def test_station_keys_are_built_from_valid_chunks_only() -> None:
    assert KEYS.station_cmd("afd", "mode") == "fts/station/afd/cmd/mode"
    assert KEYS.station_input("afd", "minimaster/left") == "fts/station/afd/input/minimaster/left"
    assert Keys("lab/fts").station_cmd_any == "lab/fts/station/*/cmd/*"
    assert Keys("lab/fts").command_of("lab/fts/station/afd/cmd/mode") == Route("afd", "mode")
    for bad in ("*", "a/b", "", "a b"):
        with pytest.raises(ValueError, match="station id"):
            KEYS.station_cmd(bad, "mode")


@pytest.fixture
def node(world):
    world.reset()
    bus = MemoryBus()
    n = SimNode(SimLoop(world), bus, Keys(), clock=lambda: 1.7e9, monotonic=ManualClock(),
                authority=AuthorityConfig(holder_timeout_s=1e6))
    n.log = []  # type: ignore[attr-defined]
    bus.subscribe("fts/log/cmd", lambda s: n.log.append(codec.decode(m.CommandLogEntry, s.payload)))
    yield n
    n.close()


def request(node: SimNode, key: str, body: dict) -> dict:
    future = node.bus.request_async(key, json.dumps(body).encode(), timeout=2.0)
    node.step(0.01)
    return json.loads(future.result(1.0))


def q(node: SimNode, joint: str) -> float:
    return float(node.loop.world.q()[node.loop.world.joint_index[joint]])


def test_a_payload_naming_another_station_is_refused_counted_and_logged(node: SimNode) -> None:
    assert request(node, KEYS.station_cmd("afd", "authority"), {"action": "request"})["ok"]
    assert node.authority.holder == "afd"  # the station left out of the payload came from the key
    before = q(node, "fts_head_pan")
    for verb, body in (("joint_target", {"joint": "fts_head_pan", "q": before + 0.3}),
                       ("mode", {"arm": "rms", "mode": "single_joint"}),
                       ("authority", {"action": "release"})):
        reply = request(node, KEYS.station_cmd("ssf", verb), {**body, "station": "afd"})
        assert reply == {"ok": False, "error": "station 'afd' in the payload is not the sending station 'ssf' "
                                               f"(the key fts/station/ssf/cmd/{verb})"}
    assert node.rejected["station_mismatch"] == 3
    assert node.authority.holder == "afd" and node.authority.pending is None
    assert node.loop.modes["rms"] == "hold"
    for _ in range(20):
        node.step(0.01)
    assert q(node, "fts_head_pan") == pytest.approx(before, abs=1e-6)
    assert [(e.verb, e.station, e.ok) for e in node.log[-3:]] == [
        ("joint_target", "ssf", False), ("mode", "ssf", False), ("authority", "ssf", False)]
    # The holder's own, with or without its name in the payload.
    body = {"arm": "rms", "mode": "single_joint", "station": "afd"}
    assert request(node, KEYS.station_cmd("afd", "mode"), body)["ok"]
    assert request(node, KEYS.station_cmd("afd", "mode"), {"arm": "rms", "mode": "hold"})["ok"]


def test_v1_keys_answer_only_estop_and_name_the_v2_key(node: SimNode) -> None:
    assert request(node, KEYS.station_cmd("afd", "authority"), {"action": "request"})["ok"]
    reply = request(node, KEYS.cmd("authority"), {"station": "afd", "action": "release"})
    assert not reply["ok"] and "fts/station/<your station id>/cmd/authority" in reply["error"]
    reply = request(node, KEYS.cmd("joint_target"), {"joint": "fts_head_pan", "q": 0.3, "station": "afd"})
    assert not reply["ok"] and "names no sending station" in reply["error"]
    assert node.rejected["v1_key"] == 2 and node.authority.holder == "afd"
    # Declined verbs too: nobody serves pdp_press or procedure on v1, so the robot side says why.
    reply = request(node, KEYS.cmd("pdp_press"), {"station": "afd", "row": 0, "col": 0})
    assert not reply["ok"] and "fts/station/<your station id>/cmd/pdp_press" in reply["error"]
    assert node.rejected["v1_key"] == 3
    # Stopping is never refused; the name in a v1 payload proves nothing, so the log says nobody.
    assert request(node, KEYS.cmd("estop"), {"station": "afd"}) == {"ok": True, "estop": True}
    assert node.loop.estop
    assert (node.log[-1].verb, node.log[-1].station, node.log[-1].ok) == ("estop", None, True)
    # The direct path (tests, benches) judges the key the same way.
    assert not node.handle(KEYS.cmd("reset"), b"{}").ok
    assert node.handle(KEYS.station_cmd("afd", "reset"), b"{}").ok


def stream(node: SimNode, key: str, station: str | None, n: int = 20) -> None:
    body = {"joint": JOINT, "rate": 0.1} | ({"station": station} if station else {})
    for _ in range(n):
        node.bus.put(key, json.dumps(body).encode())
        node.step(0.02)


def test_inputs_take_the_sender_from_the_key(node: SimNode) -> None:
    assert request(node, KEYS.station_cmd("afd", "authority"), {"action": "request"})["ok"]
    assert request(node, KEYS.station_cmd("afd", "mode"), {"arm": "rms", "mode": "single_joint"})["ok"]
    before = q(node, JOINT)
    stream(node, KEYS.station_input("ssf", "rms_joint"), "afd")  # afd's name on ssf's stream
    assert node.rejected["input_station_mismatch"] == 20
    stream(node, KEYS.input("rms_joint"), "afd")  # v1: nobody's
    assert node.rejected["input_v1_key"] == 20
    stream(node, KEYS.station_input("ssf", "rms_joint"), None)  # ssf as itself: no authority
    assert node.rejected["input_no_authority"] == 20
    assert q(node, JOINT) == pytest.approx(before, abs=1e-4)
    stream(node, KEYS.station_input("afd", "rms_joint"), None, n=50)  # the holder, its name left out
    assert node.loop.servos.setpoint[node.loop.world.joint_index[JOINT]] > before + 0.01
