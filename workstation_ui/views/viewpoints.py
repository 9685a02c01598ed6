"""Thin viser binding of the VIEW controls (``workstation_ui/model/features/viewpoints.py``): the "View" folder's
buttons put the chosen viewpoint on every browser client's camera (and keep it there while it follows the robot),
its checkboxes add and remove the grid, the frame labels and the cameras' frustums."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import viser
import viser.transforms as vtf

from workstation_ui.model.features.viewpoints import FREE, HOME, CameraPose, FrameLabel, Viewpoints

__all__ = ["HOME", "HIDE_SOFTWARE_WEBGL_NOTICE", "ViewpointsView"]

POSE_EPS = 1e-3
"""A following viewpoint is re-sent to the clients only when it moved more than this (m): the RMS's ringing booms
move the FTS by less, and every send is a camera message to every browser."""
GRID_ROOT = "/view/grid"
LABELS_ROOT = "/view/frames"
FRUSTUMS_ROOT = "/view/cameras"
FRUSTUM_SCALE = 0.4
"""How far a camera's frustum reaches (m): long enough to show where a bay camera points across a 18 m bay, short
enough not to hide the arms in front of a wrist camera."""
FRUSTUM_COLOR = (255, 170, 40)
DEFAULT_ASPECT = 4.0 / 3.0
"""A frame's width over its height until ``fts/info`` gives the video size (the default 320 x 240)."""
HIDE_SOFTWARE_WEBGL_NOTICE = (
    "<style>.mantine-Notification-root[style*='--mantine-color-orange-filled']{display:none}</style>")
"""viser raises an orange "Software WebGL rendering detected" toast in the top-left corner of the 3-D view on every
load in a browser without a GPU (every station machine here), and it stays until closed. The page raises no orange
notice of its own, so this hides exactly that one; the View folder says the scene is software-rendered instead."""

_NONE = "(none)"


