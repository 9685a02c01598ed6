"""Composition root of one workstation: viser server, bus subscriptions, model, views, and four threads:
refresh, input, predictor and video overlay; a fifth, the procedure review's, starts with the first REVIEW."""

from __future__ import annotations

import bisect
import json
import logging
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import viser  # noqa: E402

import robots  # noqa: E402
from server.protocol import codec  # noqa: E402
from server.protocol import messages as msg  # noqa: E402
from server.protocol.bus import Bus, Request, Sample  # noqa: E402
from server.protocol.errors import ProtocolError  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from workstation_ui.command_store import CommandLogFile  # noqa: E402
from workstation_ui.model.commands import BusCommandSink, ObservedSink  # noqa: E402
from workstation_ui.model.delay import CostMeter  # noqa: E402
from workstation_ui.model.inputs import INPUT_HZ, InputHandoff  # noqa: E402
from workstation_ui.model.station import StationModel  # noqa: E402
from workstation_ui.predictor import Predictor  # noqa: E402
from workstation_ui.review import REVIEW_SPEED, ProcedureReview  # noqa: E402
from workstation_ui.views.annunciators import AnnunciatorView, history_markdown  # noqa: E402
from workstation_ui.views.delay import DelayView  # noqa: E402
from workstation_ui.views.gizmos import FlyToView, HandControllerView  # noqa: E402
from workstation_ui.views.masters import MastersView  # noqa: E402
from workstation_ui.views.monitors import MonitorView, diagnostics_markdown, health_markdown  # noqa: E402
from workstation_ui.views.panel import PanelView, command_log, joint_table  # noqa: E402
from workstation_ui.views.pdp import PdpView  # noqa: E402
from workstation_ui.views.procedure import ProcedureView  # noqa: E402
from workstation_ui.views.scene3d import RobotSceneView  # noqa: E402

_log = logging.getLogger(__name__)

try:  # the phantom views were written alongside this wiring: a station without them still runs, and says so
    from workstation_ui.views.phantom import (  # noqa: E402
        OverlayUnavailableError,
        PhantomSceneView,
        VideoOverlay,
        is_robot_body,
    )
except ImportError as _exc:
    PhantomSceneView = VideoOverlay = is_robot_body = None  # type: ignore[assignment,misc]
    OverlayUnavailableError = RuntimeError  # type: ignore[assignment,misc]
    _PHANTOM_MISSING: str | None = f"phantom views not importable: {_exc}"
else:
    _PHANTOM_MISSING = None

PANEL_PERIOD_S = 1.0
"""The station's panel state goes out on every change and at least this often."""
TEXT_HZ = 5.0
"""Text that changes all the time (ages, joint readouts) is redrawn at this rate, not every refresh: each
change re-renders part of the page, and in a software-rendered browser that competes with the sim."""
PREDICT_HZ = 30.0
"""The predictor thread's rate: the phantom is drawn by the 30 Hz refresh, so more would not be seen."""
STATE_HISTORY = 600
"""Received states kept by sim time (about 20 s at the refresh rate), to pose the camera of a delayed video
frame as it was when the frame was taken."""
OVERLAY_MAX_LAG_FRAMES = 3
"""The primary monitor shows the newest composite while it is at most this many frames behind the newest
raw frame, so the phantom does not flicker on and off when compositing is slower than the video."""
REVIEW_COLOR = (140, 255, 120)
"""The review phantom's green: not the predictive phantom's cyan, so the two are never confused."""
ORUS = ("oru", "oru_spare")
"""The free bodies telemetry poses (``State.poses``) and a procedure moves."""


