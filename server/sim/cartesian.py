"""Resolved-rate (Cartesian) control: hand-controller rates to joint rates through a small IK QP.

One :class:`ArmResolver` per arm. Every primitive period of that arm (25 ms FTS, 80 ms RMS: seed SS-06,
JL-11) it

1. turns the commanded twist (in the selected reference frame) into world axes and shapes it: clamped to
   the maximum rates, acceleration limited (``max / ramp_time_s``), so a step input never jerks the arm;
2. advances a *commanded pose* of the point of resolution by that twist. The pose is kept in the arm's
   base frame (the FTS body for an FTS arm, so a Cartesian-holding FTS arm rides along when the RMS
   moves; the world for the RMS), and tracking it instead of integrating rates keeps straight lines
   straight: linearisation errors are corrected next period instead of accumulating as drift;
3. solves one IK QP, mink's: a frame task on the point of resolution, a light posture task, configuration
   limits, and every DOF but the arm's frozen (the other arm and the RMS hold);
4. scales the joint rates *uniformly* onto the joint rate limits, so saturation slows the motion down
   without bending its direction; near a singularity (RMS straight elbow, wrist pitch/roll aligned) the
   damped solve plus this scaling give slow motion instead of runaway rates.

If the commanded pose runs ahead of what the arm can do (saturated rates, a joint limit, a singularity)
it is pulled back to within a short lead of the reached pose, so releasing the hand controller stops the
arm where it is instead of letting it catch up.

**The QP.** It is the problem ``mink.solve_ik`` builds from ``FrameTask(point, "site", position_cost=1,
orientation_cost=1, lm_damping=1e-2)``, ``PostureTask(cost=1e-3)`` (target: the posture at mode entry),
``ConfigurationLimit`` (gain 0.95), a ``DofFreezingTask`` on every other DOF as an equality constraint and
the solve's ``damping``. The frozen DOF are held at zero displacement, which leaves exactly a problem in
the arm's n joint displacements x (n = 7 for an FTS arm, 6 for the RMS):

    min  1/2 x'Hx + g'x   s.t.   0.95 (q_min - q) <= x <= 0.95 (q_max - q)
    H = J'J + (1e-6 + damping + 1e-2 |e|^2) I,    g = J'e + 1e-6 (q - q_entry)

with e and J mink's frame-task error ``log(T_point^-1 T_target)`` and Jacobian
``-jlog(T_target^-1 T_point) J_site`` (the arm's columns of the site-frame Jacobian), and the velocity
x / dt. :meth:`ArmResolver.solve` builds it with ``mj_jacSite`` on the resolver's own ``MjData`` and mink's
C Lie-group ops, solves the normal equations by Cholesky, and only when that leaves the box (a joint near
its limit) hands the n-variable problem to DAQP, mink's solver. ``tests/test_server/test_cartesian_solve.py``
checks it against ``mink.solve_ik`` over the whole model.

Why not through ``mink.solve_ik``: its generic assembly over all 38 DOF (objective, limits, the freezing
equality, the qpsolvers wrapper, ``check_limits``), with the numpy 3-vector shaping around it, cost 0.5-0.9 ms
of Python and numpy overhead per arm and period: the IK was 45 % of the heavy scenario's tick
(``bench/sim_rtf.py``; 17-19 % now). Solved here (mink's own C Lie-group ops, one ``dsyevd`` for sigma, a
Cholesky solve, floats for the 3-vectors and quaternions) the resolver's step costs a quarter to a fifth of
that, and one FTS arm's whole primitive step 0.17-0.19 ms against 0.57-0.69 ms (``bench/ik.py --mink``
times both, interleaved). What is left is mostly per-call numpy overhead; the hand-controller shaping and the
servo drive around the resolver (rate_modes, servo) now cost about as much as the resolver itself.

Also as mink, there is no solution when a frozen limited joint is past its range (by more than DAQP's
tolerance): its limit rows then contradict the freeze. That happens when a passive gripper follower sits a
hair past its stop (30-odd periods over tests/test_server/test_rate_modes.py and tests/test_procedures),
and the arm then holds with IK FAILED for those periods. It is kept so that the arm does exactly what it
did (tests/test_server/test_grasp_auto.py's released ORU depends on that hold); the frozen joints' limits
cannot matter to the solve, so dropping the check in :meth:`ArmResolver._solve` would remove it.

Pure with respect to the rest of the system: it reads the world's model and the setpoints it is given and
returns joint rates; the loop applies them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import daqp
import mink
import mujoco
import numpy as np
from scipy.linalg.lapack import dsyevd as _dsyevd

from server.sim.world import World, group_of

try:  # mink's own C Lie-group ops (what its FrameTask calls); mink is pinned, the fallback is its Python path
    from mink.lie import _lie_ops_c as _lie
except ImportError:  # pragma: no cover - a mink build without its C extension
    _lie = None

# The IK problem (module docstring): mink's task and limit parameters.
FRAME_COST = 1.0  # position and orientation cost of the frame task
FRAME_LM_DAMPING = 1e-2  # the frame task's Levenberg-Marquardt term, times its squared weighted error
POSTURE_COST = 1e-3  # the posture task: a regulariser toward the posture at mode entry
LIMIT_GAIN = 0.95  # mink.ConfigurationLimit's default: a joint may close 95 % of its gap to a limit per step
BASE_DAMPING = 1e-6  # the solve's damping away from singularities
DAQP_PRIMAL_TOL = 1e-6  # DAQP's default primal tolerance (as mink calls it): how far a limit row may be broken
_WF2, _WP2 = FRAME_COST ** 2, POSTURE_COST ** 2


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
    n = math.sqrt(float(v @ v))
    return v * (limit / n) if n > limit > 0 else v


def clamp3(x: float, y: float, z: float, limit: float) -> tuple[float, float, float]:
    """:func:`clamp_norm` of a 3-vector as floats."""
    n = math.sqrt(x * x + y * y + z * z)
    if n > limit > 0:
        s = limit / n
        return x * s, y * s, z * s
    return x, y, z


Quat = tuple[float, float, float, float]  # (w, x, y, z), unit


def _quat_of_rotvec(x: float, y: float, z: float) -> Quat:
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-12:
        return 1.0, 0.0, 0.0, 0.0  # as so3_exp: the identity
    s = math.sin(0.5 * theta) / theta
    return math.cos(0.5 * theta), x * s, y * s, z * s


def _quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _quat_conj(q: Quat) -> Quat:
    return q[0], -q[1], -q[2], -q[3]


def _quat_to_rotvec(q: Quat) -> tuple[float, float, float]:
    """Rotation vector of a unit quaternion, as ``mju_quat2Vel`` (so as :func:`so3_log`)."""
    w, x, y, z = q
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        return 0.0, 0.0, 0.0
    angle = 2.0 * math.atan2(s, w)
    if angle > math.pi:  # the shorter way round
        angle -= 2.0 * math.pi
    k = angle / s
    return x * k, y * k, z * k


def _quat_to_mat(q: Quat) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                     [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
                     [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)]])


def _py_frame_wxyz_xyz(xmat: np.ndarray, xpos: np.ndarray) -> np.ndarray:
    return mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(xmat.reshape(3, 3)), xpos).wxyz_xyz


def _py_rminus_and_jlog(target: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, f = mink.SE3(wxyz_xyz=target), mink.SE3(wxyz_xyz=frame)
    return t.minus(f), (t.inverse() @ f).jlog()


def _py_rotation_adjoint(xmat: np.ndarray) -> np.ndarray:
    return mink.SE3.from_rotation(mink.SO3.from_matrix(xmat.reshape(3, 3)).inverse()).adjoint()


def _c_rminus_and_jlog(target: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    assert _lie is not None
    return _lie.se3_rminus(target, frame), _lie.se3_jlog(_lie.se3_inverse_multiply(target, frame))


# Frame task pieces, as mink computes them: a frame's wxyz_xyz from MuJoCo's pose, the error
# log(T_frame^-1 T_target) with jlog(T_target^-1 T_frame), and the rotation adjoint A(T_fw).
if _lie is not None:
    _frame_wxyz_xyz = _lie.xmat_xpos_to_wxyz_xyz
    _rminus_and_jlog = _c_rminus_and_jlog
    _rotation_adjoint = _lie.se3_rotation_adjoint_from_xmat
else:  # pragma: no cover
    _frame_wxyz_xyz, _rminus_and_jlog, _rotation_adjoint = \
        _py_frame_wxyz_xyz, _py_rminus_and_jlog, _py_rotation_adjoint


SETTLED_RATE = 1e-12
"""rad/s: joint rates this small from a zero twist are the solve's rounding, not motion (3.6e-9 rad an hour)."""


