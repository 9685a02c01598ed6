"""Faults, each in real processes over Zenoh on loopback (issue item 6 of 7): the holder station killed; the
router between the robot side and the stations killed and restarted; a station restarted; the robot side
restarted under a running station.

A station is watched from outside through what it puts on the bus: its panel and its health query
(``<prefix>/station/<id>/health``, :meth:`workstation_ui.model.station.StationModel.health`), which says what
its HEALTH page shows: whether the link is up, the newest state seq, how often it took ``fts/info``, the lit
annunciators (``link`` is TLM STALE, the station's "link lost") and the newest frame of each camera.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest

from server.protocol import BusTimeout, codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import (
    SIM,
    bus_client,
    kill,
    robot_side,
    router_process,
    running,
    station_args,
    wait_for,
)

pytestmark = pytest.mark.zenoh

HOLDER_TIMEOUT_S = 2.0
STARTUP_S = 90.0  # a station and a robot side on a loaded 2-core machine; what a fault test waits for first
# The station's PDP (workstation_ui/model/panel.toml): page, row and column of the switches these tests press.
MAIN_AUTH, AUTH_REQUEST, TO_MAIN = (1, 4), (0, 0), (3, 4)
MAIN_MODE, MODE_RMS_SINGLE_JOINT = (0, 1), (3, 1)
JNT_SHOULDER_PITCH, JNT_DRIVE_MINUS, JNT_DRIVE_PLUS = (0, 1), (2, 0), (2, 2)
JOINT = "rms_shoulder_pitch"
ARMS = ("fts_left", "fts_right", "rms")
# Video as light as it goes: these tests need frames to come and go, not pictures.
LIGHT_VIDEO = ("--video-rate", "5", "--video-size", "160x120")


def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def logs(tmp: Path) -> str:
    return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted(tmp.glob("*.log")))


def health(client: Client, station: str, timeout: float = 2.0) -> dict[str, Any] | None:
    """The station's health report, or None if it did not answer (not up, or just killed)."""
    try:
        return codec.loads(client.bus.request(client.keys.station(station, "health"), b"", timeout))
    except BusTimeout:
        return None


def wait_health(client: Client, station: str, predicate: Callable[[dict[str, Any]], bool], timeout: float,
                what: str) -> dict[str, Any]:
    """Asks for the station's health until a report satisfies ``predicate``; fails with the last one."""
    last: list[dict[str, Any] | None] = [None]

    def ok() -> bool:
        last[0] = health(client, station)
        return last[0] is not None and predicate(last[0])

    try:
        wait_for(ok, timeout, what)
    except AssertionError:
        raise AssertionError(f"timed out waiting for {what}; last health: {last[0]}") from None
    assert last[0] is not None
    return last[0]


def started(client: Client, station: str, tmp: Path) -> dict[str, Any]:
    """Waits until the station has telemetry and ``fts/info``; fails with every process's log."""
    try:
        return wait_health(client, station, lambda h: h["link_ok"] and h["infos_taken"] >= 1, STARTUP_S,
                           f"station {station} to start")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{logs(tmp)}") from None


def press(presser: Client, switch: tuple[int, int]) -> str:
    """Presses a switch of the presser's station, exactly as a click does; returns the page shown after."""
    return presser.cmd("pdp_press", timeout=5.0, row=switch[0], col=switch[1])["page"]


def at_rest(state: m.State) -> bool:
    return max(abs(j.qd) for j in state.joints.values()) < 2e-3


def cw_ids(state: m.State) -> set[str]:
    return {c.id for c in state.cw}