class _Newest:
    """A one-item handoff: the newest item wins, a taker waits for one (the overlay thread's job slot)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Any = None
        self._closed = False

    def put(self, item: Any) -> None:
        with self._cond:
            self._item = item
            self._cond.notify()

    def take(self, timeout: float) -> Any:
        with self._cond:
            self._cond.wait_for(lambda: self._item is not None or self._closed, timeout)
            item, self._item = self._item, None
            return None if self._closed else item

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


@dataclass(frozen=True)
class _OverlayJob:
    camera: str
    seq: int
    jpeg: bytes
    width: int
    height: int
    q_camera: dict[str, float]
    q_phantom: dict[str, float]
    ptz: dict[str, float] | None


@dataclass(frozen=True)
class StationSettings:
    station_id: str = "afd"
    host: str = "127.0.0.1"  # viser's own default is 0.0.0.0; we never expose the page by default
    port: int = 8080
    refresh_hz: float = 30.0
    prefix: str = DEFAULT_PREFIX
    input_hz: float = INPUT_HZ
    log_dir: Path | None = None
    """Where to store every ``fts/log/cmd`` entry heard, one JSON line each; None: nowhere."""
    predict_hz: float = PREDICT_HZ
    video_overlay: bool = True
    """Composite the phantom over the primary monitor's video while the phantom shows (needs EGL)."""
    review_speed: float = REVIEW_SPEED
    """Review time per wall second of a procedure review (REVIEW on the PROC page)."""


