"""The resolver's arm-DOF IK solve against ``mink.solve_ik`` on the whole model (the reference).

``ArmResolver.solve`` poses mink's QP (frame task, posture task, configuration limits, every other DOF frozen)
on the arm's DOF only and solves it itself; these tests pose the very problem to mink over all 38 DOF, on
random configurations of each arm, at joint limits (box active) and near singularities (variable damping
active), and replay a flight through the resolver as it was before (every period through mink).
"""

from __future__ import annotations

import math

import mink
import numpy as np
import pytest

from server.sim import SimLoop, cartesian
from server.sim.cartesian import (
    BASE_DAMPING,
    FRAME_COST,
    FRAME_LM_DAMPING,
    LIMIT_GAIN,
    POSTURE_COST,
    ArmResolver,
    ResolveResult,
    clamp_norm,
    so3_exp,
    so3_log,
)
from server.sim.world import World

ARMS = ("fts_left", "fts_right", "rms")
TOL = 1e-6  # rad/s, on velocities of order 1 (scaled up for larger ones)


class MinkProblem:
    """The resolver's problem as mink poses it: its own Configuration, tasks over every DOF, ``solve_ik``."""

    def __init__(self, r: ArmResolver) -> None:
        m = r.model
        self.r = r
        self.configuration = mink.Configuration(m)
        arm = set(r.dofs.tolist())
        self.frozen = mink.DofFreezingTask(m, dof_indices=[d for d in range(m.nv) if d not in arm])
        self.limits: list[mink.Limit] = [mink.ConfigurationLimit(m, gain=LIMIT_GAIN)]
        self.posture = mink.PostureTask(m, cost=POSTURE_COST)
        assert r.point_site is not None
        self.task = mink.FrameTask(r.point_site, "site", position_cost=FRAME_COST, orientation_cost=FRAME_COST,
                                   lm_damping=FRAME_LM_DAMPING)

    def update(self, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        q = qpos_world.copy()
        q[self.r._qpos_adr] = setpoints
        self.configuration.update(q)

    def set_target(self, r_target: np.ndarray, p_target: np.ndarray) -> None:
        self.task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(r_target), p_target))

    def sigma_min(self) -> float:
        jac = self.task.compute_jacobian(self.configuration)[:, self.r.dofs]
        return float(np.linalg.svd(jac, compute_uv=False)[-1])

    def damping(self, sigma_min: float) -> float:
        r = self.r
        damping = BASE_DAMPING
        if sigma_min < r.singular_sigma:
            damping += r.singular_damping * (1.0 - (sigma_min / r.singular_sigma) ** 2)
        return damping

    def solve(self, dt: float, damping: float) -> np.ndarray:
        vel = mink.solve_ik(self.configuration, [self.task, self.posture], dt=dt, solver="daqp", damping=damping,
                            limits=self.limits, constraints=[self.frozen])
        return np.asarray(vel)[self.r.dofs]


