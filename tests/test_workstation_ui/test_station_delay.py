"""A whole station's delay wiring on a real ViserServer and a MemoryBus with the real sim node, no browser:
the predictor hears every command, input and state; the phantom shows with PREDICT and a delay; the LINK
page changes the robot side's link; the video overlay composites the primary monitor off the refresh
thread and turns itself off when it cannot render."""

from __future__ import annotations

import io
import json

import pytest
from PIL import Image

import workstation_ui.views.phantoms as phantoms
from server.bridge import SimNode
from server.link import LinkModel, LinkParams
from server.protocol import Keys, MemoryBus
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import cycle
from workstation_ui.app import Station, StationSettings

MAIN_LINK, LINK_LOOP_4, LINK_PREDICT = (1, 3), (0, 2), (2, 0)


@pytest.fixture
def rig(world):
    world.reset()
    bus = MemoryBus()
    # The link model reports 1 s each way but nothing delays the MemoryBus: the station sees a delayed link
    # while the test steps robot and station in lock step.
    node = SimNode(SimLoop(world), bus, Keys(), link=LinkModel(LinkParams(delay_up_s=1.0, delay_down_s=1.0)))
    station = Station(bus, StationSettings(station_id="afd", port=free_port()))
    yield bus, node, station
    station.stop()
    node.close()


def press(bus: MemoryBus, node: SimNode, station: Station, row: int, col: int) -> dict:
    future = bus.request_async("fts/station/afd/cmd/pdp_press",
                               json.dumps({"station": "afd", "row": row, "col": col}).encode())
    cycle(node, station, n=1, predict=True)
    return json.loads(future.result(1.0))


def events(station: Station) -> list[tuple[str, str]]:
    return [(e.kind, e.name) for e in station.predictor._events]


def test_the_predictor_hears_every_command_input_and_state(rig) -> None:
    bus, node, station = rig
    cycle(node, station, n=3, predict=True)
    assert station.predictor.t_robot is not None and station.predictor.delay_up == 1.0, "states reach it"
    assert station.phantom_q() is not None
    m = station.model
    m.post(lambda: m.arms.set_joint_target("fts_head_pan", 0.3))
    m.post(m.press_reset)
    cycle(node, station, n=2, predict=True)
    assert ("cmd", "joint_target") in events(station) and ("cmd", "reset") in events(station)
    future = bus.request_async("fts/station/afd/cmd/mode", b'{"arm": "fts_left", "mode": "cartesian"}')
    cycle(node, station, n=3, predict=True)
    assert json.loads(future.result(1.0))["ok"]
    assert ("cmd", "mode") not in events(station), "another client's command is not this station's"
    assert ("thc", "thc") in events(station) and ("rhc", "rhc") in events(station), "streamed inputs reach it"
    assert station.predict_cost.count >= 8 and "ms mean" in station.predict_cost.describe()


def test_the_phantom_shows_with_predict_on_and_a_delay(rig) -> None:
    bus, node, station = rig
    assert station.phantom is not None and station.phantoms.phantom_error is None
    cycle(node, station, n=3, predict=True)
    assert station.model.link.phantom_wanted() and station.phantom.visible
    station._next_text = 0.0  # HEALTH redraws at 5 Hz: make this refresh one that does
    station.refresh_once()
    assert "| phantom | shown, leading by 2.0 s |" in station.health.content
    assert press(bus, node, station, *MAIN_LINK) == {"ok": True, "page": "LINK"}
    assert press(bus, node, station, *LINK_PREDICT) == {"ok": True, "page": "LINK"}
    cycle(node, station, n=1, predict=True)
    assert not station.phantom.visible and station.model.panel_state().switches[2][0].state == "unlit"
    assert press(bus, node, station, *LINK_PREDICT)["ok"]
    cycle(node, station, n=1, predict=True)
    assert station.phantom.visible
    node.link.update(delay_up_s=0.0, delay_down_s=0.0)  # no delay: nothing to predict
    cycle(node, station, n=2, predict=True)
    assert not station.phantom.visible and station.model.panel_state().switches[2][0].state == "lit"


