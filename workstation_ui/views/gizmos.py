"""Gizmos in the 3-D bay: the on-screen hand controllers and the RMS fly-to target (viser transform controls).

Thin: each drag phase is posted to the model, which owns the deflection and the target; ``refresh`` only
places and shows the handles from the model.
"""

from __future__ import annotations

import numpy as np
import viser

from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.rms import RmsDrive
from workstation_ui.model.hand_controllers import Pose

HC_NODE = "/controls/hand_controller"
FLY_TO_NODE = "/controls/fly_to"
HC_SCALE = {"fts_left": 0.3, "fts_right": 0.3, "rms": 1.5}
"""Gizmo size (m) per arm: about twice the travel of a full deflection, so full scale stays within reach."""
FLY_TO_SCALE = 1.2
POSE_EPS = 1e-4
"""The gizmo is re-placed when the anchor moved more than this (m, or quaternion component)."""


def _at(handle: viser.TransformControlsHandle, pose: Pose) -> bool:
    return (float(np.abs(handle.position - np.asarray(pose[:3])).max()) <= POSE_EPS
            and float(np.abs(handle.wxyz - np.asarray(pose[3:])).max()) <= POSE_EPS)


def _place(handle: viser.TransformControlsHandle, pose: Pose) -> None:
    handle.position = pose[:3]
    handle.wxyz = pose[3:]


class HandControllerView:
    """The THC/RHC gizmo at the hand-controller frame, shown while its arm is in a hand-controller mode.

    Dragging deflects it; letting go snaps it back to its anchor (spring-centred), so the arm stops.
    """

    def __init__(self, server: viser.ViserServer, arms: Arms) -> None:
        self._arms = arms
        # Drawn over the arm it sits on (no depth test): the control point is usually inside a link.
        self.handle = server.scene.add_transform_controls(HC_NODE, scale=HC_SCALE["rms"], line_width=3.0,
                                                          depth_test=False, visible=False)
        # async: viser awaits it on its event loop, so start, updates and end reach the model in order
        # (sync callbacks run in a thread pool and may reorder, leaving a deflection after release).
        self.handle.on_update(self._on_update)

    async def _on_update(self, event: viser.TransformControlsEvent) -> None:
        arms, post = self._arms, self._arms.core.post
        if event.phase == "start":
            post(arms.gizmo_grab)
        elif event.phase == "update":
            pos, wxyz = tuple(map(float, event.target.position)), tuple(map(float, event.target.wxyz))
            post(lambda: arms.gizmo_drag(pos, wxyz))
        else:
            post(arms.gizmo_release)

    def refresh(self) -> None:
        g = self._arms.gizmo
        if g.active and g.anchor is not None:
            scale = HC_SCALE.get(g.arm or "", HC_SCALE["rms"])
            if self.handle.scale != scale:
                self.handle.scale = scale
            if not g.dragging and not _at(self.handle, g.anchor):
                _place(self.handle, g.anchor)  # released: back to centre; at rest: follow the arm
        self.handle.visible = g.active


class FlyToView:
    """The fly-to target gizmo, shown while the RMS is in auto sequence; FLY TO sends where it is."""

    def __init__(self, server: viser.ViserServer, rms: RmsDrive) -> None:
        self._rms = rms
        self.handle = server.scene.add_transform_controls(FLY_TO_NODE, scale=FLY_TO_SCALE, line_width=3.0,
                                                          depth_test=False, visible=False)
        self.handle.on_update(self._on_update)
        self._serial = -1

    async def _on_update(self, event: viser.TransformControlsEvent) -> None:
        if event.phase == "start":
            return
        rms = self._rms
        pos, wxyz = tuple(map(float, event.target.position)), tuple(map(float, event.target.wxyz))
        rms.core.post(lambda: rms.set_fly_target(pos, wxyz))

    def refresh(self) -> None:
        rms = self._rms
        target = rms.fly_target
        if target is not None and rms.fly_target_serial != self._serial:
            # Only when the model placed it (entering auto sequence): otherwise the operator's drag is the
            # truth and re-placing it would fight the hand.
            self._serial = rms.fly_target_serial
            _place(self.handle, (*target.position, *target.wxyz))
        self.handle.visible = target is not None
