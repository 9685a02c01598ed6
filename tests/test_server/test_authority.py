"""Command authority among cooperative stations (issue 5 item 4; seed WH-31): one holder or none, request
and grant, takeover with confirmation or timeout, refusals with reasons, E-stop from anyone, a silent
holder released with the arms in hold, and the command log every station sees."""

from __future__ import annotations

import json

import pytest

from server.bridge import SimNode
from server.bridge.authority import Authority, AuthorityConfig, AuthorityError
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS as FUNCTIONS
from server.sim import SimLoop
from tests.test_server.conftest import ManualClock, send


@pytest.fixture
def node(world):
    world.reset()
    bus = MemoryBus()
    clock = ManualClock()
    n = SimNode(SimLoop(world), bus, Keys(), clock=lambda: 1.7e9, monotonic=clock,
                authority=AuthorityConfig(takeover_timeout_s=10.0, request_timeout_s=30.0, holder_timeout_s=5.0))
    n.clock = clock  # type: ignore[attr-defined]
    n.states = []  # type: ignore[attr-defined]
    n.log = []  # type: ignore[attr-defined]
    bus.subscribe("fts/state", lambda s: n.states.append(codec.decode(m.State, s.payload)))
    bus.subscribe("fts/log/cmd", lambda s: n.log.append(codec.decode(m.CommandLogEntry, s.payload)))
    yield n
    n.close()


def auth(node: SimNode, station: str, action: str) -> dict:
    return send(node, "authority", {"station": station, "action": action})


def test_the_first_request_is_granted_and_then_only_the_holder_commands(node: SimNode) -> None:
    reply = auth(node, "afd", "request")
    assert {k: reply[k] for k in ("ok", "holder", "outcome", "pending")} == \
        {"ok": True, "holder": "afd", "outcome": "granted", "pending": None}
    assert reply["functions"] == dict.fromkeys(FUNCTIONS, "granted")
    assert reply["holders"] == dict.fromkeys(FUNCTIONS, "afd") and reply["pending_functions"] == {}
    ok = send(node, "joint_target", {"joint": "fts_head_pan", "q": 0.1, "station": "afd"})
    assert ok["ok"] is True
    for body in ({"joint": "fts_head_pan", "q": 0.2, "station": "ssf"}, {"joint": "fts_head_pan", "q": 0.2}):
        reply = send(node, "joint_target", body)
        assert reply["ok"] is False and "afd does" in reply["error"]
    target = node.loop.servos.target[node.loop.world.joint_index["fts_head_pan"]]
    assert target == 0.1, "a refused command changes nothing"
    assert node.rejected["no_authority"] == 2
    node.step(0.05)
    assert node.states[-1].authority == "afd"


def test_estop_and_video_requests_need_no_authority(node: SimNode) -> None:
    auth(node, "afd", "request")
    assert send(node, "estop", {"station": "ssf"})["ok"] is True
    assert node.loop.estop
    assert send(node, "reset", {"station": "ssf"})["ok"] is False, "reset is the holder's"
    assert send(node, "reset", {"station": "afd"})["ok"] is True


def test_a_request_waits_for_the_holder_who_grants_or_denies(node: SimNode) -> None:
    auth(node, "afd", "request")
    reply = auth(node, "ssf", "request")
    assert reply["outcome"] == "pending" and reply["holder"] == "afd"
    assert reply["pending"]["station"] == "ssf" and reply["pending"]["action"] == "request"
    node.step(0.05)
    assert node.states[-1].authority_pending.station == "ssf"
    assert auth(node, "ssf", "grant")["ok"] is False, "only the holder grants"
    assert auth(node, "afd", "deny")["outcome"] == "denied ssf"
    assert node.authority.holder == "afd" and node.authority.pending is None
    auth(node, "ssf", "request")
    reply = auth(node, "afd", "grant")
    assert (reply["holder"], reply["outcome"], reply["pending"]) == ("ssf", "granted to ssf", None)


def test_takeover_succeeds_if_the_holder_does_not_answer(node: SimNode) -> None:
    auth(node, "afd", "request")
    assert auth(node, "ssf", "takeover")["outcome"] == "pending"
    for _ in range(9):
        node.clock.t += 1.0
        node.bus.put("fts/station/afd/panel", b"{}")  # the holder is alive, just not answering
        node.step(0.01)
    assert node.authority.holder == "afd"
    node.clock.t += 1.5
    node.bus.put("fts/station/afd/panel", b"{}")
    node.step(0.01)
    assert node.authority.holder == "ssf"
    assert any(e.verb == "authority" and "takeover by ssf" in (e.args or {}).get("event", "") for e in node.log)


def test_a_denied_takeover_leaves_the_holder(node: SimNode) -> None:
    auth(node, "afd", "request")
    auth(node, "ssf", "takeover")
    assert auth(node, "afd", "deny")["ok"]
    node.clock.t += 20.0
    node.bus.put("fts/station/afd/panel", b"{}")
    node.step(0.01)
    assert node.authority.holder == "afd"