class ViewpointsView:
    """The "View" folder: HOME, RESET VIEW, FOLLOW FTS, FOLLOW RMS EE, a camera's pose, GRID and FRAME LABELS.

    Args:
        server: The station's viser server.
        model: The viewpoints model.
        post: Queues an action for the refresh thread, the only one that changes the model.
    """

    def __init__(self, server: viser.ViserServer, model: Viewpoints, post: Callable[[Callable[[], object]], None]
                 ) -> None:
        self._server = server
        self._model = model
        self._applied: tuple[int, CameraPose] | None = None
        self._synced = -1  # the model revision the checkboxes were last set from
        self._grid: viser.GridHandle | None = None
        self._frames: dict[str, tuple[viser.FrameHandle, viser.LabelHandle]] = {}
        self._frustums: dict[str, tuple[viser.CameraFrustumHandle, viser.LabelHandle, CameraPose]] = {}
        gui = server.gui
        with gui.add_folder("View", expand_by_default=True):
            gui.add_html(HIDE_SOFTWARE_WEBGL_NOTICE)
            row = gui.add_button_group("Viewpoint", ("HOME", "RESET VIEW", "FOLLOW FTS", "FOLLOW RMS EE"),
                                       hint="HOME: the default framing of the worksite and both arms. RESET VIEW: the "
                                            "default framing with the grid and labels off. FOLLOW FTS / FOLLOW RMS "
                                            "EE: the view moves with the FTS body or the RMS end effector until "
                                            "another viewpoint is chosen.")
            self.buttons = row
            choice = {"HOME": lambda: model.select("home"), "RESET VIEW": model.reset,
                      "FOLLOW FTS": lambda: model.select("follow_fts"),
                      "FOLLOW RMS EE": lambda: model.select("follow_rms_ee")}
            row.on_click(lambda event: post(choice[event.target.value]))
            self.camera = gui.add_dropdown("Camera pose", (_NONE,), initial_value=_NONE,
                                           hint="Puts the 3-D view where a camera is, looking where it looks as it "
                                                "pans, tilts and zooms (the view follows it).")
            self.camera.on_update(lambda _: post(self._camera_chosen))
            self.grid = gui.add_checkbox("Grid (1 m cells, sill height)", initial_value=False,
                                         hint="A 1 m grid in the plane of the sill longerons, 5 m sections.")
            # The value as the event had it: by the time the refresh runs the action, the box may show the model's.
            self.grid.on_update(lambda event: post(lambda on=bool(event.target.value): model.set_grid(on)))
            self.labels = gui.add_checkbox("Frame labels", initial_value=False,
                                           hint="Axes and names at the bay origin, the worksite, the FTS body and "
                                                "the RMS end effector (x red, y green, z blue).")
            self.labels.on_update(lambda event: post(lambda on=bool(event.target.value): model.set_labels(on)))
            self.frustums = gui.add_checkbox("Camera frustums", initial_value=False,
                                             hint="Each camera's field of view, where it points now (orange), "
                                                  "named: what a camera would show before it is routed to a "
                                                  "monitor.")
            self.frustums.on_update(
                lambda event: post(lambda on=bool(event.target.value): model.set_frustums(on)))
            self.status = gui.add_markdown("")
        server.on_client_connect(self._on_connect)

    def _camera_chosen(self) -> None:
        value = self.camera.value
        if value != _NONE:
            self._model.select(f"camera:{value}")

    def _on_connect(self, client: viser.ClientHandle) -> None:
        applied = self._applied
        if applied is not None:
            _put(client, applied[1])

    def refresh(self, text: bool = True) -> None:
        """Applies the model: the viewpoint to every client when it changed, the overlays; with ``text``, the folder's
        line (the viewpoint, what the overlays show, and where the first browser's camera says it is)."""
        m = self._model
        options = (_NONE, *m.cameras)
        if tuple(self.camera.options) != options:
            self.camera.options = options
        target = m.target()
        if target is not None and (self._applied is None or self._applied[0] != m.revision
                                   or _moved(self._applied[1], target)):
            self._applied = (m.revision, target)
            for client in self._server.get_clients().values():
                _put(client, target)
        self._overlays()
        if text:
            line = status_line(m, self.grid_shown, self.frames_shown, self._reported_eye(), self.frustums_shown)
            if self.status.content != line:
                self.status.content = line

    def _reported_eye(self) -> tuple[float, float, float] | None:
        # What the browser reports back (viser's camera messages), so the line shows where the view really is.
        for client in self._server.get_clients().values():
            return tuple(float(v) for v in client.camera.position)  # type: ignore[return-value]
        return None

    def _overlays(self) -> None:
        m, scene = self._model, self._server.scene
        if self._synced != m.revision:  # only on a change of the model (RESET VIEW): never over a click in flight
            self._synced = m.revision
            if self.grid.value != m.grid:
                self.grid.value = m.grid
            if self.labels.value != m.labels:
                self.labels.value = m.labels
            if self.frustums.value != m.frustums:
                self.frustums.value = m.frustums
        if m.grid and self._grid is None:
            # Along the bay, centred on it, at the sill longerons' top (the world's z = 0).
            self._grid = scene.add_grid(GRID_ROOT, width=20.0, height=12.0, cell_size=1.0, section_size=5.0,
                                        position=(-9.15, 0.0, 0.0), cell_color=(120, 140, 170),
                                        section_color=(230, 200, 80), section_thickness=2.0)
        elif not m.grid and self._grid is not None:
            self._grid.remove()
            self._grid = None
        wanted = {f.name: f for f in m.frame_labels()} if m.labels else {}
        for name in [n for n in self._frames if n not in wanted]:
            frame, label = self._frames.pop(name)
            frame.remove()
            label.remove()
        for name, f in wanted.items():
            if name not in self._frames:
                self._frames[name] = _add_frame(scene, f)
            else:
                frame, label = self._frames[name]
                if _far(frame.position, f.pose[:3]) or _far(frame.wxyz, f.pose[3:]):
                    frame.position, frame.wxyz = f.pose[:3], f.pose[3:]
                    label.position = f.pose[:3]

        self._draw_frustums(m.camera_frustums())

    def _draw_frustums(self, wanted: dict[str, CameraPose]) -> None:
        scene = self._server.scene
        for name in [n for n in self._frustums if n not in wanted]:
            frustum, label, _ = self._frustums.pop(name)
            frustum.remove()
            label.remove()
        info = self._model.core.info
        video = info.video if info is not None else None
        aspect = video.width / video.height if video is not None and video.width > 0 and video.height > 0 \
            else DEFAULT_ASPECT
        for name, pose in wanted.items():
            drawn = self._frustums.get(name)
            if drawn is not None and not _moved(drawn[2], pose):
                continue
            wxyz = optical_wxyz(pose)
            if drawn is None or not math.isclose(drawn[2].fov, pose.fov):  # a zoom changes the frustum's shape
                if drawn is not None:
                    drawn[0].remove()
                    drawn[1].remove()
                frustum = scene.add_camera_frustum(f"{FRUSTUMS_ROOT}/{name}", fov=pose.fov, aspect=aspect,
                                                   scale=FRUSTUM_SCALE, color=FRUSTUM_COLOR, wxyz=wxyz,
                                                   position=pose.position, cast_shadow=False, receive_shadow=False)
                label = scene.add_label(f"{FRUSTUMS_ROOT}/{name}_label", name, position=pose.position,
                                        anchor="bottom-left")
            else:
                frustum, label = drawn[0], drawn[1]
                frustum.wxyz, frustum.position, label.position = wxyz, pose.position, pose.position
            self._frustums[name] = (frustum, label, pose)

    @property
    def frustums_shown(self) -> tuple[str, ...]:
        return tuple(self._frustums)

    @property
    def grid_shown(self) -> bool:
        return self._grid is not None

    @property
    def frames_shown(self) -> tuple[str, ...]:
        return tuple(self._frames)


