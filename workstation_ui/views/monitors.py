"""The primary (9 in) and two secondary (5 in) monitors (seed WH-09, WH-17..20): camera video with the
camera's name drawn by the page above the picture and its frame age in the caption.

A frame goes to the browser as the robot side's JPEG bytes, untouched: the station neither decodes nor
re-encodes video. The name a CCTV character generator would burn into the picture is the image element's
label instead, which the page draws above the picture and which follows a re-route at once. (Burning it in
cost a decode, a draw and a re-encode per frame and monitor, 1.3-1.8 ms at 320 x 240; ``bench/cameras.py``
measures both.)

Layout (issue 20): the primary monitor's picture fills the width of its column, and the two secondaries sit side
by side under it, each half that width, so the primary has about four times a secondary's area (the ISS robotic
workstation's camera views dominate its screen; seed WH-09: one 9 in and two 5 in monitors). viser draws an
image at its own size, so :data:`MONITOR_CSS` (one ``<style>`` in the page) scales the pictures up and puts
the secondaries' tab in two columns; each caption element is the anchor it finds them by. If a viser upgrade
changes its page structure, the pictures show at 320 x 240, stacked, and every monitor still works.
"""

from __future__ import annotations

import html
from collections.abc import Callable
from functools import cache

import numpy as np
import simplejpeg
import viser
from PIL import Image, ImageDraw

from workstation_ui.model.features.cameras import Cameras

BLANK_SIZE = (240, 320)
FrameSource = Callable[[str], "tuple[int, bytes] | None"]
"""camera -> (seq, JPEG bytes) of its newest frame, or None."""


