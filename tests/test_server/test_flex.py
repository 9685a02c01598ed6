"""The flexible RMS (issue 15 items 1 and 5): boom modes over the workspace (seed SS-05), the FTS lowering them,
a rate step that leaves the tip ringing, and the contract and IK untouched by the flex coordinates."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim import SimLoop
from server.sim import resonance as rs
from server.sim.world import World

# The grid of the seed's Fig. 5 (SS-05): shoulder pitch x elbow pitch at shoulder yaw 0.
SHOULDER = np.radians([10.0, 45.0, 80.0, 120.0])
ELBOW = np.radians([-150.0, -105.0, -60.0, -20.0])


@pytest.fixture(scope="module")
def unloaded() -> rs.ModeTable:
    return rs.mode_table(SHOULDER, ELBOW, "none")


@pytest.fixture(scope="module")
def loaded() -> rs.ModeTable:
    return rs.mode_table(SHOULDER, ELBOW, "fts")


@pytest.fixture(scope="module")
def flex_world() -> World:
    return World(flex=True)


@pytest.fixture
def loop(flex_world: World) -> SimLoop:
    flex_world.reset()
    return SimLoop(flex_world)


def test_the_unloaded_first_mode_varies_about_2x_over_the_grid(unloaded: rs.ModeTable) -> None:
    assert np.all(np.isfinite(unloaded.freq_hz)), "every grid point has a lightly damped RMS mode"
    assert 1.7 <= unloaded.spread <= 2.3, f"spread {unloaded.spread:.2f} (SS-05: about 2)"
    assert 0.4 <= float(unloaded.freq_hz.min()) and float(unloaded.freq_hz.max()) <= 1.0
    # Folding the elbow stiffens the arm: the straightest column is the lowest, the most folded the highest.
    assert np.all(unloaded.freq_hz[:, -1] < unloaded.freq_hz[:, 0])


def test_the_fts_on_the_end_lowers_the_first_mode_everywhere(unloaded: rs.ModeTable, loaded: rs.ModeTable) -> None:
    assert np.all(np.isfinite(loaded.freq_hz))
    assert np.all(loaded.freq_hz < 0.8 * unloaded.freq_hz)


def test_the_booms_alone_are_lightly_damped() -> None:
    model = rs.payload_model("none")
    data = mujoco.MjData(model)
    for q in ((0.0, SHOULDER[1], ELBOW[-1], 0.0, 0.0, 0.0), (0.0, SHOULDER[2], ELBOW[0], 0.0, 0.0, 0.0)):
        braked = rs.first_modes(model, data, q, n=1, braked=True)[0]
        assert 0.005 <= braked.zeta <= 0.05, braked
        held = rs.first_modes(model, data, q, n=1)[0]
        # The servos' damping adds to the booms' own (spar_srms/README.md, "Boom flexibility").
        assert held.zeta > braked.zeta and held.freq_hz == pytest.approx(braked.freq_hz, rel=0.1)


def test_first_modes_leaves_the_world_alone(flex_world: World) -> None:
    flex_world.reset()
    before = flex_world.data.qpos.copy(), flex_world.data.ctrl.copy()
    found = rs.first_modes(flex_world.model, flex_world.data, {"rms_elbow_pitch": -1.0}, n=2)
    assert len(found) == 2 and 0.05 < found[0].freq_hz < found[1].freq_hz
    np.testing.assert_array_equal(flex_world.data.qpos, before[0])
    np.testing.assert_array_equal(flex_world.data.ctrl, before[1])
    with pytest.raises(ValueError, match="q_rms"):
        rs.first_modes(flex_world.model, flex_world.data, (0.0, 1.0))
    with pytest.raises(ValueError, match="fts_left_elbow_pitch"):
        rs.first_modes(flex_world.model, flex_world.data, {"fts_left_elbow_pitch": 0.0})
    with pytest.raises(ValueError, match="payload"):
        rs.payload_model("oru")  # type: ignore[arg-type]


def _tip_deflection(world: World, rigid: mujoco.MjData) -> np.ndarray:
    """Physics tip minus the tip the joint angles give with every flex hinge straight."""
    m, d = world.model, world.data
    rigid.qpos[:] = d.qpos
    rigid.qpos[world.flex_qpos_adr] = 0.0
    mujoco.mj_kinematics(m, rigid)
    site = m.site(rs.TIP_SITE).id
    return d.site_xpos[site] - rigid.site_xpos[site]


def test_a_joint_rate_step_leaves_the_tip_ringing(loop: SimLoop) -> None:
    w = loop.world
    rigid = mujoco.MjData(w.model)
    joint = "rms_shoulder_pitch"  # swings the arm in its plane: the first bending modes
    rate = float(loop.servos.rate_limit[w.joint_index[joint]])
    loop.set_mode("rms", "single_joint")
    for _ in range(200):  # 4 s at the rate limit
        loop.hand_input("rms_joint", [rate], joint=joint)
        loop.tick(0.02)
    deflection, accel = [], []
    for _ in range(500):  # stopped: 10 s
        loop.hand_input("rms_joint", [0.0], joint=joint)
        loop.tick(0.02)
        deflection.append(_tip_deflection(w, rigid))
        accel.append(np.linalg.norm(w.data.sensor(rs.TIP_ACCEL_SENSOR).data))
    assert loop.servos.setpoint_rate[w.joint_index[joint]] == 0.0, "the joint has been told to stop"
    after = np.array(deflection)[100:]  # from 2 s after the stop: the setpoint has stopped ramping down
    # Along the direction it swings in, the deflection keeps changing sign: ringing, not a lag closing.
    axis = np.linalg.svd(after - after.mean(axis=0))[2][0]
    swing = after @ axis
    crossings = int(np.count_nonzero(np.diff(np.sign(swing - swing.mean())) != 0))
    assert crossings >= 4, f"{crossings} sign changes in 8 s"
    assert float(np.max(np.linalg.norm(after, axis=1))) > 0.005, "rings by more than 5 mm"
    assert max(accel[100:]) > 1e-3, "the tip accelerometer feels it"


def test_the_contract_and_the_ik_ignore_the_flex_coordinates(flex_world: World) -> None:
    rigid = World(flex=False)
    assert [j.name for j in flex_world.joints] == [j.name for j in rigid.joints]
    assert len(flex_world.flex_joints) == 13 and rigid.flex_joints == ()
    assert flex_world.model.nv == rigid.model.nv + 13
    flex_world.reset()
    loop = SimLoop(flex_world)
    assert list(loop.snapshot().joint_names) == [j.name for j in rigid.joints]
    # Actuated joints are no longer one run of qpos (the flex hinges sit between them): q() gathers.
    np.testing.assert_array_equal(flex_world.q(), flex_world.data.qpos[flex_world.qpos_adr])
    # The RMS resolver solves on the six RMS DOF, with its own booms straight.
    resolver = loop.rate_modes.resolvers["rms"]
    np.testing.assert_array_equal(resolver.dofs, flex_world.dof_adr[loop.rate_modes.rms_index])
    qpos = flex_world.data.qpos.copy()
    resolver.load(qpos, loop.servos.setpoint)
    straight = resolver.site_pose_world(rs.TIP_SITE)[1]
    qpos[flex_world.flex_qpos_adr] = 0.01
    resolver.load(qpos, loop.servos.setpoint)
    np.testing.assert_allclose(resolver.site_pose_world(rs.TIP_SITE)[1], straight, atol=1e-12)
    # The FTS resolvers keep the RMS's flex: it is where their base really is.
    fts = loop.rate_modes.resolvers["fts_left"]
    fts.load(flex_world.data.qpos, loop.servos.setpoint)
    base = fts.base_pose_world()[1]
    fts.load(qpos, loop.servos.setpoint)
    assert np.linalg.norm(fts.base_pose_world()[1] - base) > 0.05


def test_the_flexible_scene_steps_stably_under_random_setpoints(flex_world: World) -> None:
    m = flex_world.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    rng = np.random.default_rng(7)
    lower, upper = m.actuator_ctrlrange.T
    for step in range(1500):
        if step % 50 == 0:
            d.ctrl[:] = rng.uniform(lower, upper)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and not any(d.warning[i].number for i in range(len(d.warning)))
    assert float(np.max(np.abs(d.qpos[flex_world.flex_qpos_adr]))) < math.radians(5.0), "small deflections"
