"""Video routing, the camera/light/video verbs over a MemoryBus, and the robot side's render thread."""

from __future__ import annotations

import io
import time

import pytest
from PIL import Image

from server.app import RenderSlot, RobotSide, RobotSideSettings
from server.bridge import SimNode
from server.bridge.mapping import state_message, state_payload
from server.bridge.video import RenderJob, VideoRouter, VideoSettings, encode_jpeg, parse_size
from server.protocol import Keys, MemoryBus, ProtocolError, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.test_server.conftest import ManualClock, send

CAMERAS = ("bay_fwd_port", "bay_aft_port", "rms_wrist", "fts_head")


# --- settings and routing (pure) ---------------------------------------------------------------------------


def test_video_size_and_settings_are_validated() -> None:
    assert parse_size("320x240") == (320, 240) and parse_size(" 640X480 ") == (640, 480)
    for bad in ("320", "320x", "axb", "320x240x3"):
        with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
            parse_size(bad)
    with pytest.raises(ValueError, match="outside"):
        VideoSettings(rate_hz=-1.0)
    with pytest.raises(ValueError, match="video size"):
        VideoSettings(width=8)
    assert not VideoSettings(rate_hz=0.0).enabled and VideoSettings().enabled
    assert VideoSettings().lost_after_s == 1.0 and VideoSettings(rate_hz=1.0).lost_after_s == 2.0
    assert VideoSettings().rate_hz == 15.0  # the default: three routed cameras at 15 frames/s (issue 12)


def test_routed_set_is_the_union_of_fresh_station_monitors() -> None:
    r = VideoRouter(CAMERAS, panel_ttl_s=3.0)
    assert r.routed(0.0) == ()
    r.note_panel("afd", {"primary": "fts_head", "secondary_1": None, "secondary_2": "rms_wrist"}, now=0.0)
    unknown = r.note_panel("ssf", {"primary": "bay_aft_port", "secondary_1": "bay_keel"}, now=1.0)
    assert unknown == ("bay_keel",)
    assert r.routed(1.0) == ("bay_aft_port", "rms_wrist", "fts_head")  # camera order, unknown ignored
    r.note_panel("afd", {"primary": "fts_head", "secondary_1": None, "secondary_2": None}, now=2.0)
    assert r.routed(2.0) == ("bay_aft_port", "fts_head")  # a newer panel replaces the station's routing
    assert r.routed(4.0) == ("bay_aft_port", "fts_head")
    assert r.routed(4.5) == ("fts_head",)  # ssf silent for more than 3 s
    assert r.routed(5.5) == ()
    assert r.routed_since("fts_head") is None


def test_video_requests_expire_and_only_ever_extend() -> None:
    r = VideoRouter(CAMERAS)
    assert r.request(["rms_wrist"], 5.0, now=10.0) == 15.0
    r.request(["rms_wrist", "fts_head"], 1.0, now=11.0)  # does not shorten rms_wrist
    assert r.routed(11.5) == ("rms_wrist", "fts_head")
    assert r.routed_since("rms_wrist") == 11.5
    assert r.routed(12.5) == ("rms_wrist",)
    assert r.routed(15.0) == ()
    for cameras, ttl, fragment in ((["bay_keel"], 5.0, "unknown camera 'bay_keel'"),
                                   ([], 5.0, "at least one camera"),
                                   (["fts_head"], 61.0, r"ttl_s 61 is outside \(0, 60\]"),
                                   (["fts_head"], 0.0, "outside")):
        with pytest.raises(ProtocolError, match=fragment):
            r.request(cameras, ttl, now=20.0)
    assert r.routed(20.0) == ()


def test_render_slot_keeps_only_the_newest_job() -> None:
    slot = RenderSlot()
    assert slot.take(timeout=0.01) is None
    jobs = [RenderJob(i, None, ("fts_head",)) for i in range(3)]  # type: ignore[arg-type]
    for job in jobs:
        slot.put(job)
    assert slot.take(timeout=0.01) is jobs[-1] and slot.replaced == 2
    slot.close()
    assert slot.take(timeout=1.0) is None