def status_line(m: Viewpoints, grid: bool, frames: tuple[str, ...], eye: tuple[float, float, float] | None,
                frustums: tuple[str, ...] = ()) -> str:
    """The View folder's line: the viewpoint, the overlays shown, the browser camera's position."""
    mode = m.mode.replace("camera:", "camera ").replace("_", " ")
    parts = [f"**view** {mode}{' (following)' if m.following else ''}"]
    if m.mode == FREE:
        parts = ["**view** free (drag to orbit, right-drag to pan; HOME or RESET VIEW to come back)"]
    shown = [name for name, on in (("grid", grid), (f"{len(frames)} frame labels", bool(frames)),
                                   (f"{len(frustums)} camera frustums", bool(frustums))) if on]
    parts.append(" + ".join(shown) + " shown" if shown else "no overlays")
    if eye is not None:
        parts.append("eye ({:.1f}, {:.1f}, {:.1f}) m".format(*eye))
    parts.append("3-D is software-rendered (no GPU)")
    return " · ".join(parts)


def optical_wxyz(pose: CameraPose) -> tuple[float, float, float, float]:
    """The orientation (wxyz, world frame) of a camera looking from ``pose``, in viser's camera convention (OpenCV:
    +z forward, +x right, +y down)."""
    forward = np.subtract(pose.look_at, pose.position)
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, pose.up)
    right = right / np.linalg.norm(right)
    down = np.cross(forward, right)
    wxyz = vtf.SO3.from_matrix(np.column_stack([right, down, forward])).wxyz
    return (float(wxyz[0]), float(wxyz[1]), float(wxyz[2]), float(wxyz[3]))


def _add_frame(scene: viser.SceneApi, f: FrameLabel) -> tuple[viser.FrameHandle, viser.LabelHandle]:
    frame = scene.add_frame(f"{LABELS_ROOT}/{f.name}", axes_length=0.6, axes_radius=0.02, position=f.pose[:3],
                            wxyz=f.pose[3:])
    label = scene.add_label(f"{LABELS_ROOT}/{f.name}_label", f.text, position=f.pose[:3], anchor="bottom-left")
    return frame, label


def _far(a: object, b: object) -> bool:
    return max(abs(float(x) - float(y)) for x, y in zip(a, b, strict=True)) > POSE_EPS  # type: ignore[call-overload]


def _moved(a: CameraPose, b: CameraPose) -> bool:
    return _far(a.position, b.position) or _far(a.look_at, b.look_at) or _far(a.up, b.up) or \
        not math.isclose(a.fov, b.fov)


def _put(client: viser.ClientHandle, pose: CameraPose) -> None:
    with client.atomic():
        client.camera.up_direction = pose.up
        client.camera.position = pose.position
        client.camera.look_at = pose.look_at
        client.camera.fov = pose.fov