@cache
def blank(text: str) -> np.ndarray:
    """A dark picture with ``text`` in the middle (shown while a monitor has no camera or no video); cached,
    since the same few are shown again and again. Treat it as read-only."""
    img = Image.new("RGB", (BLANK_SIZE[1], BLANK_SIZE[0]), (8, 10, 12))
    draw = ImageDraw.Draw(img)
    draw.text((BLANK_SIZE[1] // 2 - 4 * len(text), BLANK_SIZE[0] // 2 - 6), text, fill=(110, 120, 110))
    out = np.asarray(img)
    out.flags.writeable = False
    return out


CAPTION_CLASS = "fts-monitor-caption"
_CAPTION_CSS = "font-size:12px;line-height:15px;color:#c8c8c8"
# viser 1.1.1 puts each GUI element of a tab as one div (an HTML element's holds its content, an image element's
# its label's <p> and the <img>, max-width 100 %, height auto) in the tab's container div.
_ELEMENT = f"div:has(> .{CAPTION_CLASS}[data-monitor=%s])"
_TAB = f"div:has(> div > .{CAPTION_CLASS}[data-monitor=%s])"
MONITOR_CSS = (
    "<style>"
    # The primary's picture: the element after its caption's. As wide as the column, unless the window is too short
    # for it in the upper half (viser splits the column's height evenly between its two panels; 4:3 frames).
    f"{_ELEMENT % 'primary'} + div img{{width:min(100%,calc((50vh - 110px) * 4 / 3))!important;height:auto}}"
    # The primary display's six tabs in one row: labels without their icons, closer together.
    '[role=tablist]:has(> [role=tab][title="VIDEO"]) > [role=tab]{padding:0 0.5em!important}'
    '[role=tablist]:has(> [role=tab][title="VIDEO"]) > [role=tab] > div:first-child:has(svg){display:none!important}'

    # The secondaries' tab: caption over picture, SEC 1 in the left column and SEC 2 in the right.
    f"{_TAB % 'secondary_1'}{{display:grid!important;grid-template-columns:1fr 1fr;grid-template-rows:auto auto;"
    "grid-auto-flow:column;column-gap:4px;align-items:end}"
    f"{_TAB % 'secondary_1'} img{{width:100%!important;height:auto}}"
    "</style>"
)
"""The page's monitor layout; put once anywhere in the page (a ``<style>`` applies to the whole document)."""


def is_complete_jpeg(data: bytes) -> bool:
    """Whether ``data`` has a readable JPEG header and ends with the end-of-image marker: the cheap check
    (microseconds, no decoding) that keeps a corrupt or truncated frame off a monitor."""
    if len(data) < 4 or data[:2] != b"\xff\xd8" or data[-2:] != b"\xff\xd9":
        return False
    try:
        simplejpeg.decode_jpeg_header(data)
    except ValueError:
        return False
    return True


def show_jpeg(image: viser.GuiImageHandle, jpeg: bytes) -> None:
    """Sends ``jpeg`` to the browser as the image's content, as it came.

    viser's public ``image`` setter takes only an array and encodes it again; this sets the two image
    properties that setter ends with (``_format``, ``_data``: the wire format of viser 1.1.1, pinned in
    pyproject.toml), so a frame costs the station no decode and no encode. The handle's ``image`` array
    keeps the last picture set through the setter (a blank): frames are read from the frame source.
    """
    image._format = "jpeg"
    image._data = jpeg


class MonitorView:
    """One monitor: the routed camera's newest frame, labelled by the page with the camera's name, and a
    caption with the monitor, the camera and the frame age."""

    def __init__(self, gui: viser.GuiApi, cameras: Cameras, monitor: str, title: str,
                 frames: FrameSource, note: Callable[[], str] | None = None) -> None:
        self._cameras, self.monitor, self._title, self._frames = cameras, monitor, title, frames
        self._note = note  # appended to the caption: what the picture carries besides video
        self.caption = gui.add_html(self._caption_html(f"<b>{html.escape(title)}</b>"))
        self.caption_text = title
        """The caption as text (what the page shows in it)."""
        self.image = gui.add_image(blank("NO CAMERA"), label=cameras.camera_label(None), format="jpeg",
                                   jpeg_quality=80)
        self._shown: tuple[str | None, int] | None = None
        self.bad_frames = 0
        """Frames that were not complete JPEGs (the monitor kept its last good picture)."""

    def refresh(self, captions: bool = True) -> None:
        """Shows a new frame if one came, and the camera's label; the caption (frame age) only when
        ``captions``."""
        camera = self._cameras.monitors.get(self.monitor)
        label = self._cameras.camera_label(camera)
        if self.image.label != label:
            self.image.label = label
        frame = self._frames(camera) if camera else None
        key = (camera, frame[0] if frame else -1)
        if key != self._shown:
            self._shown = key
            if camera is None:
                self.image.image = blank("NO CAMERA")
            elif frame is None:
                self.image.image = blank(f"{label}: NO SIGNAL")
            elif is_complete_jpeg(frame[1]):
                show_jpeg(self.image, frame[1])
            else:  # a corrupt frame: keep the last good picture
                self.bad_frames += 1
        if not captions and self.caption_text.startswith(f"{self._title} · {label} "):
            return
        age = self._cameras.frame_age(camera) if camera else None
        title, name = f"<b>{html.escape(self._title)}</b>", html.escape(label)
        if camera is None:
            text, markup = f"{self._title} · no camera", f"{title} · no camera"
        elif camera not in self._cameras.frames:
            text = f"{self._title} · {label} ({camera}) · waiting for video"
            markup = f"{title} · {name} (<code>{html.escape(camera)}</code>) · waiting for video"
        else:
            stale = " · NO SIGNAL" if age is not None and age > 2.0 else ""
            text = f"{self._title} · {label} ({camera}) · frame age {age:.1f} s{stale}"
            markup = (f"{title} · {name} (<code>{html.escape(camera)}</code>) · frame age {age:.1f} s"
                      + (" · <b>NO SIGNAL</b>" if stale else ""))
        ptz = self._cameras.ptz_text(camera)  # the pointing, actual and commanded (issue 20)
        if ptz:
            text += f" · {ptz}"
            markup += f" · {html.escape(ptz)}"
        note = self._note() if self._note is not None else ""
        if note:
            text += f" · {note}"
            markup += f" · {html.escape(note)}"
        if self.caption_text != text:
            self.caption_text = text
            self.caption.content = self._caption_html(markup)

    def _caption_html(self, markup: str) -> str:
        return (f'<div class="{CAPTION_CLASS}" data-monitor="{html.escape(self.monitor, quote=True)}" '
                f'style="{_CAPTION_CSS}">{markup}</div>')