class Frames:
    """Every video frame heard, per camera: (seq, monotonic arrival)."""

    def __init__(self, client: Client) -> None:
        self._lock = threading.Lock()
        self.heard: dict[str, list[tuple[int, float]]] = {}
        self._sub = client.bus.subscribe(client.keys.video_any, self._on_frame)

    def _on_frame(self, sample: Sample) -> None:
        meta = codec.decode(m.VideoFrame, sample.attachment or b"")
        with self._lock:
            self.heard.setdefault(meta.camera, []).append((meta.seq, time.monotonic()))

    def since(self, camera: str, t: float) -> list[int]:
        """Seqs of ``camera``'s frames that arrived after monotonic ``t``."""
        with self._lock:
            return [seq for seq, at in self.heard.get(camera, []) if at > t]

    def close(self) -> None:
        self._sub.close()


@contextmanager
def drive_joint(observer: Client, presser: Client) -> Iterator[float]:
    """Puts the RMS in single joint from the station's PDP, selects :data:`JOINT` and drives it toward its
    farther limit (DRIVE latched: the station streams ``rms_joint`` until STOP); yields the joint's rate limit
    once it moves at half that rate or more."""
    info = observer.info()
    joint = next(j for j in info.joints if j.name == JOINT)
    q = observer.wait_for_state().joints[JOINT].q
    assert press(presser, TO_MAIN) == "MAIN" and press(presser, MAIN_MODE) == "MODE"
    assert press(presser, MODE_RMS_SINGLE_JOINT) == "RMS JNT"
    observer.wait_until(lambda s: s.mode["rms"] == "single_joint", timeout=10.0)
    press(presser, JNT_SHOULDER_PITCH)
    # Up: away from the worksite and the bay floor, which the clearance rules would slow the arm toward (the FTS
    # rides within 5 ft of them at home, ES-04); the overhead keep-out box is 2 m off, a few seconds away.
    assert joint.upper - q > 0.5
    press(presser, JNT_DRIVE_PLUS)
    # Half the rate: it takes the 2 s ramp, and a station starved of CPU restarts it from a stale-input hold.
    observer.wait_until(lambda s: abs(s.joints[JOINT].qd) > 0.5 * joint.rate_limit, timeout=30.0)
    yield joint.rate_limit


def take_authority(observer: Client, presser: Client) -> None:
    assert press(presser, MAIN_AUTH) == "AUTH" and press(presser, AUTH_REQUEST) == "AUTH"
    observer.wait_until(lambda s: s.authority == presser.station, timeout=10.0)


def test_a_killed_holder_station_loses_authority_after_the_holder_timeout_and_the_arms_hold(tmp_path: Path) -> None:
    afd_ep = endpoint()
    with robot_side(tmp_path / "sim.log", "--video-rate", "0", "--holder-timeout", str(HOLDER_TIMEOUT_S)) as \
            (sim_ep, observer, _), \
            running(station_args("afd", sim_ep, free_port(), listen=afd_ep), tmp_path / "afd.log") as station, \
            bus_client([sim_ep, afd_ep], station="afd") as afd:
        entries: list[m.CommandLogEntry] = []
        observer.on_command_log(entries.append)
        started(afd, "afd", tmp_path)
        # The station itself takes authority and flies the RMS: its own PDP, its own input stream.
        take_authority(observer, afd)
        with drive_joint(observer, afd):
            kill(station)
            killed = time.monotonic()
            # The stream stopped: the arm holds at once, long before authority goes.
            stale = observer.wait_until(lambda s: "input_stale/rms_joint" in cw_ids(s), timeout=5.0)
            assert stale.authority == "afd"
            state = observer.wait_until(lambda s: s.authority is None, timeout=HOLDER_TIMEOUT_S + 5.0)
            assert time.monotonic() - killed >= 0.8 * HOLDER_TIMEOUT_S
            assert all(state.mode[arm] == "hold" for arm in ARMS), state.mode
            assert "authority_lost/afd" in cw_ids(state)
            observer.wait_until(at_rest, timeout=20.0)
            lapses = [e.args for e in list(entries) if e.verb == "authority" and e.args.get("kind") == "silent"]
            assert [a.get("from") for a in lapses] == ["afd"], lapses


