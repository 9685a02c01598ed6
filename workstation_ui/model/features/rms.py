"""The RMS joint drive (``single_joint``, ``direct_drive``, ``backup_drive``; the RMS JNT page, seed ES-03) and
the fly-to of ``auto_sequence``: a world target the operator places and sends (POS CTL page, FLY TO)."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import FLY_TO_MODE, JOINT_DRIVE_MODES, RMS_JOINTS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.features.sources import InputSources
from workstation_ui.model.hand_controllers import FlyToTarget
from workstation_ui.model.inputs import ONSCREEN
from workstation_ui.model.panel_types import PanelFacts

DRIVES = {"+": 1, "-": -1, "0": 0}
"""``drive:`` arguments and the direction each commands."""


class RmsDrive(Feature):
    """The selected RMS joint and its drive, and the fly-to target.

    Args:
        core: The station's shared core.
        arms: The hand controllers' scale sets the drive rate (vernier is slower).
        link: RATE LIM scales the drive rate.
        sources: Whether the screen streams ``rms_joint``; while another source drives it DRIVE is disabled.
            None: always.
    """

    ACTIONS: ClassVar[tuple[type[Action[RmsDrive]], ...]]

    def __init__(self, core: StationCore, arms: Arms, link: LinkDisplay, sources: InputSources | None = None) -> None:
        self.core = core
        self._arms = arms
        self._link = link
        self._sources = sources
        self.rms_joint: str | None = None  # the RMS joint DRIVE moves
        self.rms_drive = 0  # -1, 0, +1
        self.fly_target: FlyToTarget | None = None
        self.fly_target_serial = 0  # +1 whenever the model, not the operator, moves the target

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
            self.fly_target = FlyToTarget.of(position, wxyz)
        except ValueError:
            return
        self.core.bump()

    def fly_to_ready(self) -> bool:
        s = self.core.state
        return self.fly_target is not None and s is not None and not s.estop and s.mode.get("rms") == FLY_TO_MODE

    def fly_to_send(self) -> Future[msg.Reply] | None:
        """Sends the fly-to target; None (and a log line saying why) when there is nothing to send."""
        target = self.fly_target
        if target is None or not self.fly_to_ready():
            self.core.note("FLY_TO: not sent: the RMS must be in AUTO SEQ")
            return None
        return self.core.send("fly_to", {"position": list(target.position), "quat": list(target.wxyz)})

    def fly_to_status(self) -> str | None:
        """The fly-to's progress as reported, or None while no fly-to is under way or placed."""
        reported = self.core.state.fly_to if self.core.state is not None else None
        if reported is not None:
            return reported.status
        return "target placed" if self.fly_target is not None else None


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


RmsDrive.ACTIONS = (SelectJoint, Drive, FlyTo)