def test_jpeg_encoding_round_trips_the_size() -> None:
    import numpy as np

    rgb = np.zeros((240, 320, 3), dtype=np.uint8)
    rgb[:, 160:] = 200
    img = Image.open(io.BytesIO(encode_jpeg(rgb, 70)))
    assert img.format == "JPEG" and img.size == (320, 240)
    back = np.asarray(img.convert("RGB"), dtype=float)
    assert abs(back[:, :150].mean()) < 3 and abs(back[:, 170:].mean() - 200) < 3  # the picture, not just a size
    flipped = Image.open(io.BytesIO(encode_jpeg(rgb[::-1, ::-1], 70)))  # a strided view encodes as the image
    assert np.asarray(flipped.convert("L"), dtype=float)[:, :150].mean() > 190


@pytest.mark.parametrize(("shape", "dtype", "quality", "fragment"), [
    ((240, 320), "uint8", 70, r"\(H, W, 3\) uint8, got \(240, 320\)"),
    ((240, 320, 4), "uint8", 70, r"got \(240, 320, 4\)"),
    ((240, 320, 3), "float32", 70, "float32"),
    ((240, 320, 3), "uint8", 0, "JPEG quality 0 is outside 1..95"),
    ((240, 320, 3), "uint8", 96, "JPEG quality 96"),
])
def test_jpeg_encoding_refuses_what_is_not_an_rgb_image(shape: tuple[int, ...], dtype: str, quality: int,
                                                        fragment: str) -> None:
    import numpy as np

    with pytest.raises(ValueError, match=fragment):
        encode_jpeg(np.zeros(shape, dtype=dtype), quality)


# --- SimNode over a MemoryBus --------------------------------------------------------------------------------


@pytest.fixture
def node(world):
    world.reset()
    bus = MemoryBus()
    clock = ManualClock()
    n = SimNode(SimLoop(world), bus, Keys(), state_rate_hz=60.0, clock=lambda: 1.7e9, video=VideoSettings(),
                monotonic=clock)
    n.fake_clock = clock  # type: ignore[attr-defined]
    n.states = []  # type: ignore[attr-defined]
    n.jobs = []  # type: ignore[attr-defined]
    n.video.sink = n.jobs.append  # type: ignore[attr-defined]
    bus.subscribe("fts/state", lambda s: n.states.append(codec.decode(m.State, s.payload)))  # type: ignore[attr-defined]
    yield n
    n.close()


def run(node: SimNode, seconds: float, tick: float = 0.02) -> None:
    for _ in range(round(seconds / tick)):
        node.fake_clock.t += tick  # type: ignore[attr-defined]
        node.step(tick)


def panel(station: str, **monitors: str | None) -> bytes:
    routing = {"primary": None, "secondary_1": None, "secondary_2": None, **monitors}
    return codec.encode(m.PanelState(station=station, page="MAIN", switches=(), monitors=routing,
                                     master_alarm=False))


def test_camera_ptz_verb_moves_the_camera_and_state_reports_it(node: SimNode) -> None:
    reply = send(node, "camera_ptz", {"camera": "bay_aft_stbd", "pan": -20, "station": "afd"})
    assert reply == {"ok": True, "camera": "bay_aft_stbd", "pan": -20.0, "tilt": 0.0, "fovy": 40.0}
    run(node, 2.0)
    assert node.states[-1].cameras["bay_aft_stbd"] == m.PtzSample(-20.0, 0.0, 40.0)
    assert set(node.states[-1].cameras) == {"bay_fwd_port", "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd",
                                            "rms_elbow", "fts_head"}


@pytest.mark.parametrize(
    ("verb", "payload", "fragment"),
    [
        ("camera_ptz", {"camera": "bay_aft_stbd", "pan": 200.0}, "outside its limits [-170, 170]"),
        ("camera_ptz", {"camera": "bay_aft_stbd", "pan": 10.0, "tilt": 85.0}, "tilt 85 deg"),
        ("camera_ptz", {"camera": "fts_aux", "pan": 10.0}, "has no pan/tilt/zoom"),
        ("camera_ptz", {"camera": "bay_aft_stbd"}, "at least one of pan, tilt, fovy"),
        ("camera_ptz", {"camera": "bay_aft_stbd", "zoom": 2}, "unknown field 'zoom'"),
        ("camera_ptz", b'{"camera": "bay_aft_stbd", "pan": NaN}', "non-finite"),
        ("light", {"light": "sun", "level": 0.0}, "unknown light 'sun'"),
        ("light", {"light": "fts_worklight_left", "level": 2.0}, "outside [0, 1]"),
        ("light", {"light": "fts_worklight_left", "state": "on"}, "unknown field 'state'"),
        ("video_request", {"cameras": ["bay_keel"]}, "unknown camera 'bay_keel'"),
        ("video_request", {"cameras": ["fts_head"], "ttl_s": 120}, "outside (0, 60]"),
        ("video_request", {"cameras": "fts_head"}, "expected a list"),
    ],
)
def test_bad_camera_light_and_video_commands_are_refused_and_change_nothing(node: SimNode, verb: str,
                                                                           payload: object, fragment: str) -> None:
    run(node, 0.05)
    before = node.states[-1]
    reply = send(node, verb, payload)
    assert reply["ok"] is False and fragment in reply["error"], reply
    run(node, 0.2)
    after = node.states[-1]
    assert after.cameras == before.cameras and after.lights == before.lights
    assert node.video.router.routed(node.fake_clock.t) == ()  # type: ignore[attr-defined]


