"""The phantoms (seed MS-07) and the video overlay: the predicted robots beside the delayed ones in the bay,
the green review phantom, the predicted arm composited over the primary monitor's video, and the synthetic
view (seed WH-20: the scene generator's output routed to a monitor like a camera, the phantom in it).

:class:`Phantoms` owns the phantom views, the history of received states (to pose a delayed frame's camera as
it was when the frame was taken), the newest predicted joints, and the overlay thread's job slot and body.
The refresh thread calls :meth:`Phantoms.remember`, :meth:`Phantoms.offer` and :meth:`Phantoms.refresh`; the
predictor thread :meth:`Phantoms.set_phantom_q`; the overlay thread :meth:`Phantoms.composite_step`, which
also renders the synthetic view (:meth:`Phantoms.synthetic_step`) at :data:`SYNTHETIC_RATE_HZ` while some
monitor shows it: its EGL context is bound to that thread too (STACK-NOTES s.2), and the robot side is never
asked for it.
"""

from __future__ import annotations

import bisect
import logging
import math
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import viser

import robots
from server.protocol import messages as msg
from server.protocol.vocabulary import ORUS, SYNTHETIC
from server.threads import NewestSlot, Periodic
from workstation_ui.model.delay import CostMeter
from workstation_ui.model.features.cameras import SyntheticView
from workstation_ui.model.station import StationModel
from workstation_ui.predictor import Predictor
from workstation_ui.review import ProcedureReview
from workstation_ui.views.monitors import FrameSource
from workstation_ui.views.phantom import (
    OverlayUnavailableError,
    PhantomSceneView,
    SyntheticRenderer,
    VideoOverlay,
    is_robot_body,
)

_log = logging.getLogger(__name__)

STATE_HISTORY = 600
"""Received states kept by sim time (about 20 s at the refresh rate), to pose the camera of a delayed video
frame as it was when the frame was taken."""
OVERLAY_MAX_LAG_FRAMES = 3
"""The primary monitor shows the newest composite while it is at most this many frames behind the newest
raw frame, so the phantom does not flicker on and off when compositing is slower than the video."""
REVIEW_COLOR = (140, 255, 120)
"""The review phantom's green: not the predictive phantom's cyan, so the two are never confused."""
JOB_WAIT_S = 0.25
"""The overlay thread waits this long for a job before it looks at its stop flag again."""

SYNTHETIC_RATE_HZ = 10.0
"""The synthetic view's frame rate while a monitor shows it (assumption; one render costs about what a robot
camera's bay view does, about twice that with the phantom in it). A render that takes longer lowers the rate: the
schedule restarts after it rather than catching up."""
SYNTHETIC_SIZE = (320, 240)
"""The synthetic view's picture, the robot side's default video size (width, height)."""

Frames = Mapping[str, tuple[int, float, bytes, float]]
"""camera -> (seq, sim_time, JPEG, received) of its newest frame."""


@dataclass(frozen=True)
class SyntheticScene:
    """What the synthetic view draws, as the refresh thread last saw it (the overlay thread renders it)."""

    view: SyntheticView
    q: dict[str, float]
    free: dict[str, tuple[float, ...]]
    q_phantom: dict[str, float] | None
    sim_time: float


@dataclass(frozen=True)
class OverlayJob:
    camera: str
    seq: int
    jpeg: bytes
    width: int
    height: int
    q_camera: dict[str, float]
    q_phantom: dict[str, float]
    ptz: dict[str, float] | None


