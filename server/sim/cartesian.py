"""Resolved-rate (Cartesian) control: hand-controller rates to joint rates through mink IK.

One :class:`ArmResolver` per arm. Every primitive period of that arm (25 ms FTS, 80 ms RMS: seed SS-06,
JL-11) it

1. turns the commanded twist (in the selected reference frame) into world axes and shapes it: clamped to
   the maximum rates, acceleration limited (``max / ramp_time_s``), so a step input never jerks the arm;
2. advances a *commanded pose* of the point of resolution by that twist. The pose is kept in the arm's
   base frame (the FTS body for an FTS arm, so a Cartesian-holding FTS arm rides along when the RMS
   moves; the world for the RMS), and tracking it instead of integrating rates keeps straight lines
   straight: linearisation errors are corrected next period instead of accumulating as drift;
3. solves one mink QP: a frame task on the point of resolution, a light posture task, configuration
   limits, and every DOF but the arm's frozen as a hard constraint (the other arm and the RMS hold);
4. scales the joint rates *uniformly* onto the joint rate limits, so saturation slows the motion down
   without bending its direction; near a singularity (RMS straight elbow, wrist pitch/roll aligned) the
   damped solve plus this scaling give slow motion instead of runaway rates.

If the commanded pose runs ahead of what the arm can do (saturated rates, a joint limit, a singularity)
it is pulled back to within a short lead of the reached pose, so releasing the hand controller stops the
arm where it is instead of letting it catch up.

Pure with respect to the rest of the system: it reads the world's model and the setpoints it is given and
returns joint rates; the loop applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import mink
import mujoco
import numpy as np

from server.sim.world import World

FREE_JOINT = mujoco.mjtJoint.mjJNT_FREE


@dataclass(frozen=True)
class CartesianConfig:
    """``[cartesian]`` of a robot's control.toml: hand-controller scaling for one arm type.

    Hand-controller samples are deflections in [-1, 1] per axis; full deflection at coarse scale is
    ``max_linear``/``max_angular`` and ``vernier`` multiplies them (seed ES-03 names the
    rates; the numbers are in each robot's README).
    """

    max_linear: float  # m/s
    max_angular: float  # rad/s
    vernier: float
    deadband: float  # fraction of full deflection
    stale_after_s: float
    singular_sigma: float  # smallest Jacobian singular value (m/s per rad/s) that counts as regular
    singular_damping: float  # damped-least-squares damping at a singularity

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CartesianConfig:
        out = cls(float(d["max_linear"]), float(d["max_angular"]), float(d["vernier"]),
                  float(d["deadband"]), float(d["stale_after_s"]),
                  float(d["singular_sigma"]), float(d["singular_damping"]))
        if min(out.max_linear, out.max_angular, out.stale_after_s) <= 0 or not 0 < out.vernier <= 1:
            raise ValueError("[cartesian]: max rates and stale_after_s must be > 0 and vernier in (0, 1]")
        return out


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (Rodrigues)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * kx + (1.0 - math.cos(theta)) * kx @ kx


def so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector of the rotation matrix ``r``."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r).reshape(9))
    vec = np.empty(3)
    mujoco.mju_quat2Vel(vec, quat, 1.0)
    return vec


def clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit > 0 else v


@dataclass
class ResolveResult:
    qdot: np.ndarray  # rad/s for the arm's joints, in the resolver's joint order
    scaled: float  # 1 when no joint hit its rate limit, else the factor the rates were divided by
    sigma_min: float  # smallest singular value of the arm's Jacobian at the point of resolution
    ok: bool  # False when the QP found no solution (the arm holds)


class ArmResolver:
    """Resolved-rate control of one arm.

    Args:
        world: The world (its model is shared; the resolver keeps its own ``MjData`` through mink).
        arm: ``fts_left``, ``fts_right`` or ``rms``.
        joints: The arm's joint names, in the order of :attr:`index`.
        base_site: Site whose frame the commanded pose is kept in; ``None`` for the world.
        singular_sigma: Smallest Jacobian singular value that counts as regular.
        singular_damping: Damping of the solve at a singularity (it fades to none at ``singular_sigma``).
    """

    def __init__(self, world: World, arm: str, joints: tuple[str, ...], base_site: str | None,
                 singular_sigma: float, singular_damping: float) -> None:
        self.arm = arm
        self.singular_sigma = singular_sigma
        self.singular_damping = singular_damping
        self.model = world.model
        self.index = np.array([world.joint_index[j] for j in joints])
        self._qpos_adr = world.qpos_adr
        self.dofs = world.dof_adr[self.index]
        self.base_site = base_site
        self.configuration = mink.Configuration(self.model)
        frozen = [d for d in range(self.model.nv) if d not in set(self.dofs.tolist())]
        self._frozen = mink.DofFreezingTask(self.model, dof_indices=frozen)
        self._limits = [mink.ConfigurationLimit(self.model)]
        self._posture = mink.PostureTask(self.model, cost=1e-3)
        self.point_site: str | None = None
        self._task: mink.FrameTask | None = None
        self.pose_in_base: tuple[np.ndarray, np.ndarray] | None = None  # (R, p) of the commanded point
        self.twist_world = np.zeros(6)  # shaped (v, w) after the last period
        self._q_full = world.data.qpos.copy()

    # --- kinematics on the resolver's own data ----------------------------------------------------------

    def load(self, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        """Puts the scene at ``qpos_world`` with the actuated joints at ``setpoints`` and runs FK."""
        np.copyto(self._q_full, qpos_world)
        self._q_full[self._qpos_adr] = setpoints
        self.configuration.update(self._q_full)

    def site_pose_world(self, site: str) -> tuple[np.ndarray, np.ndarray]:
        data = self.configuration.data
        sid = self.model.site(site).id
        return data.site_xmat[sid].reshape(3, 3).copy(), data.site_xpos[sid].copy()

    def base_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        if self.base_site is None:
            return np.eye(3), np.zeros(3)
        return self.site_pose_world(self.base_site)

    def point_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        assert self.point_site is not None
        return self.site_pose_world(self.point_site)

    # --- control -----------------------------------------------------------------------------------------

    def enter(self, point_site: str, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        """Starts resolving at ``point_site`` from where the setpoints are: no jump, no residual motion."""
        self.load(qpos_world, setpoints)
        if point_site != self.point_site:
            self._task = mink.FrameTask(point_site, "site", position_cost=1.0, orientation_cost=1.0,
                                        lm_damping=1e-2)
            self.point_site = point_site
        self._posture.set_target_from_configuration(self.configuration)
        r_base, p_base = self.base_pose_world()
        r_pt, p_pt = self.point_pose_world()
        self.pose_in_base = (r_base.T @ r_pt, r_base.T @ (p_pt - p_base))
        self.twist_world = np.zeros(6)

    def commanded_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The commanded pose of the point of resolution, in the world, for the current base pose."""
        assert self.pose_in_base is not None
        r_base, p_base = self.base_pose_world()
        r, p = self.pose_in_base
        return r_base @ r, r_base @ p + p_base

    def set_commanded_world(self, r_world: np.ndarray, p_world: np.ndarray) -> None:
        r_base, p_base = self.base_pose_world()
        self.pose_in_base = (r_base.T @ r_world, r_base.T @ (p_world - p_base))

    def step(self, qpos_world: np.ndarray, setpoints: np.ndarray, twist_world: np.ndarray, period: float,
             max_rates: tuple[float, float], accel: tuple[float, float], rate_limit: np.ndarray,
             lead: tuple[float, float]) -> ResolveResult:
        """One primitive period: joint rates that move the point of resolution by ``twist_world``.

        Args:
            qpos_world: The physics ``qpos`` (for the joints this resolver does not command).
            setpoints: Every actuated joint's setpoint (world joint order).
            twist_world: Commanded (v m/s, w rad/s) in world axes, before shaping.
            period: The primitive period, s.
            max_rates: Clamp on |v| and |w|.
            accel: Acceleration limits on |v| and |w| (per second).
            rate_limit: The arm's joint rate limits, in :attr:`index` order.
            lead: How far (m, rad) the commanded pose may lead the reached one.
        """
        assert self._task is not None and self.pose_in_base is not None
        self.load(qpos_world, setpoints)
        v = clamp_norm(twist_world[:3], max_rates[0])
        w = clamp_norm(twist_world[3:], max_rates[1])
        v = self.twist_world[:3] + clamp_norm(v - self.twist_world[:3], accel[0] * period)
        w = self.twist_world[3:] + clamp_norm(w - self.twist_world[3:], accel[1] * period)
        self.twist_world = np.concatenate([v, w])

        r_cmd, p_cmd = self.commanded_pose_world()
        r_now, p_now = self.point_pose_world()
        # Keep the commanded pose within ``lead`` of the reached one (see the module docstring).
        dp = clamp_norm(p_cmd - p_now, lead[0])
        dr = clamp_norm(so3_log(r_cmd @ r_now.T), lead[1])
        r_cmd, p_cmd = so3_exp(dr) @ r_now, p_now + dp
        r_cmd, p_cmd = so3_exp(w * period) @ r_cmd, p_cmd + v * period
        self.set_commanded_world(r_cmd, p_cmd)

        self._task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(r_cmd), p_cmd))
        jac = self._task.compute_jacobian(self.configuration)[:, self.dofs]
        sigma_min = float(np.linalg.svd(jac, compute_uv=False)[-1])
        # Damped least squares with damping that grows as the arm nears a singularity (Nakamura and
        # Hanafusa's variable damping): far from one the solve is exact, at one the singular direction
        # gets no motion instead of an arbitrarily large, sign-flipping one.
        damping = 1e-6
        if sigma_min < self.singular_sigma:
            damping += self.singular_damping * (1.0 - (sigma_min / self.singular_sigma) ** 2)
        try:
            vel = mink.solve_ik(self.configuration, [self._task, self._posture], dt=period, solver="daqp",
                                damping=damping, limits=self._limits, constraints=[self._frozen])
        except mink.NoSolutionFound:
            return ResolveResult(np.zeros(len(self.index)), 1.0, sigma_min, ok=False)
        qdot = np.asarray(vel)[self.dofs]
        if not np.all(np.isfinite(qdot)):
            return ResolveResult(np.zeros(len(self.index)), 1.0, sigma_min, ok=False)
        over = float(np.max(np.abs(qdot) / rate_limit))
        scaled = max(1.0, over)
        return ResolveResult(qdot / scaled, scaled, sigma_min, ok=True)


def shape_deadband(vec: np.ndarray, deadband: float) -> np.ndarray:
    """Zero below the deadband (a hand controller at rest reads a little off centre), unchanged above."""
    return vec if float(np.linalg.norm(vec)) >= deadband else np.zeros_like(vec)


def trapezoid_speed(distance: float, v_max: float, accel: float, period: float) -> float:
    """Speed toward a goal ``distance`` away that can still stop on it (fly-to approach profile)."""
    return min(v_max, math.sqrt(2.0 * accel * distance), distance / period)