def test_light_verb_sets_levels_and_refuses_a_light_past_the_renderer_limit(node: SimNode) -> None:
    assert send(node, "light", {"light": "bay_flood_aft_port", "level": m.LIGHT_DIM_LEVEL}) == {
        "ok": True, "light": "bay_flood_aft_port", "level": 0.3}
    reply = send(node, "light", {"light": "bay_flood_aft_stbd", "level": 1})
    assert not reply["ok"] and "at most 7" in reply["error"] and "bay_flood_aft_port" in reply["error"]
    run(node, 0.05)
    assert node.states[-1].lights["bay_flood_aft_port"] == 0.3 and node.states[-1].lights["bay_flood_aft_stbd"] == 0
    assert send(node, "light", {"light": "fts_worklight_right", "level": 0})["ok"]
    assert send(node, "light", {"light": "bay_flood_aft_stbd", "level": 1})["ok"]


def test_station_panels_route_cameras_to_the_render_sink(node: SimNode) -> None:
    node.bus.put("fts/station/afd/panel", panel("afd", secondary_1="fts_head"))
    node.bus.put("fts/station/ssf/panel", b"{not a panel")
    run(node, 0.3)
    assert node.jobs and all(job.cameras == ("fts_head",) for job in node.jobs)  # type: ignore[attr-defined]
    expected = 0.3 * node.video.settings.rate_hz  # one job per video period of sim time, give or take one
    assert expected - 1 <= len(node.jobs) <= expected + 1 and node.video.bad_panels == 1  # type: ignore[attr-defined]
    seqs = [job.seq for job in node.jobs]  # type: ignore[attr-defined]
    assert seqs == sorted(seqs) and node.jobs[-1].snapshot.qpos.shape == node.loop.world.data.qpos.shape  # type: ignore[attr-defined]
    run(node, 3.2)  # afd falls silent: its routing expires
    count = len(node.jobs)  # type: ignore[attr-defined]
    run(node, 0.5)
    assert len(node.jobs) == count and node.video.routed == ()  # type: ignore[attr-defined]


def test_video_request_streams_without_a_station_until_its_ttl(node: SimNode) -> None:
    reply = send(node, "video_request", {"cameras": ["rms_wrist", "bay_aft_port"], "ttl_s": 1.0})
    assert reply == {"ok": True, "cameras": ["rms_wrist", "bay_aft_port"], "ttl_s": 1.0, "rate_hz": 15.0,
                     "width": 320, "height": 240}
    run(node, 0.5)
    assert node.jobs[-1].cameras == ("bay_aft_port", "rms_wrist")  # type: ignore[attr-defined]
    run(node, 1.0)
    assert node.video.routed == ()


