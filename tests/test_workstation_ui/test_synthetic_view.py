"""The PTZ page and the synthetic view (issue 20; seed WH-20: the scene generator's output routed to a monitor like
a camera): the head camera pointed from the PTZ page with its pan/tilt/fovy readout, the synthetic view orbited
with the same keys, rendered station-side with the phantom in it, and on a monitor following the scene."""

from __future__ import annotations

import io
import threading

import msgspec
import mujoco
import numpy as np
import pytest
from PIL import Image

import robots
from server.bridge import SimNode
from server.bridge.video import VideoRouter
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.errors import ProtocolError
from server.protocol.vocabulary import SYNTHETIC
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import cycle
from workstation_ui.app import Station, StationSettings
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.features.cameras import VIEWPOINTS, SyntheticView
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel
from workstation_ui.views.phantom import SyntheticRenderer, VideoOverlay


@pytest.fixture
def served():
    """A station model whose commands a fake robot side answers, echoing camera_ptz's whole target."""
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:  # noqa: ANN001
        body = codec.loads(req.payload)
        body.pop("discretes", None)
        verb = Keys().verb_of(req.key)
        sent.append((verb, body))
        reply = {"ok": True}
        if verb == "camera_ptz":
            reply |= {"camera": body["camera"], "pan": body.get("pan", 0.0), "tilt": body.get("tilt", -43.0),
                      "fovy": body.get("fovy", 50.0)}
        req.reply(codec.dumps(reply))

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def telemetry(**cameras: dict[str, float]) -> m.State:
    state = m.State(seq=1, sim_time=1.0, wall_time=1001.0, joints={}, estop=False,
                    mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"})
    return msgspec.structs.replace(state, cameras={k: m.PtzSample(**v) for k, v in cameras.items()})


def find(model: StationModel, *legend: str) -> tuple[int, int]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend[: len(legend)] == legend:
                return r, c
    raise AssertionError(f"no switch {legend} on page {model.page}")


def face(model: StationModel, *legend: str) -> m.Switch:
    r, c = find(model, *legend)
    return model.panel_state().switches[r][c]


def settle(model: StationModel) -> None:
    for _ in range(20):  # the fake robot side answers on the bus thread; the replies land through the inbox
        model.poll()


def test_the_ptz_page_points_the_head_and_shows_its_pan_tilt_and_fovy(served) -> None:
    model, sent = served
    model.apply_state(telemetry(fts_head={"pan": 0.0, "tilt": -43.0, "fovy": 50.0}))
    model.press(*find(model, "CAMERA"))
    model.press(*find(model, "HEAD"))
    assert model.press(*find(model, "PTZ", "HEAD")) is None and model.page == "PTZ"
    assert face(model, "PAN").legend == ("PAN", "+0.0°", "")  # actual, no command yet
    assert face(model, "TILT").legend == ("TILT", "-43.0°", "")
    assert face(model, "ZOOM", "IN").state == "unlit"  # the head has pan/tilt/zoom now
    assert model.press(*find(model, "PAN", "LEFT")) is None
    assert model.press(*find(model, "ZOOM", "IN")) is None
    settle(model)
    assert sent == [("camera_ptz", {"camera": "fts_head", "pan": 5.0, "station": "afd"}),
                    ("camera_ptz", {"camera": "fts_head", "fovy": 45.0, "station": "afd"})]
    assert model.cameras.commanded["fts_head"] == (0.0, -43.0, 45.0)  # the robot side's whole target
    assert face(model, "FOVY").legend == ("FOVY", "+50.0°", "→+45°")
    assert model.cameras.ptz_text("fts_head") == "pan +0.0° · tilt -43.0° · fovy +50.0° (cmd +45.0°)"
    assert model.cameras.ptz_text("fts_left_wrist") == ""  # no pan/tilt/zoom, no readout


def test_the_synthetic_view_is_a_camera_source_the_ptz_keys_orbit_without_a_command(served) -> None:
    model, sent = served
    model.apply_state(telemetry())
    model.press(*find(model, "CAMERA"))
    assert model.press(*find(model, "SYNTH", "BAY")) is None and model.cameras.selected_camera == SYNTHETIC
    model.press(*find(model, "TO SEC2"))
    assert model.cameras.monitors["secondary_2"] == SYNTHETIC
    assert model.panel_state().monitors["secondary_2"] == SYNTHETIC
    model.press(*find(model, "TO PRI"))
    model.page = "POS CTL"
    assert face(model, "FRAME", "CAMERA").state == "disabled", "the robot has no camera frame for the synthetic view"
    model.page = "CAMERA"
    model.press(*find(model, "PTZ", "SYNTH"))
    assert face(model, "VIEW", "BAY").state == "latched"
    model.press(*find(model, "PAN", "LEFT"))
    for _ in range(20):  # tilt stops at its limit
        model.press(*find(model, "TILT", "UP"))
    model.press(*find(model, "ZOOM", "OUT"))
    settle(model)
    assert sent == [], "the synthetic view is the station's own: the robot side is not asked"
    s = model.cameras.synthetic
    assert (s.viewpoint, s.pan, s.tilt, s.fovy) == ("bay", 5.0, 60.0, VIEWPOINTS["bay"].fovy + 5.0)
    assert s.camera()[3] == pytest.approx(VIEWPOINTS["bay"].elevation + 60.0)
    assert face(model, "VIEW", "BAY").state == "lit" and face(model, "PAN").legend == ("PAN", "+5.0°", "→+5°")
    assert "view BAY" in model.cameras.ptz_text(SYNTHETIC)
    model.press(*find(model, "VIEW", "FTS"))
    assert model.cameras.synthetic == SyntheticView("fts", 0.0, 0.0, VIEWPOINTS["fts"].fovy)
    assert face(model, "VIEW", "FTS").state == "latched" and face(model, "SYNTH").legend == ("SYNTH", "FTS")
    stepped = SyntheticView("bay", 175.0).stepped("pan", 10.0)
    assert stepped.pan == pytest.approx(-175.0), "pan goes round the orbit"


def test_the_robot_side_never_renders_the_synthetic_view() -> None:
    router = VideoRouter(("fts_head", "bay_aft_port"))
    ignored = router.note_panel("afd", {"primary": "fts_head", "secondary_2": SYNTHETIC}, 0.0)
    assert ignored == (SYNTHETIC,) and router.routed(0.5) == ("fts_head",)
    with pytest.raises(ProtocolError, match="unknown camera 'synthetic'"):
        router.request([SYNTHETIC], 5.0, 0.0)


def home_q(model: mujoco.MjModel) -> dict[str, float]:
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    return {model.joint(j).name: float(d.qpos[model.jnt_qposadr[j]]) for j in range(model.njnt)
            if int(model.jnt_type[j]) in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)}


