"""The arms' modes and the controls that fly them: the MODE page, the hand controllers (arm, frame, scale and
the on-screen THC/RHC gizmo), the replica mini-masters (seed WH-25, WH-26) and the FTS grippers."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import Future
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import (
    ARMS,
    FRAMES,
    FTS_ARMS,
    FTS_MODES,
    GRIPS,
    HC_MODES,
    RMS_MODES,
    SCALES,
    STATION_CAMERAS,
)
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.cameras import Cameras
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.features.sources import InputSources
from workstation_ui.model.hand_controllers import ZERO, HandControllerGizmo, Vec3
from workstation_ui.model.inputs import ONSCREEN
from workstation_ui.model.masters import MiniMaster
from workstation_ui.model.panel_types import PanelFacts

GRIP_AT_LIMIT = 0.1
"""A gripper within this fraction of its travel from a limit shows that GRIP switch latched (assumption:
fingers closed on an ORU handle stop short of the closed limit)."""


class Arms(Feature):
    """Modes, hand controllers, mini-masters and grippers.

    Args:
        core: The station's shared core.
        cameras: The camera frame is the primary monitor's camera; the status line names it.
        link: RATE LIM scales every deflection.
        sources: Which devices the on-screen controls stream; a control whose device another source drives
            follows the arm. None: every device is this screen's (a station without ownership).
    """

    ACTIONS: ClassVar[tuple[type[Action[Arms]], ...]]

    def __init__(self, core: StationCore, cameras: Cameras, link: LinkDisplay,
                 sources: InputSources | None = None) -> None:
        self.core = core
        self.cameras = cameras
        self.link = link
        self.sources = sources
        # Local hand-controller settings: shown only until the robot side reports its own (State.hc).
        self.frame = "body"
        self.rate_scale = "coarse"
        self.hc_arm = "rms"
        self.hc_camera: str | None = None
        self.gizmo = HandControllerGizmo()
        self.masters = {arm: MiniMaster(arm) for arm in FTS_ARMS}

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        for arm, master in self.masters.items():
            # A master starts where its slave is, and is re-synced whenever the arm is not in teleop, so
            # entering teleop never trips the alignment guard by surprise; likewise while another source drives
            # it, so taking it back starts from where the arm is.
            if not self.master_live(arm):
                master.sync_to(state)
        self.gizmo.set_anchor(state.poses.get("hc_frame"), self.hc_active_arm())
        if not self.gizmo_live():
            self.gizmo.release()  # another source flies the arm: the gizmo sits at the hand-controller frame

    def _streams(self, device: str) -> bool:
        return self.sources is None or self.sources.streams(device)

    # --- modes ---------------------------------------------------------------------------------------------

    def mode_available(self, arm: str, mode: str) -> bool:
        """Whether the robot side runs ``mode`` (per ``fts/info``); unknown until info arrives."""
        info = self.core.info
        available = info.modes_available if info is not None else {}
        if not available:
            return True  # nothing known yet: let the robot side answer
        arms = ARMS if arm == "all" else (arm,)
        return all(mode in available.get(a, ()) for a in arms)

    def set_mode(self, arm: str, mode: str) -> None:
        """Sends ``mode`` to ``arm``, or to every arm for ``all``."""
        for a in ARMS if arm == "all" else (arm,):
            self.core.send("mode", {"arm": a, "mode": mode})

    # --- hand controllers ----------------------------------------------------------------------------------

    def hc_setting(self) -> msg.HcState:
        """What the hand controllers fly, as the robot side reports it (local settings before it does)."""
        state = self.core.state
        if state is not None and state.hc is not None:
            return state.hc
        return msg.HcState(self.hc_arm, self.frame, self.hc_camera, self.rate_scale)  # type: ignore[arg-type]

    def hc_active_arm(self) -> str | None:
        """The hand controllers' arm while it is in a hand-controller mode (the gizmo shows), else None."""
        s = self.core.state
        if s is None or s.hc is None or s.estop:
            return None
        return s.hc.arm if s.mode.get(s.hc.arm) in HC_MODES.get(s.hc.arm, ()) else None

    def set_frame(self, frame: str) -> None:
        body: dict[str, str | None] = {"frame": frame}
        if frame == "camera":
            # The viewing camera is the one the operator watches: the primary monitor's (seed WH-19).
            self.hc_camera = self.cameras.primary
            body["camera"] = self.hc_camera
        self.frame = frame
        self.core.send("hand_controller", body)

    def set_scale(self, scale: str) -> None:
        self.rate_scale = scale
        self.core.send("hand_controller", {"scale": scale})

    def set_hc_arm(self, arm: str) -> None:
        self.hc_arm = arm
        self.core.send("hand_controller", {"arm": arm})

    def gizmo_live(self) -> bool:
        """Whether the on-screen hand controller streams: THC or RHC is this screen's (:class:`InputSources`)."""
        return self._streams("thc") or self._streams("rhc")

    def gizmo_grab(self) -> None:
        if self.gizmo_live():
            self.gizmo.grab()

    def gizmo_drag(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """The operator holds the on-screen hand controller at this world pose (ignored while another source
        flies the arm: the gizmo stays at its anchor)."""
        if self.gizmo_live():
            self.gizmo.drag(position, wxyz)

    def gizmo_release(self) -> None:
        self.gizmo.release()
        self.core.bump()

    def hc_samples(self) -> list[tuple[str, msg.TranslationInput | msg.RotationInput]]:
        """``thc`` and ``rhc`` while the hand controllers' arm is in a hand-controller mode (zeros at rest,
        since a stream that stops holds the arm); zeros with stale telemetry; scaled by RATE LIM."""
        if self.hc_active_arm() is None:
            return []
        v, w = (self.gizmo.v, self.gizmo.w) if self.core.link_ok() else (ZERO, ZERO)
        k = self.link.rate_limit_factor()
        if k != 1.0:
            v, w = _scaled(v, k), _scaled(w, k)
        sid = self.core.station_id
        return [("thc", msg.TranslationInput(v, station=sid, source=ONSCREEN)),
                ("rhc", msg.RotationInput(w, station=sid, source=ONSCREEN))]

    def hc_status(self) -> str:
        """One status line: the hand-controller arm, frame, scale, and whether they fly it now."""
        hc = self.hc_setting()
        frame = f"camera {self.cameras.camera_label(hc.camera)}" if hc.frame == "camera" else hc.frame
        return f"{hc.arm} · {frame} · {hc.scale} ({self.hc_activity()})"

    def hc_activity(self) -> str:
        """``flying`` only while the on-screen controller is deflected (issue 20: it said so while nothing
        touched it); ``driven by <source>`` while another source owns THC or RHC and streams; ``centred`` in a
        hand-controller mode at rest; ``idle`` outside one."""
        if self.hc_active_arm() is None:
            return "idle"
        if self.gizmo_live() and (any(self.gizmo.v) or any(self.gizmo.w)):
            return "flying"
        state = self.core.state
        for device in ("thc", "rhc"):
            owner = state.inputs.get(device) if state is not None else None
            if owner is not None and owner.source is not None and not owner.source.endswith(f"/{ONSCREEN}"):
                return f"driven by {owner.source}"
        return "centred"

    # --- mini-masters -------------------------------------------------------------------------------------

    def set_master_joint(self, arm: str, index: int, q: float) -> None:
        self.masters[arm].q[index] = float(q)

    def set_master_freeze(self, arm: str, freeze: bool) -> None:
        self.masters[arm].freeze = bool(freeze)
        self.core.bump()

    def master_grip(self, arm: str, grip: str) -> None:
        if grip not in GRIPS:
            raise ValueError(f"grip must be open or close, not {grip!r}")
        self.masters[arm].grip = grip

    def master_live(self, arm: str) -> bool:
        """Whether ``arm``'s on-screen master drives it: the arm is in teleop and the screen streams its
        device; otherwise the master follows the slave."""
        state = self.core.state
        return (state is not None and state.mode.get(arm) == "teleop"
                and self._streams(self.masters[arm].device))

    def master_samples(self) -> list[tuple[str, msg.MinimasterInput]]:
        """(device, sample) for every arm in teleop; takes a pending grip, so call once a refresh."""
        modes = self.core.state.mode if self.core.state else {}
        return [(m.device, m.sample(self.core.station_id)) for arm, m in self.masters.items()
                if modes.get(arm) == "teleop"]

    # --- grippers -------------------------------------------------------------------------------------------

    def gripper_limits(self, arm: str) -> tuple[float, float] | None:
        """(closed, open) positions of an FTS gripper from ``fts/info``, or None before it arrives."""
        joint = self.core.joint_info.get(f"{arm}_gripper")
        return None if joint is None else (joint.lower, joint.upper)

    def gripper_at(self, arm: str, grip: str) -> bool:
        limits = self.gripper_limits(arm)
        sample = self.core.state.joints.get(f"{arm}_gripper") if self.core.state else None
        if limits is None or sample is None or limits[1] <= limits[0]:
            return False
        limit = limits[1] if grip == "open" else limits[0]
        return abs(sample.q - limit) <= GRIP_AT_LIMIT * (limits[1] - limits[0])

    def set_joint_target(self, joint: str, q: float) -> Future[msg.Reply]:
        return self.core.send("joint_target", {"joint": joint, "q": q})


def _scaled(v: Vec3, k: float) -> Vec3:
    return (v[0] * k, v[1] * k, v[2] * k)


class Mode(Action[Arms]):
    """``mode:<arm|all>:<mode>``: latched while every arm named is in that mode; disabled for a mode the robot
    side does not run (``Info.modes_available``)."""

    kind, arity = "mode", 2

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        arm, mode = args
        if arm != "all" and arm not in ARMS:
            return f"unknown arm {arm!r}"
        if mode not in (RMS_MODES if arm == "rms" else FTS_MODES if arm != "all" else ("hold",)):
            return f"unknown mode {mode!r} for {arm}"
        return None

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.mode_available(*args)

    def state(self, args: tuple[str, ...]) -> str:
        modes = self.feature.core.state.mode if self.feature.core.state else {}
        arms = list(modes) if args[0] == "all" else [args[0]]
        return "latched" if arms and all(modes.get(a) == args[1] for a in arms) else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_mode(*args)


class Frame(Action[Arms]):
    """``frame:<body|tool|camera>``: the FTS rate frame; the camera frame needs a camera on the primary
    monitor, and shows lit once the primary monitor shows another camera than the one pressed with."""

    kind, arity = "frame", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in FRAMES else f"unknown frame {args[0]!r}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        # The synthetic view is the station's own picture: the robot side has no camera frame for it.
        return args[0] != "camera" or self.feature.cameras.primary not in (None, *STATION_CAMERAS)

    def state(self, args: tuple[str, ...]) -> str:
        hc = self.feature.hc_setting()
        if hc.frame != args[0]:
            return "unlit"
        return "lit" if args[0] == "camera" and hc.camera != self.feature.cameras.primary else "latched"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_frame(args[0])


class Rate(Action[Arms]):
    """``rate:<coarse|vernier>``: the hand controllers' scale."""

    kind, arity = "rate", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in SCALES else f"unknown rate scale {args[0]!r}"

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if self.feature.hc_setting().scale == args[0] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_scale(args[0])


class HandControllerArm(Action[Arms]):
    """``hc:<arm>``: the arm the hand controllers fly."""

    kind, arity = "hc", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in ARMS else f"unknown arm {args[0]!r}; the hand controllers fly {', '.join(ARMS)}"

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if self.feature.hc_setting().arm == args[0] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_hc_arm(args[0])


class Grip(Action[Arms]):
    """``grip:<fts arm>:<open|close>``: drives the gripper to that limit; latched there, disabled before
    ``fts/info`` gives the limits."""

    kind, arity = "grip", 2

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0] not in FTS_ARMS:
            return f"unknown gripper arm {args[0]!r}; grippers: {', '.join(FTS_ARMS)}"
        return None if args[1] in GRIPS else f"grip {args[1]!r} must be open or close"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.gripper_limits(args[0]) is not None

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if self.feature.gripper_at(args[0], args[1]) else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        limits = self.feature.gripper_limits(args[0])
        if limits is not None:
            self.feature.set_joint_target(f"{args[0]}_gripper", limits[1] if args[1] == "open" else limits[0])


Arms.ACTIONS = (Mode, Frame, Rate, HandControllerArm, Grip)
