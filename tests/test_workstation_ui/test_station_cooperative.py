"""Two whole stations (afd, ssf) on one MemoryBus with the real sim node: command authority taken and
handed over on the AUTH page, refusals in the command log, each station showing and storing the other's
commands (seed WH-31); and the input thread streaming on while the refresh thread is slow."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import cycle
from workstation_ui.app import Station, StationSettings

# The input thread's 50 Hz is measured on the wall clock: the module runs alone (tests/conftest.py, solo).
pytestmark = pytest.mark.solo

MAIN_AUTH = (1, 4)
REQUEST, TAKEOVER, GRANT = (0, 0), (0, 1), (1, 0)
MAIN = (3, 4)
MAIN_MODE, MODE_RMS_SINGLE_JOINT, MODE_L_CART = (0, 1), (3, 1), (0, 2)


@pytest.fixture
def pair(world, tmp_path: Path):
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    afd = Station(bus, StationSettings(station_id="afd", port=free_port()))
    ssf = Station(bus, StationSettings(station_id="ssf", port=free_port(), log_dir=tmp_path / "logs"))
    yield bus, node, afd, ssf
    afd.stop()
    ssf.stop()
    node.close()


def press(bus: MemoryBus, node: SimNode, stations: tuple[Station, ...], who: str, row: int, col: int) -> dict:
    future = bus.request_async(f"fts/station/{who}/cmd/pdp_press",
                               json.dumps({"station": who, "row": row, "col": col}).encode())
    cycle(node, *stations, n=1)
    reply = json.loads(future.result(1.0))
    cycle(node, *stations, n=3)  # the command it sent is served, its reply logged, the state shows it
    return reply


def texts(station: Station) -> list[tuple[str | None, str]]:
    return [(e.origin, e.text) for e in station.model.log]


def test_authority_on_the_auth_page_refusals_and_each_others_commands(pair) -> None:
    bus, node, afd, ssf = pair
    both = (afd, ssf)
    cycle(node, *both)
    assert press(bus, node, both, "afd", *MAIN_AUTH) == {"ok": True, "page": "AUTH"}
    assert press(bus, node, both, "afd", *REQUEST)["ok"]
    assert node.authority.holder == "afd" and afd.model.state.authority == "afd"
    assert afd.model.panel_state().switches[0][0].state == "latched"
    assert ("afd", "AUTHORITY REQUEST: ok") in texts(ssf)  # ssf sees afd take it
    assert "**NO AUTHORITY** here" in ssf.panel.status.content

    # A mode pressed at ssf: the switch acts, the robot side refuses the command, the log says why.
    assert press(bus, node, both, "ssf", *MAIN_MODE)["ok"]
    assert press(bus, node, both, "ssf", *MODE_RMS_SINGLE_JOINT)["ok"]
    assert afd.model.state.mode["rms"] == "hold"
    refusal = "MODE: REFUSED: station ssf does not hold command authority over rms; afd does"
    assert (None, refusal) in texts(ssf)
    assert any(o == "ssf" and t.startswith("MODE") and "REFUSED" in t for o, t in texts(afd))  # afd sees it

    # afd's commands go through, and ssf shows and stores them.
    assert press(bus, node, both, "afd", *MAIN)["ok"] and press(bus, node, both, "afd", *MAIN_MODE)["ok"]
    assert press(bus, node, both, "afd", *MODE_L_CART)["ok"]
    assert afd.model.state.mode["fts_left"] == "cartesian"
    assert ("afd", 'MODE {"arm": "fts_left", "mode": "cartesian"}: ok') in texts(ssf)
    stored = [json.loads(line) for line in ssf.command_file.path.read_text().splitlines()]
    fields = ("verb", "station", "args", "ok", "error")
    assert {"verb": "mode", "station": "afd", "args": {"arm": "fts_left", "mode": "cartesian", "station": "afd"},
            "ok": True, "error": None} in [{k: e[k] for k in fields} for e in stored]
    assert any(e["station"] == "ssf" and e["verb"] == "mode" and not e["ok"] for e in stored)  # its own, too
    assert [e["seq"] for e in stored] == sorted(e["seq"] for e in stored)

    # ssf asks; afd sees AUTH REQ and grants from its AUTH page.
    assert press(bus, node, both, "ssf", *MAIN)["ok"] and press(bus, node, both, "ssf", *MAIN_AUTH)["ok"]
    assert ssf.model.panel_state().switches[0][1].state == "unlit"  # TAKE OVER enabled: afd holds it
    assert press(bus, node, both, "ssf", *REQUEST)["ok"]
    assert afd.model.cw.annunciators["auth_request"].state == "alarm"
    assert "**AUTH REQ**: `ssf` asks" in afd.panel.status.content
    afd.model.page = "AUTH"
    assert afd.model.panel_state().switches[1][0].legend == ("GRANT", "SSF")
    assert press(bus, node, both, "afd", *GRANT)["ok"]
    assert node.authority.holder == "ssf"
    assert afd.model.cw.annunciators["auth_request"].active is False
    assert "**NO AUTHORITY** here" in afd.panel.status.content

    # Emergency stop needs no authority: afd, no longer the holder, can still stop the robot.
    before = dict(node.discretes)
    afd.model.post(afd.model.press_estop)
    cycle(node, *both, n=3)
    assert afd.model.state.estop and (None, "ESTOP: ok") in texts(afd)
    assert node.discretes == before  # afd's backup switches did not overwrite ssf's


def test_inputs_keep_streaming_at_50_hz_while_the_refresh_thread_is_slow(pair, monkeypatch) -> None:
    bus, node, afd, ssf = pair
    ssf.stop()  # one station streams here
    cycle(node, afd, n=3)
    future = bus.request_async("fts/station/afd/cmd/mode", b'{"arm": "fts_left", "mode": "cartesian"}')
    cycle(node, afd, n=3)
    assert json.loads(future.result(1.0))["ok"] and afd.model.arms.hc_active_arm() == "fts_left"

    heard: list[tuple[float, dict]] = []
    bus.subscribe("fts/station/afd/input/thc", lambda s: heard.append((time.monotonic(), codec.loads(s.payload))))
    redraws: list[float] = []
    redraw = afd._redraw

    def slow_redraw() -> None:  # a page redraw stalled by a browser competing for the CPU
        redraws.append(time.monotonic())
        time.sleep(0.25)
        redraw()

    monkeypatch.setattr(afd, "_redraw", slow_redraw)
    afd.start()
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        node.step(0.02)
        time.sleep(0.02)
    afd.stop()
    assert max(b - a for a, b in zip(redraws, redraws[1:], strict=False)) >= 0.25  # the refresh really was slow
    times = [t for t, _ in heard]
    assert len(times) >= 0.6 * 50 * 1.5, len(times)
    # The robot side holds an arm whose stream is quiet for 0.2 s; stay well inside that.
    assert max(b - a for a, b in zip(times, times[1:], strict=False)) < 0.15
    assert all(p == {"v": [0.0, 0.0, 0.0], "station": "afd", "source": "onscreen"} for _, p in heard)
    assert not [a for a in afd.model.state.cw if a.id.startswith("input_stale")]
    assert node.rejected["input"] == 0