def test_a_router_killed_and_restarted_leaves_the_arms_holding_and_everything_resumes(tmp_path: Path) -> None:
    router_ep = endpoint()
    holder_timeout_s = 20.0  # longer than the outage: authority must survive it, not lapse and come back
    with ExitStack() as stack:
        router = stack.enter_context(router_process(tmp_path / "router-1.log", router_ep))
        stack.enter_context(running([*SIM, "--zenoh-mode", "client", "--zenoh-connect", router_ep, "--video-rate",
                                     "0", "--holder-timeout", str(holder_timeout_s)], tmp_path / "sim.log"))
        stack.enter_context(running(station_args("afd", router_ep, free_port(), mode="client"),
                                    tmp_path / "afd.log"))
        observer = stack.enter_context(bus_client([router_ep], mode="client"))
        afd = stack.enter_context(bus_client([router_ep], mode="client", station="afd"))
        entries: list[m.CommandLogEntry] = []
        observer.on_command_log(entries.append)
        started(afd, "afd", tmp_path)
        take_authority(observer, afd)
        with drive_joint(observer, afd) as rate:
            before = observer.wait_for_state()
            kill(router)
            killed = time.monotonic()
            # The outage: the robot side, the station and the observer each alone. Zenoh clients retry their
            # router on their own, 1, 3 and 7 s after they lost it: a router back after about 5 s is found by
            # all of them at the same retry, so the observer does not come back seconds after the station
            # (whose latched DRIVE then flies the arm again, which would hide the hold below).
            time.sleep(4.0)
            router = stack.enter_context(router_process(tmp_path / "router-2.log", router_ep))
            after = observer.wait_until(lambda s: s.seq > before.seq, timeout=30.0)
            back = time.monotonic()
            outage_s = back - killed
            # The robot side kept running alone: its seq counted on through the outage, no restart.
            assert after.seq - before.seq >= 0.5 * 60.0 * outage_s, (before.seq, after.seq, outage_s)
            # The arm held: without the station's stream it braked after the stale time (0.2 s) and a
            # controlled stop (1.5 s at most, about 0.75 s of full rate), instead of driving on at full rate
            # for the whole outage (5 s and more).
            moved = abs(after.joints[JOINT].q - before.joints[JOINT].q)
            assert moved < rate * 1.5, (moved, rate, outage_s)
            assert after.authority == "afd" and after.mode["rms"] == "single_joint"
            # The station hears state again and its latched DRIVE flies the arm again: its inputs count,
            # since its authority is intact.
            wait_health(afd, "afd", lambda h: h["link_ok"] and h["state_seq"] > before.seq, 30.0,
                        "the station's telemetry back")
            observer.wait_until(lambda s: abs(s.joints[JOINT].qd) > 1e-3 and "input_stale/rms_joint" not in cw_ids(s),
                                timeout=15.0)
            assert observer.wait_for_state().authority == "afd"
        # Nothing applied twice: the mode the station pressed once is in the log once, and the log has no gap
        # the outage could hide a second one in.
        afd.cmd("estop")  # one more entry after the outage, to close the log's range
        wait_for(lambda: any(e.verb == "estop" for e in list(entries)), 10.0, "the estop in the command log")
        seqs = [e.seq for e in entries]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), seqs
        modes = [e for e in entries if e.verb == "mode" and e.args.get("mode") == "single_joint"]
        assert len(modes) == 1 and modes[0].ok and modes[0].station == "afd", modes


