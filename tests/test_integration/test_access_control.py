"""Zenoh's own authentication and access control (config/zenoh/) in front of the robot side, on loopback.

Each test runs twice: against a robot side that listens itself (robot.json5: peers connect to it) and
behind a router (router.json5, opened here as a zenoh-python router session; the robot side connects
to it as user ``robot``, everyone in client mode). A station user commands; an observer reads state,
info and video and is refused everything else; a peer without valid credentials gets nothing.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from server.protocol import BusTimeout, codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from server.protocol.cli import config_user
from server.protocol.client import Client
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.test_integration.procs import ROOT, SIM, Topology, assert_nothing_reaches, run_cli, running, sim_process

pytestmark = pytest.mark.zenoh

CONFIG = ROOT / "config" / "zenoh"
JOINT = "rms_wrist_roll"
RATE = 0.12  # rad/s, the joint's rate limit: the largest motion a short stream can make
# Short on purpose: a refused query has no queryable to reach and ends at once, so this only bounds
# the wait when something is wrong.
REFUSED_TIMEOUT = 1.0


@contextmanager
def session(endpoint: str, config: str | None, *, mode: str = "peer", timeout: float = 3.0,
            extra: dict[str, str] | None = None) -> Iterator[Client]:
    """A client whose Zenoh session is configured from ``config/zenoh/<config>`` (None: no credentials),
    speaking as the station its user is (``afd`` for station-afd.json5), as ``fts-client`` does."""
    settings = ZenohSettings(mode=mode, connect=(endpoint,), config_file=str(CONFIG / config) if config else None,
                             extra=extra or {})
    bus = ZenohBus(settings)
    try:
        with Client(bus=bus, timeout=timeout, station=config_user(settings.to_config())) as client:
            yield client
    finally:
        bus.close()


@contextmanager
def direct(tmp: Path) -> Iterator[tuple[str, str]]:
    with sim_process(tmp / "sim.log", "--zenoh-config", "config/zenoh/robot.json5", "--video-size",
                     "160x120") as (endpoint, _):
        yield endpoint, "peer"


@contextmanager
def routed(tmp: Path) -> Iterator[tuple[str, str]]:
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # zenohd is not installed here; a router-mode session runs the same routing and ACL code in-process.
    router = ZenohBus(ZenohSettings(mode="router", listen=(endpoint,), config_file=str(CONFIG / "router.json5")))
    try:
        # Peers behind a router with gossip off never hear of each other and the router does not relay
        # between them, so everyone joins the router as a client.
        with running([*SIM, "--zenoh-config", "config/zenoh/robot-via-router.json5", "--zenoh-connect",
                      endpoint, "--zenoh-mode", "client", "--video-size", "160x120"], tmp / "sim.log"):
            yield endpoint, "client"
    finally:
        router.close()


@pytest.fixture(scope="module", params=["direct", "routed"])
def topology(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Topology]:
    tmp = tmp_path_factory.mktemp(request.param)
    start = direct if request.param == "direct" else routed
    with start(tmp) as (endpoint, mode), session(endpoint, "station-afd.json5", mode=mode) as station:
        try:
            station.wait_for_state(timeout=60.0)
        except BusTimeout:
            raise AssertionError(f"sim did not start:\n{(tmp / 'sim.log').read_text()}") from None
        yield Topology(request.param, endpoint, mode, station, tmp / "sim.log")


def drive_rms_joint(client: Client, seconds: float) -> None:
    """Streams ``rms_joint`` samples at 50 Hz, as a device driver does."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        client.send_input("rms_joint", m.RmsJointInput(joint=JOINT, rate=RATE))
        time.sleep(0.02)


@contextmanager
def rms_single_joint(station: Client) -> Iterator[float]:
    """Puts the RMS in ``single_joint`` at rest and yields ``JOINT``'s angle; back to hold afterwards."""
    station.cmd("mode", arm="rms", mode="single_joint")
    try:
        state = station.wait_until(lambda s: abs(s.joints[JOINT].qd) < 1e-4, timeout=10.0)
        yield state.joints[JOINT].q
    finally:
        station.cmd("mode", arm="rms", mode="hold")


