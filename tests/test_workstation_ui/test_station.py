"""A whole station on a real ViserServer and a MemoryBus, with the real sim node, no browser."""

from __future__ import annotations

import asyncio
import json
import math

import msgspec
import numpy as np
import pytest
import viser
from viser._gui_handles import GuiEvent

from server.bridge import SimNode
from server.protocol import BusTimeout, Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import cycle
from workstation_ui.app import Station, StationSettings
from workstation_ui.model.hand_controllers import quat_to_matrix


@pytest.fixture
def rig(world):
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    panels: list[m.PanelState] = []
    bus.subscribe("fts/station/*/panel", lambda s: panels.append(codec.decode(m.PanelState, s.payload)))
    station = Station(bus, StationSettings(station_id="afd", port=free_port()))
    cycle(node, station, n=1)  # its first panel: the robot side now knows afd is on the bus
    yield bus, node, station, panels
    station.stop()
    node.close()


def press(bus: MemoryBus, node: SimNode, station: Station, body: dict) -> dict:
    future = bus.request_async("fts/station/afd/cmd/pdp_press", json.dumps(body).encode(), timeout=2.0)
    cycle(node, station, n=1)
    return json.loads(future.result(1.0))


def test_pdp_press_from_the_bus_acts_like_a_click_and_gets_one_reply(rig) -> None:
    bus, node, station, panels = rig
    cycle(node, station)
    assert press(bus, node, station, {"station": "afd", "row": 0, "col": 0}) == {"ok": True, "page": "CAMERA"}
    cycle(node, station)
    assert panels[-1].page == "CAMERA" and panels[-1].switches[0][0].legend == ("HEAD",)


def test_a_press_on_the_stations_own_key_may_leave_the_station_out(rig) -> None:
    bus, node, station, _ = rig
    cycle(node, station)
    assert press(bus, node, station, {"row": 0, "col": 0}) == {"ok": True, "page": "CAMERA"}


def test_a_press_for_another_station_is_declined_by_everyone(rig) -> None:
    bus, node, station, _ = rig
    ssf = msgspec.structs.replace(station.model.panel_state(), station="ssf")
    bus.put("fts/station/ssf/panel", codec.encode(ssf))  # ssf is on the bus (it would answer its own press)
    future = bus.request_async("fts/station/ssf/cmd/pdp_press", b'{"station": "ssf", "row": 0, "col": 0}',
                               timeout=2.0)
    cycle(node, station, n=1)
    with pytest.raises(BusTimeout, match="declined"):
        future.result(1.0)
    assert station.model.page == "MAIN"


@pytest.mark.parametrize(("key", "payload", "fragment"), [
    # To a station not on the bus: the robot side refuses it.
    ("fts/station/iss/cmd/pdp_press", b'{"row": 0, "col": 0}', "no station 'iss' on the bus"),
    # On the station's own key, whatever is wrong with it: the station answers.
    ("fts/station/afd/cmd/pdp_press", b'{"station": 7, "row": 0, "col": 0}', "station"),
    ("fts/station/afd/cmd/pdp_press", b"{not json", "malformed JSON"),
    ("fts/station/afd/cmd/pdp_press", b"[]", "object"),
    # On the v1 key, which names no sender: the robot side refuses it with the key to use.
    ("fts/cmd/pdp_press", b'{"station": "afd", "row": 0, "col": 0}', "fts/station/<your station id>/cmd/pdp_press"),
])
def test_every_press_gets_exactly_one_reply(rig, key: str, payload: bytes, fragment: str) -> None:
    bus, node, station, _ = rig
    replies: list[bytes] = []
    future = bus.request_async(key, payload, timeout=2.0)
    future.add_done_callback(lambda f: replies.append(f.result()))
    cycle(node, station, n=2)
    assert len(replies) == 1 and fragment in json.loads(replies[0])["error"]
    assert station.model.page == "MAIN"


