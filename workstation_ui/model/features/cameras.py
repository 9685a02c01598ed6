"""Cameras and monitors: the camera the CAMERA page works, which camera each monitor shows (any camera on any
monitor, seed WH-18), pan/tilt/zoom steps and their readout, the synthetic view's viewpoint (seed WH-20: the
scene generator's output routed like a camera), and the video feeds' health."""

from __future__ import annotations

import math
from collections.abc import Mapping
from concurrent.futures import Future
from dataclasses import dataclass, replace
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import MONITORS, PTZ_AXES, SYNTHETIC
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.delay import loop_delay_configured
from workstation_ui.model.panel_types import PanelFacts

FEED_LOST_AFTER_S = 2.0
"""A routed camera with no frame for this long raises the CAMERA FEED caution (assumption; 20 frames)."""


@dataclass(frozen=True)
class Viewpoint:
    """A named viewpoint of the synthetic view: an orbit camera (MuJoCo's free camera) about a look-at point.

    Attributes:
        label: The PDP legend's second line.
        target: The body the view looks at and follows (its origin plus ``offset`` in its frame), or None for
            the fixed world point ``offset``.
        offset: The look-at point, in the target body's frame (m), or the world's without a target.
        azimuth: Degrees about world z of the viewing direction (MuJoCo's convention); with ``relative`` from the
            target body's x axis, so the view stays behind it wherever the RMS carries it.
        elevation: Degrees of the viewing direction above horizontal (negative looks down).
        distance: From the look-at point (m).
        fovy: Vertical field of view (deg).
        relative: Azimuth from the target body's heading rather than the world's x axis.
    """

    label: str
    target: str | None
    offset: tuple[float, float, float]
    azimuth: float
    elevation: float
    distance: float
    fovy: float
    relative: bool = False


VIEWPOINTS: dict[str, Viewpoint] = {
    # The bay from above the crew cabin, starboard side, looking aft: the 3-D view's own default framing.
    "bay": Viewpoint("BAY", None, (-7.5, 1.0, 0.0), azimuth=127.7, elevation=-28.4, distance=15.8, fovy=45.0),
    # Over the FTS's shoulders along its body x (its head's way, toward the worksite): the operator's "behind".
    "fts": Viewpoint("FTS", "fts_base", (1.8, 0.0, -0.9), azimuth=0.0, elevation=-55.0, distance=4.5, fovy=55.0,
                     relative=True),
    # The worksite and its receptacle from the starboard side, above.
    "worksite": Viewpoint("WKSITE", "worksite", (0.0, 0.0, 0.3), azimuth=135.0, elevation=-35.0, distance=3.5,
                          fovy=50.0),
}
"""The synthetic view's named viewpoints (assumptions; seed JL-09: the operator "able to rotate the view")."""

SYNTH_PAN = (-180.0, 180.0)
SYNTH_TILT = (-60.0, 60.0)
SYNTH_FOVY = (10.0, 90.0)
SYNTH_MAX_ELEVATION = 89.0
"""The orbit stops short of straight up or down, where the free camera's azimuth is undefined."""


@dataclass(frozen=True)
class SyntheticView:
    """The synthetic view's viewpoint and its pan/tilt/zoom, as the PTZ keys set them (the station renders it).

    ``pan`` orbits the viewpoint about the vertical through its look-at point (+ turns the view left, as a
    camera's pan), ``tilt`` changes its elevation (+ raises the view, the camera going lower), ``fovy`` zooms.
    """

    viewpoint: str = "bay"
    pan: float = 0.0
    tilt: float = 0.0
    fovy: float = VIEWPOINTS["bay"].fovy

    @property
    def spec(self) -> Viewpoint:
        return VIEWPOINTS[self.viewpoint]

    def camera(self) -> tuple[str | None, tuple[float, float, float], float, float, float, float, bool]:
        """What the renderer needs: target, offset, azimuth, elevation, distance, fovy, relative."""
        v = self.spec
        elevation = max(-SYNTH_MAX_ELEVATION, min(SYNTH_MAX_ELEVATION, v.elevation + self.tilt))
        return v.target, v.offset, v.azimuth + self.pan, elevation, v.distance, self.fovy, v.relative

    def stepped(self, axis: str, step: float) -> SyntheticView:
        """This view with one axis stepped: pan wraps around the orbit, tilt and fovy stop at their limits."""
        if axis == "pan":
            pan = (self.pan + step + 180.0) % 360.0 - 180.0
            return replace(self, pan=pan)
        lo, hi = SYNTH_TILT if axis == "tilt" else SYNTH_FOVY
        value = max(lo, min(hi, getattr(self, axis) + step))
        return replace(self, **{axis: value})


