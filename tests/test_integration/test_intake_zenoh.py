"""The command intake over real Zenoh on loopback: a robot-side node in this process (real MuJoCo, stepped by
the test, so ticks are counted rather than timed), flooding and commanding clients in sessions of their own,
and a real station for ``pdp_press``.

- A station flooding ``joint_target`` at 200 Hz gets rate-limited replies, counted in ``fts/diagnostics``,
  while a 1 kHz ``thc`` input flood runs from another station; a second station's command and an E-STOP
  from a third are served in the one tick after they arrive.
- Fuzzed ``pdp_press`` requests (malformed JSON, wrong types, unknown station, huge values) each get exactly
  one reply on the wire, counted with a raw Zenoh get that sees every reply.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.bridge import SimNode
from server.protocol import Keys, codec
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from server.sim import SimLoop
from server.threads import Periodic
from tests.conftest import free_port
from tests.hostile import json_bytes
from tests.test_integration.procs import wait_for
from workstation_ui.app import Station, StationSettings

pytestmark = pytest.mark.zenoh

TICK = 0.01
FLOOD_HZ = 200.0
INPUT_HZ = 1000.0


@pytest.fixture(scope="module")
def robot() -> Iterator[tuple[str, SimNode]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = ZenohBus(ZenohSettings(listen=(endpoint,)))
    node = SimNode(SimLoop(), bus, Keys())
    try:
        yield endpoint, node
    finally:
        node.close()
        bus.close()


def connect(endpoint: str) -> ZenohBus:
    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    # Connected once the robot side answers: fts/info is served from the callback, no tick needed.
    wait_for(lambda: _answers(bus, "fts/info"), 10.0, "the robot side on the bus")
    return bus


def _answers(bus: ZenohBus, key: str) -> bool:
    try:
        bus.request(key, b"", timeout=0.5)
        return True
    except Exception:
        return False


def _repeat(hz: float, stop: threading.Event, act) -> threading.Thread:  # noqa: ANN001
    def run() -> None:
        period, due = 1.0 / hz, time.perf_counter()
        while not stop.is_set():
            act()
            due += period
            delay = due - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_a_flooding_station_is_rate_limited_while_another_command_and_an_estop_are_served_in_the_next_tick(
        robot: tuple[str, SimNode]) -> None:
    endpoint, node = robot
    node.loop.reset()
    ssf, afd, ops, iss = (connect(endpoint) for _ in range(4))
    stop = threading.Event()
    flood: list[Future[bytes]] = []
    flood_body = json.dumps({"joint": "rms_wrist_roll", "q": 0.05, "station": "ssf"}).encode()
    thc = json.dumps({"v": [0.0, 0.0, 0.1], "station": "iss"}).encode()
    try:
        flooder = _repeat(FLOOD_HZ, stop,
                          lambda: flood.append(ssf.request_async("fts/station/ssf/cmd/joint_target", flood_body, 10.0)))
        inputs = _repeat(INPUT_HZ, stop, lambda: iss.put("fts/station/iss/input/thc", thc))
        for _ in range(50):  # half a second of ticks under both floods
            time.sleep(TICK)
            node.step(TICK)
        wait_for(lambda: node.intake.diagnostics()["stations"]["ssf"]["rate_limited"] > 0, 10.0,
                 "the first rate-limited flood command")
        mine = afd.request_async("fts/station/afd/cmd/camera_ptz", json.dumps(
            {"camera": "bay_aft_port", "pan": 12.0, "station": "afd"}).encode(), 10.0)
        halt = ops.request_async("fts/station/ops/cmd/estop", b'{"station": "ops"}', 10.0)
        wait_for(lambda: {"afd", "estop"} <= set(node.intake.pending()), 10.0, "both requests at the robot side")
        node.step(TICK)  # exactly one tick: no other tick runs until both replies are checked
        assert node.loop.estop
        assert json.loads(halt.result(10.0)) == {"ok": True, "estop": True}
        assert json.loads(mine.result(10.0))["pan"] == 12.0
        for _ in range(50):
            time.sleep(TICK)
            node.step(TICK)
        stop.set()
        flooder.join(5.0)
        inputs.join(5.0)
        for _ in range(3000):  # ticks until the last flood command is answered (or it never is: fails below)
            if all(f.done() for f in flood):
                break
            time.sleep(TICK)
            node.step(TICK)
    finally:
        stop.set()
        for bus in (ssf, afd, ops, iss):
            bus.close()
    replies = [json.loads(f.result()) for f in flood]  # each got its reply: none timed out
    limited = sum(1 for r in replies if not r["ok"] and r["error"].startswith("rate limited: station ssf"))
    diag = codec.loads(node.bus.request("fts/diagnostics", b""))["intake"]["stations"]
    print(f"flood: {len(flood)} sent, {limited} rate limited; afd {diag['afd']}; ssf {diag['ssf']}")
    assert limited > 0 and diag["ssf"]["rate_limited"] == limited
    assert diag["afd"]["rate_limited"] == 0
    node.loop.reset()


PRESSES = st.one_of(
    st.fixed_dictionaries({"station": st.sampled_from(["afd", "ssf", "", "AFD"]),
                           "row": st.one_of(st.integers(-(2**70), 2**70), st.text(max_size=3), st.none()),
                           "col": st.one_of(st.integers(-3, 8), st.floats(), st.booleans())}),
    st.dictionaries(st.sampled_from(["station", "row", "col", "extra"]),
                    st.one_of(st.integers(), st.text(max_size=5), st.lists(st.integers(), max_size=2)), max_size=4),
).map(json_bytes) | st.binary(max_size=30) | st.sampled_from(
    [b"", b"{not json", b"[]", b'{"station": "afd", "row": 1e999, "col": 0}', b'{"station": "afd", "row": 9}'])


@pytest.fixture(scope="module")
def station_rig(robot: tuple[str, SimNode]) -> Iterator[zenoh.Session]:
    endpoint, node = robot
    ticking = Periodic("robot-side-loop", TICK, lambda: node.step(TICK)).start()
    # The station listens too and the fuzzer connects to both: peers do not route for each other.
    station_endpoint = f"tcp/127.0.0.1:{free_port()}"
    station_bus = ZenohBus(ZenohSettings(listen=(station_endpoint,), connect=(endpoint,)))
    station = Station(station_bus, StationSettings(station_id="afd", port=free_port())).start()
    session = zenoh.open(ZenohSettings(connect=(endpoint, station_endpoint)).to_config())
    try:
        wait_for(lambda: node.intake.stations_on_bus() == ["afd"], 30.0, "afd's panel at the robot side")
        probe = b'{"station": "afd", "row": "x", "col": 0}'  # afd's to refuse: heard once connected to it
        wait_for(lambda: len(replies_on_the_wire(session, probe)) == 1, 30.0, "the fuzzer connected to afd")
        yield session
    finally:
        session.close()
        station.stop()
        station_bus.close()
        ticking.stop()


def replies_on_the_wire(session: zenoh.Session, payload: bytes, target: str = "afd") -> list[bytes]:
    """Every reply to one ``pdp_press`` get to ``target``'s panel, as the transport delivers them (no
    first-reply shortcut)."""
    out = []
    for reply in session.get(f"fts/station/{target}/cmd/pdp_press", payload=payload, target=zenoh.QueryTarget.ALL,
                             consolidation=zenoh.ConsolidationMode.NONE, timeout=10.0):
        out.append(reply.ok.payload.to_bytes() if reply.ok is not None else b"error: " + reply.err.payload.to_bytes())
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=PRESSES, target=st.sampled_from(["afd", "ssf"]))
def test_every_fuzzed_press_gets_exactly_one_reply_through_a_real_station(station_rig: zenoh.Session,
                                                                          payload: bytes, target: str) -> None:
    replies = replies_on_the_wire(station_rig, payload, target)
    assert len(replies) == 1, (payload, replies)
    body = json.loads(replies[0])
    assert body["ok"] is True or body["error"], body


@pytest.mark.parametrize(("target", "payload", "fragment"), [
    ("ssf", b'{"row": 0, "col": 0}', "no station 'ssf' on the bus"),
    ("afd", b'{"station": "afd", "row": "0", "col": 0}', "expected an integer"),
    ("afd", b'{"station": "afd", "row": 99999999999999, "col": 0}', "4 x 5"),
    ("afd", b"{not json", "malformed JSON"),
    ("afd", b'{"station": "ssf", "row": 0, "col": 0}', "'ssf' in the payload is not the station of the key"),
])
def test_each_kind_of_bad_press_is_answered_once_with_the_reason(station_rig: zenoh.Session, target: str,
                                                                 payload: bytes, fragment: str) -> None:
    replies = replies_on_the_wire(station_rig, payload, target)
    assert len(replies) == 1 and fragment in json.loads(replies[0])["error"]