def panel(station: str, seq: int, camera: str) -> bytes:
    return codec.encode(m.PanelState(station=station, page="MAIN", switches=(),
                                     monitors={"primary": camera, "secondary_1": None, "secondary_2": None},
                                     master_alarm=False, seq=seq, wall_time=time.time()))


def test_a_station_commands_and_its_inputs_drive_the_arm(topology: Topology) -> None:
    station = topology.station
    start = station.wait_for_state().joints["fts_head_pan"].q
    goal = start + 0.2 if start < 0.5 else start - 0.2
    assert station.cmd("joint_target", joint="fts_head_pan", q=goal)["q"] == goal
    station.wait_until(lambda s: abs(s.joints["fts_head_pan"].q - goal) < math.radians(0.2), timeout=10.0)
    assert station.info().joints

    with rms_single_joint(station) as before:
        drive_rms_joint(station, 0.8)
        station.wait_until(lambda s: abs(s.joints[JOINT].q - before) > 0.005, timeout=3.0)


def test_an_observer_reads_state_and_info_but_its_commands_reach_nothing(topology: Topology) -> None:
    station = topology.station
    with session(topology.endpoint, "observer.json5", mode=topology.mode, timeout=REFUSED_TIMEOUT) as observer:
        state = observer.wait_for_state(timeout=5.0)
        assert observer.info().joints
        start = state.joints["fts_head_pan"].q
        goal = start + 0.2 if start < 0.5 else start - 0.2
        try:
            for verb, args in (("joint_target", {"joint": "fts_head_pan", "q": goal}), ("estop", {}),
                               ("video_request", {"cameras": ["fts_head"], "ttl_s": 5})):
                with pytest.raises(BusTimeout, match="no reply"):
                    observer.cmd(verb, **args)
            time.sleep(0.3)  # several ticks: time for a command that got through to show
            after = station.wait_for_state()
            assert not after.estop
            assert abs(after.joints["fts_head_pan"].q - start) < 1e-3
        finally:
            station.cmd("reset")  # if an E-STOP got through, the other tests still see a live arm


def test_an_observers_hand_controller_stream_moves_nothing(topology: Topology) -> None:
    station = topology.station
    with rms_single_joint(station) as before:
        with session(topology.endpoint, "observer.json5", mode=topology.mode) as observer:
            observer.wait_for_state(timeout=5.0)
            drive_rms_joint(observer, 0.8)
        time.sleep(0.3)
        state = station.wait_for_state()
        # A stream that got through would move the joint by RATE x 0.8 s; 1 mrad leaves room for the
        # last of an earlier test's motion settling out.
        assert abs(state.joints[JOINT].q - before) < 1e-3 and abs(state.joints[JOINT].qd) < 1e-3
        # A stream the robot side had heard and then lost would raise this caution; it never heard one.
        assert "input_stale/rms_joint" not in {c.id for c in state.cw}


def test_an_observer_sees_the_video_a_station_routes_and_its_own_panel_routes_none(topology: Topology) -> None:
    station = topology.station
    frames: dict[str, int] = {}
    lock = threading.Lock()

    def on_frame(sample: Sample) -> None:
        with lock:
            camera = sample.key.rsplit("/", 1)[1]
            frames[camera] = frames.get(camera, 0) + 1

    with session(topology.endpoint, "observer.json5", mode=topology.mode) as observer:
        observer.wait_for_state(timeout=5.0)
        observer.bus.subscribe("fts/video/*", on_frame)
        deadline = time.monotonic() + 15.0
        seq = 0
        while time.monotonic() < deadline:  # both publish their panel as stations do, more often
            seq += 1
            station.bus.put("fts/station/afd/panel", panel("afd", seq, "fts_head"))
            observer.bus.put("fts/station/observer/panel", panel("observer", seq, "bay_fwd_port"))
            time.sleep(0.25)
            with lock:
                if frames.get("fts_head", 0) >= 3:
                    break
        # Both panels a few frame periods more: had the observer's been heard, its camera would stream.
        for _ in range(3):
            seq += 1
            station.bus.put("fts/station/afd/panel", panel("afd", seq, "fts_head"))
            observer.bus.put("fts/station/observer/panel", panel("observer", seq, "bay_fwd_port"))
            time.sleep(0.25)
        with lock:
            got = dict(frames)
    assert got.get("fts_head", 0) >= 3, f"{got}\n{topology.log.read_text()[-2000:]}"
    assert "bay_fwd_port" not in got, got


