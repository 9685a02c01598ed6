"""Cameras and monitors: the camera the CAMERA page works, which camera each monitor shows (any camera on any
monitor, seed WH-18), pan/tilt/zoom steps, and the video feeds' health."""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from server.protocol.vocabulary import MONITORS, PTZ_AXES
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.delay import loop_delay_configured
from workstation_ui.model.panel_types import PanelFacts

FEED_LOST_AFTER_S = 2.0
"""A routed camera with no frame for this long raises the CAMERA FEED caution (assumption; 20 frames)."""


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
        """The camera's reported pan, tilt and fovy (deg), or ``None`` if it has no pan/tilt/zoom."""
        cams = getattr(self.core.state, "cameras", None) or {}
        ptz = cams.get(camera)
        if ptz is None:
            return None
        return {k: float(ptz[k] if isinstance(ptz, dict) else getattr(ptz, k)) for k in PTZ_AXES}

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
        return {"camera": self.camera_label(self.selected_camera),
                **{m: self.camera_label(cam) for m, cam in self.monitors.items()}}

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
        ptz = self.feature.camera_ptz(cam) if cam else None
        if cam is not None and ptz is not None:
            self.feature.core.send("camera_ptz", {"camera": cam, args[0]: ptz[args[0]] + float(args[1])})


Cameras.ACTIONS = (SelectCamera, Route, PanTiltZoom)