class Station:
    """One operator workstation on a bus.

    Four threads: the refresh thread (``refresh_hz``) is the only one that touches the model and the views;
    the input thread (``input_hz``) only publishes the input samples each refresh hands it
    (:class:`InputHandoff`), so a slow redraw cannot starve the robot side's stale-input hold; the
    predictor thread (``predict_hz``) steps the :class:`Predictor`, whose re-sync replays up to a round trip
    of commands and so must not stall the refresh, and leaves a snapshot of the phantom's joints; the
    overlay thread owns the video overlay's EGL context and composites the phantom over the primary
    monitor's newest frame (a render, 10-30 ms on llvmpipe, would eat most of a refresh period). A fifth, the
    procedure review's (:class:`ProcedureReview`), starts with the first REVIEW and plays one procedure at a
    time on its own local robot side; the refresh takes its status and pose for the model and the green
    review phantom.

    The predictor is fed everything this station sends: every command through the model's sink
    (:class:`ObservedSink`), every input sample as the input thread publishes it, and every state the
    refresh takes.

    Args:
        bus: The bus; the caller owns it and closes it after :meth:`stop`.
        settings: Station id, web address, rates, command log folder.
    """

    def __init__(self, bus: Bus, settings: StationSettings | None = None) -> None:
        self.settings = s = settings or StationSettings()
        self.bus = bus
        self.keys = Keys(s.prefix)
        self.predictor = Predictor()
        # The graphical review of procedures (seed WH: "graphics generated review of task sequences").
        self.review = ProcedureReview(station=s.station_id, speed=s.review_speed)
        self.model = StationModel(s.station_id, ObservedSink(BusCommandSink(bus, self.keys), self._on_sent),
                                  reviewer=self.review)
        self._review_drawn = -1
        self._review_shown = False
        self._procedure_key: tuple[Any, ...] | None = None
        self.predict_cost = CostMeter()
        self.composite_cost = CostMeter()
        self._phantom_q: tuple[int, dict[str, float]] | None = None  # serial, joints: the predictor's snapshot
        self._phantom_drawn = -1
        self._phantom_shown = False
        self.phantom_error: str | None = _PHANTOM_MISSING
        self.overlay_error: str | None = _PHANTOM_MISSING if s.video_overlay else "off (StationSettings.video_overlay)"
        self.overlay_frame_errors = 0
        self._history_t: deque[float] = deque(maxlen=STATE_HISTORY)  # sim_time of each state taken
        self._history: deque[tuple[dict[str, float], dict[str, dict[str, float]]]] = deque(maxlen=STATE_HISTORY)
        self._overlay_jobs = _Newest()
        self._overlay_seq: tuple[str, int] | None = None
        self._composites: dict[str, tuple[int, bytes]] = {}
        self.server = viser.ViserServer(host=s.host, port=s.port, verbose=False)
        if self.server.get_port() != s.port:
            # viser silently moves to the next free port; say so rather than serve somewhere unexpected.
            _log.warning("port %d was taken; the workstation is on port %d", s.port, self.server.get_port())
        self._build_page()
        self._latest: tuple[bytes, float, float] | None = None  # payload, received (monotonic, unix)
        self._frames: dict[str, tuple[int, float, bytes, float]] = {}  # camera -> seq, sim_time, JPEG, received
        self._lock = threading.Lock()
        self._presses: list[Request] = []
        self._log_payloads: list[bytes] = []
        self.inputs = InputHandoff()
        self.command_file = CommandLogFile(s.log_dir, s.station_id) if s.log_dir is not None else None
        self.bad_states = 0
        self.bad_frames = 0
        self.bad_log_entries = 0
        self._subs = [
            bus.subscribe(self.keys.state, self._on_state),
            bus.subscribe(self.keys.video_any, self._on_video),
            bus.subscribe(self.keys.command_log, self._on_command_log),
            bus.serve(self.keys.cmd("pdp_press"), self._on_press),
        ]
        self._info_future = None
        self._panel_published: tuple[msg.PanelState, float] | None = None
        self._next_text = 0.0
        self.panel_seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._input_thread: threading.Thread | None = None
        self._predict_thread: threading.Thread | None = None
        self._overlay_thread: threading.Thread | None = None
        self._stopped = False

    def _build_page(self) -> None:
        server, model = self.server, self.model
        server.gui.configure_theme(show_share_button=False, control_width="large", dark_mode=True)
        server.gui.main_panel.set_width(520)
        server.scene.set_up_direction("+z")
        # From above the crew cabin on the starboard side, looking aft down the bay: the whole RMS, the
        # FTS and the worksite in one view (the IRIS synthetic scene of seed WH-14).
        server.initial_camera.position = (1.0, -8.5, 7.5)
        server.initial_camera.look_at = (-7.5, 2.5, 0.0)
        server.initial_camera.up_direction = (0.0, 0.0, 1.0)
        self.scene = RobotSceneView(server, robots.load_scene_model(), root="/bay")
        # The phantom (seed MS-07): the predicted robots, translucent, beside the delayed ones.
        self.phantom = None
        if PhantomSceneView is not None:
            try:
                self.phantom = PhantomSceneView(server, robots.load_scene_model(), root="/phantom")
                self.phantom.set_visible(False)
            except Exception as exc:  # the station is still usable without it; HEALTH says why
                _log.exception("phantom view failed")
                self.phantom_error = f"phantom view failed: {exc}"
        # The review phantom: the review's robot and the ORUs it moves, in green, while a review shows.
        self.review_phantom = None
        if PhantomSceneView is not None:
            try:
                scene_model = robots.load_scene_model()
                self.review_phantom = PhantomSceneView(
                    server, scene_model, root="/review", color=REVIEW_COLOR, opacity=0.4,
                    bodies=lambda b: is_robot_body(scene_model, b) or scene_model.body(b).name in ORUS)
                self.review_phantom.set_visible(False)
            except Exception:  # the review still runs and the step list still follows it
                _log.exception("review phantom view failed")
        self.hand_controller = HandControllerView(server, model)
        self.fly_to = FlyToView(server, model)

        # Main column: stop, status, the PDP matrix, C&W, backup switches (seed WH-22, WH-28, WH-29).
        self.panel = PanelView(server, model)
        self.pdp = PdpView(server, model)
        with server.gui.add_folder("Caution & warning"):
            self.cw = AnnunciatorView(server, model)
        self.delay_view = DelayView(server, model)
        with server.gui.add_folder("Backup switches", expand_by_default=False):
            self.backup = {}
            for b in model.config.backup_switches:
                box = server.gui.add_checkbox(b.legend, initial_value=False,
                                              hint="discrete merged into every command block (seed WH-28)")
                box.on_update(lambda ev, name=b.name: model.post(lambda: model.set_backup(name, ev.target.value)))
                self.backup[b.name] = box
        self.masters = MastersView(server, model)
        with server.gui.add_folder("Command log", expand_by_default=False):
            self.log = server.gui.add_markdown("")

        # Primary display, 9 in (seed WH-19): health and status, joints, safety, video.
        self.primary_panel = server.gui.add_panel()
        with self.primary_panel.add_tab("VIDEO", viser.Icon.DEVICE_TV):
            self.primary = MonitorView(server.gui, model, "primary", "PRIMARY", self._primary_frame_of,
                                       note=lambda: "phantom overlay" if self._overlay_shown() else "")
            # The selected, reviewed or running procedure beside the picture the operator watches.
            self.procedure = ProcedureView(server.gui, model)
        with self.primary_panel.add_tab("HEALTH", viser.Icon.HEART_RATE_MONITOR):
            self.health = server.gui.add_markdown("")
        with self.primary_panel.add_tab("JOINTS", viser.Icon.ADJUSTMENTS):
            self.joints = server.gui.add_markdown("")
        with self.primary_panel.add_tab("SAFETY", viser.Icon.ALERT_TRIANGLE):
            self.diagnostics = server.gui.add_markdown("")
            self.history = server.gui.add_markdown("")
        self.primary_panel.dock_left()
        self.primary_panel.set_width(360)
        # Two secondary displays, 5 in, video only (seed WH-20).
        self.secondary_panel = server.gui.add_panel()
        with self.secondary_panel.add_tab("SECONDARY", viser.Icon.DEVICE_TV):
            self.secondary = [MonitorView(server.gui, model, "secondary_1", "SEC 1", self._frame_of),
                              MonitorView(server.gui, model, "secondary_2", "SEC 2", self._frame_of)]
        self.secondary_panel.dock_below(self.primary_panel)

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.server.get_port()}"

    def start(self) -> Station:
        sid = self.settings.station_id
        self._thread = threading.Thread(target=self._run, name=f"station-{sid}", daemon=True)
        self._input_thread = threading.Thread(target=self._stream, name=f"station-{sid}-inputs", daemon=True)
        self._predict_thread = threading.Thread(target=self._predict, name=f"station-{sid}-predictor", daemon=True)
        self._thread.start()
        self._input_thread.start()
        self._predict_thread.start()
        if self.overlay_error is None:
            self._overlay_thread = threading.Thread(target=self._composite, name=f"station-{sid}-overlay",
                                                    daemon=True)
            self._overlay_thread.start()
        return self

    def stop(self) -> None:
        """Stops both threads, answers queued presses, closes the command log file; a second call does nothing."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        self._overlay_jobs.close()
        self.review.close()
        for thread in (self._thread, self._input_thread, self._predict_thread, self._overlay_thread):
            if thread is not None:
                thread.join(timeout=5.0)
        for sub in self._subs:
            sub.close()
        if self.command_file is not None:
            self.command_file.close()
        with self._lock:
            presses, self._presses = self._presses, []
        for req in presses:
            req.reply(codec.dumps({"ok": False, "error": "station shutting down"}))
        self.server.stop()

    def __enter__(self) -> Station:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- bus callbacks: only store or enqueue -------------------------------------------------------

    def _on_state(self, sample: Sample) -> None:
        with self._lock:
            # Latest wins; stamped here, on arrival, since its age is the downlink delay (seed MS-06 c).
            self._latest = (sample.payload, time.monotonic(), time.time())

    def _on_sent(self, verb: str, body: dict[str, Any]) -> None:
        self.predictor.on_command(verb, body, sent_at=time.time())

    def _on_video(self, sample: Sample) -> None:
        camera = sample.key.rsplit("/", 1)[-1]
        try:
            meta = json.loads(sample.attachment or b"{}")
            seq, sim_time = int(meta.get("seq", 0)), float(meta.get("sim_time", 0.0))
        except (ValueError, TypeError, AttributeError):
            self.bad_frames += 1
            return
        with self._lock:
            self._frames[camera] = (seq, sim_time, sample.payload, time.monotonic())

    def _on_command_log(self, sample: Sample) -> None:
        with self._lock:
            self._log_payloads.append(sample.payload)

    def _on_press(self, request: Request) -> None:
        with self._lock:
            self._presses.append(request)

    def _frame_of(self, camera: str) -> tuple[int, bytes] | None:
        frame = self._frames.get(camera)
        return (frame[0], frame[2]) if frame else None

    def _primary_frame_of(self, camera: str) -> tuple[int, bytes] | None:
        """The primary monitor's picture: the newest composite with the phantom while the overlay is on."""
        raw = self._frame_of(camera)
        if raw is not None and self._overlay_shown():
            composite = self._composites.get(camera)
            if composite is not None and raw[0] - composite[0] <= OVERLAY_MAX_LAG_FRAMES:
                return composite
        return raw

    def _overlay_shown(self) -> bool:
        return self.overlay_error is None and self.model.phantom_wanted()

    # --- the refresh loop -----------------------------------------------------------------------------

    def refresh_once(self) -> None:
        """One refresh: queued presses and actions, the newest state and frames, then redraw and publish."""
        self._poll_info()
        self._serve_presses()
        self.model.poll()
        self.model.apply_review(self.review.status())
        with self._lock:
            latest, self._latest = self._latest, None
            frames = dict(self._frames)
        for camera, (seq, sim_time, _, received) in frames.items():
            known = self.model.frames.get(camera)
            if known is None or known[0] != seq:
                self.model.apply_frame(camera, seq, sim_time, received_at=received)
        if latest is not None:
            try:
                state = codec.decode(msg.State, latest[0])
            except ProtocolError:
                self.bad_states += 1
            else:
                self.predictor.on_state(state)
                self._remember(state)
                self.model.apply_state(state, received_at=latest[1], received_wall=latest[2])
                self.scene.update(self.model.displayed_q())  # the delayed robot, filtered with FILTER
                for obj in ORUS:  # a procedure moves them; without this the bay shows them where they started
                    pose = state.poses.get(obj)
                    if pose is not None:
                        try:
                            self.scene.update_free(obj, pose[:3], pose[3:])
                        except (KeyError, ValueError):
                            pass  # a scene without that body, or a degenerate quaternion: keep the last pose
        self._offer_overlay_job(frames)
        self._apply_command_log()
        self.model.update_conditions()
        self.inputs.offer(self.model.stream_samples())
        self._redraw()
        self._publish_panel()

    def stream_once(self) -> None:
        """Publishes the input samples the last refresh handed over (the input thread's one step), and tells
        the predictor exactly what went out."""
        sent_at = time.time()
        for device, sample in self.inputs.take():
            data = codec.to_data(sample)
            self.bus.put(self.keys.input(device), codec.dumps(data))
            self.predictor.on_input(device, data, sent_at=sent_at)

    def predict_once(self, now: float | None = None) -> None:
        """Steps the predictor to ``now`` (unix; default the clock) and snapshots the phantom's joints for the
        views (the predictor thread's one step)."""
        t0 = time.perf_counter()
        self.predictor.step(now)
        q = self.predictor.joint_q()
        self.predict_cost.add(time.perf_counter() - t0)
        with self._lock:
            serial = self._phantom_q[0] + 1 if self._phantom_q is not None else 0
            self._phantom_q = (serial, q)

    def phantom_q(self) -> dict[str, float] | None:
        """The newest snapshot of the predicted joints (what the phantom shows), None before the first."""
        with self._lock:
            return dict(self._phantom_q[1]) if self._phantom_q is not None else None

    # --- the phantom and the video overlay (seed MS-07) ----------------------------------------------

    def _remember(self, state: msg.State) -> None:
        if self._history_t and state.sim_time < self._history_t[-1]:
            self._history_t.clear()  # the robot side restarted: its sim time began again
            self._history.clear()
        cameras = {name: {"pan": c.pan, "tilt": c.tilt, "fovy": c.fovy} for name, c in state.cameras.items()}
        self._history_t.append(state.sim_time)
        self._history.append(({name: j.q for name, j in state.joints.items()}, cameras))

    def delayed_at(self, sim_time: float) -> tuple[dict[str, float], dict[str, dict[str, float]]] | None:
        """Joint positions and camera pointing of the received state nearest ``sim_time``, or None."""
        times = self._history_t
        if not times:
            return None
        i = bisect.bisect_left(times, sim_time)
        if i == len(times) or (i > 0 and sim_time - times[i - 1] <= times[i] - sim_time):
            i -= 1
        return self._history[i]

    def _offer_overlay_job(self, frames: dict[str, tuple[int, float, bytes, float]]) -> None:
        if not self._overlay_shown() or self.model.info is None or self.model.info.video is None:
            return
        camera = self.model.monitors.get("primary")
        frame = frames.get(camera) if camera else None
        snapshot = self._phantom_q
        if camera is None or frame is None or snapshot is None or self._overlay_seq == (camera, frame[0]):
            return
        delayed = self.delayed_at(frame[1])
        if delayed is None:
            return
        self._overlay_seq = (camera, frame[0])
        video = self.model.info.video
        self._overlay_jobs.put(_OverlayJob(camera, frame[0], frame[2], video.width, video.height, delayed[0],
                                           snapshot[1], delayed[1].get(camera)))

    def composite_once(self, job: _OverlayJob, overlay: Any) -> None:
        t0 = time.perf_counter()
        out = overlay.composite(job.jpeg, job.camera, job.q_camera, job.q_phantom, job.ptz)
        self.composite_cost.add(time.perf_counter() - t0)
        self._composites[job.camera] = (job.seq, out)

    def _composite(self) -> None:
        """The overlay thread: the only one that touches the overlay (its EGL context is bound to it)."""
        assert VideoOverlay is not None
        overlay = None
        try:
            while not self._stop.is_set():
                job = self._overlay_jobs.take(0.25)
                if job is None:
                    continue
                try:
                    if overlay is None:
                        overlay = VideoOverlay(robots.load_scene_model(), job.width, job.height)
                    self.composite_once(job, overlay)
                except OverlayUnavailableError as exc:
                    self.overlay_error = f"off: {exc}"
                    _log.warning("video overlay off: %s", exc)
                    return
                except Exception as exc:  # one bad frame (corrupt JPEG, odd size): skip it, keep going
                    self.overlay_frame_errors += 1
                    if self.overlay_frame_errors == 1:
                        _log.warning("video overlay: frame skipped: %s", exc)
        finally:
            if overlay is not None:
                overlay.close()

    def _apply_command_log(self) -> None:
        with self._lock:
            payloads, self._log_payloads = self._log_payloads, []
        for payload in payloads:
            try:
                entry = codec.decode(msg.CommandLogEntry, payload)
            except ProtocolError:
                self.bad_log_entries += 1
                continue
            self.model.apply_command_log(entry)
            if self.command_file is not None:
                self.command_file.write(entry)
        if payloads and self.command_file is not None:
            self.command_file.flush()

    def _redraw(self) -> None:
        m = self.model
        now = time.monotonic()
        text_due = now >= self._next_text
        if text_due:
            self._next_text = now + 1.0 / TEXT_HZ
        self.panel.refresh()
        self.pdp.refresh()
        self._refresh_phantom()
        self._refresh_review_phantom()
        # The step list redraws at the text rate (its step clock ticks) and at once when a step changes.
        run = m.state.procedure if m.state is not None else None
        review = m.review
        key = (m.selected_procedure, run and (run.name, run.state, run.step),
               review and (review.review_id, review.state, review.step), m.procedure_listing is None)
        if text_due or key != self._procedure_key:
            self._procedure_key = key
            self.procedure.refresh()
        self.hand_controller.refresh()
        self.fly_to.refresh()
        self.cw.refresh()
        for view in (self.primary, *self.secondary):
            view.refresh(captions=text_due)
        for name, box in self.backup.items():
            if box.value != m.backup[name]:
                box.value = m.backup[name]
        if not text_due:
            return
        self.masters.refresh()
        self.delay_view.refresh()
        for handle, content in ((self.health, health_markdown(m, self._health_rows())), (self.joints, joint_table(m)),
                                (self.diagnostics, diagnostics_markdown(m, self.bad_states, self._diagnostics())),
                                (self.history, history_markdown(m)), (self.log, command_log(m))):
            if handle.content != content:
                handle.content = content

    def _refresh_phantom(self) -> None:
        if self.phantom is None:
            return
        wanted = self.model.phantom_wanted()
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
        wanted = self.model.review_phantom_wanted()
        pose = self.review.pose()
        if pose is not None and pose[0] != self._review_drawn:
            self._review_drawn = pose[0]
            self.review_phantom.update(pose[1])  # hidden, it only keeps the values
            for obj, p in pose[2].items():
                self.review_phantom.update_free(obj, p[:3], p[3:])
        if wanted != self._review_shown:
            self.review_phantom.set_visible(wanted)
            self._review_shown = wanted

    def _health_rows(self) -> list[tuple[str, str]]:
        p = self.predictor
        if self.phantom_error is not None:
            phantom = f"**{self.phantom_error}**"
        elif self.model.phantom_wanted():
            phantom = f"shown, leading by {p.lead_s:.1f} s"
        else:
            phantom = "hidden (PREDICT off or no delay)"
        overlay = (f"**{self.overlay_error}**" if self.overlay_error is not None
                   else "on the primary monitor" if self._overlay_shown() else "idle (shows with the phantom)")
        review = self.model.review
        reviewed = "none" if review is None else (
            f"{review.name} · {review.state} · {review.sim_s:.1f} s reviewed in {review.wall_s:.1f} s "
            f"({review.speed:g}x)")
        return [("predictor", f"{p.resyncs} re-syncs · divergence {math.degrees(p.divergence):.2f} deg · step "
                              f"{1000 * self.predict_cost.mean_s:.1f} ms mean"),
                ("phantom", phantom), ("video overlay", overlay),
                ("procedure review", f"{reviewed} · thread busy {self.review.wall_busy_s:.1f} s in all")]

    def _diagnostics(self) -> list[str]:
        lines = [f"Predictor step: {self.predict_cost.describe()}",
                 f"Video overlay composite: {self.composite_cost.describe()}"
                 + (f"; {self.overlay_frame_errors} frames skipped" if self.overlay_frame_errors else "")]
        if self.overlay_error is not None:
            lines.append(f"Video overlay: {self.overlay_error}")
        if self.phantom_error is not None:
            lines.append(f"Phantom: {self.phantom_error}")
        return lines

    def _serve_presses(self) -> None:
        with self._lock:
            presses, self._presses = self._presses, []
        for req in presses:
            try:
                press = codec.decode(msg.PdpPress, req.payload)
            except ProtocolError as exc:
                req.reply(codec.dumps({"ok": False, "error": str(exc)}))
                continue
            if press.station != self.settings.station_id:
                req.decline()  # another station's panel
                continue
            refused = self.model.press(press.row, press.col)
            if refused:
                req.reply(codec.dumps({"ok": False, "error": refused}))
            else:
                req.reply(codec.dumps({"ok": True, "page": self.model.page}))

    def _publish_panel(self) -> None:
        state = self.model.panel_state()
        now = time.monotonic()
        last = self._panel_published
        if last is not None and last[0] == state and now - last[1] < PANEL_PERIOD_S:
            return
        self._panel_published = (state, now)
        self.panel_seq += 1
        stamped = msg.PanelState(**{**state.__dict__, "seq": self.panel_seq, "wall_time": time.time()})
        self.bus.put(self.keys.station(self.settings.station_id, "panel"), codec.encode(stamped))

    def _poll_info(self) -> None:
        if self.model.info is not None:
            return
        if self._info_future is None:
            # The robot side answers from behind the link: wait a round trip and more once telemetry has
            # said what the link is (a fixed 1 s never got an answer through 0.75 s each way).
            self._info_future = self.bus.request_async(self.keys.info, b"", self.model.reply_timeout_s() or 2.0)
        elif self._info_future.done():
            try:
                self.model.apply_info(codec.decode(msg.Info, self._info_future.result()))
            except Exception as exc:  # not up yet, or a bad reply: ask again next refresh
                _log.debug("info not available yet: %s", exc)
            self._info_future = None

    def _run(self) -> None:
        period = 1.0 / self.settings.refresh_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.refresh_once()
            except Exception:
                _log.exception("station refresh failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def _predict(self) -> None:
        period = 1.0 / self.settings.predict_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.predict_once()
            except Exception:
                _log.exception("station predictor step failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    def _stream(self) -> None:
        period = 1.0 / self.settings.input_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.stream_once()
            except Exception:
                _log.exception("station input stream failed")
            # A fixed schedule keeps the mean rate; after a stall it restarts from now instead of bursting.
            next_t += period
            now = time.monotonic()
            if next_t < now:
                next_t = now
            self._stop.wait(next_t - now)