def test_a_routed_camera_without_frames_raises_feed_lost_until_frames_come(node: SimNode) -> None:
    frames: list = []
    node.bus.subscribe("fts/video/*", frames.append)
    send(node, "video_request", {"cameras": ["fts_head"], "ttl_s": 10})
    run(node, 0.9)
    assert not any(c.id.startswith("camera_feed_lost") for c in node.states[-1].cw)
    run(node, 0.3)
    lost = [c for c in node.states[-1].cw if c.id == "camera_feed_lost/fts_head"]
    assert lost and lost[0].level == "caution" and lost[0].text == "FTS_HEAD FEED LOST"
    snap = node.loop.snapshot()
    import dataclasses

    snap = dataclasses.replace(snap, cautions=snap.cautions + node.video.cautions())
    fast = codec.decode(m.State, state_payload(snap, 9, None, clock=lambda: 2.0))
    assert fast == state_message(snap, 9, None, wall_time=2.0) and fast.cameras and fast.lights and fast.cw
    for _ in range(2):
        node.video.publish_frame("fts_head", b"\xff\xd8jpeg", 1.25, 320, 240)
    run(node, 0.05)
    assert not any(c.id.startswith("camera_feed_lost") for c in node.states[-1].cw)
    assert [f.key for f in frames] == ["fts/video/fts_head"] * 2 and frames[0].payload == b"\xff\xd8jpeg"
    attachments = [codec.decode(m.VideoFrame, f.attachment) for f in frames]
    assert [a.seq for a in attachments] == [1, 2]
    assert attachments[0] == m.VideoFrame(seq=1, sim_time=1.25, camera="fts_head", width=320, height=240,
                                          wall_time=1.7e9)


def test_info_describes_video_ptz_and_the_light_limit(node: SimNode) -> None:
    info = codec.decode(m.Info, node.bus.request("fts/info", b""))
    assert {"camera_ptz", "light", "video_request"} <= set(info.verbs)
    assert info.video == m.VideoInfo(rate_hz=15.0, width=320, height=240, format="jpeg", cameras=info.cameras,
                                     panel_ttl_s=3.0, request_max_ttl_s=60.0)
    assert len(info.video.cameras) == 10
    assert info.ptz["bay_fwd_port"] == m.PtzInfo((-170.0, 170.0), (-80.0, 80.0), (8.0, 60.0), 15.0, 15.0, 10.0)
    assert set(info.ptz) == {"bay_fwd_port", "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd", "rms_elbow", "fts_head"}
    assert info.lights_on_max == 7 and len(info.lights) == 8


def test_video_off_refuses_video_request_and_subscribes_nothing(world) -> None:
    bus = MemoryBus()
    n = SimNode(SimLoop(world), bus, Keys())
    try:
        reply = send(n, "video_request", {"cameras": ["fts_head"]})
        assert not reply["ok"] and "video is off" in reply["error"]
        assert codec.decode(m.Info, bus.request("fts/info", b"")).video.rate_hz == 0.0
        assert send(n, "camera_ptz", {"camera": "rms_elbow", "tilt": -10})["ok"]  # cameras still move
    finally:
        n.close()


def test_old_state_payloads_without_cameras_or_lights_still_decode() -> None:
    old = b'{"seq":1,"sim_time":0.5,"wall_time":1.0,"joints":{},"mode":{},"estop":false,"cw":[],"authority":null}'
    state = codec.decode(m.State, old)
    assert state.cameras == {} and state.lights == {}


# --- the robot side's render thread, in process -----------------------------------------------------------------


def test_robot_side_renders_requested_cameras_on_its_render_thread() -> None:
    bus = MemoryBus()
    frames: dict[str, list] = {}
    bus.subscribe("fts/video/*", lambda s: frames.setdefault(s.key.rsplit("/", 1)[1], []).append(s))
    side = RobotSide(bus, RobotSideSettings(video=VideoSettings(rate_hz=20.0, width=160, height=120))).start()
    try:
        reply = codec.loads(bus.request("fts/station/afd/cmd/video_request", b'{"cameras": ["fts_head"], "ttl_s": 10}'))
        assert reply["ok"], reply
        deadline = time.monotonic() + 15.0
        while len(frames.get("fts_head", [])) < 6 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        side.stop()
    got = frames.get("fts_head", [])
    assert len(got) >= 6 and set(frames) == {"fts_head"}
    meta = [codec.decode(m.VideoFrame, s.attachment) for s in got]
    assert [a.seq for a in meta] == list(range(1, len(meta) + 1))
    assert all(b.sim_time >= a.sim_time for a, b in zip(meta, meta[1:], strict=False))
    assert Image.open(io.BytesIO(got[-1].payload)).size == (160, 120) and meta[-1].width == 160
    stats = side.render_stats
    assert stats.frames >= 6 and stats.errors == 0 and stats.init_s > 0
    video = side.node.diagnostics()["video"]  # fts/diagnostics: where a frame's time goes
    assert video["frames"] == stats.frames and video["jobs"] == stats.jobs and video["errors"] == 0
    assert video["render_s"] > 0 and video["encode_s"] > 0 and video["publish_s"] > 0