def degrees_text(value: float | None, decimals: int = 1) -> str:
    """A PTZ angle for a face or caption, signed with its unit (``+12.5°``); ``--`` when unknown."""
    if value is None or not math.isfinite(value):
        return "--"
    return f"{value:+.{decimals}f}°"


class Cameras(Feature):
    """The selected camera, the monitors' routing and the frames heard.

    Args:
        core: The station's shared core.
        labels: Camera name to its short label (``[camera_labels]``).
        monitors: Each monitor's camera at start (``[monitors]``).
    """

    CONDITIONS = ("camera_selected", "ptz")
    STATION_CONDITIONS = ("camera_feed_lost",)
    ACTIONS: ClassVar[tuple[type[Action[Cameras]], ...]]

    def __init__(self, core: StationCore, labels: Mapping[str, str], monitors: Mapping[str, str | None]) -> None:
        self.core = core
        self.labels = dict(labels)
        self.selected_camera: str | None = None
        self.monitors: dict[str, str | None] = dict(monitors)
        self.frames: dict[str, tuple[int, float, float]] = {}  # camera -> (seq, sim_time, received_at)
        self._routed_since: dict[str, float] = {}
        self.synthetic = SyntheticView()
        """The synthetic view's viewpoint and pan/tilt/zoom (the station renders it, seed WH-20)."""
        self.commanded: dict[str, tuple[float, float, float]] = {}
        """Each camera's whole pan/tilt/fovy target as the robot side last replied to this station's camera_ptz."""

    def apply_frame(self, camera: str, seq: int, sim_time: float, received_at: float | None = None) -> None:
        """Records that a video frame of ``camera`` arrived (the view shows the image itself)."""
        self.frames[camera] = (seq, sim_time, self.core.clock() if received_at is None else received_at)

    def select(self, camera: str) -> None:
        self.selected_camera = camera

    def route(self, monitor: str, camera: str | None) -> None:
        """Shows ``camera`` on ``monitor``.

        Raises:
            KeyError: For a monitor the station does not have.
        """
        if monitor not in self.monitors:
            raise KeyError(f"unknown monitor {monitor!r}; monitors: {', '.join(self.monitors)}")
        if self.monitors[monitor] != camera:
            self.monitors[monitor] = camera
            self._routed_since.pop(camera or "", None)
            self.core.bump()

    @property
    def primary(self) -> str | None:
        """The primary monitor's camera: the one the operator watches (seed WH-19)."""
        return self.monitors.get("primary")

    def camera_label(self, camera: str | None) -> str:
        if camera is None:
            return "--"
        return self.labels.get(camera, camera)

    def camera_ptz(self, camera: str) -> dict[str, float] | None:
        """The camera's reported pan, tilt and fovy (deg), or ``None`` if it has no pan/tilt/zoom; the synthetic
        view's own."""
        if camera == SYNTHETIC:
            s = self.synthetic
            return {"pan": s.pan, "tilt": s.tilt, "fovy": s.fovy}
        cams = getattr(self.core.state, "cameras", None) or {}
        ptz = cams.get(camera)
        if ptz is None:
            return None
        return {k: float(ptz[k] if isinstance(ptz, dict) else getattr(ptz, k)) for k in PTZ_AXES}

    def commanded_ptz(self, camera: str) -> tuple[float, float, float] | None:
        """The camera's commanded pan, tilt and fovy (deg): the synthetic view's own, a robot camera's as the
        robot side last replied to this station (None before this station pointed it)."""
        if camera == SYNTHETIC:
            return self.synthetic.pan, self.synthetic.tilt, self.synthetic.fovy
        return self.commanded.get(camera)

    def ptz_text(self, camera: str | None) -> str:
        """The camera's pan, tilt and fovy, actual with the commanded where it differs, for a caption; empty for
        a camera without pan/tilt/zoom."""
        ptz = self.camera_ptz(camera) if camera else None
        if camera is None or ptz is None:
            return ""
        cmd = self.commanded_ptz(camera)
        parts = []
        for k, axis in enumerate(PTZ_AXES):
            text = f"{axis} {degrees_text(ptz[axis])}"
            if cmd is not None and abs(cmd[k] - ptz[axis]) >= 0.05:
                text += f" (cmd {degrees_text(cmd[k])})"
            parts.append(text)
        if camera == SYNTHETIC:
            parts.append(f"view {self.synthetic.spec.label}")
        return " · ".join(parts)

    def select_viewpoint(self, name: str) -> None:
        """Puts the synthetic view at a named viewpoint, its pan and tilt back to none, its zoom the viewpoint's.

        Raises:
            KeyError: For a viewpoint that does not exist.
        """
        v = VIEWPOINTS[name]
        self.synthetic = SyntheticView(name, 0.0, 0.0, v.fovy)
        self.core.bump()

    def step_ptz(self, camera: str, axis: str, step: float) -> None:
        """Steps one axis of ``camera`` from its reported pointing: the synthetic view here at once, a robot
        camera with ``camera_ptz`` (its whole target is recorded from the reply)."""
        if camera == SYNTHETIC:
            self.synthetic = self.synthetic.stepped(axis, step)
            self.core.bump()
            return
        ptz = self.camera_ptz(camera)
        if ptz is None:
            return
        future = self.core.send("camera_ptz", {"camera": camera, axis: ptz[axis] + step})

        def done(f: Future[msg.Reply]) -> None:
            reply = f.result()
            try:
                target = (float(reply.data["pan"]), float(reply.data["tilt"]), float(reply.data["fovy"]))
            except (KeyError, TypeError, ValueError):
                return  # refused (the log says why) or an older robot side's reply
            if reply.ok:
                self.core.post(lambda: self.commanded.__setitem__(camera, target))

        future.add_done_callback(done)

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
            grace += loop_delay_configured(self.core.configured_link()) or 0.0
        return age > grace

    def frame_age(self, camera: str) -> float | None:
        """Seconds since ``camera``'s last frame; since it was routed if none came yet."""
        now = self.core.clock()
        if camera in self.frames:
            return max(0.0, now - self.frames[camera][2])
        return max(0.0, now - self._routed_since.setdefault(camera, now))

    # --- the panel's side ---------------------------------------------------------------------------------

    def condition(self, name: str) -> bool:
        if name == "camera_selected":
            return self.selected_camera is not None
        if name == "ptz":
            return self.selected_camera is not None and self.camera_ptz(self.selected_camera) is not None
        return super().condition(name)

    def legend_fields(self) -> dict[str, str]:
        cam = self.selected_camera
        ptz = self.camera_ptz(cam) if cam else None
        cmd = self.commanded_ptz(cam) if cam else None
        fields = {"camera": self.camera_label(cam), "view": self.synthetic.spec.label,
                  **{m: self.camera_label(c) for m, c in self.monitors.items()}}
        for k, axis in enumerate(PTZ_AXES):
            fields[axis] = degrees_text(ptz[axis]) if ptz is not None else "--"
            # The commanded value on its own line, arrowed: where the camera is going.
            fields[f"{axis}_cmd"] = "→" + degrees_text(cmd[k], 0) if ptz is not None and cmd is not None else ""
        return fields

    def station_conditions(self) -> list[str]:
        return ["camera_feed_lost"] if any(self.feed_lost(cam) for cam in self.routed_cameras()) else []


