"""A whole station on a real ViserServer and a MemoryBus, with the real sim node, no browser."""

from __future__ import annotations

import json

import pytest
from viser._gui_handles import GuiEvent

from server.bridge import SimNode
from server.protocol import BusTimeout, Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.conftest import free_port
from workstation_ui.app import Station, StationSettings


@pytest.fixture(scope="module")
def world():
    return SimLoop().world


@pytest.fixture
def rig(world):
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    panels: list[m.PanelState] = []
    bus.subscribe("fts/station/*/panel", lambda s: panels.append(codec.decode(m.PanelState, s.payload)))
    station = Station(bus, StationSettings(station_id="afd", port=free_port()))
    yield bus, node, station, panels
    station.stop()
    node.close()


def cycle(node: SimNode, station: Station, n: int = 2) -> None:
    for _ in range(n):
        node.step(0.02)
        station.refresh_once()


def press(bus: MemoryBus, node: SimNode, station: Station, body: dict) -> dict:
    future = bus.request_async("fts/cmd/pdp_press", json.dumps(body).encode(), timeout=2.0)
    cycle(node, station, 1)
    return json.loads(future.result(1.0))


def test_pdp_press_from_the_bus_acts_like_a_click_and_gets_one_reply(rig) -> None:
    bus, node, station, panels = rig
    cycle(node, station)
    assert press(bus, node, station, {"station": "afd", "row": 0, "col": 0}) == {"ok": True, "page": "CAMERA"}
    cycle(node, station)
    assert panels[-1].page == "CAMERA" and panels[-1].switches[0][0].legend == ("HEAD",)


def test_a_press_for_another_station_is_declined_by_everyone(rig) -> None:
    bus, node, station, _ = rig
    future = bus.request_async("fts/cmd/pdp_press", b'{"station": "ssf", "row": 0, "col": 0}', timeout=2.0)
    cycle(node, station, 1)
    with pytest.raises(BusTimeout, match="declined"):
        future.result(1.0)
    assert station.model.page == "MAIN"


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ({"station": "afd", "row": 3, "col": 4}, "blank"),
        ({"station": "afd", "row": 9, "col": 0}, "4 x 5"),
        ({"station": "afd", "row": "0", "col": 0}, "expected an integer"),
        ({"row": 0, "col": 0}, "missing field 'station'"),
    ],
)
def test_bad_or_blank_presses_are_refused_with_a_reason(rig, body: dict, fragment: str) -> None:
    bus, node, station, _ = rig
    reply = press(bus, node, station, body)
    assert reply["ok"] is False and fragment in reply["error"]
    assert station.model.page == "MAIN"


def test_clicking_a_key_in_the_page_presses_the_switch(rig) -> None:
    _, node, station, _ = rig
    keys = station.pdp.keys[0]
    keys.value = "PDP 0,3"
    for cb in keys._impl.update_cb:  # viser has no test client; fire its click callbacks directly
        cb(GuiEvent(client=None, client_id=None, target=keys))
    assert station.model.page == "MAIN"  # queued, not yet applied
    cycle(node, station, 1)
    assert station.model.page == "LIGHTS"
    content = station.pdp.rows[0].content
    assert "FLOOD" in content
    assert all(f'data-col="{c}" data-state="{sw.state}"' in content
               for c, sw in enumerate(station.model.panel_state().switches[0]))


def test_the_panel_is_published_on_change_but_not_repeated_while_unchanged(rig) -> None:
    bus, node, station, panels = rig
    cycle(node, station, 3)
    count = len(panels)
    assert count == 1 and panels[0].station == "afd" and set(panels[0].monitors) == set(m.MONITORS)
    press(bus, node, station, {"station": "afd", "row": 0, "col": 1})
    cycle(node, station, 1)
    assert len(panels) == count + 1 and panels[-1].page == "MODE" and panels[-1].seq == panels[0].seq + 1


def test_robot_side_cw_lights_the_annunciator_and_ack_silences_it(rig) -> None:
    bus, node, station, _ = rig
    j = node.loop.world.joint("fts_left_wrist_pitch")
    start = float(node.loop.world.q()[node.loop.world.joint_index[j.name]])
    node.loop.set_joint_target(j.name, j.upper)
    for _ in range(int(((j.upper - start) / j.control.rate_limit + 1.5) / 0.02)):
        node.step(0.02)
    station.refresh_once()
    limit = station.model.cw.annunciators["joint_limit"]
    assert limit.state == "alarm" and station.model.cw.audible
    assert 'data-id="joint_limit" data-state="alarm"' in station.cw.panel.content
    assert "fts-audible-alarm" in station.cw.panel.content
    station.model.post(station.model.acknowledge)
    cycle(node, station, 1)
    assert limit.state == "active" and "fts-audible-alarm" not in station.cw.panel.content


def test_the_on_screen_mini_master_drives_the_arm_in_teleop(rig) -> None:
    bus, node, station, _ = rig
    cycle(node, station, 3)  # telemetry arrives; the masters sit where the slaves are
    w = node.loop.world
    elbow = w.joint_index["fts_left_elbow_pitch"]
    start = float(w.q()[elbow])
    assert station.model.masters["fts_left"].q[3] == pytest.approx(start, abs=1e-6)
    future = bus.request_async("fts/cmd/mode", b'{"arm": "fts_left", "mode": "teleop"}')
    cycle(node, station, 2)
    assert json.loads(future.result(1.0))["ok"]
    slider = station.masters.sliders["fts_left"][3]
    slider.value = start + 0.1
    for cb in slider._impl.update_cb:  # as viser does when the operator drags the slider
        cb(GuiEvent(client=None, client_id=None, target=slider))
    for _ in range(100):
        cycle(node, station, 1)
    assert float(w.q()[elbow]) == pytest.approx(start + 0.1, abs=0.005)
    assert node.rejected["input"] == 0