def difference(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def _render_elsewhere(renderer: SyntheticRenderer, view: SyntheticView, q: dict[str, float],
                      errors: list[Exception]) -> None:
    try:
        renderer.render(view, q)
    except RuntimeError as exc:
        errors.append(exc)


def test_on_a_secondary_monitor_the_synthetic_view_follows_the_scene(world) -> None:
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    station = Station(bus, StationSettings(station_id="afd", port=free_port()))
    try:
        cycle(node, station, n=2)
        phantoms = station.phantoms
        assert phantoms._synthetic_scene is None, "nothing to render while no monitor shows it"
        station.model.cameras.route("secondary_2", SYNTHETIC)
        station.model.cameras.select_viewpoint("fts")  # over the FTS's shoulders: its arms fill the picture
        cycle(node, station, n=1)
        drawn = phantoms._synthetic_scene.q["fts_left_shoulder_pitch"]
        phantoms.synthetic_step()  # the overlay thread's work, here on the test's thread
        cycle(node, station, n=1)
        sec2 = station.secondary[1]
        first = station.phantoms.frame_of(station._frame_of)(SYNTHETIC)
        assert first is not None and sec2._shown == (SYNTHETIC, first[0])
        # Recorded as the synthetic camera's frame: its age and CAMERA FEED count from it (not asserted: wall time).
        assert sec2.image.label == "SYNTH" and station.model.cameras.frames[SYNTHETIC][0] == first[0]
        node.loop.set_joint_target("fts_left_shoulder_pitch", 0.8)  # whoever moves it: the view follows telemetry
        for _ in range(25):  # the arm at 30 deg/s; the station needs only the last state
            node.step(0.05)
        cycle(node, station, n=2)
        assert phantoms._synthetic_scene.q["fts_left_shoulder_pitch"] - drawn > 0.4  # telemetry's arm moved
        phantoms.synthetic_step()
        cycle(node, station, n=1)
        second = station.phantoms.frame_of(station._frame_of)(SYNTHETIC)
        assert second is not None and second[0] == first[0] + 1 and sec2._shown == (SYNTHETIC, second[0])
        a, b = (np.asarray(Image.open(io.BytesIO(f[1])).convert("RGB")) for f in (first, second))
        assert difference(a, b) > 1.0, "the synthetic picture follows the moved arm"
        station._next_text = 0.0
        station.refresh_once()
        assert "synthetic view" in station.health.content and "rendering" in station.health.content
        assert "SYNTH (synthetic)" in sec2.caption_text and "view FTS" in sec2.caption_text
        # The renderer itself (the station's, on this thread: one EGL context for the module).
        renderer = phantoms._synthetic
        assert isinstance(renderer, SyntheticRenderer)
        q = phantoms._synthetic_scene.q
        moved = {**q, "fts_right_shoulder_pitch": q["fts_right_shoulder_pitch"] + 0.8}
        view = SyntheticView("fts", fovy=VIEWPOINTS["fts"].fovy)
        plain = renderer.render(view, q).copy()
        assert plain.shape == (240, 320, 3) and plain.std() > 10.0  # a picture, not a blank
        with_phantom = renderer.render(view, q, q_phantom=moved).copy()
        tinted = np.abs(with_phantom.astype(np.int16) - plain.astype(np.int16)).sum(axis=2) > 30
        assert tinted.mean() > 0.01, "the phantom shows where the arm will be"
        assert difference(renderer.render(view.stepped("pan", 30.0), q), plain) > 3.0, "pan orbits the view"
        assert difference(renderer.render(SyntheticView("bay"), q), plain) > 3.0
        errors: list[Exception] = []
        thread = threading.Thread(target=lambda: _render_elsewhere(renderer, view, q, errors))
        thread.start()
        thread.join()
        assert len(errors) == 1 and "bound to the thread" in str(errors[0])
        # The primary's overlay poses the head camera from the joints alone: State.cameras now reports its neck's
        # angles as pan/tilt, which must not turn it a second time (a bay camera's do turn it).
        overlay = VideoOverlay(robots.load_scene_model(), 80, 60)
        try:
            turned, modelled = {"pan": 40.0, "tilt": 20.0, "fovy": 50.0}, {"fovy": 50.0}
            assert np.array_equal(overlay.mask("fts_head", q, q, turned), overlay.mask("fts_head", q, q, modelled))
            assert not np.array_equal(overlay.mask("bay_aft_port", q, q, {**turned, "fovy": 40.0}),
                                      overlay.mask("bay_aft_port", q, q, {"fovy": 40.0}))
        finally:
            overlay.close()
    finally:
        station.stop()
        node.close()
