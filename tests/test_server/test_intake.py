"""The command intake (server/bridge/intake.py) under a SimNode on a MemoryBus, on a manual clock: E-STOP is
applied in the next tick whatever is queued, a flooding station is rate limited and counted while the others
are served in the next tick, and every request gets exactly one reply. Ticks are counted, never timed."""

from __future__ import annotations

import json
from concurrent.futures import Future

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.bridge import SimNode
from server.bridge.intake import OTHERS, CommandIntake, IntakeLimits, TokenBucket
from server.protocol import Keys, MemoryBus, codec
from server.protocol.bus import Request, Sample
from server.sim import SimLoop
from tests.hostile import json_bytes
from tests.test_server.conftest import ManualClock

JOINT = "rms_wrist_roll"


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def node(world, clock: ManualClock):
    world.reset()
    n = SimNode(SimLoop(world), MemoryBus(), Keys(), clock=lambda: 1.7e9, monotonic=clock)
    yield n
    n.close()


def send(node: SimNode, verb: str, body: dict) -> Future[bytes]:
    """``verb`` on the key of the station ``body`` names (afd if none), as that station sends it."""
    station = body.get("station", "afd")
    return node.bus.request_async(f"fts/station/{station}/cmd/{verb}", json.dumps(body).encode(), timeout=30.0)


def reply(future: Future[bytes]) -> dict:
    assert future.done(), "no reply yet"
    return json.loads(future.result())


def target(station: str, q: float = 0.1) -> dict:
    return {"joint": JOINT, "q": q, "station": station}


def test_a_200_hz_flood_is_rate_limited_and_counted_while_the_others_are_served_in_the_next_tick(
        node: SimNode, clock: ManualClock) -> None:
    flood: list[Future[bytes]] = []
    others: dict[str, Future[bytes]] = {}
    for tick in range(100):  # one second of 10 ms ticks, two flood commands each: 200 Hz
        for _ in range(2):
            flood.append(send(node, "joint_target", target("ssf", 0.001 * (len(flood) % 50))))
            clock.t += 0.005
        if tick == 50:  # mid-flood: another station's command and a third's E-STOP, then one tick
            others["afd"] = send(node, "camera_ptz", {"camera": "bay_aft_port", "pan": 10.0, "station": "afd"})
            others["ops"] = send(node, "estop", {"station": "ops"})
            node.step(0.01)
            assert node.loop.estop, "the E-STOP was applied in the tick after it arrived"
            assert reply(others["ops"]) == {"ok": True, "estop": True}
            assert reply(others["afd"])["ok"] is True
            continue
        node.step(0.01)
    node.step(0.01)
    replies = [reply(f) for f in flood]  # every flood command has exactly its one reply by now
    limited = [r for r in replies if not r["ok"] and r["error"].startswith("rate limited: station ssf")]
    # 50 at once, then 100 a second: a second of 200 Hz leaves about 50 refused.
    assert 40 <= len(limited) <= 60
    assert "over 100 commands/s (burst 50)" in limited[0]["error"]
    assert not any(r["ok"] is False and "rate limited" in r["error"] for r in replies[:50]), "the burst passes"
    diag = codec.loads(node.bus.request("fts/diagnostics", b""))["intake"]
    assert diag["stations"]["ssf"]["rate_limited"] == len(limited)
    assert diag["stations"]["ssf"]["accepted"] == len(flood) - len(limited)
    assert diag["stations"]["afd"]["rate_limited"] == 0 and diag["estops"] == 1
    assert "ops" not in diag["stations"], "an E-STOP takes no station's lane and spends no token"


def test_an_estop_behind_more_than_a_tick_of_queued_commands_is_applied_in_the_next_tick(node: SimNode) -> None:
    queued = [send(node, "joint_target", target(s)) for s in ("afd", "ssf", "rms", "iss") for _ in range(20)]
    assert sum(node.intake.pending().values()) == 80 > 64
    stop = send(node, "estop", {"station": "ops"})
    node.step(0.01)
    assert node.loop.estop and reply(stop)["estop"] is True
    # The 64 served after it in the same tick met the latched stop; the rest waits for the next tick.
    served = [reply(f) for f in queued if f.done()]
    assert len(served) == 64 and all("emergency stop" in r["error"] for r in served)
    node.step(0.01)
    assert all(f.done() for f in queued)