def test_a_restarted_station_gets_info_state_and_its_monitors_video_again(tmp_path: Path) -> None:
    afd_ep, port = endpoint(), free_port()
    with robot_side(tmp_path / "sim.log", *LIGHT_VIDEO) as (sim_ep, observer, _), \
            bus_client([sim_ep, afd_ep], station="afd") as afd:
        args = station_args("afd", sim_ep, port, listen=afd_ep)
        frames = Frames(observer)
        with running(args, tmp_path / "afd-1.log") as first:
            h1 = started(afd, "afd", tmp_path)
            routed = sorted({c for c in h1["monitors"].values() if c})
            assert routed, h1
            wait_health(afd, "afd", lambda h: all(c in h["frames"] for c in routed), 20.0, "its monitors' video")
            kill(first)
            killed = time.monotonic()
        # Nobody routes those cameras now: once the panel's ttl (3 s) ran out the robot side stops rendering
        # them (a second without a frame of any of them, well after the ttl).
        info = observer.info()
        ttl = info.video.panel_ttl_s
        wait_for(lambda: time.monotonic() - killed > ttl and
                 not any(frames.since(c, time.monotonic() - 1.0) for c in routed), ttl + 10.0, "the routes to lapse")
        last = {c: max(frames.since(c, 0.0)) for c in routed}
        seq = observer.wait_for_state().seq
        with running(args, tmp_path / "afd-2.log"):
            h2 = started(afd, "afd", tmp_path)
            # A new process: it took fts/info itself and hears the robot side's state, which ran on.
            assert h2["infos_taken"] == 1 and h2["state_seq"] > seq, h2
            assert h2["monitors"] == h1["monitors"]
            # Its panel routes its monitors again: the robot side renders them, and the station gets them.
            h3 = wait_health(afd, "afd", lambda h: all(h["frames"].get(c, -1) > last[c] for c in routed), 20.0,
                             "its monitors' video again")
            assert all(frames.since(c, killed) and max(frames.since(c, killed)) > last[c] for c in routed)
            assert h3["cw"].get("camera") not in ("alarm", "active"), h3  # CAMERA FEED does not hold
        frames.close()


def test_a_station_shows_the_link_lost_when_the_robot_side_dies_and_recovers_when_it_restarts(tmp_path: Path) -> None:
    sim_ep, afd_ep = endpoint(), endpoint()
    sim = [*SIM, "--zenoh-listen", sim_ep, *LIGHT_VIDEO]
    with ExitStack() as stack:
        first = stack.enter_context(running(sim, tmp_path / "sim-1.log"))
        stack.enter_context(running(station_args("afd", sim_ep, free_port(), listen=afd_ep), tmp_path / "afd.log"))
        afd = stack.enter_context(bus_client([afd_ep], station="afd"))
        primary = started(afd, "afd", tmp_path)["monitors"]["primary"]
        # Long enough that the new robot side's seq is still below this when the station first hears it.
        before = wait_health(afd, "afd", lambda h: primary in h["frames"] and h["state_seq"] >= 900, 30.0,
                             "the primary monitor's video and 15 s of state")
        kill(first)
        # The link goes stale after 0.5 s; TLM STALE alarms once that held its 0.5 s minimum (C&W debounce,
        # issue 20) and stays while nobody publishes.
        lost = wait_health(afd, "afd", lambda h: h["cw"].get("link") == "alarm", 10.0, "TLM STALE")
        assert not lost["link_ok"], lost
        stack.enter_context(running(sim, tmp_path / "sim-2.log"))
        # The same station process, the same page: the link comes back by itself.
        back = wait_health(afd, "afd", lambda h: h["link_ok"], STARTUP_S, "the link back")
        # State from the new robot side, whose seq started again (a station taking only a higher seq would
        # stay blind until it passed the old one), and its fts/info taken again.
        assert back["state_seq"] < before["state_seq"], (before, back)
        assert back["telemetry_returns"] > before["telemetry_returns"], (before, back)
        back = wait_health(afd, "afd", lambda h: h["infos_taken"] > before["infos_taken"] and not h["info_due"],
                           20.0, "fts/info taken again")
        # Cleared once the link has been back for TLM STALE's hold-off, waiting for the operator's ACK.
        back = wait_health(afd, "afd", lambda h: h["cw"].get("link") != "alarm", 5.0, "TLM STALE clear")
        assert back["cw"].get("link") == "latched", back
        # The new robot side hears the station's panel and renders its monitors: frames keep coming.
        for _ in range(2):
            seen = back["frames"][primary]
            back = wait_health(afd, "afd", lambda h: h["frames"][primary] != seen, 20.0, "video again")
