"""StationModel: one workstation's feature models composed over their shared core.

Each feature model (cameras, lights, arms, RMS drive, authority, link, procedures, C&W, backup switches, the
PDP's pages, the clearance display, the force display) holds its own state and owns its PDP action kinds; this
class builds them, hands each the core and the features it depends on, and routes telemetry, presses and the inbox
to them. All mutation happens on the station loop's thread (:meth:`StationModel.post`, :meth:`StationModel.poll`).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from server.protocol import messages as msg
from workstation_ui.model.actions import Feature, LiveActions
from workstation_ui.model.authority import describe, origin_of
from workstation_ui.model.commands import CommandSink
from workstation_ui.model.core import LogEntry, StationCore
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.authority import Authority
from workstation_ui.model.features.backup import BackupSwitches
from workstation_ui.model.features.cameras import Cameras
from workstation_ui.model.features.clearance import Clearance
from workstation_ui.model.features.cw import CautionAndWarning
from workstation_ui.model.features.experiment import Experiment, PredictedTool
from workstation_ui.model.features.force import Force
from workstation_ui.model.features.lights import Lights
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.features.metrics import RunMetricsDisplay
from workstation_ui.model.features.pages import Pages
from workstation_ui.model.features.procedures import Procedures
from workstation_ui.model.features.recording import Recordings
from workstation_ui.model.features.replay import Replay
from workstation_ui.model.features.rms import FlyToPreviewer, RmsDrive
from workstation_ui.model.features.shaping import Shaping
from workstation_ui.model.features.sources import InputSources
from workstation_ui.model.features.viewpoints import Viewpoints
from workstation_ui.model.features.voice import Voice
from workstation_ui.model.inputs import StreamSample
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config
from workstation_ui.model.panel_types import COLS, ROWS, PanelConfig, PanelFacts
from workstation_ui.model.pdp import faces
from workstation_ui.model.procedures import Reviewer
from workstation_ui.model.registry import REGISTRY
from workstation_ui.model.shortcuts import ShortcutTable

InputSample = msg.TranslationInput | msg.RotationInput | msg.RmsJointInput
FeatureFactory = Callable[[StationCore], Feature]


class StationModel:
    """The station's state: its feature models over one core.

    Args:
        station_id: This station's id, stamped on every command it sends.
        sink: Where commands go.
        clock: Monotonic clock, injectable for tests.
        config: The panel definition (``panel.toml`` by default).
        wall_clock: Unix clock that telemetry ``wall_time`` is compared with and log entries carry.
        reviewer: Plays a procedure on the station's local model (REVIEW); None: no review, so no RUN.
        previewer: Plays the RMS's fly-to on the station's local model (PREVIEW next to FLY TO); None: no preview.
        extra_features: More feature models, each made from the core (a panel file that uses their action
            kinds is parsed with ``REGISTRY.extended(...)`` of their classes).
        experiment_root: Where the EXPERIMENT page's sessions are written (a folder each); None: nowhere.
        predicted_tool: The predictor's tool in the FTS body frame, for runs with the predictor on.
        publish_log: Puts an entry on ``fts/log/cmd`` (the voice's replies); None: they stay in this station.
    """

    def __init__(self, station_id: str, sink: CommandSink, clock: Callable[[], float] = time.monotonic,
                 config: PanelConfig | None = None, wall_clock: Callable[[], float] = time.time,
                 reviewer: Reviewer | None = None, extra_features: Sequence[FeatureFactory] = (),
                 previewer: FlyToPreviewer | None = None, experiment_root: Path | None = None,
                 predicted_tool: PredictedTool | None = None,
                 publish_log: Callable[[msg.CommandLogEntry], None] | None = None) -> None:
        self.core = core = StationCore(station_id, sink, clock, wall_clock)
        self.config = config = config or load_panel_config(DEFAULT_PATH)
        self.cameras = Cameras(core, config.camera_labels, config.monitors)
        self.lights = Lights(core)
        self.link = LinkDisplay(core)
        self.sources = InputSources(core)
        self.arms = Arms(core, self.cameras, self.link, self.sources)
        self.rms = RmsDrive(core, self.arms, self.link, self.sources, previewer)
        self.pages = Pages(core, config.start_page, self.arms, self.rms)
        self.authority = Authority(core)
        self.procedures = Procedures(core, reviewer, config.procedure_labels)
        self.backup = BackupSwitches(core, config.backup_switches)
        self.shaping = Shaping(core)
        self.clearance = Clearance(core)
        self.force = Force(core, self.arms)
        self.metrics = RunMetricsDisplay(core)
        self.cw = CautionAndWarning(core, config.annunciators, self.station_conditions)
        self.recordings = Recordings(core)
        self.replay = Replay(core, self.cameras)  # only a replay's player makes it show (a timeline)
        self.experiment = Experiment(core, self.link, self.arms, experiment_root, predicted_tool)
        self.viewpoints = Viewpoints(core)  # the 3-D view's presets, grid and frame labels (issue 20)
        # Voice and typed commands (issue 21): sentences run through the features above, as their keys do.
        self.voice = Voice(core, self.cameras, self.procedures, self.cw, self.pages, config.camera_labels,
                           config.procedure_labels, publish_log=publish_log)
        self.extra = tuple(make(core) for make in extra_features)
        # Telemetry reaches them in this order: the display filter first, so the others see what is shown.
        self.features: tuple[Feature, ...] = (self.link, self.pages, self.cameras, self.lights, self.sources,
                                              self.arms, self.rms, self.authority, self.procedures, self.cw,
                                              self.backup, self.shaping, self.clearance, self.force, self.metrics,
                                              self.replay, self.recordings, self.experiment, self.viewpoints,
                                              self.voice,
                                              *self.extra)
        used = {sw.action.kind for page in config.pages.values() for sw in page.switches.values()}
        self.actions = LiveActions(self.features, used)
        # Keyboard shortcuts (issue 20 item 5): the same actions PDP keys press.
        self.shortcuts = ShortcutTable(REGISTRY, PanelFacts(config.camera_labels, tuple(config.pages)))

    # --- the core's shared state --------------------------------------------------------------------------

    @property
    def station_id(self) -> str:
        return self.core.station_id

    @property
    def state(self) -> msg.State | None:
        return self.core.state

    @property
    def info(self) -> msg.Info | None:
        return self.core.info

    @property
    def log(self) -> deque[LogEntry]:
        return self.core.log

    @property
    def revision(self) -> int:
        return self.core.revision

    @property
    def page(self) -> str:
        return self.pages.page

    @page.setter
    def page(self, name: str) -> None:
        if name not in self.config.pages:
            raise KeyError(f"unknown page {name!r}; pages: {', '.join(self.config.pages)}")
        self.pages.page = name

    # --- inputs from the bus ---------------------------------------------------------------------------

    def apply_state(self, state: msg.State, received_at: float | None = None,
                    received_wall: float | None = None) -> None:
        """Takes a telemetry sample; ``received_at`` (model clock) and ``received_wall`` (unix) are when it
        arrived, if earlier than now (the bus thread stamps it; the refresh applies it later)."""
        last = self.core.state
        if not self.core.take_state(state, received_at, received_wall):
            return
        for feature in self.features:
            feature.on_state(last, state)
        self.update_conditions()

    def apply_info(self, info: msg.Info) -> None:
        self.core.take_info(info)
        for feature in self.features:
            feature.on_info(info)

    def apply_frame(self, camera: str, seq: int, sim_time: float, received_at: float | None = None) -> None:
        """Records that a video frame of ``camera`` arrived (the view shows the image itself)."""
        self.cameras.apply_frame(camera, seq, sim_time, received_at)

    def apply_command_log(self, entry: msg.CommandLogEntry) -> None:
        """Shows one ``fts/log/cmd`` entry from another station, or an authority event, in the command log
        (seed WH-31: the cooperative station displays the other's commands). This station's own commands
        are already there, from their replies."""
        origin = origin_of(entry)
        if origin == self.station_id:
            return
        self.core.log.append(LogEntry(entry.wall_time, describe(entry), entry.ok, origin))
        self.core.bump()

    def tick(self) -> None:
        """What advances with the clock rather than with telemetry (the refresh calls it every cycle): the
        experiment's run."""
        self.experiment.tick()
        self.voice.tick()

    def update_conditions(self) -> None:
        """Re-evaluates caution and warning from the latest telemetry and the station's own checks."""
        self.cw.update()

    def station_conditions(self) -> list[str]:
        """Conditions only the station can see (each feature's: stale telemetry, a quiet feed, AUTH REQ)."""
        return self.actions.station_conditions()

    # --- inputs from views (any thread) ----------------------------------------------------------------

    def post(self, action: Callable[[], Any]) -> None:
        """Queues an operator action for the next :meth:`poll`; safe from any thread."""
        self.core.post(action)

    def poll(self) -> None:
        """Runs queued actions; called by the station loop."""
        self.core.poll()

    # --- operator actions -------------------------------------------------------------------------------

    def press_estop(self) -> Future[msg.Reply]:
        with self.core.control("E-STOP"):
            return self.pages.press_estop()

    def press_reset(self) -> Future[msg.Reply]:
        with self.core.control("RESET"):
            return self.pages.press_reset()

    def press(self, row: int, col: int) -> str | None:
        """Presses PDP ``row``, ``col`` of the current page, exactly as a click does.

        Returns:
            ``None`` if the switch acted, else why it did nothing (blank, disabled, off the matrix).
        """
        if not (0 <= row < ROWS and 0 <= col < COLS):
            return self._refuse_press(row, col, f"no switch at row {row}, column {col}: the matrix is "
                                                f"{ROWS} x {COLS}, counted from 0")
        page = self.page
        sw = self.config.pages[page].switches.get((row, col))
        if sw is None:
            return self._refuse_press(row, col, f"switch {row},{col} is blank on page {page}")
        if not self.actions.enabled(sw):
            return self._refuse_press(row, col, f"switch {row},{col} ({' '.join(sw.legend)}) is disabled "
                                                f"on page {page}")
        with self.core.control(f"PDP {page} {row},{col}"):
            self.actions.press(sw)
        if sw.goto is not None:
            self.pages.page = sw.goto
        self.core.bump()
        return None

    def press_shortcut(self, key: str) -> str | None:
        """Presses keyboard shortcut ``key`` (:mod:`workstation_ui.model.shortcuts`) as its PDP action's key would:
        None if it acted, else why not (logged)."""
        refused = self.shortcuts.press(self.actions, key)
        if refused:
            self.core.note(refused)
        else:
            self.core.bump()
        return refused

    def _refuse_press(self, row: int, col: int, reason: str) -> str:
        # Logged, so an operator whose press did nothing can see why.
        self.core.note(f"PDP {row},{col}: {reason}")
        return reason

    # --- what goes out ------------------------------------------------------------------------------------

    def stream_samples(self) -> tuple[tuple[str, StreamSample], ...]:
        """Every input sample to stream now: mini-masters in teleop, then the rate inputs, of the devices this
        screen drives (:meth:`InputSources.streams`: not while another source owns one or is selected).

        Nothing for a device the robot side would drop it for (another station holds the function it drives, or
        nobody does and it runs with ``--require-authority``): a second station streaming zeros must not be what
        flies the arm. Grips pressed meanwhile are dropped, not saved up to fire when authority comes back.
        """
        samples = (*self.arms.master_samples(), *self.input_samples())
        # Per device: the robot side drops a device's samples from a station without the function it drives.
        auth, state = self.core.authority(), self.core.state
        hc_arm = state.hc.arm if state is not None and state.hc is not None else None
        return tuple((d, s) for d, s in self.sources.filter(samples) if auth.may_drive(d, hc_arm))

    def input_samples(self) -> list[tuple[str, InputSample]]:
        """(device, sample) of every rate input the station streams this refresh: ``thc`` and ``rhc`` while
        the hand controllers fly an arm (the experiment's command in place of the gizmo's while it drives them),
        ``rms_joint`` while the RMS is driven joint by joint."""
        return [*self.experiment.stream(self.arms.hc_samples()), *self.rms.joint_samples()]

    def health(self) -> dict[str, Any]:
        """What ``<prefix>/station/<id>/health`` answers: the HEALTH page's facts as data, so a script or a
        test sees what the operator sees (the link lost and back, the robot side restarted) without a browser.

        ``cw`` holds each lit annunciator's state (:attr:`Annunciator.state`): ``link`` is TLM STALE, the
        station's own "link lost"; ``frames`` the newest frame seq heard of each camera."""
        core, state = self.core, self.core.state
        return {"station": self.station_id, "link_ok": core.link_ok(), "telemetry_age_s": core.telemetry_age(),
                "state_seq": state.seq if state is not None else None, "telemetry_returns": core.telemetry_returns,
                "infos_taken": core.infos_taken, "info_due": core.info_due,
                "authority": state.authority if state is not None else None,
                "cw": {a.definition.id: a.state for a in self.cw.annunciators.values() if a.lit},
                "monitors": dict(self.cameras.monitors),
                "frames": {camera: seq for camera, (seq, _, _) in self.cameras.frames.items()}}

    def panel_state(self, seq: int = 0, wall_time: float = 0.0) -> msg.PanelState:
        """What ``<prefix>/station/<id>/panel`` publishes."""
        return msg.PanelState(station=self.station_id, page=self.page,
                              switches=faces(self.config.pages[self.page], self.actions),
                              monitors=dict(self.cameras.monitors), master_alarm=self.cw.master_alarm, seq=seq,
                              wall_time=wall_time)
