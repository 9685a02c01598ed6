"""The 3-D view's viewpoints (issue 20 item 3): the default framing, presets that follow the FTS or the RMS end
effector as they move, each camera's pose as it pans, tilts and zooms, a reset, and the grid, frame-label and
camera-frustum overlays.

Pure: the poses come from telemetry (``State.poses``, ``State.cameras``) and, for the cameras, from a function the
view hands in (the scene model's camera frames, pointed by telemetry's pan, tilt and zoom); the view
(``workstation_ui/views/viewpoints.py``) puts :meth:`Viewpoints.target` on
every browser client's camera and draws the overlays.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from server.protocol import messages as msg
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class CameraPose:
    """A viewer camera: where it is, what it looks at, which way is up (world frame, m) and its vertical field of
    view (rad), as viser's ``client.camera`` takes them."""

    position: Vec3
    look_at: Vec3
    up: Vec3 = (0.0, 0.0, 1.0)
    fov: float = math.radians(60.0)


CameraPoseOf = Callable[[str, msg.PtzSample | None], CameraPose | None]
"""A camera's pose from its name and its reported pan, tilt and zoom (the view's scene model answers it)."""

HOME = CameraPose(position=(-13.2, -2.8, 2.2), look_at=(-9.4, 0.0, -0.2), fov=math.radians(60.0))
"""The default framing: from aft, starboard and above the worksite, looking forward and down at the FTS as it faces
aft over the task panel, so both arms reach toward the viewer side by side with nothing in front of them (from
behind, the FTS body hides its far arm), the ORUs and receptacles between them and the RMS beyond. A test holds the
arms' and the worksite's projected box to at least a quarter of a portrait canvas, 600 x 1000 and 480 x 800
(``tests/test_workstation_ui/test_viewpoints.py``); the camera stays clear of the keep-out box above the FTS, whose
translucent faces would veil the view."""

WORKSITE: Vec3 = (-10.0, 0.0, -0.6)
"""The worksite frame's origin, the task panel's top centre (``robots/orbiter_payload_bay/payload_bay.xml``)."""

FOLLOW_FTS_EYE: Vec3 = (-2.2, -1.5, 1.3)
"""The follow-FTS camera in the FTS body frame (``fts_body``: x the way the FTS faces and reaches, y its left, z up):
behind it, off its right shoulder and above, the way the default framing sees it."""
FOLLOW_FTS_AT: Vec3 = (1.3, 0.0, -0.4)
"""What the follow-FTS camera looks at, in the FTS body frame: the work volume in front of the arms."""
FOLLOW_RMS_EYE: Vec3 = (3.0, -4.0, 3.0)
"""The follow-RMS-end-effector camera's offset from the end effector, world axes: the horizon stays level while the
RMS swings, and the end effector stays in the middle of the view."""

PRESETS = ("home", "follow_fts", "follow_rms_ee")
"""The named viewpoints; ``camera:<name>`` selects a camera's pose."""
FREE = "free"
"""No viewpoint is imposed: the operator orbits the view as they like."""


def rotate(wxyz: Sequence[float], v: Sequence[float]) -> Vec3:
    """``v`` turned by the unit quaternion ``wxyz``."""
    w, x, y, z = wxyz
    vx, vy, vz = v
    # t = 2 q_vec x v; v' = v + w t + q_vec x t
    tx, ty, tz = 2.0 * (y * vz - z * vy), 2.0 * (z * vx - x * vz), 2.0 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz, vz + w * tz + x * ty - y * tx)


