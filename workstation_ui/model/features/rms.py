"""The RMS joint drive (``single_joint``, ``direct_drive``, ``backup_drive``; the RMS JNT page, seed ES-03) and
the fly-to of ``auto_sequence``: a world target the operator places and sends (POS CTL page, FLY TO), and its
PREVIEW (issue 16 item 5): the fly-to played on the station's local model first, checking clearance along the
whole motion (``workstation_ui/review.py``, the procedure review's machinery).

The preview's rules: it stands for the target it played and the robot as it started from (moving the target
drops it; the robot changing since makes it stale, :class:`ReviewSeed`); FLY TO is refused at the station while
the preview of the same target plays or after it was refused by a clearance rule, and sent as always without a
preview (the robot side's rules still protect the arm). A preview is used once: FLY TO drops it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import ClassVar, Protocol

from server.protocol import messages as msg
from server.protocol.vocabulary import FLY_TO_MODE, JOINT_DRIVE_MODES, RMS_JOINTS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.clearance import object_label
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.features.sources import InputSources
from workstation_ui.model.hand_controllers import FlyToTarget
from workstation_ui.model.inputs import ONSCREEN
from workstation_ui.model.panel_types import PanelFacts
from workstation_ui.model.procedures import ReviewSeed, ReviewStatus

DRIVES = {"+": 1, "-": -1, "0": 0}
"""``drive:`` arguments and the direction each commands."""
RMS_PAGES = ("MODE", "RMS JNT", "POS CTL", "SHAPING")
"""The PDP pages that work the RMS: the D&C readout block shows under their keys (issue 20)."""
FRAME_LABELS = {"orbiter": "ORB", "end_effector": "END EFF", "payload": "PAYLOAD"}
"""The readout's frame as the MODE page's keys name it (ORB UNLD / ORB LOAD, END EFF, PAY LOAD)."""
REACH_CAUTION_FRACTION = 0.9
"""The reach reads in caution colour from this fraction of the envelope (assumption: the seed gives only the
envelope, TR-02), and in warning colour past it."""


@dataclass(frozen=True)
class DcReadout:
    """The RMS's D&C readouts as the page shows them (seed ES-03, TR-07; ``fts/state`` ``rms_readout``): the point
    of resolution's position (m) and attitude (pitch, yaw, roll, deg) in Orbiter axes, its rates (m/s, deg/s) in
    the selected frame, the reach against the envelope, and the RMS LOAD caution's text while it is on."""

    frame: str
    point: str
    position_m: tuple[float, float, float]
    attitude_deg: tuple[float, float, float]
    linear_rate_m_s: tuple[float, float, float]
    angular_rate_deg_s: tuple[float, float, float]
    reach_m: float
    envelope_m: float
    reach_level: str  # clear | caution | warning
    payload_kg: float
    load: str | None


@dataclass(frozen=True)
class JointReadout:
    """The selected RMS joint on the RMS JNT page (the walk-through: shoulder pitch driven to its +145 deg limit with
    nothing on the page saying so): angle, limits and rate in degrees, and the robot side's limit C&W for it
    (``joint_near_limit/<joint>``: caution, ``joint_at_limit/<joint>``: warning)."""

    joint: str
    angle_deg: float
    lower_deg: float
    upper_deg: float
    rate_deg_s: float
    rate_limit_deg_s: float
    level: str  # clear | caution | warning


class FlyToPreviewer(Protocol):
    """What the model asks of the station's fly-to preview (workstation_ui/review.py ``ProcedureReview``)."""

    def preview_fly_to(self, review_id: int, position: Sequence[float], wxyz: Sequence[float],
                       state: msg.State) -> None:
        """Plays the fly-to to the target on a local robot side seeded from ``state``; a new one replaces any
        still playing."""
        ...

    def cancel(self) -> None:
        """Stops the preview that plays, if one does."""
        ...


