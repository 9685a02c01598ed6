"""Composition root of one workstation: viser server, bus subscriptions, model, views, and four self-paced
threads (:class:`server.threads.Periodic`): ``station-<id>-refresh``, ``-inputs``, ``-predictor`` and
``-overlay``; a fifth, the procedure review's, starts with the first REVIEW, and a sixth, the fly-to preview's,
with the first PREVIEW."""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

os.environ.setdefault("MUJOCO_GL", "egl")

import viser  # noqa: E402

import robots  # noqa: E402
from server.protocol import codec, verbs  # noqa: E402
from server.protocol import messages as msg  # noqa: E402
from server.protocol.bus import Bus, Request, Sample  # noqa: E402
from server.protocol.errors import ProtocolError  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from server.protocol.poses import matrix_to_quat  # noqa: E402
from server.protocol.vocabulary import FTS_ARMS, ORUS  # noqa: E402
from server.threads import Periodic  # noqa: E402
from workstation_ui.command_store import CommandLogFile  # noqa: E402
from workstation_ui.model.commands import BusCommandSink, ObservedSink  # noqa: E402
from workstation_ui.model.delay import CostMeter  # noqa: E402
from workstation_ui.model.features.experiment import STATUS_PERIOD_S, body_frame_tool  # noqa: E402
from workstation_ui.model.hand_controllers import Vec3  # noqa: E402
from workstation_ui.model.inputs import INPUT_HZ, InputHandoff  # noqa: E402
from workstation_ui.model.station import StationModel  # noqa: E402
from workstation_ui.predictor import Predictor  # noqa: E402
from workstation_ui.review import REVIEW_SPEED, ProcedureReview  # noqa: E402
from workstation_ui.views.annunciators import AnnunciatorView  # noqa: E402
from workstation_ui.views.backup import BackupView  # noqa: E402
from workstation_ui.views.clearance import ClearanceView  # noqa: E402
from workstation_ui.views.delay import DelayView  # noqa: E402
from workstation_ui.views.experiment import ExperimentView  # noqa: E402
from workstation_ui.views.force import FeedbackView, ForceView  # noqa: E402
from workstation_ui.views.gizmos import FlyToView, HandControllerView  # noqa: E402
from workstation_ui.views.health import HealthView  # noqa: E402
from workstation_ui.views.masters import MastersView  # noqa: E402
from workstation_ui.views.metrics import MetricsView  # noqa: E402
from workstation_ui.views.monitors import MONITOR_CSS, MonitorView  # noqa: E402
from workstation_ui.views.panel import PanelView, command_log, joint_table  # noqa: E402
from workstation_ui.views.pdp import PdpView, ShortcutView  # noqa: E402
from workstation_ui.views.phantoms import OverlayJob, Phantoms  # noqa: E402
from workstation_ui.views.procedure import ProcedureView  # noqa: E402
from workstation_ui.views.replay import ReplayView  # noqa: E402
from workstation_ui.views.rms_readout import RmsReadoutView  # noqa: E402
from workstation_ui.views.scene3d import RobotSceneView, light_scene  # noqa: E402
from workstation_ui.views.sources import InputSourcesView  # noqa: E402
from workstation_ui.views.viewpoints import HOME as VIEW_HOME  # noqa: E402
from workstation_ui.views.viewpoints import ViewpointsView  # noqa: E402
from workstation_ui.views.voice import VoiceView  # noqa: E402

_log = logging.getLogger(__name__)

