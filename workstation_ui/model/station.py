"""StationModel: what one workstation knows and shows, and the commands its controls send.

All mutation happens on the station loop's thread: views and bus callbacks call :meth:`post` or hand in
telemetry, and :meth:`poll` applies them at a fixed point of each refresh (ARCHITECTURE.md section 2).
"""

from __future__ import annotations

import math
import queue
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from server.protocol import messages as msg
from workstation_ui.model import pdp
from workstation_ui.model.commands import CommandSink
from workstation_ui.model.cw import CautionWarning
from workstation_ui.model.masters import MASTER_ARMS, MiniMaster
from workstation_ui.model.panel_config import COLS, DEFAULT_PATH, ROWS, PanelConfig, load_panel_config

STALE_AFTER_S = 0.5
"""Telemetry older than this marks the link stale on the panel (assumption; ~25 missed states)."""
FEED_LOST_AFTER_S = 2.0
"""A routed camera with no frame for this long raises the CAMERA FEED caution (assumption; 20 frames)."""
DIM_LEVEL = 0.3


@dataclass(frozen=True)
class JointRow:
    """One line of the joint readout: position and rate in display units, and where q sits in its travel."""

    name: str
    group: str
    q: float  # deg for hinges, mm for slides
    qd: float  # deg/s or mm/s
    unit: str
    fraction: float | None  # 0 at the lower limit, 1 at the upper; None until limits are known


@dataclass(frozen=True)
class LogEntry:
    wall_time: float
    text: str
    ok: bool