class RmsDrive(Feature):
    """The selected RMS joint and its drive, and the fly-to target.

    Args:
        core: The station's shared core.
        arms: The hand controllers' scale sets the drive rate (vernier is slower).
        link: RATE LIM scales the drive rate.
        sources: Whether the screen streams ``rms_joint``; while another source drives it DRIVE is disabled.
            None: always.
        previewer: Plays the fly-to on the station's local model (PREVIEW); None: no preview on this station.
    """

    ACTIONS: ClassVar[tuple[type[Action[RmsDrive]], ...]]

    def __init__(self, core: StationCore, arms: Arms, link: LinkDisplay, sources: InputSources | None = None,
                 previewer: FlyToPreviewer | None = None) -> None:
        self.core = core
        self._arms = arms
        self._link = link
        self._sources = sources
        self._previewer = previewer
        self.rms_joint: str | None = None  # the RMS joint DRIVE moves
        self.rms_drive = 0  # -1, 0, +1
        self.fly_target: FlyToTarget | None = None
        self.fly_target_serial = 0  # +1 whenever the model, not the operator, moves the target
        self.preview: ReviewStatus | None = None
        """The latest preview of the placed target (None once the target moved or FLY TO used it)."""
        self._preview_id = 0
        self._preview_seed: ReviewSeed | None = None

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        rms = state.mode.get("rms")
        if (state.estop or rms not in JOINT_DRIVE_MODES or (last is not None and last.mode.get("rms") != rms)
                or not self._streams()):
            # Any RMS mode change stops the joint drive: direct and backup drive run at a fixed rate, so a
            # drive carried over from single joint would move faster than the operator set it going. Another
            # source driving the joint stops it too: taking the device back must not resume a drive.
            self.rms_drive = 0
        if rms != FLY_TO_MODE:
            self.fly_target = None
            self._drop_preview()
        elif self.fly_target is None and "rms_end_effector" in state.poses:
            # Entering auto sequence puts the target on the end effector, so the operator moves it from
            # where the arm is rather than from some stale pose.
            self.fly_target = FlyToTarget.from_pose(state.poses["rms_end_effector"])
            self.fly_target_serial += 1

    def _streams(self) -> bool:
        return self._sources is None or self._sources.streams("rms_joint")

    def stop(self) -> None:
        """Stops the joint drive at once (E-STOP), not one telemetry sample later."""
        self.rms_drive = 0

    # --- the readouts (issue 20) ---------------------------------------------------------------------------

    def dc_readout(self) -> DcReadout | None:
        """The D&C readouts of the latest telemetry, or None before a robot side that reports them."""
        s = self.core.state
        r = s.rms_readout if s is not None else None
        if r is None:
            return None
        deg = 180.0 / math.pi
        level = ("warning" if r.reach_m > r.envelope_m
                 else "caution" if r.reach_m >= REACH_CAUTION_FRACTION * r.envelope_m else "clear")
        load = next((a.text for a in s.cw if a.id.startswith("rms_load/")), None) if s is not None else None
        return DcReadout(
            FRAME_LABELS.get(r.frame, r.frame.upper()), r.point, r.position,
            (r.attitude[0] * deg, r.attitude[1] * deg, r.attitude[2] * deg), r.linear_rate,
            (r.angular_rate[0] * deg, r.angular_rate[1] * deg, r.angular_rate[2] * deg),
            r.reach_m, r.envelope_m, level, r.payload_kg, load)

    def joint_readout(self) -> JointReadout | None:
        """The selected RMS joint's angle, limits and rate (the displayed joints: FILTER applies), or None before a
        joint is selected or ``fts/info`` and telemetry have said."""
        s, joint = self.core.state, self.rms_joint
        info = self.core.joint_info.get(joint or "")
        if s is None or joint is None or info is None:
            return None
        rows = self._link.joint_rows((joint,))
        if not rows:
            return None
        ids = {a.id for a in s.cw}
        level = ("warning" if f"joint_at_limit/{joint}" in ids
                 else "caution" if f"joint_near_limit/{joint}" in ids else "clear")
        deg = 180.0 / math.pi
        return JointReadout(joint, rows[0].q, info.lower * deg, info.upper * deg, rows[0].qd, info.rate_limit * deg,
                            level)

    # --- joint drive -------------------------------------------------------------------------------------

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
        joint = self.core.joint_info.get(self.rms_joint or "")
        if joint is None:
            return None
        if self._arms.hc_setting().scale != "vernier":
            return joint.rate_limit
        cart = self.core.info.cartesian.get("rms") if self.core.info is not None else None
        return None if cart is None else joint.rate_limit * cart.vernier

    def joint_drive_ready(self) -> bool:
        s = self.core.state
        return (s is not None and not s.estop and s.mode.get("rms") in JOINT_DRIVE_MODES
                and self.rms_joint is not None and self.rms_joint_rate() is not None and self._streams())

    def joint_samples(self) -> list[tuple[str, msg.RmsJointInput]]:
        """``rms_joint`` while the RMS is driven joint by joint and a joint is selected: zero with stale
        telemetry (a station that cannot see the arm commands no motion), scaled by RATE LIM."""
        s = self.core.state
        if s is None or s.mode.get("rms") not in JOINT_DRIVE_MODES or self.rms_joint is None:
            return []
        full = self.rms_joint_rate()
        k = self._link.rate_limit_factor()
        live = self.core.link_ok()
        rate = float(self.rms_drive * full * k) if live and full is not None and self.rms_drive else 0.0
        return [("rms_joint", msg.RmsJointInput(self.rms_joint, rate, station=self.core.station_id,
                                                  source=ONSCREEN))]

    # --- fly-to ------------------------------------------------------------------------------------------

    def set_fly_target(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """Moves the fly-to target (world frame); ignored outside auto sequence or for a degenerate pose."""
        if self.fly_target is None:
            return
        try:
            target = FlyToTarget.of(position, wxyz)
        except ValueError:
            return
        if target != self.fly_target:
            self._drop_preview()  # it previewed where the target was
        self.fly_target = target
        self.core.bump()

    def fly_to_ready(self) -> bool:
        s = self.core.state
        return self.fly_target is not None and s is not None and not s.estop and s.mode.get("rms") == FLY_TO_MODE

    def fly_to_send(self) -> Future[msg.Reply] | None:
        """Sends the fly-to target; None (and a log line saying why) when there is nothing to send, or when the
        preview of this target still plays or was refused by a clearance rule."""
        target = self.fly_target
        if target is None or not self.fly_to_ready():
            self.core.note("FLY_TO: not sent: the RMS must be in AUTO SEQ")
            return None
        blocked = self.fly_to_blocked()
        if blocked is not None:
            self.core.note(f"FLY_TO: not sent: {blocked}")
            return None
        self._drop_preview()  # used: it previewed this flight, from where the arm is now
        return self.core.send("fly_to", {"position": list(target.position), "quat": list(target.wxyz)})

    def fly_to_status(self) -> str | None:
        """The fly-to's progress as reported, or None while no fly-to is under way or placed; then the
        placed target's preview, if it has one."""
        reported = self.core.state.fly_to if self.core.state is not None else None
        status = reported.status if reported is not None else "target placed" if self.fly_target is not None else None
        preview = self.preview_text()
        if preview is None:
            return status
        return preview if status is None else f"{status} · {preview}"

    # --- the fly-to preview ------------------------------------------------------------------------------

    def preview_ready(self) -> bool:
        return self._previewer is not None and self.fly_to_ready()

    def preview_start(self) -> None:
        """Plays the fly-to to the placed target on the station's local model from the robot as telemetry
        shows it now (PREVIEW); a new preview replaces any still playing."""
        state, target = self.core.state, self.fly_target
        if self._previewer is None or state is None or target is None or not self.fly_to_ready():
            why = ("no preview on this station" if self._previewer is None
                   else "no telemetry yet" if state is None else "the RMS must be in AUTO SEQ with a target placed")
            self.core.note(f"PREVIEW: not started: {why}")
            return
        self._preview_id += 1
        self.preview = ReviewStatus(self._preview_id, "fly-to preview", "starting", steps=1,
                                    message="building the station's model of the robot")
        self._preview_seed = ReviewSeed.of(state)
        try:
            self._previewer.preview_fly_to(self._preview_id, target.position, target.wxyz, state)
        except ValueError as exc:  # FlyToTarget is checked already; the previewer's own check still wins
            self._drop_preview()
            self.core.note(f"PREVIEW: not started: {exc}")
            return
        self.core.note("PREVIEW: playing the fly-to on the station's model", ok=True)

    def apply_preview(self, status: ReviewStatus | None) -> None:
        """Takes the preview thread's latest status; one of an older preview is ignored."""
        if status is None or self.preview is None or status.review_id != self._preview_id or status == self.preview:
            return
        was_busy = self.preview.busy
        self.preview = status
        self.core.bump()
        if was_busy and not status.busy:
            text = self.preview_text()
            self.core.note(text or "PREVIEW: ended", ok=status.state == "done")

    def preview_changed(self) -> str | None:
        """Why the finished preview no longer stands for the robot as it is now, or None."""
        state, seed = self.core.state, self._preview_seed
        if self.preview is None or self.preview.busy or state is None or seed is None:
            return None
        return seed.changed_in(state)

    def preview_text(self) -> str | None:
        """The placed target's preview as the status line shows it (``PREVIEW: closest 0.23 m FTS BODY - STOW
        SLOT``, ``PREVIEW REFUSED: ...``), None without one."""
        p = self.preview
        if p is None:
            return None
        if p.busy:
            return "PREVIEW: playing on the station's model"
        if p.state == "cancelled":
            return "PREVIEW: cancelled"
        if p.refused:
            text = f"PREVIEW REFUSED: {p.refused}"
        elif p.state == "done":
            text = ("PREVIEW: nothing a clearance rule covers came near" if p.min_clearance_m is None
                    else f"PREVIEW: closest {p.min_clearance_m:.2f} m "
                       f"{' - '.join(object_label(n) for n in p.min_clearance_pair or ())}"
                       + (f" (stop {p.min_clearance_stop_m:.2f} m)" if p.min_clearance_stop_m is not None else ""))
        else:
            failed = p.message
            if failed.startswith("review failed"):
                failed = failed.partition(": ")[2] or failed  # the review's own prefix says what PREVIEW does
            text = f"PREVIEW FAILED: {failed}"
        changed = self.preview_changed()
        return text if changed is None else f"{text} (stale: {changed}; PREVIEW again)"

    def fly_to_blocked(self) -> str | None:
        """Why FLY TO is refused at the station because of the placed target's preview, or None."""
        p = self.preview
        if p is None:
            return None
        if p.busy:
            return "the PREVIEW of this target is still playing: wait for it, or move the target"
        if p.refused and self.preview_changed() is None:
            return f"PREVIEW REFUSED: {p.refused}"
        return None

    def preview_phantom_wanted(self) -> bool:
        """The review phantom shows the placed target's preview once it has begun to play, until the target
        moves or FLY TO uses it."""
        return self.preview is not None and self.preview.state != "starting"

    def _drop_preview(self) -> None:
        if self.preview is not None and self.preview.busy and self._previewer is not None:
            self._previewer.cancel()
        self.preview = None
        self._preview_seed = None


class SelectJoint(Action[RmsDrive]):
    """``joint:<rms joint>``: the joint DRIVE moves."""

    kind, arity = "joint", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in RMS_JOINTS else f"unknown RMS joint {args[0]!r}; joints: {', '.join(RMS_JOINTS)}"

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if self.feature.rms_joint == args[0] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.select_rms_joint(args[0])


class Drive(Action[RmsDrive]):
    """``drive:<+|-|0>``: drives the selected joint until stopped; + and - need a joint that can drive."""

    kind, arity = "drive", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in DRIVES else f"drive {args[0]!r} must be +, - or 0"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return args[0] == "0" or self.feature.joint_drive_ready()

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if args[0] != "0" and self.feature.rms_drive == DRIVES[args[0]] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.drive_rms_joint(DRIVES[args[0]])


class FlyTo(Action[RmsDrive]):
    """``flyto``: sends the target; lit while the fly-to is under way, latched once it arrived."""

    kind, arity = "flyto", 0

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.fly_to_ready()

    def state(self, args: tuple[str, ...]) -> str:
        state = self.feature.core.state
        status = state.fly_to.status if state and state.fly_to else None
        return "latched" if status == "arrived" else "lit" if status is not None else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.fly_to_send()


class FlyToPreview(Action[RmsDrive]):
    """``flyto_preview``: plays the fly-to to the placed target on the station's model (PREVIEW); latched while
    it plays, lit once it passed (FLY TO then flies what was previewed)."""

    kind, arity = "flyto_preview", 0

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.preview_ready()

    def state(self, args: tuple[str, ...]) -> str:
        p = self.feature.preview
        if p is None:
            return "unlit"
        if p.busy:
            return "latched"
        return "lit" if p.state == "done" and not p.refused and self.feature.preview_changed() is None else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.preview_start()


RmsDrive.ACTIONS = (SelectJoint, Drive, FlyTo, FlyToPreview)
