"""Composition root of one workstation: viser server, bus subscriptions, model, views, refresh loop and
input thread."""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import viser  # noqa: E402

import robots  # noqa: E402
from server.protocol import codec  # noqa: E402
from server.protocol import messages as msg  # noqa: E402
from server.protocol.bus import Bus, Request, Sample  # noqa: E402
from server.protocol.errors import ProtocolError  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from workstation_ui.command_store import CommandLogFile  # noqa: E402
from workstation_ui.model.commands import BusCommandSink  # noqa: E402
from workstation_ui.model.inputs import INPUT_HZ, InputHandoff  # noqa: E402
from workstation_ui.model.station import StationModel  # noqa: E402
from workstation_ui.views.annunciators import AnnunciatorView, history_markdown  # noqa: E402
from workstation_ui.views.gizmos import FlyToView, HandControllerView  # noqa: E402
from workstation_ui.views.masters import MastersView  # noqa: E402
from workstation_ui.views.monitors import MonitorView, diagnostics_markdown, health_markdown  # noqa: E402
from workstation_ui.views.panel import PanelView, command_log, joint_table  # noqa: E402
from workstation_ui.views.pdp import PdpView  # noqa: E402
from workstation_ui.views.scene3d import RobotSceneView  # noqa: E402

_log = logging.getLogger(__name__)

PANEL_PERIOD_S = 1.0
"""The station's panel state goes out on every change and at least this often."""
TEXT_HZ = 5.0
"""Text that changes all the time (ages, joint readouts) is redrawn at this rate, not every refresh: each
change re-renders part of the page, and in a software-rendered browser that competes with the sim."""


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


class Station:
    """One operator workstation on a bus.

    Two threads: the refresh thread (``refresh_hz``) is the only one that touches the model and the views;
    the input thread (``input_hz``) only publishes the input samples each refresh hands it
    (:class:`InputHandoff`), so a slow redraw cannot starve the robot side's stale-input hold.

    Args:
        bus: The bus; the caller owns it and closes it after :meth:`stop`.
        settings: Station id, web address, rates, command log folder.
    """

    def __init__(self, bus: Bus, settings: StationSettings | None = None) -> None:
        self.settings = s = settings or StationSettings()
        self.bus = bus
        self.keys = Keys(s.prefix)
        self.model = StationModel(s.station_id, BusCommandSink(bus, self.keys))
        self.server = viser.ViserServer(host=s.host, port=s.port, verbose=False)
        if self.server.get_port() != s.port:
            # viser silently moves to the next free port; say so rather than serve somewhere unexpected.
            _log.warning("port %d was taken; the workstation is on port %d", s.port, self.server.get_port())
        self._build_page()
        self._latest: tuple[bytes, float] | None = None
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
        self.hand_controller = HandControllerView(server, model)
        self.fly_to = FlyToView(server, model)

        # Main column: stop, status, the PDP matrix, C&W, backup switches (seed WH-22, WH-28, WH-29).
        self.panel = PanelView(server, model)
        self.pdp = PdpView(server, model)
        with server.gui.add_folder("Caution & warning"):
            self.cw = AnnunciatorView(server, model)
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
            self.primary = MonitorView(server.gui, model, "primary", "PRIMARY", self._frame_of)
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
        self._thread.start()
        self._input_thread.start()
        return self

    def stop(self) -> None:
        """Stops both threads, answers queued presses, closes the command log file; a second call does nothing."""
        if self._stopped:
            return
        self._stopped = True
        self._stop.set()
        for thread in (self._thread, self._input_thread):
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
            self._latest = (sample.payload, time.monotonic())  # latest wins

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

    # --- the refresh loop -----------------------------------------------------------------------------

    def refresh_once(self) -> None:
        """One refresh: queued presses and actions, the newest state and frames, then redraw and publish."""
        self._poll_info()
        self._serve_presses()
        self.model.poll()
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
                self.model.apply_state(state, received_at=latest[1])
                self.scene.update({name: j.q for name, j in state.joints.items()})
        self._apply_command_log()
        self.model.update_conditions()
        self.inputs.offer(self.model.stream_samples())
        self._redraw()
        self._publish_panel()

    def stream_once(self) -> None:
        """Publishes the input samples the last refresh handed over (the input thread's one step)."""
        for device, sample in self.inputs.take():
            self.bus.put(self.keys.input(device), codec.encode(sample))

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
        for handle, content in ((self.health, health_markdown(m)), (self.joints, joint_table(m)),
                                (self.diagnostics, diagnostics_markdown(m, self.bad_states)),
                                (self.history, history_markdown(m)), (self.log, command_log(m))):
            if handle.content != content:
                handle.content = content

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
            self._info_future = self.bus.request_async(self.keys.info, b"", 1.0)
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