@pytest.mark.parametrize("credentials", ["none", "wrong password"])
def test_a_peer_without_valid_credentials_gets_nothing_and_commands_nothing(topology: Topology,
                                                                            credentials: str) -> None:
    # The station's user with another password: a known name alone gets nobody in.
    extra = {} if credentials == "none" else {"transport/auth/usrpwd/user": '"afd"',
                                              "transport/auth/usrpwd/password": '"not-the-password"'}
    if topology.mode == "client":
        # A client that cannot open its one transport fails at once.
        with pytest.raises(Exception, match="Unable to connect"):
            with session(topology.endpoint, None, mode="client", extra=extra):
                pass
        return
    # A peer whose handshake was refused still opens a session, with nobody in it.
    with session(topology.endpoint, None, timeout=REFUSED_TIMEOUT, extra=extra) as stranger:
        assert_nothing_reaches(stranger)
    assert not topology.station.wait_for_state().estop


def test_fts_client_takes_the_config_files(topology: Topology) -> None:
    def cli(config: str, *args: str) -> tuple[int, str]:
        out = run_cli(["server.protocol.cli", "--zenoh-config", f"config/zenoh/{config}", "--zenoh-connect",
                       topology.endpoint, "--zenoh-mode", topology.mode, "--timeout", "1", *args])
        return out.returncode, out.stdout + out.stderr

    code, text = cli("observer.json5", "watch", "--count", "2", "--joints", "rms_*")
    assert code == 0 and text.count("seq=") == 2, text
    code, text = cli("observer.json5", "cmd", "estop")
    assert code == 3 and "no reply" in text, text  # exit 3: nothing answered
    code, text = cli("station-ssf.json5", "cmd", "reset")
    assert code == 0 and '"ok": true' in text, text


@pytest.mark.parametrize("path", sorted(CONFIG.glob("*.json5")), ids=lambda p: p.name)
def test_every_shipped_config_keeps_scouting_off_and_its_placeholders_give_way(path: Path) -> None:
    config = ZenohSettings(config_file=str(path)).to_config()
    assert config.get_json("scouting/multicast/enabled") == "false"
    assert config.get_json("scouting/gossip/enabled") == "false"
    for key in ("listen/endpoints", "connect/endpoints"):
        assert all(e.startswith("tcp/127.0.0.1:") for e in json.loads(config.get_json(key))), key
    moved = ZenohSettings(listen=("tcp/127.0.0.1:1",), connect=("tcp/127.0.0.1:2",), config_file=str(path))
    config = moved.to_config()
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:1"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:2"]


def rejected(client: Client) -> dict[str, int]:
    return dict(client.diagnostics()["rejected"])


def grew(before: dict[str, int], after: dict[str, int], reason: str) -> int:
    return after.get(reason, 0) - before.get(reason, 0)