class StationModel:
    """The station's state: latest telemetry, joint metadata, command log.

    Args:
        station_id: This station's id, stamped on every command it sends.
        sink: Where commands go.
        clock: Monotonic clock, injectable for tests.
        config: The panel definition (``panel.toml`` by default).
    """

    def __init__(self, station_id: str, sink: CommandSink, clock: Callable[[], float] = time.monotonic,
                 config: PanelConfig | None = None) -> None:
        self.station_id = station_id
        self._sink = sink
        self._clock = clock
        self.config = config or load_panel_config(DEFAULT_PATH)
        self.page = self.config.start_page
        self.selected_camera: str | None = None
        self.monitors: dict[str, str | None] = dict(self.config.monitors)
        self.frame = "body"
        self.rate_scale = "coarse"
        self.backup = {b.name: False for b in self.config.backup_switches}
        self.cw = CautionWarning(self.config.annunciators)
        self.frames: dict[str, tuple[int, float, float]] = {}  # camera -> (seq, sim_time, received_at)
        self.masters = {arm: MiniMaster(arm) for arm in MASTER_ARMS}
        self._routed_since: dict[str, float] = {}
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self.state: msg.State | None = None
        self.state_received_at: float | None = None
        self.info: msg.Info | None = None
        self._joint_info: dict[str, msg.JointInfo] = {}
        self.log: deque[LogEntry] = deque(maxlen=200)
        self.revision = 0  # bumps on every change a view should redraw

    # --- inputs from the bus ---------------------------------------------------------------------------

    def apply_state(self, state: msg.State, received_at: float | None = None) -> None:
        last = self.state
        if last is not None and state.seq <= last.seq and state.wall_time <= last.wall_time:
            return  # a late duplicate; a lower seq stamped later means the robot side restarted
        self.state = state
        self.state_received_at = self._clock() if received_at is None else received_at
        self.revision += 1
        for arm, master in self.masters.items():
            # A master starts where its slave is, and is re-synced whenever the arm is not in teleop, so
            # entering teleop never trips the alignment guard by surprise.
            if state.mode.get(arm) != "teleop":
                master.sync_to(state)
        self.update_conditions()

    def apply_frame(self, camera: str, seq: int, sim_time: float, received_at: float | None = None) -> None:
        """Records that a video frame of ``camera`` arrived (the view shows the image itself)."""
        self.frames[camera] = (seq, sim_time, self._clock() if received_at is None else received_at)

    def update_conditions(self) -> None:
        """Re-evaluates caution and warning from the latest telemetry and the station's own checks."""
        robot_ids = [a.id for a in self.state.cw] if self.state else []
        if self.cw.update(robot_ids, self.station_conditions(), time.time()):
            self.revision += 1

    def station_conditions(self) -> list[str]:
        """Conditions only the station can see: its telemetry going stale, a routed feed going quiet."""
        out = []
        if self.state is not None and not self.link_ok():
            out.append("telemetry_stale")
        if any(self.frame_age(cam) is not None and self.frame_age(cam) > FEED_LOST_AFTER_S  # type: ignore[operator]
               for cam in self.routed_cameras()):
            out.append("camera_feed_lost")
        return out
    def apply_info(self, info: msg.Info) -> None:
        self.info = info
        self._joint_info = {j.name: j for j in info.joints}
        self.revision += 1

    # --- inputs from views (any thread) ----------------------------------------------------------------

    def post(self, action: Callable[[], Any]) -> None:
        """Queues an operator action for the next :meth:`poll`; safe from any thread."""
        self._inbox.put(action)

    def poll(self) -> None:
        """Runs queued actions; called by the station loop."""
        while True:
            try:
                action = self._inbox.get_nowait()
            except queue.Empty:
                return
            action()

    # --- operator actions -------------------------------------------------------------------------------

    def press_estop(self) -> Future[msg.Reply]:
        return self._send("estop", {})

    def press_reset(self) -> Future[msg.Reply]:
        return self._send("reset", {})

    def set_joint_target(self, joint: str, q: float) -> Future[msg.Reply]:
        return self._send("joint_target", {"joint": joint, "q": q})

    def acknowledge(self) -> None:
        """C&W acknowledge: silences the master alarm; active legends stay lit."""
        if self.cw.acknowledge(time.time()):
            self.revision += 1

    def set_backup(self, name: str, value: bool) -> None:
        """Sets a backup switch discrete (seed WH-28).

        Raises:
            KeyError: For a switch the panel does not have.
        """
        if name not in self.backup:
            raise KeyError(f"unknown backup switch {name!r}; known: {', '.join(self.backup)}")
        if self.backup[name] != value:
            self.backup[name] = value
            self.revision += 1
            self._send("discretes", {})  # the flags ride in every command block; send one now

    def set_master_joint(self, arm: str, index: int, q: float) -> None:
        self.masters[arm].q[index] = float(q)

    def set_master_freeze(self, arm: str, freeze: bool) -> None:
        self.masters[arm].freeze = bool(freeze)
        self.revision += 1

    def master_grip(self, arm: str, grip: str) -> None:
        if grip not in ("open", "close"):
            raise ValueError(f"grip must be open or close, not {grip!r}")
        self.masters[arm].grip = grip

    def master_samples(self) -> list[tuple[str, msg.MinimasterInput]]:
        """(device, sample) for every arm in teleop: the station streams these each refresh."""
        modes = self.state.mode if self.state else {}
        return [(m.device, m.sample(self.station_id)) for arm, m in self.masters.items()
                if modes.get(arm) == "teleop"]

    def press(self, row: int, col: int) -> str | None:
        """Presses PDP ``row``, ``col`` of the current page, exactly as a click does.

        Returns:
            ``None`` if the switch acted, else why it did nothing (blank, disabled, off the matrix).
        """
        if not (0 <= row < ROWS and 0 <= col < COLS):
            return self._refuse_press(row, col, f"no switch at row {row}, column {col}: the matrix is "
                                                f"{ROWS} x {COLS}, counted from 0")
        sw = self.config.pages[self.page].switches.get((row, col))
        if sw is None:
            return self._refuse_press(row, col, f"switch {row},{col} is blank on page {self.page}")
        if pdp.state_of(self, sw) == "disabled":
            return self._refuse_press(row, col, f"switch {row},{col} ({' '.join(sw.legend)}) is disabled "
                                                f"on page {self.page}")
        self._act(sw.action.kind, sw.action.args)
        self.revision += 1
        return None

    def _refuse_press(self, row: int, col: int, reason: str) -> str:
        # Logged, so an operator whose press did nothing can see why.
        self.log.append(LogEntry(time.time(), f"PDP {row},{col}: {reason}", False))
        self.revision += 1
        return reason
    # --- what views show ------------------------------------------------------------------------------

    @property
    def estop_active(self) -> bool:
        return bool(self.state and self.state.estop)

    def telemetry_age(self) -> float | None:
        if self.state_received_at is None:
            return None
        return max(0.0, self._clock() - self.state_received_at)

    def link_ok(self) -> bool:
        age = self.telemetry_age()
        return age is not None and age < STALE_AFTER_S

    def joint_rows(self, names: Sequence[str] | None = None) -> list[JointRow]:
        if self.state is None:
            return []
        rows = []
        for name, sample in self.state.joints.items():
            if names is not None and name not in names:
                continue
            info = self._joint_info.get(name)
            slide = info is not None and info.kind == "slide"
            scale, unit = (1000.0, "mm") if slide else (180.0 / math.pi, "deg")
            fraction = None
            if info is not None and info.upper > info.lower:
                fraction = min(1.0, max(0.0, (sample.q - info.lower) / (info.upper - info.lower)))
            group = info.group if info is not None else name.split("_")[0]
            rows.append(JointRow(name, group, sample.q * scale, sample.qd * scale, unit, fraction))
        return rows

    def _act(self, kind: str, args: tuple[str, ...]) -> None:
        if kind == "page":
            self.page = args[0]
        elif kind == "camera":
            self.selected_camera = args[0]
        elif kind == "route":
            self.route(args[0], self.selected_camera)
        elif kind == "ptz":
            cam, axis, step = self.selected_camera, args[0], float(args[1])
            ptz = self.camera_ptz(cam) if cam else None
            if cam is not None and ptz is not None:
                self._send("camera_ptz", {"camera": cam, axis: ptz[axis] + step})
        elif kind == "mode":
            arms = msg.ARMS if args[0] == "all" else (args[0],)
            for arm in arms:
                self._send("mode", {"arm": arm, "mode": args[1]})
        elif kind == "frame":
            self.frame = args[0]
        elif kind == "rate":
            self.rate_scale = args[0]
        elif kind == "light":
            level = self.light_level(args[0])
            following = 1.0 if level <= 0.0 else DIM_LEVEL if level >= 0.999 else 0.0  # off -> on -> dim -> off
            self._send("light", {"light": args[0], "level": following})
        elif kind == "ack":
            self.acknowledge()
        elif kind == "estop":
            self.press_estop()

    def route(self, monitor: str, camera: str | None) -> None:
        """Shows ``camera`` on ``monitor`` (any camera on any monitor, seed WH-18)."""
        if monitor not in self.monitors:
            raise KeyError(f"unknown monitor {monitor!r}; monitors: {', '.join(self.monitors)}")
        if self.monitors[monitor] != camera:
            self.monitors[monitor] = camera
            self._routed_since.pop(camera or "", None)
            self.revision += 1

    # --- cameras and lights as the telemetry reports them -----------------------------------------------

    def camera_label(self, camera: str | None) -> str:
        if camera is None:
            return "--"
        return self.config.camera_labels.get(camera, camera)

    def camera_ptz(self, camera: str) -> dict[str, float] | None:
        """The camera's reported pan, tilt and fovy (deg), or ``None`` if it has no pan/tilt/zoom."""
        cams = getattr(self.state, "cameras", None) or {}
        ptz = cams.get(camera)
        if ptz is None:
            return None
        return {k: float(ptz[k] if isinstance(ptz, dict) else getattr(ptz, k)) for k in ("pan", "tilt", "fovy")}

    def light_level(self, light: str) -> float:
        lights = getattr(self.state, "lights", None) or {}
        return float(lights.get(light, 0.0))

    def mode_available(self, arm: str, mode: str) -> bool:
        """Whether the robot side runs ``mode`` (per ``fts/info``); unknown until info arrives."""
        available = self.info.modes_available if self.info is not None else {}
        if not available:
            return True  # nothing known yet: let the robot side answer
        arms = msg.ARMS if arm == "all" else (arm,)
        return all(mode in available.get(a, ()) for a in arms)

    def routed_cameras(self) -> list[str]:
        return sorted({c for c in self.monitors.values() if c is not None})

    def frame_age(self, camera: str) -> float | None:
        """Seconds since ``camera``'s last frame; since it was routed if none came yet."""
        now = self._clock()
        if camera in self.frames:
            return max(0.0, now - self.frames[camera][2])
        return max(0.0, now - self._routed_since.setdefault(camera, now))

    def panel_state(self, seq: int = 0, wall_time: float = 0.0) -> msg.PanelState:
        """What ``<prefix>/station/<id>/panel`` publishes."""
        return msg.PanelState(station=self.station_id, page=self.page, switches=pdp.faces(self),
                              monitors=dict(self.monitors), master_alarm=self.cw.master_alarm, seq=seq,
                              wall_time=wall_time)

    def _send(self, verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        # Backup-switch discretes are merged into every command block (seed WH-28).
        body = {**body, "station": self.station_id, "discretes": dict(self.backup)}
        future = self._sink.send(verb, body)
        # The reply lands on a bus thread; log it via the inbox so the log is only touched in poll().
        future.add_done_callback(lambda f: self.post(lambda: self._record(verb, f.result())))
        return future

    def _record(self, verb: str, reply: msg.Reply) -> None:
        text = f"{verb.upper()}: " + ("ok" if reply.ok else f"REFUSED: {reply.error}")
        self.log.append(LogEntry(time.time(), text, reply.ok))
        self.revision += 1