def test_a_silent_holder_loses_authority_and_the_arms_hold(node: SimNode) -> None:
    auth(node, "afd", "request")
    assert send(node, "mode", {"arm": "rms", "mode": "orbiter_unloaded", "station": "afd"})["ok"]
    node.clock.t += 4.0
    node.step(0.01)
    assert node.authority.holder == "afd"
    node.clock.t += 2.0  # 6 s without a word from afd
    node.step(0.01)
    assert node.authority.holder is None and node.loop.modes["rms"] == "hold"
    node.step(0.05)
    assert "authority_lost/afd" in {a.id for a in node.states[-1].cw}
    auth(node, "ssf", "request")
    node.step(0.05)
    assert not any(a.id.startswith("authority_lost/") for a in node.states[-1].cw)


def test_inputs_from_a_station_without_authority_are_dropped_and_counted(node: SimNode) -> None:
    auth(node, "afd", "request")
    send(node, "mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})
    before = node.loop.world.q()[node.loop.world.joint_index["rms_wrist_roll"]]
    for _ in range(20):
        node.bus.put("fts/station/ssf/input/rms_joint", json.dumps({"joint": "rms_wrist_roll", "rate": 0.1,
                                                                    "station": "ssf"}).encode())
        node.step(0.02)
    assert node.rejected["input_no_authority"] == 20
    assert node.loop.world.q()[node.loop.world.joint_index["rms_wrist_roll"]] == pytest.approx(before, abs=1e-4)
    for _ in range(50):
        node.bus.put("fts/station/afd/input/rms_joint", json.dumps({"joint": "rms_wrist_roll", "rate": 0.1,
                                                                    "station": "afd"}).encode())
        node.step(0.02)
    assert node.loop.servos.setpoint[node.loop.world.joint_index["rms_wrist_roll"]] > before + 0.01


def test_every_command_is_logged_for_the_other_stations(node: SimNode) -> None:
    auth(node, "afd", "request")
    send(node, "light", {"light": "bay_flood_fwd_port", "level": 1.0, "station": "afd"})
    send(node, "light", {"light": "bay_flood_fwd_port", "level": 0.0, "station": "ssf"})
    entries = [(e.verb, e.station, e.ok) for e in node.log]
    assert entries == [("authority", "afd", True), ("light", "afd", True), ("light", "ssf", False)]
    assert node.log[1].args["level"] == 1.0 and "does not hold" in node.log[2].error
    assert [e.seq for e in node.log] == [1, 2, 3]


def test_required_authority_refuses_everyone_until_someone_holds_it() -> None:
    a = Authority(AuthorityConfig(required=True))
    with pytest.raises(AuthorityError, match="no station holds"):
        a.check("afd", "joint_target")
    assert not a.may_input("afd")
    a.check(None, "estop")
    a.act("afd", "request", 0.0)
    a.check("afd", "joint_target")
    assert a.may_input("afd") and not a.may_input(None)


@pytest.mark.parametrize(("station", "action", "fragment"), [
    (None, "request", "need"), ("afd", "steal", "unknown authority action"), ("afd", "release", "does not hold"),
    ("afd", "grant", "only the holder"),
])
def test_bad_authority_actions_say_why(station: str | None, action: str, fragment: str) -> None:
    a = Authority()
    with pytest.raises(AuthorityError, match=fragment):
        a.act(station, action, 0.0)
    assert a.holder is None


def test_release_hands_authority_to_a_waiting_station() -> None:
    a = Authority()
    a.act("afd", "request", 0.0)
    a.act("ssf", "request", 1.0)
    with pytest.raises(AuthorityError, match="already waiting"):
        a.act("script", "takeover", 2.0)
    assert a.act("afd", "release", 3.0) == "released to ssf"
    assert a.holder == "ssf"


def test_only_the_holders_discretes_count(node: SimNode) -> None:
    auth(node, "afd", "request")
    send(node, "discretes", {"station": "afd", "discretes": {"direct_drive_enable": True}})
    assert send(node, "estop", {"station": "ssf", "discretes": {"direct_drive_enable": False}})["ok"]
    assert node.discretes == {"direct_drive_enable": True}


def test_asking_again_keeps_the_clock_and_never_downgrades_a_takeover() -> None:
    a = Authority(AuthorityConfig(takeover_timeout_s=10.0))
    a.act("afd", "request", 0.0)
    a.act("ssf", "takeover", 1.0)
    a.act("ssf", "request", 8.0)
    assert a.pending.takeover and a.pending.since == 1.0
    events = a.tick(11.5)
    assert a.holder == "ssf" and events[0]["kind"] == "takeover" and events[0]["from"] == "afd"
