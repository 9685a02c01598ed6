"""StationModel: what one workstation knows and shows, and the commands its controls send.

All mutation happens on the station loop's thread: views and bus callbacks call :meth:`post` or hand in
telemetry, and :meth:`poll` applies them at a fixed point of each refresh (ARCHITECTURE.md section 2).
"""

from __future__ import annotations

import dataclasses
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
from workstation_ui.model.authority import AuthorityView, describe, origin_of
from workstation_ui.model.commands import NO_REPLY, CommandSink
from workstation_ui.model.cw import CautionWarning
from workstation_ui.model.delay import (
    DelayMonitor,
    LowPass,
    filter_tau_s,
    link_key,
    link_preset,
    loop_delay_configured,
    rate_limit_scale,
    reply_timeout_s,
)
from workstation_ui.model.hand_controllers import (
    FLY_TO_MODE,
    HC_MODES,
    JOINT_DRIVE_MODES,
    RMS_JOINTS,
    ZERO,
    FlyToTarget,
    HandControllerGizmo,
)
from workstation_ui.model.inputs import StreamSample
from workstation_ui.model.masters import MASTER_ARMS, MiniMaster
from workstation_ui.model.panel_config import (
    COLS,
    DEFAULT_PATH,
    DRIVES,
    ROWS,
    TOGGLES,
    PanelConfig,
    load_panel_config,
)
from workstation_ui.model.procedures import (
    ACTIVE,
    ProcedureControls,
    ProcedureDisplay,
    ProcedureInfo,
    Reviewer,
    ReviewSeed,
    ReviewStatus,
    build_display,
)

STALE_AFTER_S = 0.5
"""Telemetry older than this marks the link stale on the panel (assumption; ~25 missed states)."""
FEED_LOST_AFTER_S = 2.0
"""A routed camera with no frame for this long raises the CAMERA FEED caution (assumption; 20 frames)."""
DIM_LEVEL = 0.3
GRIP_AT_LIMIT = 0.1
"""A gripper within this fraction of its travel from a limit shows that GRIP switch latched (assumption:
fingers closed on an ORU handle stop short of the closed limit)."""
LIST_RETRY_S = 10.0
"""A procedure listing that failed (no service yet, a lost reply) is asked for again this much later."""
UNMEASURED_VERBS = ("link", "procedure")
"""Commands whose round trip is not the link's: a ``link`` command goes up the old link and comes down the new
one; ``procedure`` is answered by the procedure service, which today sits before the robot side's link
(server/app.py) and so answers at once whatever the delay."""

InputSample = msg.TranslationInput | msg.RotationInput | msg.RmsJointInput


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
    origin: str | None = None
    """None for this station's own commands (logged from their replies); else who sent it, as
    ``fts/log/cmd`` reports it: a station id, ``robot`` (an authority event) or ``no station``."""


