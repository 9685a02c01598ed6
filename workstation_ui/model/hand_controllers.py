"""Rate-commanded inputs the station streams, and the pose maths behind them (numpy only).

- The on-screen hand controllers: a translational (THC) and a rotational (RHC) controller, drawn as one
  gizmo at ``State.poses["hc_frame"]``. Like the aft-deck controllers (seed ES-03, WH-26) they are spring
  centred: the deflection is how far the operator holds the gizmo from its centre, the robot side turns it
  into a rate, and letting go returns it to centre, so the arm stops.
- The RMS joint drive of ``single_joint``, ``direct_drive`` and ``backup_drive`` (seed ES-03).
- The fly-to target of ``auto_sequence``: a world pose the operator places and then sends.

Poses are the contract's ``(x, y, z, qw, qx, qy, qz)`` in the world frame (x forward, y port, z up).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from server.protocol.poses import quat_to_matrix, unit_quat

Pose = tuple[float, float, float, float, float, float, float]
Vec3 = tuple[float, float, float]
_Array = npt.NDArray[np.float64]

FTS_FULL_SCALE_M = 0.15
"""Gizmo travel for full THC deflection on an FTS arm (assumption: a hand's width at the worksite)."""
RMS_FULL_SCALE_M = 1.5
"""Gizmo travel for full THC deflection on the RMS (assumption: scaled to the 15 m arm's workspace)."""
FULL_SCALE_RAD = math.radians(30.0)
"""Gizmo rotation for full RHC deflection, every arm (assumption: about a real RHC's throw)."""


def full_scale(arm: str) -> tuple[float, float]:
    """(metres, radians) of gizmo motion that make a full deflection for ``arm``."""
    return (RMS_FULL_SCALE_M if arm == "rms" else FTS_FULL_SCALE_M), FULL_SCALE_RAD


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> _Array:
    """Hamilton product ``a b``, so that ``R(a b) = R(a) R(b)``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def relative_rotvec(from_wxyz: Sequence[float], to_wxyz: Sequence[float]) -> _Array:
    """The rotation vector (axis * angle, rad) of ``R_from^T R_to``, in ``from``'s axes, angle in [0, pi]."""
    a, b = unit_quat(from_wxyz), unit_quat(to_wxyz)
    rel = quat_multiply(a * np.array([1.0, -1.0, -1.0, -1.0]), b)
    if rel[0] < 0.0:
        rel = -rel  # q and -q are one rotation; take the short way round
    s = float(np.linalg.norm(rel[1:]))
    if s < 1e-12:
        return np.zeros(3)
    return rel[1:] / s * (2.0 * math.atan2(s, float(rel[0])))


def deflection(centre: Pose, position: Sequence[float], wxyz: Sequence[float],
               arm: str) -> tuple[Vec3, Vec3]:
    """THC and RHC deflections, each axis in [-1, 1], of a gizmo held at (``position``, ``wxyz``) when its
    spring centre is ``centre``; both in the centre's axes, which are the axes the robot side reads them in.

    ``v = clip(R_c^T (p - p_c) / full_scale_m)``, ``w = clip(rotvec(R_c^T R) / full_scale_rad)``.
    """
    metres, radians = full_scale(arm)
    r_c = quat_to_matrix(centre[3:])
    dp = np.asarray(position, dtype=np.float64).reshape(3) - np.asarray(centre[:3], dtype=np.float64)
    v = np.clip(r_c.T @ dp / metres, -1.0, 1.0)
    w = np.clip(relative_rotvec(centre[3:], wxyz) / radians, -1.0, 1.0)
    return _vec3(v), _vec3(w)


def _vec3(a: _Array) -> Vec3:
    # + 0.0 folds -0.0, so a centred controller always reads exactly (0, 0, 0).
    return (float(a[0]) + 0.0, float(a[1]) + 0.0, float(a[2]) + 0.0)


ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass
class HandControllerGizmo:
    """The on-screen THC/RHC: where it is anchored, and how far the operator holds it from centre.

    The spring centre is latched when the operator grabs the gizmo, not tracked live: the arm moves while
    the operator holds a deflection, and a centre that followed it would turn a rate command into a
    position servo that stops the arm under the hand. Held still, a real controller keeps commanding the
    same rate; so does this one.
    """

    anchor: Pose | None = None
    """Where the hand controllers act now (``State.poses["hc_frame"]``): the gizmo is drawn here at rest."""
    arm: str | None = None
    """The arm it flies, while that arm is in a hand-controller mode; else None (gizmo hidden)."""
    centre: Pose | None = None
    """The anchor as it was when the operator grabbed the gizmo; None while released."""
    v: Vec3 = ZERO
    w: Vec3 = ZERO

    @property
    def active(self) -> bool:
        return self.arm is not None and self.anchor is not None

    @property
    def dragging(self) -> bool:
        return self.centre is not None

    def set_anchor(self, anchor: Pose | None, arm: str | None) -> None:
        """Follows the robot side; a change of arm, or losing the anchor, lets go of the gizmo."""
        if arm != self.arm or anchor is None or arm is None:
            self.release()
        self.anchor = tuple(float(x) for x in anchor) if anchor is not None else None  # type: ignore[assignment]
        self.arm = arm

    def grab(self) -> None:
        if self.active and self.centre is None:
            self.centre = self.anchor

    def drag(self, position: Sequence[float], wxyz: Sequence[float]) -> None:
        """The gizmo is held at this world pose; an update without a grab (a missed start) grabs first."""
        self.grab()
        if self.centre is None or self.arm is None:
            return
        try:
            v, w = deflection(self.centre, position, wxyz, self.arm)
        except ValueError:
            return  # a degenerate pose from the browser: keep the last good deflection
        if all(math.isfinite(x) for x in (*v, *w)):
            self.v, self.w = v, w

    def release(self) -> None:
        """Back to centre: zero deflection."""
        self.centre = None
        self.v = self.w = ZERO


@dataclass(frozen=True)
class FlyToTarget:
    """A fly-to pose the operator places (world frame, unit quaternion w, x, y, z)."""

    position: Vec3
    wxyz: tuple[float, float, float, float]

    @classmethod
    def of(cls, position: Sequence[float], wxyz: Sequence[float]) -> FlyToTarget:
        """Raises ValueError for a non-finite position or a quaternion that cannot be normalised."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ValueError(f"fly-to position {tuple(position)} is not finite")
        q = unit_quat(wxyz)
        return cls(_vec3(p), (float(q[0]), float(q[1]), float(q[2]), float(q[3])))

    @classmethod
    def from_pose(cls, pose: Sequence[float]) -> FlyToTarget:
        return cls.of(pose[:3], pose[3:7])
