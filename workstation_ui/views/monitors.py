"""The primary (9 in) and two secondary (5 in) monitors (seed WH-09, WH-17..20): camera video with the
camera's name burned in and its frame age beside it."""

from __future__ import annotations

import io
from collections.abc import Callable

import numpy as np
import viser
from PIL import Image, ImageDraw

from workstation_ui.model.features.cameras import Cameras

BLANK_SIZE = (240, 320)
FrameSource = Callable[[str], "tuple[int, bytes] | None"]
"""camera -> (seq, JPEG bytes) of its newest frame, or None."""


def blank(text: str) -> np.ndarray:
    img = Image.new("RGB", (BLANK_SIZE[1], BLANK_SIZE[0]), (8, 10, 12))
    draw = ImageDraw.Draw(img)
    draw.text((BLANK_SIZE[1] // 2 - 4 * len(text), BLANK_SIZE[0] // 2 - 6), text, fill=(110, 120, 110))
    return np.asarray(img)


def with_label(jpeg: bytes, label: str) -> np.ndarray:
    """Decodes a frame and burns the camera label into its top-left corner, as a CCTV character generator
    would, so the name travels with the picture."""
    img = Image.open(io.BytesIO(jpeg)).convert("RGB")
    draw = ImageDraw.Draw(img)
    w = 7 * len(label) + 8
    draw.rectangle((2, 2, 2 + w, 16), fill=(0, 0, 0))
    draw.text((6, 4), label, fill=(255, 255, 255))
    return np.asarray(img)


class MonitorView:
    """One monitor: the routed camera's newest frame and a caption with the camera and frame age."""

    def __init__(self, gui: viser.GuiApi, cameras: Cameras, monitor: str, title: str,
                 frames: FrameSource, note: Callable[[], str] | None = None) -> None:
        self._cameras, self.monitor, self._title, self._frames = cameras, monitor, title, frames
        self._note = note  # appended to the caption: what the picture carries besides video
        self.caption = gui.add_markdown(f"**{title}**")
        self.image = gui.add_image(blank("NO CAMERA"), format="jpeg", jpeg_quality=80)
        self._shown: tuple[str | None, int] | None = None

    def refresh(self, captions: bool = True) -> None:
        """Shows a new frame if one came; the caption (frame age) only when ``captions``."""
        camera = self._cameras.monitors.get(self.monitor)
        label = self._cameras.camera_label(camera)
        frame = self._frames(camera) if camera else None
        key = (camera, frame[0] if frame else -1)
        if key != self._shown:
            self._shown = key
            if camera is None:
                self.image.image = blank("NO CAMERA")
            elif frame is None:
                self.image.image = blank(f"{label}: NO SIGNAL")
            else:
                try:
                    self.image.image = with_label(frame[1], label)
                except (OSError, ValueError):  # a corrupt frame: keep the last good picture
                    pass
        if not captions and self.caption.content.startswith(f"**{self._title}** · {label} "):
            return
        age = self._cameras.frame_age(camera) if camera else None
        if camera is None:
            text = f"**{self._title}** · no camera"
        elif camera not in self._cameras.frames:
            text = f"**{self._title}** · {label} (`{camera}`) · waiting for video"
        else:
            stale = " · **NO SIGNAL**" if age is not None and age > 2.0 else ""
            text = f"**{self._title}** · {label} (`{camera}`) · frame age {age:.1f} s{stale}"
        note = self._note() if self._note is not None else ""
        if note:
            text += f" · {note}"
        if self.caption.content != text:
            self.caption.content = text