def test_a_station_cannot_speak_as_another_whatever_it_writes_or_where(topology: Topology) -> None:
    """What a tester did with contract v1: user ssf, with its own valid credentials, stamped its commands
    and inputs ``"station": "afd"`` while afd held authority, released afd's authority and took it. Now the
    robot side refuses (and counts) every one sent on ssf's own keys, the ACL drops every one sent on afd's
    keys, and afd's authority, arms and own commands are untouched."""
    afd = topology.station
    keys = afd.keys
    afd.authority("request")
    try:
        with rms_single_joint(afd) as before, \
                session(topology.endpoint, "station-ssf.json5", mode=topology.mode,
                        timeout=REFUSED_TIMEOUT) as ssf:
            assert ssf.station == "ssf"
            ssf.wait_for_state(timeout=5.0)
            head = afd.wait_for_state().joints["fts_head_pan"].q
            goal = head + 0.3 if head < 0.5 else head - 0.3
            counts = rejected(afd)
            as_afd = {"joint_target": {"joint": "fts_head_pan", "q": goal, "station": "afd"},
                      "mode": {"arm": "rms", "mode": "hold", "station": "afd"},
                      "authority": {"station": "afd", "action": "release"}}
            # On its own keys, with afd's name in the payload: the robot side refuses, naming both.
            for verb, body in as_afd.items():
                reply = ssf.request(verb, codec.dumps(body), timeout=3.0)
                assert not reply.ok and "station 'afd' in the payload is not the sending station 'ssf'" in (
                    reply.error or ""), (verb, reply)
            # On afd's keys: the ACL lets user ssf put and query only under fts/station/ssf/, so nothing
            # reaches the robot side and nothing answers.
            for verb, body in as_afd.items():
                with pytest.raises(BusTimeout, match="no reply"):
                    ssf.bus.request(keys.station_cmd("afd", verb), codec.dumps(body), REFUSED_TIMEOUT)
            # Contract v1's keys name nobody: refused with the v2 key to use.
            reply = ssf.bus.request(keys.cmd("joint_target"), codec.dumps(as_afd["joint_target"]), 3.0)
            assert not codec.loads(reply)["ok"] and "names no sending station" in codec.loads(reply)["error"]
            # rms_joint streams stamped afd: on afd's input key (ACL), on ssf's own (refused) and on v1.
            sample = codec.encode(m.RmsJointInput(joint=JOINT, rate=RATE, station="afd"))
            end = time.monotonic() + 0.8
            while time.monotonic() < end:
                ssf.bus.put(keys.station_input("afd", "rms_joint"), sample)
                ssf.bus.put(keys.station_input("ssf", "rms_joint"), sample)
                ssf.bus.put(keys.input("rms_joint"), sample)
                time.sleep(0.02)
            time.sleep(0.3)  # several ticks: time for anything that got through to show
            after = rejected(afd)
            state = afd.wait_for_state()
            assert state.authority == "afd" and state.authority_pending is None
            assert state.mode["rms"] == "single_joint"
            assert abs(state.joints["fts_head_pan"].q - head) < 1e-3
            assert abs(state.joints[JOINT].q - before) < 1e-3 and abs(state.joints[JOINT].qd) < 1e-3
            assert grew(counts, after, "station_mismatch") == 3, after
            assert grew(counts, after, "v1_key") == 1, after
            assert grew(counts, after, "input_station_mismatch") > 0, after
            # The shipped ACL lets no one put on v1 fts/input/**: the robot side never hears those.
            assert grew(counts, after, "input_v1_key") == 0, after
            # afd itself is still obeyed.
            assert afd.cmd("joint_target", joint="fts_head_pan", q=goal)["q"] == goal
            afd.wait_until(lambda s: abs(s.joints["fts_head_pan"].q - goal) < math.radians(0.2), timeout=10.0)
    finally:
        afd.authority("release")


def test_an_observer_cannot_speak_as_a_station(topology: Topology) -> None:
    with session(topology.endpoint, "observer.json5", mode=topology.mode, timeout=REFUSED_TIMEOUT) as observer:
        observer.wait_for_state(timeout=5.0)
        for verb, body in (("estop", {"station": "afd"}), ("authority", {"station": "afd", "action": "request"})):
            with pytest.raises(BusTimeout, match="no reply"):
                observer.bus.request(observer.keys.station_cmd("afd", verb), codec.dumps(body), REFUSED_TIMEOUT)
    state = topology.station.wait_for_state()
    assert not state.estop and state.authority is None