class MinkResolver(MinkProblem):
    """``ArmResolver.step`` as it was before the arm-DOF solve (numpy shaping, every period through mink)."""

    def __init__(self, r: ArmResolver, qpos_world: np.ndarray, setpoints: np.ndarray) -> None:
        super().__init__(r)
        self.update(qpos_world, setpoints)
        self.posture.set_target_from_configuration(self.configuration)
        r_base, p_base = self.base_pose()
        r_pt, p_pt = self.site_pose(r.point_site)
        self.pose_in_base = (r_base.T @ r_pt, r_base.T @ (p_pt - p_base))
        self.twist_world = np.zeros(6)

    def site_pose(self, site: str | None) -> tuple[np.ndarray, np.ndarray]:
        assert site is not None
        d, sid = self.configuration.data, self.r.model.site(site).id
        return d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy()

    def base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.eye(3), np.zeros(3)) if self.r.base_site is None else self.site_pose(self.r.base_site)

    def step(self, qpos_world: np.ndarray, setpoints: np.ndarray, twist_world: np.ndarray, period: float,
             max_rates: tuple[float, float], accel: tuple[float, float], rate_limit: np.ndarray,
             lead: tuple[float, float]) -> ResolveResult:
        self.update(qpos_world, setpoints)
        v = clamp_norm(twist_world[:3], max_rates[0])
        w = clamp_norm(twist_world[3:], max_rates[1])
        v = self.twist_world[:3] + clamp_norm(v - self.twist_world[:3], accel[0] * period)
        w = self.twist_world[3:] + clamp_norm(w - self.twist_world[3:], accel[1] * period)
        self.twist_world = np.concatenate([v, w])
        r_base, p_base = self.base_pose()
        r_cmd, p_cmd = r_base @ self.pose_in_base[0], r_base @ self.pose_in_base[1] + p_base
        r_now, p_now = self.site_pose(self.r.point_site)
        dp = clamp_norm(p_cmd - p_now, lead[0])
        dr = clamp_norm(so3_log(r_cmd @ r_now.T), lead[1])
        r_cmd, p_cmd = so3_exp(dr) @ r_now, p_now + dp
        r_cmd, p_cmd = so3_exp(w * period) @ r_cmd, p_cmd + v * period
        self.pose_in_base = (r_base.T @ r_cmd, r_base.T @ (p_cmd - p_base))
        self.set_target(r_cmd, p_cmd)
        sigma_min = self.sigma_min()
        try:
            qdot = self.solve(period, self.damping(sigma_min))
        except mink.NoSolutionFound:
            return ResolveResult(np.zeros(len(self.r.index)), 1.0, sigma_min, ok=False)
        scaled = max(1.0, float(np.max(np.abs(qdot) / rate_limit)))
        return ResolveResult(qdot / scaled, scaled, sigma_min, ok=True)


