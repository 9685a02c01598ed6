"""Robot-side video over real Zenoh: the robot side in its own process renders only what a station routes."""

from __future__ import annotations

import io
import threading
import time

import pytest
from PIL import Image

from server.protocol import codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from tests.test_integration.procs import robot_side

pytestmark = pytest.mark.zenoh


def panel_state(seq: int, **monitors: str | None) -> bytes:
    routing = {"primary": None, "secondary_1": None, "secondary_2": None, **monitors}
    return codec.encode(m.PanelState(station="itest", page="MAIN", switches=(), monitors=routing,
                                     master_alarm=False, seq=seq, wall_time=time.time()))


def test_a_routed_camera_streams_jpeg_frames_and_an_unrouted_one_does_not(tmp_path) -> None:
    log = tmp_path / "sim.log"
    with robot_side(log, "--video-rate", "10") as (_, client, _):
        info = client.info()
        assert info.video.rate_hz == 10.0 and (info.video.width, info.video.height) == (320, 240)
        assert "camera_ptz" in info.verbs and "fts_head" in info.video.cameras

        frames: dict[str, list[Sample]] = {}
        lock = threading.Lock()

        def on_frame(sample: Sample) -> None:
            with lock:
                frames.setdefault(sample.key.rsplit("/", 1)[1], []).append(sample)

        client.bus.subscribe("fts/video/*", on_frame)
        # The station's panel state, at least once a second as stations publish it; routes fts_head only.
        seq = 0
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            seq += 1
            client.bus.put("fts/station/itest/panel", panel_state(seq, secondary_1="fts_head"))
            time.sleep(0.25)
            with lock:
                if len(frames.get("fts_head", [])) >= 8:
                    break
        with lock:
            got = list(frames.get("fts_head", []))
            others = {k for k in frames if k != "fts_head"}
        assert len(got) >= 8, f"{len(got)} frames\n{log.read_text()[-2000:]}"
        assert not others, others  # nobody routed them: never rendered
        meta = [codec.decode(m.VideoFrame, s.attachment) for s in got]
        assert all(b.seq > a.seq for a, b in zip(meta, meta[1:], strict=False))
        assert all(a.camera == "fts_head" and (a.width, a.height) == (320, 240) for a in meta)
        img = Image.open(io.BytesIO(got[-1].payload))
        assert img.format == "JPEG" and img.size == (320, 240)
        state = client.wait_for_state()
        assert set(state.cameras) >= {"bay_fwd_port", "rms_elbow"} and "fts_worklight_left" in state.lights
        assert not any(c.id.startswith("camera_feed_lost") for c in state.cw)

        # Unrouting it stops the stream at the next video tick.
        client.bus.put("fts/station/itest/panel", panel_state(seq + 1))
        time.sleep(0.5)
        with lock:
            count = len(frames.get("fts_head", []))
        time.sleep(0.6)
        with lock:
            assert len(frames.get("fts_head", [])) == count
