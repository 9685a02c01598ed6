"""The RMS's display-and-control readouts (seed ES-03, TR-07; issue 20): where the point of resolution is, how it
is turned and how fast it moves, and its reach against the envelope, as the Shuttle's D&C panel shows them.

- The point of resolution (POR) is the one the rate modes resolve about: the end-effector tip, or the payload's
  (the FTS body) in ``payload`` (server/sim/rate_modes.py ``RateModes.point_site``).
- Position ``(x, y, z)`` and attitude ``(pitch, yaw, roll)`` are the POR's in Orbiter axes (the world: x forward,
  y port, z up), whatever the mode: what the operator reads against the bay. The attitude is an Euler sequence in
  the order the seed names the wrist joints (TR-02: wrist pitch, yaw, roll), each right-handed about the rotated
  axis: ``R = Ry(pitch) Rz(yaw) Rx(roll)``, all zero with the POR's axes along the Orbiter's (the seed gives no
  display convention: this order and sense is our reading of TR-02, recorded in robots/spar_srms/README.md).
- The rates (translational m/s, rotational rad/s) are in the *selected frame*: the axes the hand controllers
  command in the RMS's mode (Orbiter axes in the Orbiter modes and whenever no resolved mode runs, end-effector
  axes in ``end_effector``, payload axes in ``payload``), so a deflection and the rate it gives read alike.
- The reach is the POR's distance from the shoulder joint against the effective reach envelope of about 35 ft
  (TR-02, L7513; ``[envelope] reach_m`` of robots/spar_srms/control.toml), the same check fly-to makes.

Everything here runs on the state-publisher thread from arrays the loop thread copied (``SimLoop.capture``): the
loop pays only the copies of ``cvel`` and ``subtree_com``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from server.sim.world import World

FRAME_OF_MODE = {"end_effector": "end_effector", "payload": "payload"}
"""The readout's frame per RMS mode; every other mode reads in Orbiter axes."""
POINT_OF_FRAME = {"orbiter": "rms_end_effector", "end_effector": "rms_end_effector", "payload": "fts_body"}
"""The point of resolution each frame reads (a site whose pose ``fts/state`` ``poses`` carries)."""


def pitch_yaw_roll(r: np.ndarray | Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """The (pitch, yaw, roll) of ``R = Ry(pitch) Rz(yaw) Rx(roll)`` (radians; yaw in [-pi/2, pi/2]); ``r`` indexed
    ``r[row][col]``. At yaw +-90 deg pitch and roll turn about the same axis: roll is then reported 0 and pitch takes
    it all."""
    s = max(-1.0, min(1.0, float(r[1][0])))
    yaw = math.asin(s)
    if abs(s) < 1.0 - 1e-12:
        return math.atan2(-float(r[2][0]), float(r[0][0])), yaw, math.atan2(-float(r[1][2]), float(r[1][1]))
    return math.atan2(float(r[0][2]), float(r[2][2])), yaw, 0.0


def rotation_pyr(pitch: float, yaw: float, roll: float) -> np.ndarray:
    """``Ry(pitch) Rz(yaw) Rx(roll)``: the rotation a (pitch, yaw, roll) readout stands for."""
    cp, sp, cy, sy, cr, sr = (math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw), math.cos(roll),
                              math.sin(roll))
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return ry @ rz @ rx


class DcReadout:
    """The readouts' constants (site bodies, the shoulder, the envelope) and :meth:`finish`, pure on copies.

    Args:
        world: The world whose RMS it reads.
        envelope_m: The reach envelope (m from the shoulder).
    """

    def __init__(self, world: World, envelope_m: float) -> None:
        m = world.model
        self.envelope_m = float(envelope_m)
        self._shoulder = m.body("rms_shoulder_yaw_link").id
        self._body = {frame: int(m.site_bodyid[m.site(site).id]) for frame, site in POINT_OF_FRAME.items()}
        self._root = {frame: int(m.body_rootid[b]) for frame, b in self._body.items()}

    def finish(self, mode: str | None, poses: dict[str, tuple[float, ...]], cvel: np.ndarray,
               subtree_com: np.ndarray, body_xpos: np.ndarray, payload_kg: float) -> dict[str, object]:
        """``fts/state`` ``rms_readout`` from the snapshot's poses and the copied ``cvel``, ``subtree_com`` and
        ``xpos`` (whole MjData arrays of one instant). On Python floats: at three-vectors that is several times
        cheaper than numpy's per-call overhead, and it runs at the state rate."""
        frame = FRAME_OF_MODE.get(mode or "", "orbiter")
        px, py, pz, qw, qx, qy, qz = poses[POINT_OF_FRAME[frame]]
        # The rotation of the unit quaternion (w, x, y, z), rows of world-from-point.
        r = ((1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)),
             (2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)),
             (2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)))
        body = self._body[frame]
        # cvel is the body's spatial velocity at its tree's centre of mass (rotation first): the linear velocity of
        # the point p on the body is v + w x (p - com), as mj_objectVelocity computes it.
        wx, wy, wz, vx, vy, vz = cvel[body].tolist()
        cx, cy, cz = subtree_com[self._root[frame]].tolist()
        dx, dy, dz = px - cx, py - cy, pz - cz
        v = (vx + wy * dz - wz * dy, vy + wz * dx - wx * dz, vz + wx * dy - wy * dx)
        w = (wx, wy, wz)
        if frame != "orbiter":  # in the point's own axes (end effector or payload): R^T times the vector
            v = tuple(r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2] for i in range(3))
            w = tuple(r[0][i] * w[0] + r[1][i] * w[1] + r[2][i] * w[2] for i in range(3))
        sx, sy, sz = body_xpos[self._shoulder].tolist()
        reach = math.sqrt((px - sx) ** 2 + (py - sy) ** 2 + (pz - sz) ** 2)
        return {"frame": frame, "point": POINT_OF_FRAME[frame], "position": (px, py, pz),
                "attitude": pitch_yaw_roll(r), "linear_rate": v, "angular_rate": w,
                "reach_m": reach, "envelope_m": self.envelope_m, "payload_kg": float(payload_kg)}