@pytest.mark.parametrize(
    ("body", "fragment"),
    [
        ({"station": "afd", "row": 3, "col": 4}, "blank"),
        ({"station": "afd", "row": 9, "col": 0}, "4 x 5"),
        ({"station": "afd", "row": "0", "col": 0}, "expected an integer"),
        # On afd's own key: another station's name in the payload is an impersonation.
        ({"station": "ssf", "row": 0, "col": 0}, "'ssf' in the payload is not the station of the key"),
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
    cycle(node, station, n=1)
    assert station.model.page == "LIGHTS"
    content = station.pdp.rows[0].content
    assert "FLOOD" in content
    assert all(f'data-col="{c}" data-state="{sw.state}"' in content
               for c, sw in enumerate(station.model.panel_state().switches[0]))


def test_the_panel_is_published_on_change_but_not_repeated_while_unchanged(rig) -> None:
    bus, node, station, panels = rig
    cycle(node, station, n=3)
    count = len(panels)
    assert count == 1 and panels[0].station == "afd" and set(panels[0].monitors) == set(m.MONITORS)
    press(bus, node, station, {"station": "afd", "row": 0, "col": 1})
    cycle(node, station, n=1)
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
    station.model.post(station.model.cw.acknowledge)
    cycle(node, station, n=1)
    assert limit.state == "active" and "fts-audible-alarm" not in station.cw.panel.content


def test_the_on_screen_mini_master_drives_the_arm_in_teleop(rig) -> None:
    bus, node, station, _ = rig
    cycle(node, station, n=3)  # telemetry arrives; the masters sit where the slaves are
    w = node.loop.world
    elbow = w.joint_index["fts_left_elbow_pitch"]
    start = float(w.q()[elbow])
    assert station.model.arms.masters["fts_left"].q[3] == pytest.approx(start, abs=1e-6)
    future = bus.request_async("fts/station/afd/cmd/mode", b'{"arm": "fts_left", "mode": "teleop"}')
    cycle(node, station, n=2)
    assert json.loads(future.result(1.0))["ok"]
    slider = station.masters.sliders["fts_left"][3]
    slider.value = math.degrees(start + 0.1)  # the slider is in degrees (issue 20: units on every number box)
    for cb in slider._impl.update_cb:  # as viser does when the operator drags the slider
        cb(GuiEvent(client=None, client_id=None, target=slider))
    for _ in range(100):
        cycle(node, station, n=1)
    assert float(w.q()[elbow]) == pytest.approx(start + 0.1, abs=0.005)
    assert node.rejected["input"] == 0


def drag(handle: viser.TransformControlsHandle, phase: str) -> None:
    # viser awaits async gizmo callbacks on its event loop as the browser's drag messages arrive; run them here.
    for cb in handle._impl_aux.update_cb:
        asyncio.run(cb(viser.TransformControlsEvent(client=None, client_id=None, target=handle, phase=phase)))


def inputs_of(bus: MemoryBus) -> list[tuple[str, dict]]:
    heard: list[tuple[str, dict]] = []
    bus.subscribe("fts/station/*/input/**",
                  lambda s: heard.append((s.key.split("/input/", 1)[1], codec.loads(s.payload))))
    return heard


def set_mode(bus: MemoryBus, node: SimNode, station: Station, arm: str, mode: str) -> None:
    future = bus.request_async("fts/station/afd/cmd/mode", json.dumps({"arm": arm, "mode": mode}).encode())
    cycle(node, station, n=3)
    assert json.loads(future.result(1.0))["ok"]


def test_the_hand_controller_gizmo_flies_an_fts_arm_and_springs_back(rig) -> None:
    bus, node, station, _ = rig
    heard = inputs_of(bus)
    cycle(node, station, n=3)
    gizmo = station.hand_controller.handle
    assert not gizmo.visible and not [d for d, _ in heard if d in ("thc", "rhc")]
    set_mode(bus, node, station, "fts_left", "cartesian")
    state = station.model.state
    assert state.hc.arm == "fts_left"
    anchor = state.poses["hc_frame"]
    assert gizmo.visible and np.allclose(gizmo.position, anchor[:3], atol=1e-6)
    assert ("thc", {"v": [0.0, 0.0, 0.0], "station": "afd", "source": "onscreen"}) in heard  # streaming at rest
    r = quat_to_matrix(anchor[3:])
    tool0 = np.array(state.poses["fts_left_tool"][:3])
    gizmo.position = np.array(anchor[:3]) + r @ (0.075, 0.0, 0.0)  # where the browser's drag put it
    drag(gizmo, "start")
    drag(gizmo, "update")
    for _ in range(30):
        cycle(node, station, n=1)
    assert [p["v"] for d, p in heard if d == "thc"][-1] == pytest.approx([0.5, 0.0, 0.0])
    moved = np.array(station.model.state.poses["fts_left_tool"][:3]) - tool0
    assert moved @ r[:, 0] > 0.01 and np.linalg.norm(moved - (moved @ r[:, 0]) * r[:, 0]) < 0.3 * (moved @ r[:, 0])
    drag(gizmo, "end")
    cycle(node, station, n=2)
    assert [p["v"] for d, p in heard if d == "thc"][-1] == [0.0, 0.0, 0.0]
    assert np.allclose(gizmo.position, station.model.state.poses["hc_frame"][:3], atol=1e-3)  # back to centre
    assert node.rejected["input"] == 0 and not [a for a in station.model.state.cw if a.id.startswith("input_stale")]
    set_mode(bus, node, station, "fts_left", "hold")
    assert not gizmo.visible


def test_the_fly_to_gizmo_places_the_target_and_fly_to_sends_it(rig) -> None:
    bus, node, station, _ = rig
    cycle(node, station, n=3)
    target = station.fly_to.handle
    assert not target.visible and station.panel.fly_to.disabled
    set_mode(bus, node, station, "rms", "auto_sequence")
    ee = np.array(station.model.state.poses["rms_end_effector"])
    assert target.visible and np.allclose(target.position, ee[:3]) and not station.panel.fly_to.disabled
    target.position = ee[:3] + (0.0, 0.0, 0.3)
    drag(target, "update")
    drag(target, "end")
    cycle(node, station, n=1)
    assert station.model.rms.fly_target.position == pytest.approx(tuple(ee[:3] + (0.0, 0.0, 0.3)))
    for cb in station.panel.fly_to._impl.update_cb:  # the FLY TO button
        cb(GuiEvent(client=None, client_id=None, target=station.panel.fly_to))
    cycle(node, station, n=3)
    fly = station.model.state.fly_to
    assert fly is not None and fly.position == pytest.approx(tuple(ee[:3] + (0.0, 0.0, 0.3)))
    assert any(e.text == "FLY_TO: ok" for e in station.model.log)
    assert "Fly-to:" in station.panel.status.content


def test_the_rms_jnt_page_drives_one_rms_joint(rig) -> None:
    bus, node, station, _ = rig
    heard = inputs_of(bus)
    cycle(node, station, n=3)
    assert press(bus, node, station, {"station": "afd", "row": 0, "col": 4}) == {"ok": True, "page": "RMS JNT"}
    for row, col in ((3, 0), (0, 2)):  # SINGLE JOINT, ELBOW PITCH
        assert press(bus, node, station, {"station": "afd", "row": row, "col": col})["ok"]
    cycle(node, station, n=3)
    assert station.model.state.mode["rms"] == "single_joint"
    w = node.loop.world
    elbow = w.joint_index["rms_elbow_pitch"]
    start = float(w.q()[elbow])
    assert press(bus, node, station, {"station": "afd", "row": 2, "col": 2})["ok"]  # DRIVE +
    for _ in range(100):
        cycle(node, station, n=1)
    limit = next(j.rate_limit for j in station.model.info.joints if j.name == "rms_elbow_pitch")
    assert ("rms_joint", {"joint": "rms_elbow_pitch", "rate": limit, "station": "afd", "source": "onscreen"}) in heard
    assert float(w.q()[elbow]) - start > 0.2 * limit  # 2 s, ramping up over the RMS's 2 s ramp time
    assert press(bus, node, station, {"station": "afd", "row": 2, "col": 1})["ok"]  # STOP
    assert heard[-1] == ("rms_joint", {"joint": "rms_elbow_pitch", "rate": 0.0, "station": "afd", "source": "onscreen"})