def test_a_loop_delay_preset_on_the_link_page_sets_the_robot_sides_link(rig) -> None:
    bus, node, station = rig
    cycle(node, station, n=2, predict=True)
    press(bus, node, station, *MAIN_LINK)
    assert press(bus, node, station, *LINK_LOOP_4)["ok"]
    cycle(node, station, n=3, predict=True)
    assert (node.link.params.delay_up_s, node.link.params.delay_down_s) == (2.0, 2.0)
    assert station.model.panel_state().switches[0][2].state == "latched"
    assert station.model.core.reply_timeout_s() == pytest.approx(6.0)
    assert any(e.text == "LINK: ok" for e in station.model.log)


def jpeg(color: tuple[int, int, int]) -> bytes:
    buf = io.BytesIO()
    Image.new("RGB", (320, 240), color).save(buf, format="JPEG")
    return buf.getvalue()


class FakeOverlay:
    def __init__(self, *args: object) -> None:
        self.calls: list[tuple] = []

    def composite(self, frame: bytes, camera: str, q_camera: dict, q_phantom: dict, ptz: dict | None) -> bytes:
        self.calls.append((camera, q_camera, q_phantom, ptz))
        return jpeg((0, 255, 0))

    def close(self) -> None:
        pass


def test_the_overlay_composites_the_primary_monitor_at_the_frames_own_pose(rig) -> None:
    bus, node, station = rig
    cycle(node, station, n=3, predict=True)
    m = station.model
    m.cameras.route("primary", "bay_aft_port")  # a pan/tilt/zoom camera: its pointing goes with the frame
    cycle(node, station, n=1, predict=True)
    sim_time = station.phantoms.history_t[-2]
    raw = jpeg((10, 10, 10))
    with station._lock:
        station._frames["bay_aft_port"] = (7, sim_time, raw, 0.0)
    station.refresh_once()
    job = station.phantoms.jobs.take(0.0)
    assert job is not None and (job.camera, job.seq, job.width, job.height) == ("bay_aft_port", 7, 320, 240)
    assert job.q_camera == station.delayed_at(sim_time)[0] and job.q_phantom == station.phantom_q()
    assert set(job.ptz) == {"pan", "tilt", "fovy"}
    station.refresh_once()
    assert station.phantoms.jobs.take(0.0) is None, "one job per frame"
    overlay = FakeOverlay()
    station.composite_once(job, overlay)
    assert station._primary_frame_of("bay_aft_port") == (7, jpeg((0, 255, 0)))
    assert station.phantoms.composite_cost.count == 1
    station.refresh_once()
    assert "phantom overlay" in station.primary.caption.content
    m.link.set_toggle("predict", False)
    assert station._primary_frame_of("bay_aft_port") == (7, raw), "no phantom, raw video"


def test_an_overlay_that_cannot_render_turns_itself_off_and_says_why(rig, monkeypatch) -> None:
    bus, node, station = rig

    class NoEgl(FakeOverlay):
        def composite(self, *args: object) -> bytes:
            raise phantoms.OverlayUnavailableError("no EGL here")

    monkeypatch.setattr(phantoms, "VideoOverlay", NoEgl)
    cycle(node, station, n=3, predict=True)
    with station._lock:
        station._frames["fts_head"] = (3, station.phantoms.history_t[-1], jpeg((10, 10, 10)), 0.0)
    station.refresh_once()
    station.phantoms.composite_step()  # the overlay thread's step: it turns the overlay off
    assert station.phantoms.overlay_error == "off: no EGL here"
    assert station._primary_frame_of("fts_head")[0] == 3
    station._next_text = 0.0
    station.refresh_once()
    assert "Video overlay: off: no EGL here" in station.diagnostics.content
    assert "**off: no EGL here**" in station.health.content