def _add(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def body_fixed(pose: Sequence[float], eye: Vec3, at: Vec3, fov: float = HOME.fov) -> CameraPose:
    """A camera fixed in the frame of ``pose`` (x, y, z, qw, qx, qy, qz): ``eye`` and ``at`` in that frame, up its z."""
    origin, quat = pose[:3], pose[3:7]
    return CameraPose(_add(origin, rotate(quat, eye)), _add(origin, rotate(quat, at)), rotate(quat, (0.0, 0.0, 1.0)),
                      fov)


def projected_box(points: Iterable[Sequence[float]], pose: CameraPose,
                  aspect: float) -> tuple[float, float, float, float, bool]:
    """The box the points make in the view through ``pose`` (a pinhole, vertical field of view ``pose.fov``, width
    over height ``aspect``), in normalised coordinates (-1..1 across and up): x0, y0, x1, y1, and whether every point
    lies in front of the camera and inside the view.

    Raises:
        ValueError: If the camera looks straight along its up direction, or there are no points.
    """
    f = _unit(_sub(pose.look_at, pose.position))
    r = _cross(f, pose.up)
    if math.hypot(*r) < 1e-9:
        raise ValueError("camera up direction is parallel to its view direction")
    r = _unit(r)
    u = _cross(r, f)
    t = math.tan(pose.fov / 2.0)
    xs: list[float] = []
    ys: list[float] = []
    inside = True
    for p in points:
        d = _sub(p, pose.position)
        depth = _dot(d, f)
        if depth <= 1e-6:
            inside = False
            continue
        x, y = _dot(d, r) / (depth * t * aspect), _dot(d, u) / (depth * t)
        inside = inside and -1.0 <= x <= 1.0 and -1.0 <= y <= 1.0
        xs.append(x)
        ys.append(y)
    if not xs:
        raise ValueError("no point in front of the camera")
    return min(xs), min(ys), max(xs), max(ys), inside


def coverage(box: tuple[float, float, float, float, bool]) -> float:
    """The fraction of the view a :func:`projected_box` covers, clipped to the view."""
    x0, y0, x1, y1, _ = box
    w = max(0.0, min(x1, 1.0) - max(x0, -1.0))
    h = max(0.0, min(y1, 1.0) - max(y0, -1.0))
    return w * h / 4.0


def _sub(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.hypot(*a)
    if n == 0.0:
        raise ValueError("camera position and look-at point coincide")
    return (a[0] / n, a[1] / n, a[2] / n)


@dataclass(frozen=True)
class FrameLabel:
    """One labelled frame the FRAME LABELS overlay draws: its text and world pose (x, y, z, qw, qx, qy, qz)."""

    name: str
    text: str
    pose: tuple[float, float, float, float, float, float, float]


class Viewpoints(Feature):
    """Which viewpoint the 3-D view keeps (``free`` until one is chosen), and whether the grid and the frame labels
    show. A following viewpoint is recomputed from every telemetry sample, so the view keeps the FTS or the RMS end
    effector in frame while the RMS carries it (issue 20: "driving the RMS takes the FTS out of view").

    Args:
        core: The station's core (telemetry).
        camera_pose: A camera's pose by name and its pan, tilt and zoom from telemetry (None: not reported, its
            mounting pointing), the scene model's camera frame as the view's kinematics has it; None for a camera it
            does not know.
        home: The default framing.
    """

    def __init__(self, core: StationCore, camera_pose: CameraPoseOf | None = None, home: CameraPose = HOME) -> None:
        self.core = core
        self.home = home
        self.camera_pose: CameraPoseOf = camera_pose or (lambda _name, _ptz: None)
        self.mode = FREE
        self.grid = False
        self.labels = False
        self.frustums = False
        self.revision = 0
        """Bumped by every change of mode or overlay, so a view re-applies a pose the operator orbited away from."""

    @property
    def cameras(self) -> tuple[str, ...]:
        info = self.core.info
        return tuple(info.cameras) if info is not None else ()

    def select(self, viewpoint: str) -> None:
        """Chooses a viewpoint: ``home``, ``follow_fts``, ``follow_rms_ee``, ``camera:<name>`` or ``free``.

        Raises:
            ValueError: Naming the viewpoint, if it is none of those (nothing changes).
        """
        if viewpoint not in (*PRESETS, FREE):
            name = viewpoint.removeprefix("camera:")
            if not viewpoint.startswith("camera:") or (self.cameras and name not in self.cameras):
                known = ", ".join((*PRESETS, FREE, *(f"camera:{c}" for c in self.cameras)))
                raise ValueError(f"viewpoint {viewpoint!r} is not one of {known}")
        self.mode = viewpoint
        self.revision += 1

    def reset(self) -> None:
        """Back to the default framing with the overlays off: the page as it first loads."""
        self.grid = self.labels = self.frustums = False
        self.select("home")

    def set_grid(self, on: bool) -> None:
        self.grid = bool(on)
        self.revision += 1

    def set_labels(self, on: bool) -> None:
        self.labels = bool(on)
        self.revision += 1

    def set_frustums(self, on: bool) -> None:
        self.frustums = bool(on)
        self.revision += 1

    def camera(self, name: str) -> CameraPose | None:
        """Camera ``name``'s pose now: where it is, where it points as telemetry has it panned, tilted and zoomed."""
        state = self.core.state
        return self.camera_pose(name, state.cameras.get(name) if state is not None else None)

    def camera_frustums(self) -> dict[str, CameraPose]:
        """The poses CAMERA FRUSTUMS draws: every camera of ``fts/info`` the scene model has, pointed as it is
        now, so the operator sees what each camera covers before routing it (empty while the overlay is off)."""
        if not self.frustums:
            return {}
        poses = {name: self.camera(name) for name in self.cameras}
        return {name: pose for name, pose in poses.items() if pose is not None}

    @property
    def following(self) -> bool:
        """Whether the viewpoint moves with the robot (the view re-applies it as telemetry comes)."""
        return self.mode in ("follow_fts", "follow_rms_ee") or self.mode.startswith("camera:")

    def _pose(self, name: str) -> tuple[float, ...] | None:
        state = self.core.state
        pose = state.poses.get(name) if state is not None else None
        return tuple(pose) if pose is not None and all(map(math.isfinite, pose)) else None

    def target(self) -> CameraPose | None:
        """Where the viewer cameras go now: None while ``free``, or while the robot a preset follows has not been
        reported yet (the view then keeps what it shows)."""
        if self.mode == FREE:
            return None
        if self.mode == "home":
            return self.home
        if self.mode == "follow_fts":
            body = self._pose("fts_body")
            return None if body is None else body_fixed(body, FOLLOW_FTS_EYE, FOLLOW_FTS_AT, self.home.fov)
        if self.mode == "follow_rms_ee":
            ee = self._pose("rms_end_effector")
            if ee is None:
                return None
            return CameraPose(_add(ee[:3], FOLLOW_RMS_EYE), (ee[0], ee[1], ee[2]), fov=self.home.fov)
        return self.camera(self.mode.removeprefix("camera:"))

    def frame_labels(self) -> list[FrameLabel]:
        """The frames FRAME LABELS draws: the bay origin, the worksite, the FTS body and the RMS end effector (the
        last two where telemetry has them)."""
        identity = (1.0, 0.0, 0.0, 0.0)
        out = [FrameLabel("bay", "BAY ORIGIN (fwd bulkhead, sill)", (0.0, 0.0, 0.0, *identity)),
               FrameLabel("worksite", "WORKSITE", (*WORKSITE, *identity))]
        for name, site, text in (("fts", "fts_body", "FTS BODY"), ("rms_ee", "rms_end_effector", "RMS EE")):
            pose = self._pose(site)
            if pose is not None:
                out.append(FrameLabel(name, text, pose))  # type: ignore[arg-type]
        return out

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        return None