class SelectCamera(Action[Cameras]):
    """``camera:<name>``: the camera the CAMERA page routes and steers."""

    kind, arity = "camera", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in facts.camera_labels else f"unknown camera {args[0]!r} (add it to [camera_labels])"

    def state(self, args: tuple[str, ...]) -> str:
        if self.feature.selected_camera == args[0]:
            return "latched"
        return "lit" if args[0] in self.feature.monitors.values() else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.select(args[0])


class Route(Action[Cameras]):
    """``route:<monitor>``: shows the selected camera on that monitor."""

    kind, arity = "route", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in MONITORS else f"unknown monitor {args[0]!r}"

    def state(self, args: tuple[str, ...]) -> str:
        return "latched" if self.feature.monitors.get(args[0]) == self.feature.selected_camera else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.route(args[0], self.feature.selected_camera)


class PanTiltZoom(Action[Cameras]):
    """``ptz:<axis>:<step>``: steps the selected camera's pan, tilt (deg) or fovy (deg)."""

    kind, arity = "ptz", 2

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0] not in PTZ_AXES:
            return f"unknown PTZ axis {args[0]!r}"
        try:
            float(args[1])
        except ValueError:
            return f"PTZ step {args[1]!r} is not a number"
        return None

    def press(self, args: tuple[str, ...]) -> None:
        cam = self.feature.selected_camera
        if cam is not None:
            self.feature.step_ptz(cam, args[0], float(args[1]))


class SyntheticViewpoint(Action[Cameras]):
    """``synth_view:<name>``: puts the synthetic view at a named viewpoint (``VIEWPOINTS``), PTZ reset."""

    kind, arity = "synth_view", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in VIEWPOINTS else (f"unknown synthetic viewpoint {args[0]!r}; viewpoints: "
                                                   f"{', '.join(VIEWPOINTS)}")

    def state(self, args: tuple[str, ...]) -> str:
        s = self.feature.synthetic
        if s.viewpoint != args[0]:
            return "unlit"
        return "latched" if s == SyntheticView(args[0], 0.0, 0.0, s.spec.fovy) else "lit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.select_viewpoint(args[0])


Cameras.ACTIONS = (SelectCamera, Route, PanTiltZoom, SyntheticViewpoint)