def test_a_refused_estop_supersedes_no_reset(node: SimNode) -> None:
    """A malformed E-STOP stops nothing, so the reset queued beside it is served as sent."""
    send_and_step(node, "estop", {"station": "afd"})
    reset = send(node, "reset", {"station": "afd"})
    bad = send(node, "estop", {"station": "ssf", "force": True})
    node.step(0.01)
    assert "unknown field 'force'" in reply(bad)["error"]
    assert reply(reset)["ok"] is True and not node.loop.estop
    assert node.rejected["reset_superseded"] == 0


def test_a_reset_queued_before_an_estop_does_not_clear_it(node: SimNode) -> None:
    reset = send(node, "reset", {"station": "afd"})
    stop = send(node, "estop", {"station": "ssf"})
    node.step(0.01)
    assert node.loop.estop and reply(stop)["ok"] is True
    assert "an E-STOP arrived after it" in reply(reset)["error"]
    assert node.rejected["reset_superseded"] == 1
    assert reply(send_and_step(node, "reset", {"station": "afd"}))["ok"] is True and not node.loop.estop


def send_and_step(node: SimNode, verb: str, body: dict) -> Future[bytes]:
    future = send(node, verb, body)
    node.step(0.01)
    return future


def test_the_tick_drains_stations_round_robin(world, clock: ManualClock) -> None:
    world.reset()
    # Limits high enough that one station can queue more than a tick's 64: the order is what is tested.
    node = SimNode(SimLoop(world), MemoryBus(), Keys(), monotonic=clock,
                   intake=IntakeLimits(burst=500, queue_max=500))
    try:
        flood = [send(node, "camera_ptz", {"camera": "bay_aft_port", "pan": 1.0, "station": "ssf"})
                 for _ in range(300)]
        mine = send(node, "camera_ptz", {"camera": "bay_fwd_port", "pan": 5.0, "station": "afd"})
        node.step(0.01)
        assert reply(mine)["ok"] is True, "afd's command was not behind ssf's 300"
        assert sum(f.done() for f in flood) == 63
    finally:
        node.close()


def test_a_full_queue_is_refused_as_rate_limited(world, clock: ManualClock) -> None:
    world.reset()
    node = SimNode(SimLoop(world), MemoryBus(), Keys(), monotonic=clock, intake=IntakeLimits(burst=100,
                                                                                              queue_max=32))
    try:
        futures = [send(node, "joint_target", target("ssf")) for _ in range(40)]
        refused = [reply(f) for f in futures[32:]]
        assert all("has 32 commands waiting" in r["error"] for r in refused)
        assert node.diagnostics()["intake"]["stations"]["ssf"]["queue_full"] == 8
    finally:
        node.close()


def test_invented_station_ids_share_one_lane(world, clock: ManualClock) -> None:
    world.reset()
    node = SimNode(SimLoop(world), MemoryBus(), Keys(), monotonic=clock, intake=IntakeLimits(max_stations=4))
    try:
        futures = [send(node, "joint_target", target(f"fake{i}")) for i in range(60)]
        lanes = node.diagnostics()["intake"]["stations"]
        assert len(lanes) == 5 and lanes[OTHERS]["accepted"] == 50 and lanes[OTHERS]["rate_limited"] == 6
        assert sum(not reply(f)["ok"] for f in futures if f.done()) == 6
    finally:
        node.close()


def test_shutdown_answers_what_is_queued_and_what_arrives_later(world) -> None:
    world.reset()
    node = SimNode(SimLoop(world), MemoryBus(), Keys())
    queued = [send(node, "joint_target", target("afd")), send(node, "estop", {})]
    node.close()
    later = node.intake  # a request racing the close of the queryable still gets its reply
    late: Future[bytes] = Future()
    later.offer(Request("fts/station/afd/cmd/reset", b"{}", late.set_result))
    for f in [*queued, late]:
        assert "shutting down" in reply(f)["error"]