def rotation(rng: np.random.Generator, angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return so3_exp(axis / np.linalg.norm(axis) * angle)


def point_site(arm: str) -> str:
    return "rms_end_effector" if arm == "rms" else f"{arm}_tool"


def limited_box(world: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """qpos addresses, lower and upper of every limited hinge and slide joint of the scene."""
    m = world.model
    jnts = [j for j in range(m.njnt) if m.jnt_limited[j] and int(m.jnt_type[j]) in (2, 3)]
    return m.jnt_qposadr[jnts], m.jnt_range[jnts, 0], m.jnt_range[jnts, 1]


def random_state(world: World, r: ArmResolver, rng: np.random.Generator, kind: str
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Physics qpos (every limited joint in range, so mink's problem is feasible) and setpoints with the
    arm's joints placed by ``kind``: uniform, some at or just inside a limit, or near a singular posture."""
    adr, lo, hi = limited_box(world)
    qpos = world.data.qpos.copy()
    qpos[adr] = np.clip(qpos[adr], lo, hi)
    setpoints = world.q()
    lower, upper = world.lower[r.index], world.upper[r.index]
    q = rng.uniform(lower, upper)
    if kind == "limit":
        at = rng.random(len(q)) < 0.4
        side = rng.random(len(q)) < 0.5
        inset = np.where(rng.random(len(q)) < 0.5, 0.0, rng.uniform(0.0, 1e-3, len(q)))
        q = np.where(at, np.where(side, lower + inset, upper - inset), q)
    elif kind == "singular":
        # Straight elbow, and a wrist joint at zero (rolls aligned), each only approximately.
        names = [world.joints[i].name for i in r.index]
        for i, name in enumerate(names):
            if name.endswith(("elbow_pitch", "wrist_pitch", "wrist_yaw")) and rng.random() < 0.7:
                q[i] = np.clip(rng.normal(0.0, 0.02), lower[i], upper[i])
    setpoints[r.index] = q
    return qpos, setpoints


@pytest.mark.parametrize("arm", ARMS)
def test_the_arm_dof_solve_equals_mink_solve_ik_on_random_configurations(loop: SimLoop, arm: str) -> None:
    world = loop.world
    r = loop.rate_modes.resolvers[arm]
    rng = np.random.default_rng(ARMS.index(arm))
    dt = loop.primitive_periods[arm]
    counts = {"box active": 0, "singular": 0}
    for i in range(240):
        kind = ("uniform", "limit", "singular")[i % 3]
        qpos, entry = random_state(world, r, rng, kind)
        r.enter(point_site(arm), qpos, entry)
        ref = MinkProblem(r)
        ref.update(qpos, entry)
        ref.posture.set_target_from_configuration(ref.configuration)
        # Solve from near the entry posture (so the posture task pulls), toward a target up to far off.
        setpoints = entry.copy()
        if kind != "limit":
            setpoints[r.index] = np.clip(entry[r.index] + rng.normal(0.0, 0.05, len(r.index)),
                                         world.lower[r.index], world.upper[r.index])
        r.load(qpos, setpoints)
        ref.update(qpos, setpoints)
        r_now, p_now = r.point_pose_world()
        scale = 10.0 ** rng.uniform(-4.0, -0.7)
        r_target = rotation(rng, scale * 3.0) @ r_now
        p_target = p_now + rng.normal(0.0, scale, 3)
        ref.set_target(r_target, p_target)

        vel, sigma_min, damping = r.solve(r_target, p_target, dt)
        sigma_ref = ref.sigma_min()
        assert sigma_min == pytest.approx(sigma_ref, rel=1e-6, abs=1e-8)
        assert damping == pytest.approx(ref.damping(sigma_ref), rel=1e-6, abs=1e-12)
        expected = ref.solve(dt, damping)
        assert vel is not None
        err = float(np.max(np.abs(vel - expected))) / max(1.0, float(np.max(np.abs(expected))))
        assert err < TOL, (kind, vel, expected)

        x = expected * dt
        q = setpoints[r.index]
        lo = LIMIT_GAIN * (world.lower[r.index] - q)
        hi = LIMIT_GAIN * (world.upper[r.index] - q)
        counts["box active"] += bool(np.any(np.minimum(np.abs(x - lo), np.abs(x - hi)) < 1e-9))
        counts["singular"] += sigma_ref < r.singular_sigma
    # The samples reach both the box-constrained solve and the variable damping, not just the easy case.
    assert counts["box active"] >= 30, counts
    assert counts["singular"] >= 20, counts


@pytest.mark.parametrize("arm", ARMS)
def test_a_flight_steps_as_it_did_through_mink(loop: SimLoop, arm: str) -> None:
    """Same inputs to the resolver and to the mink-based step it replaced, fed the same setpoints each
    period: the same rates, scaling, sigma and commanded pose, through saturation and into joint limits."""
    world, rm = loop.world, loop.rate_modes
    r = rm.resolvers[arm]
    rng = np.random.default_rng(10 + ARMS.index(arm))
    period = loop.primitive_periods[arm]
    cfg = rm.rms if arm == "rms" else rm.fts
    rates = (cfg.max_linear, cfg.max_angular)
    accel = (rates[0] / 0.5, rates[1] / 0.5)
    lead = (max(2.0 * rates[0] * period, 0.002), max(2.0 * rates[1] * period, math.radians(0.2)))
    rate_limit = rm.servos.rate_limit[r.index]
    lower, upper = world.lower[r.index], world.upper[r.index]
    # From a posture with some joints at or just inside a limit, so the box binds from the start.
    qpos, setpoints = random_state(world, r, rng, "limit")
    r.enter(point_site(arm), qpos, setpoints)
    ref = MinkResolver(r, qpos, setpoints)
    saturated = limited = 0
    for k in range(300):
        if k % 30 == 0:  # a new full-deflection command now and then: accelerations and saturation
            v, w = rng.normal(size=3), rng.normal(size=3)
            twist = np.concatenate([v / np.linalg.norm(v) * rates[0], w / np.linalg.norm(w) * rates[1]])
        got = r.step(qpos, setpoints, twist, period, rates, accel, rate_limit, lead)
        want = ref.step(qpos, setpoints, twist, period, rates, accel, rate_limit, lead)
        assert got.ok and want.ok
        np.testing.assert_allclose(got.qdot, want.qdot, rtol=0.0, atol=TOL)
        assert got.scaled == pytest.approx(want.scaled, rel=1e-6)
        assert got.sigma_min == pytest.approx(want.sigma_min, rel=1e-6, abs=1e-8)
        np.testing.assert_allclose(r.twist_world, ref.twist_world, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(r.pose_in_base[0], ref.pose_in_base[0], rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(r.pose_in_base[1], ref.pose_in_base[1], rtol=0.0, atol=1e-9)
        saturated += got.scaled > 1.0
        new = np.clip(setpoints[r.index] + got.qdot * period, lower, upper)
        limited += bool(np.any(np.minimum(new - lower, upper - new) < 1e-3))
        setpoints[r.index] = new
    assert saturated > 0, "the flight never saturated a joint rate"
    assert limited > 0, "the flight never came to a joint limit"


@pytest.mark.parametrize("excess", [0.5e-6, 2e-6, 1e-4])
def test_a_frozen_joint_past_its_limit_fails_the_solve_as_in_mink(loop: SimLoop, excess: float) -> None:
    """mink's problem is infeasible once a frozen joint is past its limit beyond DAQP's tolerance (its limit
    rows contradict the freeze): the passive gripper follower of the other arm, a hair past its stop."""
    world = loop.world
    r = loop.rate_modes.resolvers["fts_left"]
    follower = world.model.joint("fts_right_gripper_follower")
    qpos, setpoints = random_state(world, r, np.random.default_rng(5), "uniform")
    r.enter("fts_left_tool", qpos, setpoints)
    r_now, p_now = r.point_pose_world()
    r_target, p_target = rotation(np.random.default_rng(6), 0.02) @ r_now, p_now + np.array([0.01, -0.005, 0.0])
    past = qpos.copy()
    past[follower.qposadr[0]] = follower.range[1] + excess
    ref = MinkProblem(r)
    ref.update(qpos, setpoints)
    ref.posture.set_target_from_configuration(ref.configuration)
    ref.update(past, setpoints)
    ref.set_target(r_target, p_target)
    r.load(past, setpoints)
    vel, _, damping = r.solve(r_target, p_target, 0.025)
    feasible = excess * LIMIT_GAIN < 1e-6
    if feasible:
        assert vel is not None
        np.testing.assert_allclose(vel, ref.solve(0.025, damping), rtol=0.0, atol=TOL)
    else:
        assert vel is None
        with pytest.raises(mink.NoSolutionFound):
            ref.solve(0.025, damping)
    out = r.step(past, setpoints, np.zeros(6), 0.025, (0.1, 0.1), (1.0, 1.0),
                 loop.rate_modes.servos.rate_limit[r.index], (0.01, 0.01))
    assert out.ok == feasible and (feasible or not np.any(out.qdot))


def test_a_non_finite_state_holds_the_arm_instead_of_raising(loop: SimLoop) -> None:
    r = loop.rate_modes.resolvers["fts_right"]
    qpos, setpoints = loop.world.data.qpos.copy(), loop.world.q()
    r.enter("fts_right_tool", qpos, setpoints)
    setpoints[r.index[3]] = math.nan
    out = r.step(qpos, setpoints, np.zeros(6), 0.025, (0.1, 0.1), (1.0, 1.0),
                 loop.rate_modes.servos.rate_limit[r.index], (0.01, 0.01))
    assert not out.ok and not np.any(out.qdot)


@pytest.mark.skipif(cartesian._lie is None, reason="mink without its C Lie-group ops")
def test_the_python_fallback_of_the_frame_task_pieces_equals_minks_c_ops() -> None:
    rng = np.random.default_rng(8)
    for _ in range(50):
        xmat = np.ascontiguousarray(rotation(rng, rng.uniform(0.0, 3.0))).reshape(9)
        xpos = rng.normal(size=3)
        frame = cartesian._frame_wxyz_xyz(xmat, xpos)
        np.testing.assert_allclose(cartesian._py_frame_wxyz_xyz(xmat, xpos), frame, atol=1e-12)
        target = cartesian._frame_wxyz_xyz(np.ascontiguousarray(rotation(rng, 0.3).reshape(3, 3) @ xmat.reshape(3, 3))
                                           .reshape(9), xpos + rng.normal(size=3) * 0.1)
        for got, want in zip(cartesian._py_rminus_and_jlog(target, frame), cartesian._rminus_and_jlog(target, frame),
                             strict=True):
            np.testing.assert_allclose(got, want, atol=1e-10)
        np.testing.assert_allclose(cartesian._py_rotation_adjoint(xmat), cartesian._rotation_adjoint(xmat), atol=1e-12)