@dataclass
class ResolveResult:
    qdot: np.ndarray  # rad/s for the arm's joints, in the resolver's joint order
    scaled: float  # 1 when no joint hit its rate limit, else the factor the rates were divided by
    sigma_min: float  # smallest singular value of the arm's Jacobian at the point of resolution
    ok: bool  # False when the QP found no solution (the arm holds)


class ArmResolver:
    """Resolved-rate control of one arm.

    Args:
        world: The world (its model is shared; the resolver keeps its own ``MjData``, in
            :attr:`configuration`).
        arm: ``fts_left``, ``fts_right`` or ``rms``.
        joints: The arm's joint names, in the order of :attr:`index` (hinges or slides).
        base_site: Site whose frame the commanded pose is kept in; ``None`` for the world.
        singular_sigma: Smallest Jacobian singular value that counts as regular.
        singular_damping: Damping of the solve at a singularity (it fades to none at ``singular_sigma``).
    """

    def __init__(self, world: World, arm: str, joints: tuple[str, ...], base_site: str | None,
                 singular_sigma: float, singular_damping: float) -> None:
        self.arm = arm
        self.singular_sigma = singular_sigma
        self.singular_damping = singular_damping
        self.model = m = world.model
        self.index = np.array([world.joint_index[j] for j in joints])
        self._qpos_adr = world.qpos_adr
        # The arm's own flex hinges (the RMS booms) are zeroed in its kinematics: its computer knows only joint
        # angles, and a ringing boom in the Jacobian near a singularity would be rate chatter. The flex of an arm
        # carrying this one (the RMS under the FTS) stays: it is where this arm's base really is.
        self._own_flex_adr = np.array([a for j, a in zip(world.flex_joints, world.flex_qpos_adr.tolist(), strict=True)
                                       if group_of(j) == arm], dtype=int)
        self.dofs = world.dof_adr[self.index]
        self.base_site = base_site
        # A mink Configuration only for its MjData: callers read the resolver's kinematics (at the setpoints)
        # as ``configuration.data``.
        self.configuration = mink.Configuration(m)
        self._data = self.configuration.data
        n = len(self.dofs)
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
        if any(int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
               for j in jids):
            raise ValueError(f"{arm}: resolved rate needs hinge or slide joints only")
        # mink.ConfigurationLimit's box, in displacement: gain * (limit - q); an unlimited joint gets its
        # +-mjMAXVAL, as there.
        lower = np.array([m.jnt_range[j, 0] if m.jnt_limited[j] else -mujoco.mjMAXVAL for j in jids])
        upper = np.array([m.jnt_range[j, 1] if m.jnt_limited[j] else mujoco.mjMAXVAL for j in jids])
        self._lower, self._upper = lower.tolist(), upper.tolist()
        # mink's problem is infeasible when a frozen limited joint is past a limit by more than DAQP's
        # tolerance (that joint's limit rows then contradict the freeze; measured: exactly at
        # gain * excess > DAQP_PRIMAL_TOL). Kept, so that the arm does what it did (module docstring).
        arm_dofs = set(self.dofs.tolist())
        frozen = [j for j in range(m.njnt) if m.jnt_limited[j] and int(m.jnt_dofadr[j]) not in arm_dofs
                  and int(m.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]
        # Checked over the span of qpos they lie in (a view, no gather): the rest of the span never fails.
        adr = m.jnt_qposadr[frozen]
        self._frozen_span = slice(int(adr.min()), int(adr.max()) + 1) if frozen else slice(0, 0)
        span = self._frozen_span.stop - self._frozen_span.start
        self._frozen_mid, self._frozen_half = np.zeros(span), np.full(span, np.inf)
        self._frozen_mid[adr - self._frozen_span.start] = 0.5 * (m.jnt_range[frozen, 0] + m.jnt_range[frozen, 1])
        self._frozen_half[adr - self._frozen_span.start] = \
            0.5 * (m.jnt_range[frozen, 1] - m.jnt_range[frozen, 0]) + DAQP_PRIMAL_TOL / LIMIT_GAIN
        self._jac = np.zeros((6, m.nv))
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        first = int(self.dofs[0])
        # The arm's columns of the Jacobian: a view when its DOF are consecutive (every arm of the scene).
        self._jac_arm = self._jac[:, first:first + n] if self.dofs.tolist() == list(range(first, first + n)) \
            else None
        self._n = n
        self._chol = np.zeros((n, n))
        self._chol_diag = self._chol.reshape(-1)[:: n + 1]  # a view of its diagonal
        self._x = np.zeros(n)
        self._no_rows = np.zeros((0, n))
        self._box_sense = np.zeros(n, dtype=np.intc)
        # Views into the resolver's MjData, which lives as long as the resolver.
        self._qpos = self._data.qpos
        self._base_id = -1 if base_site is None else m.site(base_site).id
        self._base_xmat = self._data.site_xmat[max(self._base_id, 0)]
        self._base_xpos = self._data.site_xpos[max(self._base_id, 0)]
        self._point_id = -1
        self._point_xmat, self._point_xpos = self._base_xmat, self._base_xpos  # set at enter
        self._posture_q = [0.0] * n  # the posture task's target: the arm's joints at mode entry
        self.point_site: str | None = None
        self._cmd: tuple[Quat, list[float]] | None = None  # the commanded pose in the base frame
        self.twist_world = np.zeros(6)  # shaped (v, w) after the last period
        self.settled = False
        """The last period asked for no motion and got none (no twist, shaped or commanded, and rates below
        :data:`SETTLED_RATE`): the next solve, from the same setpoints, would return the same zero rates. The
        commanded pose is kept in the arm's base frame and the frame task's error and Jacobian are in the
        point's own frame, so a moving base (the RMS carrying the FTS) changes neither. The caller may skip it
        (server/sim/rate_modes.py); :meth:`enter` clears it."""

    # --- kinematics on the resolver's own data ----------------------------------------------------------

    def load(self, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        """Puts the scene at ``qpos_world`` with the actuated joints at ``setpoints`` and runs FK."""
        d = self._data
        np.copyto(self._qpos, qpos_world)
        self._qpos[self._qpos_adr] = setpoints
        if len(self._own_flex_adr):
            self._qpos[self._own_flex_adr] = 0.0
        # What site poses and mj_jacSite need (mink's Configuration.update also makes the equality
        # constraints, which nothing here reads).
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)

    def site_pose_world(self, site: str) -> tuple[np.ndarray, np.ndarray]:
        return self._site_pose(self.model.site(site).id)

    def _site_pose(self, sid: int) -> tuple[np.ndarray, np.ndarray]:
        d = self._data
        return d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy()

    def base_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        if self._base_id < 0:
            return np.eye(3), np.zeros(3)
        return self._site_pose(self._base_id)

    def point_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        assert self._point_id >= 0
        return self._site_pose(self._point_id)

    # --- control -----------------------------------------------------------------------------------------

    def enter(self, point_site: str, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        """Starts resolving at ``point_site`` from where the setpoints are: no jump, no residual motion."""
        self.load(qpos_world, setpoints)
        if point_site != self.point_site:
            self._point_id = self.model.site(point_site).id
            self._point_xmat = self._data.site_xmat[self._point_id]
            self._point_xpos = self._data.site_xpos[self._point_id]
            self.point_site = point_site
        self._posture_q = setpoints[self.index].tolist()
        self.set_commanded_world(*self.point_pose_world())
        self.twist_world = np.zeros(6)
        self.settled = False

    @property
    def pose_in_base(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, p) of the commanded pose of the point of resolution in the base frame (``None`` before
        :meth:`enter`)."""
        if self._cmd is None:
            return None
        q, p = self._cmd
        return _quat_to_mat(q), np.array(p)

    def commanded_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The commanded pose of the point of resolution, in the world, for the current base pose."""
        assert self._cmd is not None
        q, p = self._cmd_world(self._base())
        return _quat_to_mat(q), np.array(p)

    def set_commanded_world(self, r_world: np.ndarray, p_world: np.ndarray) -> None:
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(r_world, dtype=float).reshape(9))
        w, x, y, z = quat.tolist()
        self._set_cmd_world((w, x, y, z), np.asarray(p_world, dtype=float).tolist(), self._base())

    def _base(self) -> tuple[Quat, list[float], list[float]] | None:
        """The base frame's rotation (as a quaternion and row-major matrix) and origin; ``None`` for the world."""
        if self._base_id < 0:
            return None
        b = _frame_wxyz_xyz(self._base_xmat, self._base_xpos).tolist()
        return (b[0], b[1], b[2], b[3]), self._base_xmat.tolist(), b[4:]

    def _cmd_world(self, base: tuple[Quat, list[float], list[float]] | None) -> tuple[Quat, list[float]]:
        assert self._cmd is not None
        q, p = self._cmd
        if base is None:
            return q, p
        qb, r, o = base
        return _quat_mul(qb, q), [o[0] + r[0] * p[0] + r[1] * p[1] + r[2] * p[2],
                                  o[1] + r[3] * p[0] + r[4] * p[1] + r[5] * p[2],
                                  o[2] + r[6] * p[0] + r[7] * p[1] + r[8] * p[2]]

    def _set_cmd_world(self, q: Quat, p: list[float], base: tuple[Quat, list[float], list[float]] | None
                       ) -> None:
        if base is None:
            self._cmd = (q, p)
            return
        qb, r, o = base
        x, y, z = p[0] - o[0], p[1] - o[1], p[2] - o[2]
        self._cmd = (_quat_mul(_quat_conj(qb), q), [r[0] * x + r[3] * y + r[6] * z, r[1] * x + r[4] * y + r[7] * z,
                                                     r[2] * x + r[5] * y + r[8] * z])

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
        assert self._point_id >= 0 and self._cmd is not None
        self.load(qpos_world, setpoints)
        # Vectors, rotations (as quaternions) and the commanded pose on Python floats: a numpy call on three
        # or four numbers costs more than their arithmetic.
        t = twist_world.tolist()
        s = self.twist_world.tolist()
        v = clamp3(t[0], t[1], t[2], max_rates[0])
        w = clamp3(t[3], t[4], t[5], max_rates[1])
        dv = clamp3(v[0] - s[0], v[1] - s[1], v[2] - s[2], accel[0] * period)
        dw = clamp3(w[0] - s[3], w[1] - s[4], w[2] - s[5], accel[1] * period)
        v = (s[0] + dv[0], s[1] + dv[1], s[2] + dv[2])
        w = (s[3] + dw[0], s[4] + dw[1], s[5] + dw[2])
        self.twist_world = np.array(v + w)

        frame = _frame_wxyz_xyz(self._point_xmat, self._point_xpos)
        f = frame.tolist()
        q_now = (f[0], f[1], f[2], f[3])
        base = self._base()
        q_cmd, p_cmd = self._cmd_world(base)
        # Keep the commanded pose within ``lead`` of the reached one (see the module docstring).
        dp = clamp3(p_cmd[0] - f[4], p_cmd[1] - f[5], p_cmd[2] - f[6], lead[0])
        dr = _quat_to_rotvec(_quat_mul(q_cmd, _quat_conj(q_now)))  # so3_log(r_cmd r_now')
        dr = clamp3(dr[0], dr[1], dr[2], lead[1])
        # Pulled back to the lead, then advanced by the twist: exp(w period) exp(dr) r_now.
        q_cmd = _quat_mul(_quat_mul(_quat_of_rotvec(w[0] * period, w[1] * period, w[2] * period),
                                    _quat_of_rotvec(dr[0], dr[1], dr[2])), q_now)
        p_cmd = [f[4] + dp[0] + v[0] * period, f[5] + dp[1] + v[1] * period, f[6] + dp[2] + v[2] * period]
        self._set_cmd_world(q_cmd, p_cmd, base)

        # The frame task's target (the C ops do not mind the quaternion's sign).
        vel, sigma_min, _ = self._solve(np.array(q_cmd + tuple(p_cmd)), frame, setpoints[self.index], period)
        if vel is None:
            return ResolveResult(np.zeros(len(self.index)), 1.0, sigma_min, ok=False)
        over = max(abs(a) / b for a, b in zip(vel.tolist(), rate_limit.tolist(), strict=True))
        scaled = max(1.0, over)
        return ResolveResult(vel / scaled if scaled > 1.0 else vel, scaled, sigma_min, ok=True)

    def solve(self, r_target: np.ndarray, p_target: np.ndarray, dt: float) -> tuple[np.ndarray | None, float, float]:
        """The IK velocity that moves the point of resolution toward a target pose, on the loaded kinematics.

        The velocity ``mink.solve_ik`` returns for the arm's DOF (module docstring), solved on those DOF.

        Args:
            r_target: World rotation of the target.
            p_target: World position of the target.
            dt: The step the displacement is taken over, s.

        Returns:
            The arm's joint velocities in :attr:`index` order (``None`` when there is no finite solution),
            the smallest singular value of the frame task's Jacobian on the arm's DOF, and the damping used.
        """
        target = np.empty(7)
        mujoco.mju_mat2Quat(target[:4], np.ascontiguousarray(r_target, dtype=float).reshape(9))
        target[4:] = p_target
        frame = _frame_wxyz_xyz(self._point_xmat, self._point_xpos)
        return self._solve(target, frame, self._qpos[self._qpos_adr[self.index]], dt)

    def _solve(self, target: np.ndarray, frame: np.ndarray, q_arm: np.ndarray, dt: float
               ) -> tuple[np.ndarray | None, float, float]:
        """:meth:`solve` from the target's and the point's wxyz_xyz and the arm's joint positions."""
        n = self._n
        error, jlog = _rminus_and_jlog(target, frame)
        mujoco.mj_jacSite(self.model, self._data, self._jacp, self._jacr, self._point_id)
        # mink's FrameTask Jacobian is -jlog(T_tb) A(T_fw) J: J is MuJoCo's (world axes at the site), A
        # turns it into the site frame. Its sign does not matter to the normal equations below.
        jac_arm = self._jac[:, self.dofs] if self._jac_arm is None else self._jac_arm
        jac = (jlog @ _rotation_adjoint(self._point_xmat)) @ jac_arm
        hess = jac.T @ jac
        # Its eigenvalues are the Jacobian's squared singular values (and n - 6 zeros). LAPACK's dsyevd
        # directly: numpy's wrappers cost more than the 7 x 7 problem.
        eig, _, info = _dsyevd(hess, compute_v=0)
        if info != 0:  # no convergence: a non-finite state
            return None, math.nan, math.nan
        gram_min = float(eig[max(n - 6, 0)])
        sigma_min = math.sqrt(gram_min) if gram_min > 0.0 else 0.0
        # Damped least squares with damping that grows as the arm nears a singularity (Nakamura and
        # Hanafusa's variable damping): far from one the solve is exact, at one the singular direction
        # gets no motion instead of an arbitrarily large, sign-flipping one.
        damping = BASE_DAMPING
        if sigma_min < self.singular_sigma:
            damping += self.singular_damping * (1.0 - (sigma_min / self.singular_sigma) ** 2)
        if np.count_nonzero(np.abs(self._qpos[self._frozen_span] - self._frozen_mid) > self._frozen_half):
            return None, sigma_min, damping  # as mink: a frozen joint past its limit (see __init__)
        e = error.tolist()
        mu = FRAME_LM_DAMPING * _WF2 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
                                        + e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
        # 1/2 x'Hx + g'x with H = w_f^2 J'J + (w_p^2 + damping + mu) I, g = -w_f^2 J'e + w_p^2 (q - q_entry)
        # (mink's frame task |J x + e|^2 with J = -jac, its posture task, and its damping on the diagonal).
        if _WF2 != 1.0:
            hess *= _WF2
        diag = _WP2 + damping + mu
        q = q_arm.tolist()
        je = (error @ jac).tolist()
        rhs = [_WF2 * a - _WP2 * (b - c) for a, b, c in zip(je, q, self._posture_q, strict=True)]
        chol, x = self._chol, self._x
        np.copyto(chol, hess)
        self._chol_diag += diag
        lo = [LIMIT_GAIN * (a - b) for a, b in zip(self._lower, q, strict=True)]
        hi = [LIMIT_GAIN * (a - b) for a, b in zip(self._upper, q, strict=True)]
        if mujoco.mju_cholFactor(chol, 0.0) == n:
            mujoco.mju_cholSolve(x, chol, np.array(rhs))
            xs = x.tolist()
            if not math.isfinite(sum(xs)):
                return None, sigma_min, damping
            if all(a <= b <= c for a, b, c in zip(lo, xs, hi, strict=True)):
                return x / dt, sigma_min, damping  # the unconstrained optimum is in the box: the optimum
        # The box binds (near a joint limit): DAQP's active set, the solver mink uses, on n variables.
        hess.flat[:: n + 1] += diag
        sol, _, exitflag, _ = daqp.solve(hess, -np.array(rhs), self._no_rows, np.array(hi), np.array(lo),
                                         self._box_sense)
        if exitflag <= 0 or not math.isfinite(float(sol.sum())):
            return None, sigma_min, damping
        return sol / dt, sigma_min, damping


def deadband3(x: float, y: float, z: float, deadband: float) -> tuple[float, float, float]:
    """Zero below the deadband (a hand controller at rest reads a little off centre), unchanged above."""
    return (x, y, z) if math.sqrt(x * x + y * y + z * z) >= deadband else (0.0, 0.0, 0.0)


def trapezoid_speed(distance: float, v_max: float, accel: float, period: float) -> float:
    """Speed toward a goal ``distance`` away that can still stop on it (fly-to approach profile)."""
    return min(v_max, math.sqrt(2.0 * accel * distance), distance / period)