class StationModel:
    """The station's state: latest telemetry, joint metadata, command log.

    Args:
        station_id: This station's id, stamped on every command it sends.
        sink: Where commands go.
        clock: Monotonic clock, injectable for tests.
        config: The panel definition (``panel.toml`` by default).
        wall_clock: Unix clock that telemetry ``wall_time`` is compared with, injectable for tests.
        reviewer: Plays a procedure on the station's local model (REVIEW); None: no review, so no RUN.
    """

    def __init__(self, station_id: str, sink: CommandSink, clock: Callable[[], float] = time.monotonic,
                 config: PanelConfig | None = None, wall_clock: Callable[[], float] = time.time,
                 reviewer: Reviewer | None = None) -> None:
        self.station_id = station_id
        self._sink = sink
        self._clock = clock
        self._wall_clock = wall_clock
        self.config = config or load_panel_config(DEFAULT_PATH)
        self.page = self.config.start_page
        self.selected_camera: str | None = None
        self.monitors: dict[str, str | None] = dict(self.config.monitors)
        # Local hand-controller settings: shown only until the robot side reports its own (State.hc).
        self.frame = "body"
        self.rate_scale = "coarse"
        self.hc_arm = "rms"
        self.hc_camera: str | None = None
        self.rms_joint: str | None = None  # the RMS joint DRIVE moves (RMS JNT page)
        self.rms_drive = 0  # -1, 0, +1
        self.gizmo = HandControllerGizmo()
        self.fly_target: FlyToTarget | None = None
        self.fly_target_serial = 0  # +1 whenever the model, not the operator, moves the target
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
        # Delay compensation (seed MS-06, MS-07): measurements, and the LINK page's local switches.
        self.delay = DelayMonitor(clock)
        self.toggles: dict[str, bool] = {"predict": True, "filter": False, "rate_limit": False}
        self._filter = LowPass()
        self._displayed_q: dict[str, float] = {}
        self.link_request: dict[str, float] | None = None
        """The link setting this station asked for and telemetry does not show yet."""
        # Procedures (issue 7): the robot side's listing, the PROC page's selection and the local review.
        self._reviewer = reviewer
        self.procedure_listing: dict[str, ProcedureInfo] | None = None
        self._listing_asked_at: float | None = None
        self._listing_in_flight = False
        self.selected_procedure: str | None = None
        self.review: ReviewStatus | None = None
        """The latest review of the selected procedure (None once its run started: a review is used once)."""
        self._review_id = 0
        self._review_seed: ReviewSeed | None = None
        self.review_expected: dict[str, tuple[float, ...]] = {}
        """Review seconds per step of each procedure reviewed successfully: the run's step bar measure."""
        self._run_step: tuple[str, int, str] | None = None
        self._run_step_since: float | None = None
        self._controls_cache: tuple[tuple[Any, ...], ProcedureControls] | None = None

    # --- inputs from the bus ---------------------------------------------------------------------------

    def apply_state(self, state: msg.State, received_at: float | None = None,
                    received_wall: float | None = None) -> None:
        """Takes a telemetry sample; ``received_at`` (model clock) and ``received_wall`` (unix) are when it
        arrived, if earlier than now (the bus thread stamps it; the refresh applies it later)."""
        last = self.state
        if last is not None and state.seq <= last.seq and state.wall_time <= last.wall_time:
            return  # a late duplicate; a lower seq stamped later means the robot side restarted
        self.state = state
        self.state_received_at = self._clock() if received_at is None else received_at
        self.revision += 1
        # Downlink delay from the time tag (seed MS-06 d: measured from time-tagged telemetry).
        self.delay.state_age((self._wall_clock() if received_wall is None else received_wall) - state.wall_time)
        self._filter_display(state)
        if self.link_request is not None and state.link is not None and _link_matches(state.link, self.link_request):
            self.link_request = None
        for arm, master in self.masters.items():
            # A master starts where its slave is, and is re-synced whenever the arm is not in teleop, so
            # entering teleop never trips the alignment guard by surprise.
            if state.mode.get(arm) != "teleop":
                master.sync_to(state)
        self._follow_rate_modes(last, state)
        self._follow_procedure(state)
        self.update_conditions()

    def _follow_rate_modes(self, last: msg.State | None, state: msg.State) -> None:
        rms = state.mode.get("rms")
        if state.estop or rms not in JOINT_DRIVE_MODES or (last is not None and last.mode.get("rms") != rms):
            # Any RMS mode change stops the joint drive: direct and backup drive run at a fixed rate, so a
            # drive carried over from single joint would move faster than the operator set it going.
            self.rms_drive = 0
        self.gizmo.set_anchor(state.poses.get("hc_frame"), self.hc_active_arm())
        if rms != FLY_TO_MODE:
            self.fly_target = None
        elif self.fly_target is None and "rms_end_effector" in state.poses:
            # Entering auto sequence puts the target on the end effector, so the operator moves it from
            # where the arm is rather than from some stale pose.
            self.fly_target = FlyToTarget.from_pose(state.poses["rms_end_effector"])
            self.fly_target_serial += 1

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
        if any(self.feed_lost(cam) for cam in self.routed_cameras()):
            out.append("camera_feed_lost")
        if self.authority().asked_here:
            out.append("authority_requested")
        return out

    def apply_command_log(self, entry: msg.CommandLogEntry) -> None:
        """Shows one ``fts/log/cmd`` entry from another station, or an authority event, in the command log
        (seed WH-31: the cooperative station displays the other's commands). This station's own commands
        are already there, from their replies."""
        origin = origin_of(entry)
        if origin == self.station_id:
            return
        self.log.append(LogEntry(entry.wall_time, describe(entry), entry.ok, origin))
        self.revision += 1

    def apply_info(self, info: msg.Info) -> None:
        self.info = info
        self._joint_info = {j.name: j for j in info.joints}
        self.revision += 1
        self._ask_procedure_listing()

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
        # Stop this station's own rate inputs at once, not one telemetry sample later.
        self.rms_drive = 0
        self.gizmo.release()
        return self._send("estop", {})

    def press_reset(self) -> Future[msg.Reply]:
        return self._send("reset", {})

    # --- command authority (seed WH-31) ---------------------------------------------------------------

    def authority(self) -> AuthorityView:
        """Who holds command authority and who waits, as the latest telemetry says."""
        return AuthorityView.of(self.station_id, self.state, self.info)

    def authority_action(self, action: str) -> Future[msg.Reply] | None:
        """Sends the ``authority`` verb: ``request``, ``takeover``, ``release``, ``grant`` or ``deny``.

        Returns None (and logs why) for a request or takeover of this station's that is already waiting:
        sending it again would restart its timeout, so a takeover pressed twice would wait twice as long.
        """
        view = self.authority()
        if action in ("request", "takeover") and view.waiting_here == action and view.pending is not None:
            left = math.ceil(view.pending.expires_in_s)
            self.log.append(LogEntry(time.time(), f"AUTHORITY {action.upper()}: already waiting ({left} s left)",
                                     True))
            self.revision += 1
            return None
        return self._send("authority", {"action": action})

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

    def stream_samples(self) -> tuple[tuple[str, StreamSample], ...]:
        """Every input sample to stream now: mini-masters in teleop, then the rate inputs.

        Nothing while the robot side would drop them (another station holds authority, or nobody does and
        it runs with ``--require-authority``): a second station streaming zeros must not be what flies the
        arm. Grips pressed meanwhile are dropped, not saved up to fire when authority comes back.
        """
        samples = (*self.master_samples(), *self.input_samples())
        return samples if self.authority().may_command else ()

    def master_samples(self) -> list[tuple[str, msg.MinimasterInput]]:
        """(device, sample) for every arm in teleop; takes a pending grip, so call once a refresh."""
        modes = self.state.mode if self.state else {}
        return [(m.device, m.sample(self.station_id)) for arm, m in self.masters.items()
                if modes.get(arm) == "teleop"]

    # --- rate-commanded inputs: hand controllers, RMS joint drive, fly-to ----------------------------------

    def hc_setting(self) -> msg.HcState:
        """What the hand controllers fly, as the robot side reports it (local settings before it does)."""
        if self.state is not None and self.state.hc is not None:
            return self.state.hc
        return msg.HcState(self.hc_arm, self.frame, self.hc_camera, self.rate_scale)  # type: ignore[arg-type]

    def hc_active_arm(self) -> str | None:
        """The hand controllers' arm while it is in a hand-controller mode (the gizmo shows), else None."""
        s = self.state
        if s is None or s.hc is None or s.estop:
            return None
        return s.hc.arm if s.mode.get(s.hc.arm) in HC_MODES.get(s.hc.arm, ()) else None

    def gizmo_grab(self) -> None:
        self.gizmo.grab()

    def gizmo_drag(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """The operator holds the on-screen hand controller at this world pose."""
        self.gizmo.drag(position, wxyz)

    def gizmo_release(self) -> None:
        self.gizmo.release()
        self.revision += 1

    def select_rms_joint(self, joint: str) -> None:
        """Raises KeyError for a joint that is not an RMS joint."""
        if joint not in RMS_JOINTS:
            raise KeyError(f"unknown RMS joint {joint!r}; joints: {', '.join(RMS_JOINTS)}")
        if joint != self.rms_joint:
            self.rms_drive = 0  # a drive never carries over to another joint
            self.rms_joint = joint

    def drive_rms_joint(self, direction: int) -> None:
        """Drives the selected RMS joint + (1) or - (-1) until stopped (0); only 0 while it cannot drive."""
        if direction not in (-1, 0, 1):
            raise ValueError(f"direction must be -1, 0 or 1, not {direction!r}")
        self.rms_drive = direction if self.joint_drive_ready() else 0

    def rms_joint_rate(self) -> float | None:
        """Full drive rate (rad/s) of the selected RMS joint: its rate limit, times the RMS vernier factor
        at vernier scale; None while ``fts/info`` has not said."""
        joint = self._joint_info.get(self.rms_joint or "")
        if joint is None:
            return None
        if self.hc_setting().scale != "vernier":
            return joint.rate_limit
        cart = self.info.cartesian.get("rms") if self.info is not None else None
        return None if cart is None else joint.rate_limit * cart.vernier

    def joint_drive_ready(self) -> bool:
        s = self.state
        return (s is not None and not s.estop and s.mode.get("rms") in JOINT_DRIVE_MODES
                and self.rms_joint is not None and self.rms_joint_rate() is not None)

    def gripper_limits(self, arm: str) -> tuple[float, float] | None:
        """(closed, open) positions of an FTS gripper from ``fts/info``, or None before it arrives."""
        joint = self._joint_info.get(f"{arm}_gripper")
        return None if joint is None else (joint.lower, joint.upper)

    def gripper_at(self, arm: str, grip: str) -> bool:
        limits = self.gripper_limits(arm)
        sample = self.state.joints.get(f"{arm}_gripper") if self.state else None
        if limits is None or sample is None or limits[1] <= limits[0]:
            return False
        limit = limits[1] if grip == "open" else limits[0]
        return abs(sample.q - limit) <= GRIP_AT_LIMIT * (limits[1] - limits[0])

    def set_fly_target(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """Moves the fly-to target (world frame); ignored outside auto sequence or for a degenerate pose."""
        if self.fly_target is None:
            return
        try:
            self.fly_target = FlyToTarget.of(position, wxyz)
        except ValueError:
            return
        self.revision += 1

    def fly_to_ready(self) -> bool:
        s = self.state
        return self.fly_target is not None and s is not None and not s.estop and s.mode.get("rms") == FLY_TO_MODE

    def fly_to_send(self) -> Future[msg.Reply] | None:
        """Sends the fly-to target; None (and a log line saying why) when there is nothing to send."""
        target = self.fly_target
        if target is None or not self.fly_to_ready():
            self.log.append(LogEntry(time.time(), "FLY_TO: not sent: the RMS must be in AUTO SEQ", False))
            self.revision += 1
            return None
        return self._send("fly_to", {"position": list(target.position), "quat": list(target.wxyz)})

    def input_samples(self) -> list[tuple[str, InputSample]]:
        """(device, sample) of every rate input the station streams this refresh: ``thc`` and ``rhc`` while
        the hand controllers' arm is in a hand-controller mode (zeros at rest, since a stream that stops
        holds the arm), and ``rms_joint`` while the RMS is driven joint by joint and a joint is selected.

        With stale telemetry every sample is zero: a station that cannot see the arm commands no motion.
        With RATE LIM on, every deflection and drive rate is scaled by :meth:`rate_limit_factor`.
        """
        out: list[tuple[str, InputSample]] = []
        live = self.link_ok()
        k = self.rate_limit_factor()
        if self.hc_active_arm() is not None:
            v, w = (self.gizmo.v, self.gizmo.w) if live else (ZERO, ZERO)
            if k != 1.0:
                v, w = _scaled(v, k), _scaled(w, k)
            out.append(("thc", msg.TranslationInput(v, station=self.station_id)))
            out.append(("rhc", msg.RotationInput(w, station=self.station_id)))
        s = self.state
        if s is not None and s.mode.get("rms") in JOINT_DRIVE_MODES and self.rms_joint is not None:
            full = self.rms_joint_rate()
            rate = float(self.rms_drive * full * k) if live and full is not None and self.rms_drive else 0.0
            out.append(("rms_joint", msg.RmsJointInput(self.rms_joint, rate, station=self.station_id)))
        return out

    # --- the link and delay compensation (seed MS-05..07) ----------------------------------------------

    def configured_link(self) -> msg.LinkState | None:
        """The link setting telemetry reports (None before telemetry, or from a robot side without a link)."""
        return self.state.link if self.state is not None else None

    def loop_delay(self) -> tuple[float | None, str]:
        """The loop delay the compensation uses and where it comes from (seed MS-06 d: the current delay,
        measured): the median round trip of this station's latest commands under the link setting in force;
        before any reply under it, the measured downlink delay plus the configured uplink delay."""
        link = self.configured_link()
        rtt = self.delay.round_trip_s(link_key(link))
        if rtt is not None:
            return rtt, "measured round trip"
        if link is None:
            return None, "no link reported"
        down = self.delay.downlink_s()
        if down is None:
            return link.delay_up_s + link.delay_down_s, "configured"
        return down + link.delay_up_s, "measured downlink + configured uplink"

    def loop_delay_s(self) -> float | None:
        return self.loop_delay()[0]

    def reply_timeout_s(self, link_change: dict[str, Any] | None = None) -> float | None:
        """How long a command waits for its reply under the link (delay_up + delay_down + 2 x jitter + 2 s),
        also over the setting this station asked for and telemetry does not show yet, and over
        ``link_change`` (a ``link`` command's own reply comes down the link it sets)."""
        link = self.configured_link()
        candidates = [link]
        for change in (self.link_request, link_change):
            if change:
                candidates.append(_with_link(link, change))
        return reply_timeout_s(*candidates)

    def set_link(self, **changes: float) -> Future[msg.Reply]:
        """Sends ``link`` with any of ``delay_up_s``, ``delay_down_s``, ``jitter_s`` (the LINK page)."""
        self.link_request = {**(self.link_request or {}), **changes}
        return self._send("link", dict(changes))

    def set_toggle(self, name: str, on: bool) -> None:
        """Switches a local compensation on or off: ``predict``, ``filter``, ``rate_limit`` (LINK page).

        Raises:
            KeyError: For another name.
        """
        if name not in self.toggles:
            raise KeyError(f"unknown switch {name!r}; switches: {', '.join(self.toggles)}")
        if self.toggles[name] == on:
            return
        self.toggles[name] = on
        if name == "filter" and self.state is not None:
            self._filter_display(self.state)  # on: starts from the value shown; off: the raw value at once
        self.log.append(LogEntry(time.time(), f"{TOGGLES[name]}: {'ON' if on else 'OFF'} (this station)", True))
        self.revision += 1

    def toggle_effective(self, name: str) -> bool:
        """Whether a switched-on compensation acts now: the phantom shows, the filter filters, the rate
        limit scales (each needs a delay)."""
        if name == "predict":
            return self.phantom_wanted()
        if name == "filter":
            return self.filter_tau_s() > 0.0
        return self.rate_limit_factor() < 1.0

    def phantom_wanted(self) -> bool:
        """The phantom (3-D and video overlay) shows while PREDICT is on and the link has a delay (MS-07)."""
        delay = loop_delay_configured(self.configured_link())
        return self.toggles["predict"] and delay is not None and delay > 0.0

    def filter_tau_s(self) -> float:
        """The display filter's time constant now: 0.25 x the loop delay with FILTER on, else 0 (MS-06 a, d)."""
        return filter_tau_s(self.loop_delay_s()) if self.toggles["filter"] else 0.0

    def rate_limit_factor(self) -> float:
        """The factor on hand-controller commands: 1 / (1 + T / 1 s) with RATE LIM on, else 1 (MS-06 b, d)."""
        return rate_limit_scale(self.loop_delay_s()) if self.toggles["rate_limit"] else 1.0

    def displayed_q(self) -> dict[str, float]:
        """The joint positions the readout and the 3-D robot show: telemetry, low-pass filtered with FILTER."""
        return dict(self._displayed_q)

    def _filter_display(self, state: msg.State) -> None:
        raw = {name: j.q for name, j in state.joints.items()}
        if not self.toggles["filter"]:
            self._filter.reset()
            self._displayed_q = raw
            return
        self._displayed_q = self._filter.update(raw, self.state_received_at or self._clock(), self.filter_tau_s())

    def hc_status(self) -> str:
        """One status line: the hand-controller arm, frame, scale, and whether they fly it now."""
        hc = self.hc_setting()
        frame = f"camera {self.camera_label(hc.camera)}" if hc.frame == "camera" else hc.frame
        flying = "flying" if self.hc_active_arm() is not None else "idle"
        return f"{hc.arm} · {frame} · {hc.scale} ({flying})"

    def fly_to_status(self) -> str | None:
        """The fly-to's progress as reported, or None while no fly-to is under way or placed."""
        reported = self.state.fly_to if self.state is not None else None
        if reported is not None:
            return reported.status
        return "target placed" if self.fly_target is not None else None

    # --- procedures (issue 7; seed WH: graphics generated review of task sequences) -----------------------

    def procedure_names(self) -> tuple[str, ...]:
        """The procedures the robot side offers, in PROC switch order (``fts/info`` ``procedures``)."""
        names = tuple(self.info.procedures) if self.info is not None else ()
        return names or tuple(self.procedure_listing or ())

    def procedure_controls(self) -> ProcedureControls:
        """The PROC page's state now (cached while nothing it depends on changed: a page of switches asks
        for it several times per face)."""
        key = (self.state, self.review, self.selected_procedure, self.procedure_listing, self.info, self._reviewer)
        cached = self._controls_cache
        if cached is not None and all(a is b for a, b in zip(cached[0], key, strict=True)):
            return cached[1]
        review = self.review
        changed = None
        if review is not None and review.state == "done" and self.state is not None and self._review_seed is not None:
            changed = self._review_seed.changed_in(self.state)
        controls = ProcedureControls(
            names=self.procedure_names(), listing=self.procedure_listing, selected=self.selected_procedure,
            run=self.state.procedure if self.state is not None else None, review=review, review_changed=changed,
            can_review=self._reviewer is not None and self.state is not None)
        self._controls_cache = (key, controls)
        return controls

    def procedure_display(self) -> ProcedureDisplay | None:
        """The step list and progress the primary display shows, or None with nothing selected or running."""
        return build_display(self.procedure_controls(), self.review_expected, self.run_step_elapsed_s())

    def run_step_elapsed_s(self) -> float | None:
        """Seconds since the run's current step began, as this station saw it begin."""
        return None if self._run_step_since is None else max(0.0, self._clock() - self._run_step_since)

    def select_procedure(self, name: str) -> None:
        """Selects a procedure on the PROC page; a review of another one is cancelled and dropped (its phantom
        would show a sequence that is no longer the one selected).

        Raises:
            KeyError: For a procedure the robot side does not offer.
        """
        if name not in self.procedure_names():
            raise KeyError(f"unknown procedure {name!r}; procedures: {', '.join(self.procedure_names())}")
        if name == self.selected_procedure:
            return
        self._drop_review()
        self.selected_procedure = name
        self.revision += 1

    def procedure_command(self, action: str) -> Future[msg.Reply] | None:
        """One PROC switch: ``review``, ``run``, ``pause``, ``resume``, ``confirm`` or ``abort``.

        Returns the command's future, or None when nothing was sent (a review is local; a press that would
        only be refused or repeated logs why instead).
        """
        controls = self.procedure_controls()
        if action == "review":
            self.start_review()
            return None
        if action == "abort" and self.review is not None and self.review.busy:
            self.cancel_review()
        if action == "run":
            if controls.running_selected:
                return self._note(f"RUN: {self.selected_procedure} is already running")
            blocked = controls.run_blocked()
            if blocked is not None:
                return self._note(f"RUN: not sent: {blocked}")
            return self._send("procedure", {"action": "start", "name": self.selected_procedure})
        run = controls.run
        if run is None or not controls.enabled(action) or (action == "abort" and not controls.run_active):
            return None if action == "abort" else self._note(f"PROCEDURE {action.upper()}: nothing to {action}")
        if action == "pause" and run.state == "paused":
            return self._note(f"PAUSE: {run.name} is already paused")
        return self._send("procedure", {"action": action, "name": run.name})

    def start_review(self) -> None:
        """Plays the selected procedure on the station's local model from the robot as telemetry shows it now
        (REVIEW): one review at a time, a new one replacing any still playing."""
        name, listing, state = self.selected_procedure, self.procedure_listing, self.state
        why = None
        if self._reviewer is None:
            why = "no review on this station"
        elif state is None:
            why = "no telemetry yet"
        elif name is None:
            why = "select a procedure"
        elif listing is None or name not in listing:
            why = "the robot side's listing has not arrived"
        elif not self.procedure_controls().enabled("review"):
            why = "a procedure is running"
        if why is not None or self._reviewer is None or state is None or name is None or listing is None:
            self._note(f"REVIEW: not started: {why}")
            return
        info = listing[name]
        self._review_id += 1
        self.review = ReviewStatus(self._review_id, name, "starting", steps=len(info.steps),
                                   message="building the station's model of the robot")
        self._review_seed = ReviewSeed.of(state)
        self._reviewer.start(self._review_id, name, info, state)
        self._note(f"REVIEW {name}: playing it on the station's model", ok=True)

    def cancel_review(self) -> None:
        """Stops the review that plays (ABORT); what it showed so far stays, marked cancelled."""
        if self._reviewer is not None:
            self._reviewer.cancel()
        if self.review is not None and self.review.busy:
            self.review = dataclasses.replace(self.review, state="cancelled", message="review cancelled")
            self._note(f"REVIEW {self.review.name}: cancelled", ok=True)

    def apply_review(self, status: ReviewStatus | None) -> None:
        """Takes the review thread's latest status; one of an older review is ignored."""
        if status is None or self.review is None or status.review_id != self._review_id or status == self.review:
            return
        if self.review.state == "cancelled" and status.state != "cancelled":
            return  # the thread has not seen the cancel yet
        was_busy = self.review.busy
        self.review = status
        self.revision += 1
        if was_busy and not status.busy:
            if status.state == "done":
                self.review_expected[status.name] = status.durations
            self._note(f"REVIEW {status.name}: {status.message}", ok=status.state == "done")

    def review_phantom_wanted(self) -> bool:
        """The review phantom shows the selected procedure's review while no run holds the robot (it hides
        when the real run starts)."""
        controls = self.procedure_controls()
        return (self.review is not None and self.review.name == self.selected_procedure
                and self.review.state != "starting" and not controls.run_active)

    def _drop_review(self) -> None:
        if self.review is not None and self.review.busy and self._reviewer is not None:
            self._reviewer.cancel()
        self.review = None
        self._review_seed = None

    def _follow_procedure(self, state: msg.State) -> None:
        p = state.procedure
        if p is not None and p.state in ACTIVE and self.review is not None and self.review.name == p.name:
            self._drop_review()  # the run has started: a review is good for one run, from where it was made
        key = (p.name, p.step, p.state) if p is not None else None
        last = self._run_step
        if key != last:
            # The step's clock starts when its index changes, or when a confirmation point is answered.
            if key is None or last is None or key[:2] != last[:2] or (last[2] == "confirm" and key[2] == "running"):
                self._run_step_since = self._clock() if key is not None else None
            self._run_step = key
        self._ask_procedure_listing()

    def _ask_procedure_listing(self) -> None:
        """Asks the procedure service for its listing (titles, E-moves, steps) once the robot side says it
        offers procedures; again a while after a failure."""
        if self.procedure_listing is not None or self._listing_in_flight or not self.procedure_names():
            return
        now = self._clock()
        if self._listing_asked_at is not None and now - self._listing_asked_at < LIST_RETRY_S:
            return
        self._listing_asked_at = now
        self._listing_in_flight = True
        future = self._send("procedure", {"action": "list"})
        future.add_done_callback(lambda f: self.post(lambda: self._listed(f.result())))

    def _listed(self, reply: msg.Reply) -> None:
        self._listing_in_flight = False
        if not reply.ok:
            return  # logged with the reply; asked again after LIST_RETRY_S
        try:
            entries = [ProcedureInfo.from_listing(obj) for obj in reply.data.get("procedures", [])]
        except ValueError as exc:
            self._note(f"PROCEDURE LIST: malformed: {exc}")
            return
        self.procedure_listing = {p.name: p for p in entries}
        self.revision += 1

    def _note(self, text: str, ok: bool = False) -> None:
        """A line in the command log for something the station did or would not do by itself."""
        self.log.append(LogEntry(time.time(), text, ok))
        self.revision += 1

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
        if sw.goto is not None:
            self.page = sw.goto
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
                shown = self._displayed_q.get(name, sample.q)
                fraction = min(1.0, max(0.0, (shown - info.lower) / (info.upper - info.lower)))
            group = info.group if info is not None else name.split("_")[0]
            q = self._displayed_q.get(name, sample.q)
            rows.append(JointRow(name, group, q * scale, sample.qd * scale, unit, fraction))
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
            body = {"frame": args[0]}
            if args[0] == "camera":
                # The viewing camera is the one the operator watches: the primary monitor's (seed WH-19).
                self.hc_camera = self.monitors.get("primary")
                body["camera"] = self.hc_camera
            self.frame = args[0]
            self._send("hand_controller", body)
        elif kind == "rate":
            self.rate_scale = args[0]
            self._send("hand_controller", {"scale": args[0]})
        elif kind == "hc":
            self.hc_arm = args[0]
            self._send("hand_controller", {"arm": args[0]})
        elif kind == "grip":
            limits = self.gripper_limits(args[0])
            if limits is not None:
                self.set_joint_target(f"{args[0]}_gripper", limits[1] if args[1] == "open" else limits[0])
        elif kind == "joint":
            self.select_rms_joint(args[0])
        elif kind == "drive":
            self.drive_rms_joint(DRIVES[args[0]])
        elif kind == "flyto":
            self.fly_to_send()
        elif kind == "light":
            level = self.light_level(args[0])
            following = 1.0 if level <= 0.0 else DIM_LEVEL if level >= 0.999 else 0.0  # off -> on -> dim -> off
            self._send("light", {"light": args[0], "level": following})
        elif kind == "ack":
            self.acknowledge()
        elif kind == "estop":
            self.press_estop()
        elif kind == "authority":
            self.authority_action(args[0])
        elif kind in ("link_delay", "link_jitter"):
            self.set_link(**link_preset(kind, args[0]))
        elif kind == "toggle":
            self.set_toggle(args[0], not self.toggles[args[0]])
        elif kind == "proc_select":
            name = self.procedure_controls().slot(int(args[0]))
            if name is not None:
                self.select_procedure(name)
        elif kind == "proc":
            self.procedure_command(args[0])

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

    def feed_lost(self, camera: str) -> bool:
        """No frame of a routed ``camera`` for :data:`FEED_LOST_AFTER_S`. A camera waiting for its first
        frame gets a loop delay more: the route goes up the link and the frames come down it."""
        age = self.frame_age(camera)
        if age is None:
            return False
        grace = FEED_LOST_AFTER_S
        if camera not in self.frames:
            grace += loop_delay_configured(self.configured_link()) or 0.0
        return age > grace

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
        body = {**body, "station": self.station_id}
        # The procedure service reads its commands strictly and merges no flags: discretes stay off them.
        if verb != "procedure" and not self.authority().held_elsewhere:
            # Backup-switch discretes are merged into every command block (seed WH-28). Not while another
            # station holds authority: the robot side merges the flags of any command it accepts, an estop
            # or an authority request included, and this station's flags must not overwrite the holder's.
            body["discretes"] = dict(self.backup)
        link = self.configured_link()
        # A link command goes up the old link and its reply comes down the new one: neither setting's
        # round trip, so it is shown in flight but not measured.
        expected = None
        if verb == "link" and link is not None:
            expected = link.delay_up_s + float(body.get("delay_down_s", link.delay_down_s))
        token = self.delay.sent(verb, link, measure=verb not in UNMEASURED_VERBS, expected_s=expected)
        future = self._sink.send(verb, body, timeout=self.reply_timeout_s(body if verb == "link" else None))

        def done(f: Future[msg.Reply]) -> None:
            at = self._clock()  # stamped on arrival, not when the refresh gets round to it
            reply = f.result()
            # The reply lands on a bus thread; log it via the inbox so the log is only touched in poll().
            self.post(lambda: self._replied(token, at, verb, body, reply))

        future.add_done_callback(done)
        return future

    def _replied(self, token: int, at: float, verb: str, body: dict[str, Any], reply: msg.Reply) -> None:
        self.delay.replied(token, at, answered=not reply.data.get(NO_REPLY, False))
        if verb == "link" and not reply.ok:
            self.link_request = None
        self._record(verb, body, reply)

    def _record(self, verb: str, body: dict[str, Any], reply: msg.Reply) -> None:
        head = verb.upper()
        if verb in ("authority", "procedure"):
            head += f" {str(body.get('action', '')).upper()}"
        if verb == "procedure" and body.get("action") == "start":
            head += f" {body.get('name')}"
        outcome = reply.data.get("outcome") if verb == "authority" else None
        if verb == "procedure" and body.get("action") == "list" and reply.ok:
            outcome = f"{len(reply.data.get('procedures', []))} procedures"
        text = f"{head}: " + (str(outcome or "ok") if reply.ok else f"REFUSED: {reply.error}")
        self.log.append(LogEntry(time.time(), text, reply.ok))
        self.revision += 1


def _scaled(v: tuple[float, float, float], k: float) -> tuple[float, float, float]:
    return (v[0] * k, v[1] * k, v[2] * k)


def _link_matches(link: msg.LinkState, request: dict[str, float]) -> bool:
    return all(abs(float(getattr(link, name)) - value) <= 1e-3 for name, value in request.items())


def _with_link(link: msg.LinkState | None, change: dict[str, Any]) -> msg.LinkState:
    fields = {k: float(v) for k, v in change.items() if k in ("delay_up_s", "delay_down_s", "jitter_s")}
    return dataclasses.replace(link or msg.LinkState(), **fields)