PANEL_PERIOD_S = 1.0
"""The station's panel state goes out on every change and at least this often."""
TEXT_HZ = 5.0
"""Text that changes all the time (ages, joint readouts) is redrawn at this rate, not every refresh: each
change re-renders part of the page, and in a software-rendered browser that competes with the sim."""
PREDICT_HZ = 30.0
"""The predictor thread's rate: the phantom is drawn by the 30 Hz refresh, so more would not be seen."""
MONITOR_WIDTH = 400
"""The monitors' column (left), px: the primary's picture about 376 x 282, each secondary 184 x 138."""
CONTROL_WIDTH = 430
"""The control column (right), px: five PDP faces a row. With the monitors' column it leaves the 3-D canvas 450 px
at a 1280 px wide window and 770 at 1600 (tests/test_integration/test_browser_layout.py measures them)."""
INFO_ERRORS_LOGGED = 20
"""Distinct ``fts/info`` failures logged at warning level; more are only counted (a robot side that keeps
failing in new ways must not fill the log)."""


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
    experiment_dir: Path | None = None
    """Where the EXPERIMENT page's sessions are written, a folder each (made on the first); None: nowhere."""


class Station:
    """One operator workstation on a bus.

    Four threads: the refresh thread (``refresh_hz``) is the only one that touches the model and the views;
    the input thread (``input_hz``) only publishes the input samples each refresh hands it
    (:class:`InputHandoff`), so a slow redraw cannot starve the robot side's stale-input hold; the
    predictor thread (``predict_hz``) steps the :class:`Predictor`, whose re-sync replays up to a round trip
    of commands and so must not stall the refresh, and leaves a snapshot of the phantom's joints; the
    overlay thread owns the video overlay's EGL context and composites the phantom over the primary
    monitor's newest frame (:class:`Phantoms`; a render, 10-30 ms on llvmpipe, would eat most of a refresh
    period). A fifth, the procedure review's (:class:`ProcedureReview`), starts with the first REVIEW and
    plays one procedure at a time on its own local robot side; the refresh takes its status and pose for
    the model and the green review phantom.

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
        # The fly-to's PREVIEW (issue 16 item 5): the same machinery on its own thread and model, so previewing a
        # fly-to neither cancels nor invalidates a procedure's review.
        self.preview = ProcedureReview(station=s.station_id, speed=s.review_speed, name="preview")
        self._predicted_tools: dict[str, Vec3] = {}  # arm -> the phantom's tool, body frame (predictor thread)
        self.model = StationModel(s.station_id, ObservedSink(BusCommandSink(bus, self.keys), self._on_sent),
                                  reviewer=self.review, previewer=self.preview, experiment_root=s.experiment_dir,
                                  predicted_tool=self._predicted_tools.get, publish_log=self._put_command_log)
        self.predict_cost = CostMeter()
        self._procedure_key: tuple[Any, ...] | None = None
        self._lock = threading.Lock()
        self._latest: tuple[bytes, float, float] | None = None  # payload, received (monotonic, unix)
        self._frames: dict[str, tuple[int, float, bytes, float]] = {}  # camera -> seq, sim_time, JPEG, received
        self._feedback: dict[str, tuple[bytes, float]] = {}  # device -> newest payload, received (monotonic)
        # The verbs this station serves on its own keys, each request queued for the refresh (the one thread that
        # may change the model) and answered there: verb -> (key, payload) -> reply.
        self._own_verbs: dict[str, Callable[[str, bytes], dict[str, Any]]] = {
            "pdp_press": self._press_reply, "experiment": self.model.experiment.reply, "say": self.model.voice.reply}
        self._requests: list[tuple[str, Request]] = []
        self._serving = True  # False once stop() has taken the queue
        self._log_payloads: list[bytes] = []
        self._health_queries: list[Request] = []
        self.server = viser.ViserServer(host=s.host, port=s.port, verbose=False)
        if self.server.get_port() != s.port:
            # viser silently moves to the next free port; say so rather than serve somewhere unexpected.
            _log.warning("port %d was taken; the workstation is on port %d", s.port, self.server.get_port())
        self._build_page()
        self.inputs = InputHandoff()
        self.command_file = CommandLogFile(s.log_dir, s.station_id) if s.log_dir is not None else None
        self.bad_states = 0
        self.bad_frames = 0
        self.bad_feedback = 0
        self.bad_log_entries = 0
        self.info_failures = 0
        self._info_errors_seen: set[str] = set()
        self._subs = [
            bus.serve(self.keys.station(s.station_id, "health"), self._on_health),
            bus.subscribe(self.keys.state, self._on_state),
            bus.subscribe(self.keys.feedback_any, self._on_feedback),
            bus.subscribe(self.keys.video_any, self._on_video),
            bus.subscribe(self.keys.command_log, self._on_command_log),
            bus.subscribe(self.keys.station_input_any, self._on_input),
            # Only this station's own keys: the ACL lets only this station's user declare them.
            *(bus.serve(self.keys.station_cmd(s.station_id, verb), self._own_verb(verb)) for verb in self._own_verbs),
            # A recording's player and the recorded stations' panels (the feature ignores panels unless a
            # player is heard); both only enqueue for the refresh.
            bus.subscribe(self.keys.replay_status, lambda m: self.model.post(lambda: self.model.replay.apply_status(
                m.payload))),
            bus.subscribe(self.keys.recorder_status_any, lambda m: self.model.post(
                lambda: self.model.recordings.apply_status(m.payload))),
            bus.subscribe(self.keys.station_any("panel"), lambda m: self.model.post(
                lambda: self.model.replay.apply_panel(self.keys.station_of(m.key), m.payload))),
        ]
        self._info_future: Any = None
        self._panel_published: tuple[msg.PanelState, float] | None = None
        self._next_text = 0.0
        self.panel_seq = 0
        self._experiment_published: tuple[tuple[object, ...], float] | None = None
        sid = s.station_id
        self.loops = [
            Periodic(f"station-{sid}-refresh", 1.0 / s.refresh_hz, self.refresh_once),
            # A fixed schedule keeps the mean input rate; after a stall it restarts from now instead of bursting.
            Periodic(f"station-{sid}-inputs", 1.0 / s.input_hz, self.stream_once, fixed_schedule=True),
            Periodic(f"station-{sid}-predictor", 1.0 / s.predict_hz, self.predict_once),
        ]
        overlay = self.phantoms.overlay_loop(f"station-{sid}-overlay")
        if overlay is not None:
            self.loops.append(overlay)
        self._stopped = False

    def _build_page(self) -> None:
        server, model = self.server, self.model
        server.gui.configure_theme(show_share_button=False, control_width="large", dark_mode=True)
        server.scene.set_up_direction("+z")
        # The default framing (the IRIS synthetic scene of seed WH-14): the worksite and both FTS arms fill the
        # view (viewpoints.HOME; issue 20, tested in tests/test_workstation_ui/test_viewpoints.py).
        server.initial_camera.position = VIEW_HOME.position
        server.initial_camera.look_at = VIEW_HOME.look_at
        server.initial_camera.up_direction = VIEW_HOME.up
        server.initial_camera.fov = VIEW_HOME.fov
        self.scene = RobotSceneView(server, robots.load_scene_model(), root="/bay")
        light_scene(server, self.scene.model)
        # The phantom (seed MS-07): the predicted robots, translucent, beside the delayed ones; the review's
        # in green; the predicted arm over the primary monitor's video.
        self.phantoms = Phantoms(server, model, self.predictor, self.predict_cost, self.review,
                                 self.settings.video_overlay, preview=self.preview)
        self.phantom = self.phantoms.phantom
        self.review_phantom = self.phantoms.review_phantom
        self.hand_controller = HandControllerView(server, model.arms)
        self.fly_to = FlyToView(server, model.rms)

        # The control column, docked right (issue 20: beside the 3-D canvas, never over it): E-STOP, RESET, status,
        # the PDP matrix and C&W first, within 800 px of height (the HELP page's list after them); the rest below,
        # where the column scrolls (seed WH-22, WH-28, WH-29).
        self.panel = PanelView(server, model)
        self.replay_view = ReplayView(server, model.replay)  # the timeline, hidden unless replaying a recording
        self.pdp = PdpView(server, model)
        with server.gui.add_folder("Caution & warning"):
            self.cw = AnnunciatorView(server, model.cw)
        self.pdp.add_help(server)  # below C&W: HELP's list must not push it out of sight
        self.shortcuts = ShortcutView(server, model)  # the keyboard's shortcuts, as viser's command palette hotkeys
        self.rms_readout = RmsReadoutView(server, model.rms, model.pages)  # on the RMS pages only (issue 20)
        self.voice = VoiceView(server, model.voice, model.post)  # the command line (issue 21)
        self.panel.add_fly_to(server)
        self.sources = InputSourcesView(server, model.sources)  # who drives what (the POS CTL page's SOURCE key)
        # What the THC and RHC are told to push back with (fts/feedback/<device>); the masters' are in their folders.
        self.feedback_view = FeedbackView(server, model.force, ("thc", "rhc"))
        self.delay_view = DelayView(server, model.link)
        with server.gui.add_folder("Backup switches", expand_by_default=False):
            self.backup = BackupView(server, model.backup)
        self.masters = MastersView(server, model.arms, model.force)
        self.metrics = MetricsView(server, model)  # the run metrics, and each procedure run's summary (issue 18)
        with server.gui.add_folder("Command log", expand_by_default=False):
            self.log = server.gui.add_markdown("")
        model.viewpoints.camera_pose = self.scene.camera_pose  # the cameras' poses from the scene model
        self.viewpoints = ViewpointsView(server, model.viewpoints, model.post)  # the "View" folder (issue 20)
        server.gui.add_html(MONITOR_CSS)  # the monitors' sizes and the secondaries side by side (views/monitors.py)
        server.gui.main_panel.dock_right()
        server.gui.main_panel.set_width(CONTROL_WIDTH)

        # Primary display, 9 in (seed WH-19): health and status, joints, safety, video.
        self.primary_panel = server.gui.add_panel()
        self._primary_frame_of = self.phantoms.primary_frame_of(self._frame_of)
        with self.primary_panel.add_tab("VIDEO", viser.Icon.DEVICE_TV):
            self.primary = MonitorView(server.gui, model.cameras, "primary", "PRIMARY", self._primary_frame_of,
                                       note=lambda: "phantom overlay" if self.phantoms.overlay_shown() else "")
            # Under the picture the operator flies by; its lines and regions go in the 3-D bay (issue 16).
            self.clearance = ClearanceView(server, model.clearance)
            # The selected, reviewed or running procedure beside the picture the operator watches.
            self.procedure = ProcedureView(server.gui, model.procedures)
        with self.primary_panel.add_tab("HEALTH", viser.Icon.HEART_RATE_MONITOR):
            self.health = server.gui.add_markdown("")
        with self.primary_panel.add_tab("JOINTS", viser.Icon.ADJUSTMENTS):
            self.joints = server.gui.add_markdown("")
        with self.primary_panel.add_tab("FORCE", viser.Icon.GAUGE):
            # The bars, the 10 s plots, and the arrows at the tools in the 3-D bay (issue 17; seed JL-07).
            self.force = ForceView(server, model.force)
        with self.primary_panel.add_tab("EXPERIMENT", viser.Icon.TARGET):
            # The delay experiment (issue 19): protocol, tracking display, each run's plots, the summary, MS-04.
            self.experiment = ExperimentView(server, model.experiment, model.post)
        with self.primary_panel.add_tab("SAFETY", viser.Icon.ALERT_TRIANGLE):
            self.diagnostics = server.gui.add_markdown("")
            self.history = server.gui.add_markdown("")
        self.health_view = HealthView(model, self.health, self.diagnostics, self.history,
                                      rows=self.phantoms.health_rows, dropped=self._dropped,
                                      lines=self.phantoms.diagnostics)
        # The monitors' column, docked left: the primary's picture across its width, the secondaries side by side in
        # the panel stacked below it (viser splits a docked column's height evenly between its panels).
        self.primary_panel.dock_left()
        self.primary_panel.set_width(MONITOR_WIDTH)
        # Two secondary displays, 5 in, video only (seed WH-20).
        self.secondary_panel = server.gui.add_panel()
        with self.secondary_panel.add_tab("SECONDARY", viser.Icon.DEVICE_TV):
            monitor_frame_of = self.phantoms.frame_of(self._frame_of)  # the synthetic view's frames too
            self.secondary = [MonitorView(server.gui, model.cameras, "secondary_1", "SEC 1", monitor_frame_of),
                              MonitorView(server.gui, model.cameras, "secondary_2", "SEC 2", monitor_frame_of)]
        self.secondary_panel.dock_below(self.primary_panel)

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.server.get_port()}"

    def start(self) -> Station:
        for loop in self.loops:
            loop.start()
        return self

    def stop(self) -> None:
        """Stops the threads, answers queued presses, closes the command log file; a second call does nothing."""
        if self._stopped:
            return
        self._stopped = True
        for loop in self.loops:
            loop.stop_event.set()  # all at once, then join each
        self.phantoms.close()
        self.review.close()
        self.preview.close()
        for loop in self.loops:
            loop.stop()
        with self._lock:
            self._serving = False  # a request arriving while the queryables close is answered in _on_own_verb
            requests, self._requests = self._requests, []
        for sub in self._subs:
            sub.close()
        if self.command_file is not None:
            self.command_file.close()
        for _, req in requests:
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

    def _on_feedback(self, sample: Sample) -> None:
        # 100 Hz or more per device: only the newest is kept and decoded, by the refresh.
        with self._lock:
            self._feedback[sample.key.rsplit("/feedback/", 1)[-1]] = (sample.payload, time.monotonic())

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

    def _put_command_log(self, entry: msg.CommandLogEntry) -> None:
        self.bus.put(self.keys.command_log, codec.encode(entry))

    def _on_command_log(self, sample: Sample) -> None:
        with self._lock:
            self._log_payloads.append(sample.payload)

    def _on_health(self, request: Request) -> None:
        with self._lock:
            self._health_queries.append(request)

    def _on_input(self, sample: Sample) -> None:
        # One subscription to every station's inputs feeds both features that read them; each only queues.
        self.model.metrics.queue_input(sample.key, sample.payload)
        self.model.experiment.queue_input(sample.key, sample.payload)

    def _own_verb(self, verb: str) -> Callable[[Request], None]:
        def on_request(request: Request) -> None:
            # Exactly one reply per request on the bus (docs/bus.md "Command intake"): this station serves only
            # its own keys (fts/station/<id>/cmd/<verb>), so every request here is its to answer: queued for the
            # refresh, the one thread that may change the model, and answered there.
            with self._lock:
                if self._serving:
                    self._requests.append((verb, request))
                    return
            request.reply(codec.dumps({"ok": False, "error": "station shutting down"}))

        return on_request

    def _frame_of(self, camera: str) -> tuple[int, bytes] | None:
        frame = self._frames.get(camera)
        return (frame[0], frame[2]) if frame else None

    def _dropped(self) -> dict[str, int]:
        return {"Malformed telemetry messages": self.bad_states, "Malformed video frames": self.bad_frames,
                "Malformed force feedback messages": self.bad_feedback,
                "Malformed command log entries": self.bad_log_entries, "fts/info replies": self.info_failures}

    # --- the phantom and the video overlay (seed MS-07), as tests and benches drive them ----------------

    def phantom_q(self) -> dict[str, float] | None:
        """The newest snapshot of the predicted joints (what the phantom shows), None before the first."""
        return self.phantoms.phantom_q()

    def delayed_at(self, sim_time: float) -> tuple[dict[str, float], dict[str, dict[str, float]]] | None:
        """Joint positions and camera pointing of the received state nearest ``sim_time``, or None."""
        return self.phantoms.delayed_at(sim_time)

    def composite_once(self, job: OverlayJob, overlay: Any) -> None:
        self.phantoms.composite_once(job, overlay)

    # --- the threads' steps ---------------------------------------------------------------------------

    def refresh_once(self) -> None:
        """One refresh: queued presses and actions, the newest state and frames, then redraw and publish."""
        model = self.model
        self._poll_info()
        self._serve_own_verbs()
        model.poll()
        model.procedures.apply_review(self.review.status())
        model.rms.apply_preview(self.preview.status())
        with self._lock:
            latest, self._latest = self._latest, None
            frames = dict(self._frames)
            feedback, self._feedback = self._feedback, {}
        for payload, received in feedback.values():
            try:
                model.force.apply_feedback(codec.decode(msg.ForceFeedback, payload), received_at=received)
            except ProtocolError:
                self.bad_feedback += 1
        for camera, (seq, sim_time, _, received) in frames.items():
            known = model.cameras.frames.get(camera)
            if known is None or known[0] != seq:
                model.apply_frame(camera, seq, sim_time, received_at=received)
        if latest is not None:
            try:
                state = codec.decode(msg.State, latest[0])
            except ProtocolError:
                self.bad_states += 1
            else:
                self.predictor.on_state(state)
                self.phantoms.remember(state)
                model.apply_state(state, received_at=latest[1], received_wall=latest[2])
                self.scene.update(model.link.displayed_q())  # the delayed robot, filtered with FILTER
                for obj in ORUS:  # a procedure moves them; without this the bay shows them where they started
                    pose = state.poses.get(obj)
                    if pose is not None:
                        try:
                            self.scene.update_free(obj, pose[:3], pose[3:])
                        except (KeyError, ValueError):
                            pass  # a scene without that body, or a degenerate quaternion: keep the last pose
        self.phantoms.offer(frames)
        self._apply_command_log()
        model.tick()
        model.update_conditions()
        self.inputs.offer(model.stream_samples())
        self._redraw()
        self._publish_panel()
        self._publish_experiment()
        self._serve_health()

    def stream_once(self) -> None:
        """Publishes the input samples the last refresh handed over (the input thread's one step), and tells
        the predictor exactly what went out."""
        sent_at = time.time()
        for device, sample in self.inputs.take():
            data = codec.to_data(sample)
            self.bus.put(self.keys.station_input(self.settings.station_id, device), codec.dumps(data))
            self.predictor.on_input(device, data, sent_at=sent_at)

    def predict_once(self, now: float | None = None) -> None:
        """Steps the predictor to ``now`` (unix; default the clock) and snapshots the phantom's joints for the
        views (the predictor thread's one step)."""
        t0 = time.perf_counter()
        self.predictor.step(now)
        q = self.predictor.joint_q()
        if self.model.experiment.wants_phantom:
            # The predicted tools in the FTS body frame, for an experiment run's display with the predictor on:
            # read here, on the thread that owns the predictor's model.
            poses = {site: self._predicted_pose(site) for site in ("fts_body", *(f"{a}_tool" for a in FTS_ARMS))}
            for arm in FTS_ARMS:
                tool = body_frame_tool(poses, arm)
                if tool is not None:
                    self._predicted_tools[arm] = tool  # one dict item: atomic for the refresh reading it
        self.predict_cost.add(time.perf_counter() - t0)
        self.phantoms.set_phantom_q(q)

    def _predicted_pose(self, site: str) -> tuple[float, ...]:
        r, p = self.predictor.pose(site)
        return (*(float(x) for x in p), *matrix_to_quat(r))

    # --- the refresh's parts ----------------------------------------------------------------------------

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
        self.phantoms.refresh()
        # The step list redraws at the text rate (its step clock ticks) and at once when a step changes.
        run = m.state.procedure if m.state is not None else None
        procs = m.procedures
        review = procs.review
        key = (procs.selected, run and (run.name, run.state, run.step),
               review and (review.review_id, review.state, review.step), procs.listing is None)
        if text_due or key != self._procedure_key:
            self._procedure_key = key
            self.procedure.refresh()
        self.hand_controller.refresh()
        self.viewpoints.refresh(text=text_due)
        self.fly_to.refresh()
        self.clearance.refresh(text=text_due)
        self.force.refresh(text=text_due)
        self.cw.refresh()
        for view in (self.primary, *self.secondary):
            view.refresh(captions=text_due)
        self.backup.refresh()
        self.metrics.refresh(text=text_due)
        self.replay_view.refresh(text=text_due)
        self.experiment.refresh(text=text_due)
        self.voice.refresh()
        if not text_due:
            return
        self.masters.refresh()
        self.rms_readout.refresh()
        self.feedback_view.refresh()
        self.sources.refresh()
        self.delay_view.refresh()
        self.health_view.refresh()
        for handle, content in ((self.joints, joint_table(m)), (self.log, command_log(m))):
            if handle.content != content:
                handle.content = content

    def _serve_own_verbs(self) -> None:
        with self._lock:
            requests, self._requests = self._requests, []
        for verb, req in requests:
            # Each request is answered on its own: one that fails must not leave the rest of the batch unanswered.
            try:
                reply = self._own_verbs[verb](req.key, req.payload)
            except Exception as exc:  # a bug of ours costs the client one refusal, never its reply
                _log.exception("%s %r failed", verb, req.payload[:200])
                reply = {"ok": False, "error": f"internal error in {verb}: {type(exc).__name__}"}
            try:
                req.reply(codec.dumps(reply))
            except Exception:  # the transport could not send it (a closed query)
                _log.exception("%s reply not sent", verb)

    def _press_reply(self, key: str, payload: bytes) -> dict[str, Any]:
        try:
            press = verbs.decode_station_request("pdp_press", key, payload, self.settings.station_id)
        except ProtocolError as exc:
            return {"ok": False, "error": str(exc)}
        refused = self.model.press(press.row, press.col)
        if refused:
            return {"ok": False, "error": refused}
        return {"ok": True, "page": self.model.page}

    def _publish_panel(self) -> None:
        state = self.model.panel_state()
        now = time.monotonic()
        last = self._panel_published
        if last is not None and last[0] == state and now - last[1] < PANEL_PERIOD_S:
            return
        self._panel_published = (state, now)
        self.panel_seq += 1
        stamped = msgspec.structs.replace(state, seq=self.panel_seq, wall_time=time.time())
        self.bus.put(self.keys.station(self.settings.station_id, "panel"), codec.encode(stamped))

    def _publish_experiment(self) -> None:
        """The experiment's status on every change and every :data:`STATUS_PERIOD_S`; the tracking display's sample
        at every refresh of a run."""
        experiment, sid = self.model.experiment, self.settings.station_id
        if experiment.last_sample is not None:
            self.bus.put(self.keys.experiment_sample(sid), codec.encode(experiment.last_sample))
        key, now = experiment.status_key(), time.monotonic()
        last = self._experiment_published
        if last is not None and last[0] == key and now - last[1] < STATUS_PERIOD_S:
            return
        self._experiment_published = (key, now)
        self.bus.put(self.keys.experiment_status(sid), codec.encode(experiment.status()))

    def _poll_info(self) -> None:
        if not self.model.core.info_due:
            return
        if self._info_future is None:
            # The robot side answers from behind the link: wait a round trip and more once telemetry has
            # said what the link is (a fixed 1 s never got an answer through 0.75 s each way).
            self._info_future = self.bus.request_async(self.keys.info, b"", self.model.core.reply_timeout_s() or 2.0)
        elif self._info_future.done():
            try:
                self.model.apply_info(codec.decode(msg.Info, self._info_future.result()))
            except Exception as exc:  # not up yet, or a bad reply: ask again next refresh
                self.info_failures += 1
                reason = f"{type(exc).__name__}: {exc}"
                if reason not in self._info_errors_seen and len(self._info_errors_seen) < INFO_ERRORS_LOGGED:
                    self._info_errors_seen.add(reason)
                    _log.warning("fts/info not taken (asking again): %s", reason)
            self._info_future = None

    def _serve_health(self) -> None:
        with self._lock:
            queries, self._health_queries = self._health_queries, []
        if queries:
            report = codec.dumps(self.model.health())
            for req in queries:
                req.reply(report)
