"""The contract's pose format, ``(x, y, z, qw, qx, qy, qz)`` in the world frame (``State.poses``,
``Info.sites``), as numpy rotations: one copy of the quaternion algebra for every client that cannot import
MuJoCo (the station's model, procedures, scripts)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np


def unit_quat(wxyz: Sequence[float]) -> np.ndarray:
    """``wxyz`` normalised; raises ValueError for a zero or non-finite quaternion."""
    q = np.asarray(wxyz, dtype=np.float64).reshape(4)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {tuple(wxyz)} cannot be normalised")
    return q / n


def quat_to_matrix(wxyz: Sequence[float]) -> np.ndarray:
    """World-from-local rotation matrix of a quaternion (w, x, y, z), normalised first."""
    w, x, y, z = unit_quat(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(r: np.ndarray) -> list[float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(r, float)
    t = m[0, 0] + m[1, 1] + m[2, 2]
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    n = math.sqrt(sum(v * v for v in q))
    return [v / n for v in q]


def pose_rp(pose: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of one contract pose."""
    return quat_to_matrix(pose[3:]), np.array(pose[:3], float)


def poses_rp(poses: Mapping[str, Sequence[float]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(R, p) of every pose in a mapping, e.g. ``Info.sites``."""
    return {name: pose_rp(pose) for name, pose in poses.items()}
