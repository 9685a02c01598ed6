"""MonitorView on a real ViserServer, no browser: frames go to the page as sent, the label follows routing."""

from __future__ import annotations

import io

import numpy as np
import pytest
import viser
from PIL import Image

from server.bridge.video import encode_jpeg
from server.protocol import MemoryBus
from tests.conftest import free_port
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel
from workstation_ui.views.monitors import MonitorView, blank, is_complete_jpeg


def jpeg(value: int) -> bytes:
    return encode_jpeg(np.full((240, 320, 3), value, dtype=np.uint8), 70)


@pytest.fixture
def monitor():
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    frames: dict[str, tuple[int, bytes]] = {}
    view = MonitorView(server.gui, model.cameras, "secondary_2", "SEC 2", frames.get)
    yield model, view, frames
    server.stop()


def test_a_frame_reaches_the_page_as_sent_with_the_camera_label_beside_it(monitor) -> None:
    model, view, frames = monitor
    camera = model.cameras.monitors["secondary_2"]
    label = model.cameras.camera_label(camera)
    view.refresh()
    assert view.image.label == label and view.image._format == "jpeg"
    assert Image.open(io.BytesIO(view.image._data)).size == (320, 240)  # NO SIGNAL until a frame comes
    frames[camera] = (1, jpeg(40))
    model.cameras.apply_frame(camera, 1, 0.5)
    view.refresh()
    assert view.image._data == jpeg(40), "the robot side's bytes, neither decoded nor encoded again"
    assert f"SEC 2 · {label} ({camera})" in view.caption_text and view.caption.content.count("<code>") == 1


def test_the_label_and_picture_follow_a_reroute(monitor) -> None:
    model, view, frames = monitor
    frames["bay_aft_port"] = (7, jpeg(200))
    view.refresh()
    model.cameras.route("secondary_2", "bay_aft_port")
    view.refresh()
    assert view.image.label == "AFT P" and view.image._data == jpeg(200)
    model.cameras.route("secondary_2", None)
    view.refresh()
    assert view.image.label == "--" and "no camera" in view.caption.content
    assert Image.open(io.BytesIO(view.image._data)).size == (320, 240)


def test_a_corrupt_frame_keeps_the_last_good_picture(monitor) -> None:
    model, view, frames = monitor
    model.cameras.route("secondary_2", "rms_wrist")
    good = jpeg(90)
    frames["rms_wrist"] = (1, good)
    view.refresh()
    assert view.image._data == good
    for seq, bad in enumerate((good[: len(good) // 2], b"\xff\xd8not a jpeg\xff\xd9", b""), start=2):
        assert not is_complete_jpeg(bad)
        frames["rms_wrist"] = (seq, bad)
        view.refresh()
        assert view.image._data == good
    assert view.bad_frames == 3
    frames["rms_wrist"] = (9, jpeg(10))
    view.refresh()
    assert view.image._data == jpeg(10)


def test_blank_pictures_are_made_once_and_cannot_be_changed() -> None:
    img = blank("NO CAMERA")
    assert img is blank("NO CAMERA") and img.shape == (240, 320, 3) and not img.flags.writeable