class Phantoms:
    """The predictive phantom, the review phantom and the video overlay of one station.

    Args:
        server: The viser server the phantoms are drawn in.
        model: The station model (PREDICT, the primary monitor, ``fts/info``'s video size, the review).
        predictor: What the HEALTH rows report of the predictor.
        predict_cost: The predictor step's cost, for HEALTH.
        review: The procedure review, whose pose the review phantom shows.
        video_overlay: Composite the phantom over the primary monitor's video (needs EGL).
        preview: The fly-to preview, whose pose the review phantom shows instead while the placed target has one.
        synthetic: Render the synthetic view while a monitor shows it (needs EGL).
    """

    def __init__(self, server: viser.ViserServer, model: StationModel, predictor: Predictor,
                 predict_cost: CostMeter, review: ProcedureReview, video_overlay: bool = True,
                 preview: ProcedureReview | None = None, synthetic: bool = True) -> None:
        self._model = model
        self._predictor = predictor
        self._predict_cost = predict_cost
        self._review = review
        self._preview = preview
        self.composite_cost = CostMeter()
        self.phantom_error: str | None = None
        self.overlay_error: str | None = None if video_overlay else "off (StationSettings.video_overlay)"
        self.overlay_frame_errors = 0
        self._lock = threading.Lock()
        self._phantom_q: tuple[int, dict[str, float]] | None = None  # serial, joints: the predictor's snapshot
        self._phantom_drawn = -1
        self._phantom_shown = False
        self._review_drawn: tuple[bool, int] | None = None  # (from the preview, serial) of the pose drawn
        self._review_shown = False
        self.history_t: deque[float] = deque(maxlen=STATE_HISTORY)  # sim_time of each state taken
        self.history: deque[tuple[dict[str, float], dict[str, dict[str, float]]]] = deque(maxlen=STATE_HISTORY)
        self.jobs: NewestSlot[OverlayJob] = NewestSlot()
        self._overlay_seq: tuple[str, int] | None = None
        self.composites: dict[str, tuple[int, bytes]] = {}
        self._overlay: VideoOverlay | None = None
        self._loop: Periodic | None = None
        self.synthetic_error: str | None = None if synthetic else "off (Phantoms synthetic=False)"
        self.synthetic_cost = CostMeter()
        self._synthetic_scene: SyntheticScene | None = None  # set by the refresh thread while a monitor shows it
        self._synthetic: SyntheticRenderer | None = None  # the overlay thread's
        self._synthetic_frame: tuple[int, float, bytes, float] | None = None  # seq, sim_time, JPEG, rendered
        self._synthetic_applied = 0
        self._synthetic_due = 0.0
        self.phantom: PhantomSceneView | None = None
        try:
            self.phantom = PhantomSceneView(server, robots.load_scene_model(), root="/phantom")
            self.phantom.set_visible(False)
        except Exception as exc:  # the station is still usable without it; HEALTH says why
            _log.exception("phantom view failed")
            self.phantom_error = f"phantom view failed: {exc}"
        self.review_phantom: PhantomSceneView | None = None
        try:
            scene_model = robots.load_scene_model()
            self.review_phantom = PhantomSceneView(
                server, scene_model, root="/review", color=REVIEW_COLOR, opacity=0.4,
                bodies=lambda b: is_robot_body(scene_model, b) or scene_model.body(b).name in ORUS)
            self.review_phantom.set_visible(False)
        except Exception:  # the review still runs and the step list still follows it
            _log.exception("review phantom view failed")

    # --- the predictor's snapshot (predictor thread) -------------------------------------------------------

    def set_phantom_q(self, q: dict[str, float]) -> None:
        with self._lock:
            serial = self._phantom_q[0] + 1 if self._phantom_q is not None else 0
            self._phantom_q = (serial, q)

    def phantom_q(self) -> dict[str, float] | None:
        """The newest snapshot of the predicted joints (what the phantom shows), None before the first."""
        with self._lock:
            return dict(self._phantom_q[1]) if self._phantom_q is not None else None

    # --- received states (refresh thread) -------------------------------------------------------------

    def remember(self, state: msg.State) -> None:
        if self.history_t and state.sim_time < self.history_t[-1]:
            self.history_t.clear()  # the robot side restarted: its sim time began again
            self.history.clear()
        cameras = {name: {"pan": c.pan, "tilt": c.tilt, "fovy": c.fovy} for name, c in state.cameras.items()}
        self.history_t.append(state.sim_time)
        self.history.append(({name: j.q for name, j in state.joints.items()}, cameras))

    def delayed_at(self, sim_time: float) -> tuple[dict[str, float], dict[str, dict[str, float]]] | None:
        """Joint positions and camera pointing of the received state nearest ``sim_time``, or None."""
        times = self.history_t
        if not times:
            return None
        i = bisect.bisect_left(times, sim_time)
        if i == len(times) or (i > 0 and sim_time - times[i - 1] <= times[i] - sim_time):
            i -= 1
        return self.history[i]

    # --- the video overlay ----------------------------------------------------------------------------

    def overlay_shown(self) -> bool:
        return self.overlay_error is None and self._model.link.phantom_wanted()

    def offer(self, frames: Frames) -> None:
        """Hands the overlay thread the primary monitor's newest frame, once per frame, while it shows."""
        info = self._model.info
        if not self.overlay_shown() or info is None or info.video is None:
            return
        camera = self._model.cameras.primary
        frame = frames.get(camera) if camera else None
        snapshot = self._phantom_q
        if camera is None or frame is None or snapshot is None or self._overlay_seq == (camera, frame[0]):
            return
        delayed = self.delayed_at(frame[1])
        if delayed is None:
            return
        self._overlay_seq = (camera, frame[0])
        self.jobs.put(OverlayJob(camera, frame[0], frame[2], info.video.width, info.video.height, delayed[0],
                                 snapshot[1], delayed[1].get(camera)))

    def frame_of(self, raw: FrameSource) -> FrameSource:
        """A monitor's frame source: the synthetic view's newest picture for :data:`SYNTHETIC`, else ``raw``'s."""

        def frame_of(camera: str) -> tuple[int, bytes] | None:
            if camera == SYNTHETIC:
                frame = self._synthetic_frame
                return (frame[0], frame[2]) if frame is not None else None
            return raw(camera)

        return frame_of

    def primary_frame_of(self, raw: FrameSource) -> FrameSource:
        """The primary monitor's frame source: the newest composite with the phantom while the overlay is on."""
        raw = self.frame_of(raw)

        def frame_of(camera: str) -> tuple[int, bytes] | None:
            frame = raw(camera)
            if frame is not None and self.overlay_shown():
                composite = self.composites.get(camera)
                if composite is not None and frame[0] - composite[0] <= OVERLAY_MAX_LAG_FRAMES:
                    return composite
            return frame

        return frame_of

    def composite_once(self, job: OverlayJob, overlay: Any) -> None:
        t0 = time.perf_counter()
        out = overlay.composite(job.jpeg, job.camera, job.q_camera, job.q_phantom, job.ptz)
        self.composite_cost.add(time.perf_counter() - t0)
        self.composites[job.camera] = (job.seq, out)

    def overlay_loop(self, name: str) -> Periodic | None:
        """The overlay thread (None with both the overlay and the synthetic view off): the only one that touches
        the overlay and the synthetic view's renderer, whose EGL contexts are bound to it."""
        if self.overlay_error is not None and self.synthetic_error is not None:
            return None
        self._loop = Periodic(name, 0.0, self.composite_step)
        return self._loop

    def composite_step(self) -> None:
        """One step of the overlay thread: waits for a job and composites it, and renders the synthetic view
        when its next frame is due."""
        wait = JOB_WAIT_S
        if self._synthetic_scene is not None:
            wait = max(0.0, min(wait, self._synthetic_due - time.monotonic()))
        job = self.jobs.take(wait)
        if self.jobs.closed:
            self._close_overlay()
            self._close_synthetic()
            return
        now = time.monotonic()
        if self._synthetic_scene is not None and now >= self._synthetic_due:
            # A fixed schedule, restarted after a stall rather than catching up with a burst.
            self._synthetic_due = max(self._synthetic_due + 1.0 / SYNTHETIC_RATE_HZ, now)
            self.synthetic_step()
        if job is None:
            return
        try:
            if self._overlay is None:
                self._overlay = VideoOverlay(robots.load_scene_model(), job.width, job.height)
            self.composite_once(job, self._overlay)
        except OverlayUnavailableError as exc:
            self.overlay_error = f"off: {exc}"
            _log.warning("video overlay off: %s", exc)
            self._close_overlay()
            if self._loop is not None and self.synthetic_error is not None:
                self._loop.stop_event.set()  # nothing more to do on this thread
        except Exception as exc:  # one bad frame (corrupt JPEG, odd size): skip it, keep going
            self.overlay_frame_errors += 1
            if self.overlay_frame_errors == 1:
                _log.warning("video overlay: frame skipped: %s", exc)

    def synthetic_step(self) -> None:
        """Renders the synthetic view's scene as the refresh last left it (overlay thread; a test's own thread
        when the station is not started); a renderer that cannot be made turns the view off, HEALTH says why."""
        scene = self._synthetic_scene
        if scene is None or self.synthetic_error is not None:
            return
        t0 = time.perf_counter()
        try:
            if self._synthetic is None:
                self._synthetic = SyntheticRenderer(robots.load_scene_model(), *SYNTHETIC_SIZE)
            jpeg = self._synthetic.render_jpeg(scene.view, scene.q, scene.free, scene.q_phantom)
        except OverlayUnavailableError as exc:
            self.synthetic_error = f"off: {exc}"
            _log.warning("synthetic view off: %s", exc)
            self._close_synthetic()
            return
        self.synthetic_cost.add(time.perf_counter() - t0)
        seq = self._synthetic_frame[0] + 1 if self._synthetic_frame is not None else 1
        self._synthetic_frame = (seq, scene.sim_time, jpeg, time.monotonic())  # one reference: atomic

    def _close_synthetic(self) -> None:
        if self._synthetic is not None:
            self._synthetic.close()
            self._synthetic = None

    def _close_overlay(self) -> None:
        if self._overlay is not None:
            self._overlay.close()
            self._overlay = None

    def close(self) -> None:
        """Stops the overlay thread's wait; it releases the overlay on its own thread."""
        if self._loop is not None:
            self._loop.stop_event.set()
        if self._synthetic is not None:
            # A station driven step by step rendered on the caller's thread: released here. The overlay thread's
            # refuses (another thread) and is released by that thread when it sees the slot closed.
            try:
                self._close_synthetic()
            except RuntimeError:
                pass
        self.jobs.close()

    # --- drawing (refresh thread) -----------------------------------------------------------------------

    def refresh(self) -> None:
        self._refresh_phantom()
        self._refresh_review_phantom()
        self._refresh_synthetic()

    def _refresh_synthetic(self) -> None:
        """Hands the overlay thread the scene to draw while a monitor shows the synthetic view (nothing is
        rendered otherwise), and records each new picture as the synthetic camera's frame (feed health, age)."""
        model = self._model
        frame = self._synthetic_frame
        if frame is not None and frame[0] != self._synthetic_applied:
            self._synthetic_applied = frame[0]
            model.apply_frame(SYNTHETIC, frame[0], frame[1], received_at=frame[3])
        state = model.state
        if self.synthetic_error is not None or SYNTHETIC not in model.cameras.monitors.values() or state is None:
            self._synthetic_scene = None
            return
        snapshot = self._phantom_q
        phantom = snapshot[1] if snapshot is not None and model.link.phantom_wanted() else None
        free = {obj: tuple(pose) for obj in ORUS if (pose := state.poses.get(obj)) is not None}
        self._synthetic_scene = SyntheticScene(model.cameras.synthetic, model.link.displayed_q(), free, phantom,
                                               state.sim_time)

    def _refresh_phantom(self) -> None:
        if self.phantom is None:
            return
        wanted = self._model.link.phantom_wanted()
        if wanted != self._phantom_shown:
            self.phantom.set_visible(wanted)
            self._phantom_shown = wanted
        snapshot = self._phantom_q
        if snapshot is not None and snapshot[0] != self._phantom_drawn:
            self._phantom_drawn = snapshot[0]
            self.phantom.update(snapshot[1])  # hidden, it only keeps the values

    def _refresh_review_phantom(self) -> None:
        if self.review_phantom is None:
            return
        # One green phantom for both: the fly-to's preview while the placed target has one (the operator's
        # latest question), else the selected procedure's review.
        previewing = self._preview is not None and self._model.rms.preview_phantom_wanted()
        wanted = previewing or self._model.procedures.review_phantom_wanted()
        pose = self._preview.pose() if previewing and self._preview is not None else self._review.pose()
        if pose is not None and (previewing, pose[0]) != self._review_drawn:
            self._review_drawn = (previewing, pose[0])
            self.review_phantom.update(pose[1])  # hidden, it only keeps the values
            for obj, p in pose[2].items():
                self.review_phantom.update_free(obj, p[:3], p[3:])
        if wanted != self._review_shown:
            self.review_phantom.set_visible(wanted)
            self._review_shown = wanted

    # --- HEALTH and diagnostics ---------------------------------------------------------------------------

    def health_rows(self) -> list[tuple[str, str]]:
        p = self._predictor
        if self.phantom_error is not None:
            phantom = f"**{self.phantom_error}**"
        elif self._model.link.phantom_wanted():
            phantom = f"shown, leading by {p.lead_s:.1f} s"
        else:
            phantom = "hidden (PREDICT off or no delay)"
        overlay = (f"**{self.overlay_error}**" if self.overlay_error is not None
                   else "on the primary monitor" if self.overlay_shown() else "idle (shows with the phantom)")
        review = self._model.procedures.review
        reviewed = "none" if review is None else (
            f"{review.name} · {review.state} · {review.sim_s:.1f} s reviewed in {review.wall_s:.1f} s "
            f"({review.speed:g}x)")
        synthetic = (f"**{self.synthetic_error}**" if self.synthetic_error is not None
                     else f"rendering, {1000 * self.synthetic_cost.mean_s:.0f} ms a frame"
                     if self._synthetic_scene is not None else "idle (renders while a monitor shows SYNTH)")
        rows = [("predictor", f"{p.resyncs} re-syncs · divergence {math.degrees(p.divergence):.2f} deg · step "
                              f"{1000 * self._predict_cost.mean_s:.1f} ms mean"),
                ("predictions refused", refusals_text(p.refused, p.last_refusal)),
                ("phantom", phantom), ("video overlay", overlay), ("synthetic view", synthetic),
                ("procedure review", f"{reviewed} · thread busy {self._review.wall_busy_s:.1f} s in all")]
        if self._preview is not None:
            preview = self._model.rms.preview
            previewed = "none" if preview is None else (
                f"{preview.state} · {preview.sim_s:.1f} s previewed in {preview.wall_s:.1f} s ({preview.speed:g}x)")
            rows.append(("fly-to preview", f"{previewed} · thread busy {self._preview.wall_busy_s:.1f} s in all"))
        return rows

    def diagnostics(self) -> list[str]:
        lines = [f"Predictor step: {self._predict_cost.describe()}",
                 f"Video overlay composite: {self.composite_cost.describe()}"
                 + (f"; {self.overlay_frame_errors} frames skipped" if self.overlay_frame_errors else ""),
                 f"Synthetic view frame: {self.synthetic_cost.describe()}"]
        if self.synthetic_error is not None and self.synthetic_error.startswith("off:"):
            lines.append(f"Synthetic view: {self.synthetic_error}")
        if self.overlay_error is not None:
            lines.append(f"Video overlay: {self.overlay_error}")
        if self.phantom_error is not None:
            lines.append(f"Phantom: {self.phantom_error}")
        return lines


def refusals_text(refused: Mapping[str, int], last: str | None) -> str:
    """What the predictor would not apply (the robot side refuses the same), so a phantom that does not move
    says why instead of looking like a stuck display. ``refused`` is the predictor's live counter, written by
    its own thread: copied under a retry, since a dict that grows while copied raises."""
    for _ in range(3):
        try:
            counts = dict(refused)
            break
        except RuntimeError:
            continue
    else:
        return "busy"
    if not counts:
        return "none"
    total = sum(counts.values())
    by_verb = ", ".join(f"{verb} {n}" for verb, n in sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    return f"{total} ({by_verb})" + (f" · last: {last}" if last else "")