def test_local_commands_bypass_the_rate_limit(node: SimNode) -> None:
    futures = [node.submit("camera_ptz", b'{"camera": "bay_aft_port", "pan": 2.0, "station": "afd"}', "afd")
               for _ in range(60)]
    node.step(0.01)
    assert all(reply(f)["ok"] for f in futures)


def test_the_token_bucket_refills_at_its_rate_up_to_its_burst() -> None:
    bucket = TokenBucket(50.0, 25, now=0.0)
    assert sum(bucket.take(0.0) for _ in range(30)) == 25
    assert sum(bucket.take(0.1) for _ in range(30)) == 5  # 0.1 s at 50/s
    assert sum(bucket.take(100.0) for _ in range(30)) == 25  # never more than the burst


PRESS_PAYLOADS = st.one_of(
    st.dictionaries(st.sampled_from(["station", "row", "col", "extra"]),
                    st.one_of(st.sampled_from(["afd", "ssf", "iss", ""]), st.integers(-(2**70), 2**70),
                              st.floats(), st.none(), st.lists(st.integers(), max_size=2)),
                    max_size=4).map(json_bytes),
    st.binary(max_size=40),
    st.sampled_from([b"", b"[]", b"null", b'{"station": "afd"', b'{"station": "afd", "row": NaN}']),
)


@settings(max_examples=300, deadline=None)
@given(payload=PRESS_PAYLOADS, target=st.sampled_from(["afd", "ssf", "iss"]))
def test_every_press_has_exactly_one_answerer(payload: bytes, target: str) -> None:
    """The robot side (the intake) and the stations on the bus (afd and ssf, each serving only its own key)
    never both answer a press, and one of them always does, whatever the payload."""
    clock = ManualClock()
    intake = CommandIntake(Keys(), monotonic=clock)
    for sid in ("afd", "ssf"):
        intake.note_panel(_panel(sid))
    answers: list[bytes] = []
    declines: list[None] = []
    intake.offer(Request(f"fts/station/{target}/cmd/pdp_press", payload, answers.append,
                         lambda: declines.append(None)))
    stations_answering = int(target in ("afd", "ssf"))
    assert len(answers) + stations_answering == 1 and len(answers) + len(declines) == 1
    if answers:
        assert json.loads(answers[0])["ok"] is False and json.loads(answers[0])["error"]


def test_a_press_for_a_station_gone_quiet_is_answered_by_the_robot_side() -> None:
    clock = ManualClock()
    intake = CommandIntake(Keys(), monotonic=clock)
    intake.note_panel(_panel("afd"))
    clock.t += 3.5  # past the 3 s a panel counts
    answers: list[bytes] = []
    intake.offer(Request("fts/station/afd/cmd/pdp_press", b'{"row": 0, "col": 0}', answers.append))
    assert "no station 'afd' on the bus" in json.loads(answers[0])["error"]


def _panel(station: str) -> Sample:
    return Sample(f"fts/station/{station}/panel", b"{}")


def test_a_flood_of_identical_estops_is_applied_once_a_tick_and_each_answered(node: SimNode) -> None:
    stops = [send(node, "estop", {"station": "ops"}) for _ in range(500)]
    bad = send(node, "estop", {"station": "ops", "force": True})
    log_seq = node.log_seq
    node.step(0.01)
    assert all(reply(f) == {"ok": True, "estop": True} for f in stops)
    assert "unknown field 'force'" in reply(bad)["error"], "a different payload is handled on its own"
    assert node.log_seq == log_seq + 2


def test_a_failure_inside_the_intake_still_answers_the_request() -> None:
    def broken(_: Request) -> str | None:
        raise KeyError("a bug")

    intake = CommandIntake(Keys(), station_of_request=broken)
    answers: list[bytes] = []
    intake.offer(Request("fts/station/afd/cmd/joint_target", b"{}", answers.append))
    assert len(answers) == 1 and "internal error" in json.loads(answers[0])["error"]
