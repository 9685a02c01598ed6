"""Split roles over Zenoh on loopback (issue 5 item 3): the robot side and two stations (afd, ssf) as
separate processes, a client in the test process. Command authority is taken on afd's AUTH page by
``pdp_press``; ssf's command is refused and the refusal is in the command log; ssf stores afd's commands
(``--log-dir``, seed WH-31); the client's command without authority is refused with the reason; an
emergency stop from ssf is accepted. Then authority is split by function (issue 20; seed WH-05, SW-14) on the
same processes: afd keeps the RMS and flies a joint from its RMS JNT page, ssf takes the left arm on its AUTH page
and moves it, each refused on the other's function, and an E-STOP from a third station holding only the cameras
stops everything."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from server.protocol import CommandRefused, codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import STATION, running, sim_process, wait_for

pytestmark = pytest.mark.zenoh

MAIN_AUTH, AUTH_REQUEST = (1, 4), (0, 0)
MAIN_MODE, MODE_L_CART, MODE_RMS_SINGLE_JOINT = (0, 1), (0, 2), (3, 1)
AUTH_FTS_L, AUTH_CAM, TO_MAIN = (2, 1), (2, 3), (3, 4)
RMS_JNT_WRIST_ROLL, RMS_JNT_DRIVE_PLUS = (1, 2), (2, 2)
REFUSED = "station ssf does not hold command authority over rms; afd does"
SPLIT = {"rms": "afd", "fts_left": "ssf", "fts_right": "afd", "cameras": "cam"}


def station(sid: str, endpoint: str, listen: str, port: int, *extra: str) -> list[str]:
    # Each station also listens, so the test's client can reach its pdp_press queryable and hear its panel
    # directly: with gossip scouting off, peers do not relay for each other.
    return [*STATION, "--station-id", sid, "--connect", endpoint, "--zenoh-listen", listen,
            "--port", str(port), *extra]


def test_two_stations_and_a_client_share_one_robot_under_command_authority(tmp_path: Path) -> None:
    afd_ep, ssf_ep = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    logs = tmp_path / "ssf-logs"
    with sim_process(tmp_path / "sim.log", "--video-rate", "0") as (endpoint, _), \
            running(station("afd", endpoint, afd_ep, free_port()), tmp_path / "afd.log"), \
            running(station("ssf", endpoint, ssf_ep, free_port(), "--log-dir", str(logs)), tmp_path / "ssf.log"), \
            Client(connect=[endpoint, afd_ep, ssf_ep], timeout=3.0) as client:
        panels: dict[str, m.PanelState] = {}
        entries: list[m.CommandLogEntry] = []
        lock = threading.Lock()

        def on_panel(sample: Sample) -> None:
            panel = codec.decode(m.PanelState, sample.payload)
            with lock:
                panels[panel.station] = panel

        client.bus.subscribe("fts/station/*/panel", on_panel)
        client.on_command_log(entries.append)

        def started() -> str:
            return "\n".join(f"--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(tmp_path.glob("*.log")))

        try:
            client.wait_for_state(timeout=60.0)
            wait_for(lambda: {"afd", "ssf"} <= set(panels), 60.0, "both stations' panels")
        except Exception:
            raise AssertionError(f"roles did not start:\n{started()}") from None

        def press(sid: str, row: int, col: int) -> dict:
            raw = client.bus.request(f"fts/station/{sid}/cmd/pdp_press",
                                     json.dumps({"station": sid, "row": row, "col": col}).encode(),
                                     timeout=5.0)
            return codec.loads(raw)

        def logged(predicate, what: str) -> m.CommandLogEntry:  # noqa: ANN001
            wait_for(lambda: any(predicate(e) for e in list(entries)), 15.0, what)
            return next(e for e in list(entries) if predicate(e))

        # afd takes authority on its AUTH page; its panel shows REQUEST latched.
        assert press("afd", *MAIN_AUTH) == {"ok": True, "page": "AUTH"}
        assert press("afd", *AUTH_REQUEST) == {"ok": True, "page": "AUTH"}
        client.wait_until(lambda s: s.authority == "afd", timeout=10.0)
        wait_for(lambda: panels["afd"].page == "AUTH" and panels["afd"].switches[0][0].state == "latched", 10.0,
                 "afd's REQUEST latched")

        # A mode pressed at ssf: the press acts (one reply, from ssf), the robot side refuses the command.
        assert press("ssf", *MAIN_MODE) == {"ok": True, "page": "MODE"}
        assert press("ssf", *MODE_RMS_SINGLE_JOINT) == {"ok": True, "page": "RMS JNT"}
        refused = logged(lambda e: e.verb == "mode" and e.station == "ssf", "ssf's mode in the command log")
        assert not refused.ok and refused.error == REFUSED
        assert client.wait_for_state().mode["rms"] == "hold"

        # afd commands; ssf stores it.
        assert press("afd", 3, 4) == {"ok": True, "page": "MAIN"}
        assert press("afd", *MAIN_MODE)["ok"] and press("afd", *MODE_L_CART)["ok"]
        client.wait_until(lambda s: s.mode["fts_left"] == "cartesian", timeout=10.0)
        accepted = logged(lambda e: e.verb == "mode" and e.station == "afd", "afd's mode in the command log")
        assert accepted.ok and accepted.args == {"arm": "fts_left", "mode": "cartesian", "station": "afd"}

        def stored() -> list[dict]:
            return [json.loads(line) for f in logs.glob("cmdlog-ssf-*.jsonl") for line in f.read_text().splitlines()]

        wait_for(lambda: any(e["seq"] == accepted.seq for e in stored()), 10.0, "afd's command in ssf's stored log")
        kept = {e["seq"]: e for e in stored()}
        assert kept[accepted.seq] == codec.to_data(accepted)
        assert kept[refused.seq]["error"] == REFUSED  # and its own refusal
        assert any(e["verb"] == "authority" and e["station"] == "afd" and e["ok"] for e in kept.values())

        # A script without a station id speaks as an anonymous client, refused while afd holds authority.
        with pytest.raises(CommandRefused, match=f"station {client.sender} does not hold command authority over "
                                                 "cameras; afd does"):
            client.cmd("joint_target", joint="fts_head_pan", q=0.1)

        # Emergency stop needs no authority: ssf stops the robot.
        with Client(connect=[endpoint], station="ssf", timeout=3.0) as ssf_script, \
                Client(connect=[endpoint], station="afd", timeout=3.0) as afd_script, \
                Client(connect=[endpoint], station="cam", timeout=3.0) as cam:
            assert ssf_script.cmd("estop") == {"estop": True}
            client.wait_until(lambda s: s.estop, timeout=10.0)
            stop = logged(lambda e: e.verb == "estop", "the estop in the command log")
            assert stop.ok and stop.station == "ssf"
            assert client.diagnostics()["authority"] == "afd"  # stopping took nothing from the holder
            assert afd_script.cmd("reset") == {"estop": False}

            # Split: afd gives the left arm and the cameras up on its AUTH page, ssf takes the left arm on its own,
            # cam asks for the cameras only.
            assert press("afd", *TO_MAIN)["ok"] and press("afd", *MAIN_AUTH) == {"ok": True, "page": "AUTH"}
            assert press("afd", *AUTH_FTS_L)["ok"] and press("afd", *AUTH_CAM)["ok"]
            client.wait_until(lambda s: s.authority_functions["fts_left"] is None
                              and s.authority_functions["cameras"] is None, timeout=10.0)
            assert press("ssf", *TO_MAIN)["ok"] and press("ssf", *MAIN_AUTH)["ok"] and press("ssf", *AUTH_FTS_L)["ok"]
            assert cam.authority("request", ["cameras"])["functions"] == {"cameras": "granted"}
            split = client.wait_until(lambda s: s.authority_functions == SPLIT, timeout=10.0)
            assert split.authority is None  # no station holds all four
            wait_for(lambda: panels["ssf"].switches[2][1].state == "latched"
                     and panels["afd"].switches[2][0].state == "latched"
                     and panels["afd"].switches[2][1].state == "unlit", 10.0, "the AUTH faces of each station")

            # afd flies an RMS joint from its RMS JNT page while ssf moves the left arm.
            start = client.wait_for_state().joints
            assert press("afd", *TO_MAIN)["ok"] and press("afd", *MAIN_MODE)["ok"]
            assert press("afd", *MODE_RMS_SINGLE_JOINT) == {"ok": True, "page": "RMS JNT"}
            assert press("afd", *RMS_JNT_WRIST_ROLL)["ok"] and press("afd", *RMS_JNT_DRIVE_PLUS)["ok"]
            elbow = start["fts_left_elbow_pitch"].q + 0.15
            assert ssf_script.cmd("joint_target", joint="fts_left_elbow_pitch", q=elbow) == \
                {"joint": "fts_left_elbow_pitch", "q": elbow}
            moving = client.wait_until(lambda s: s.joints["rms_wrist_roll"].q > start["rms_wrist_roll"].q + 0.01
                                       and s.joints["fts_left_elbow_pitch"].q > start["fts_left_elbow_pitch"].q
                                       + 0.05, timeout=15.0)
            assert moving.mode["rms"] == "single_joint"

            # Each is refused on the other's function, naming it and its holder.
            with pytest.raises(CommandRefused, match="^joint_target: station ssf does not hold command authority "
                                                     "over rms; afd does$"):
                ssf_script.cmd("joint_target", joint="rms_elbow_pitch", q=0.1)
            with pytest.raises(CommandRefused, match="^mode: station afd does not hold command authority "
                                                     "over fts_left; ssf does$"):
                afd_script.cmd("mode", arm="fts_left", mode="cartesian")

            # The station holding only the cameras stops everything; it may not reset.
            assert cam.cmd("estop") == {"estop": True}
            stopped = client.wait_until(lambda s: s.estop and abs(s.joints["rms_wrist_roll"].qd) < 1e-3
                                        and abs(s.joints["fts_left_elbow_pitch"].qd) < 1e-3, timeout=10.0)
            assert set(stopped.mode.values()) == {"hold"}
            assert stopped.authority_functions == SPLIT  # stopping took nothing from anyone
            with pytest.raises(CommandRefused, match="station cam does not hold command authority over any of"):
                cam.cmd("reset")
