"""Every scene compiles, resets to "home", and steps stably under bounded random servo setpoints; the
composed scene has the names, sizes, frames and home pose the rest of the project relies on.

Menagerie-style (mujoco_menagerie/test/model_test.py): one parametrized smoke test per scene, failing on
any MuJoCo warning or non-finite state, plus targeted checks of the composed scene.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import robots

STEPS = 500  # 1 s at the 2 ms timestep
CTRL_PERIOD_STEPS = 50  # a new random setpoint every 0.1 s


def _bay_and_rms_only() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(robots.scene_path()))


def _bay_alone() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(robots.robot_dir("orbiter_payload_bay") / "payload_bay.xml"))


SCENES = {
    "spar_srms/scene.xml": lambda: robots.load_model("spar_srms"),
    "nasa_fts/scene.xml": lambda: robots.load_model("nasa_fts"),
    "orbiter_payload_bay/scene.xml (MJCF only: bay + RMS)": _bay_and_rms_only,
    "orbiter_payload_bay/payload_bay.xml (bay alone)": _bay_alone,
    "composed (robots.load_scene_model)": robots.load_scene_model,
}

RMS_JOINTS = ["rms_shoulder_yaw", "rms_shoulder_pitch", "rms_elbow_pitch", "rms_wrist_pitch", "rms_wrist_yaw",
              "rms_wrist_roll"]
FTS_ARM_JOINTS = [f"fts_{side}_{j}" for side in ("left", "right") for j in (
    "shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch", "forearm_roll", "wrist_pitch",
    "wrist_yaw")]
FTS_OTHER_JOINTS = ["fts_left_gripper", "fts_right_gripper", "fts_head_pan", "fts_head_tilt"]
CAMERAS = ["bay_fwd_port", "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd", "rms_elbow", "rms_wrist",
           "fts_head", "fts_left_wrist", "fts_right_wrist", "fts_aux"]
LIGHTS = ["sun", "bay_flood_fwd_port", "bay_flood_fwd_stbd", "bay_flood_mid_port", "bay_flood_mid_stbd",
          "bay_flood_aft_port", "bay_flood_aft_stbd", "fts_worklight_left", "fts_worklight_right"]


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, obj, name)


def _reset_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    key = _id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(model, data, key)
    else:
        mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {mujoco.mjtWarning(i).name: int(data.warning[i].number) for i in range(len(data.warning))
            if data.warning[i].number}


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return robots.load_scene_model()


@pytest.mark.parametrize("name", list(SCENES))
def test_scene_steps_stably_under_random_setpoints(name: str) -> None:
    model = SCENES[name]()
    data = mujoco.MjData(model)
    if "payload_bay.xml" not in name:
        assert _id(model, mujoco.mjtObj.mjOBJ_KEY, "home") >= 0, "every scene needs a 'home' keyframe"
    _reset_home(model, data)
    assert not _warnings(data)
    rng = np.random.default_rng(12345)
    lower, upper = model.actuator_ctrlrange.T
    assert np.all(model.actuator_ctrllimited == 1)
    for step in range(STEPS):
        if step % CTRL_PERIOD_STEPS == 0 and model.nu:
            data.ctrl[:] = rng.uniform(lower, upper)
        mujoco.mj_step(model, data)
    assert not _warnings(data), _warnings(data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_composed_scene_has_every_name(scene: mujoco.MjModel) -> None:
    for joint in RMS_JOINTS + FTS_ARM_JOINTS + FTS_OTHER_JOINTS:
        assert _id(scene, mujoco.mjtObj.mjOBJ_JOINT, joint) >= 0, joint
        assert _id(scene, mujoco.mjtObj.mjOBJ_ACTUATOR, joint) >= 0, f"actuator {joint}"
    for follower in ("fts_left_gripper_follower", "fts_right_gripper_follower"):
        assert _id(scene, mujoco.mjtObj.mjOBJ_JOINT, follower) >= 0
        assert _id(scene, mujoco.mjtObj.mjOBJ_ACTUATOR, follower) < 0, "followers are not actuated"
    assert scene.nu == len(RMS_JOINTS + FTS_ARM_JOINTS + FTS_OTHER_JOINTS)
    assert sorted(scene.camera(i).name for i in range(scene.ncam)) == sorted(CAMERAS)
    assert sorted(scene.light(i).name for i in range(scene.nlight)) == sorted(LIGHTS)
    for light in LIGHTS:
        lid = _id(scene, mujoco.mjtObj.mjOBJ_LIGHT, light)
        assert not scene.light_castshadow[lid]
        assert scene.light_type[lid] == (mujoco.mjtLightType.mjLIGHT_DIRECTIONAL if light == "sun"
                                         else mujoco.mjtLightType.mjLIGHT_SPOT)
    for site in ("rms_end_effector", "fts_left_tool", "fts_right_tool", "fts_body", "receptacle_target",
                 "stow_target"):
        assert _id(scene, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, site
    for body in ("rms_ee_attach", "fts_base", "oru", "oru_spare", "stow_slot", "receptacle", "worksite"):
        assert _id(scene, mujoco.mjtObj.mjOBJ_BODY, body) >= 0, body
    for geom in ("oru_handle", "oru_spare_handle"):
        assert _id(scene, mujoco.mjtObj.mjOBJ_GEOM, geom) >= 0, geom


@pytest.mark.parametrize("name", list(SCENES))
def test_at_most_eight_active_lights(name: str) -> None:
    """MuJoCo's OpenGL renderer ignores active lights past the 8th (the headlight counts)."""
    model = SCENES[name]()
    active = int(model.light_active.sum()) + int(model.vis.headlight.active)
    assert active <= 8, f"{active} active lights: the last ones would not render"


def test_composed_scene_options(scene: mujoco.MjModel) -> None:
    np.testing.assert_array_equal(scene.opt.gravity, [0.0, 0.0, 0.0])
    assert scene.opt.timestep == pytest.approx(0.002)
    assert scene.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # The contact budget: collision geoms only (region geoms never collide; the visuals, contype and conaffinity 0,
    # have their own budget, tests/test_robots/test_visual_physics.py).
    assert sum(bool(scene.geom_contype[g] or scene.geom_conaffinity[g]) for g in range(scene.ngeom)) < 60
    primitives = {int(t) for t in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                   mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
                                   mujoco.mjtGeom.mjGEOM_ELLIPSOID)}
    assert {int(t) for t in scene.geom_type} <= primitives, "primitives only"


def test_rms_is_15_2_m_long_when_straight(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)
    for joint in RMS_JOINTS:
        data.qpos[scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, joint)]] = 0.0
    mujoco.mj_kinematics(scene, data)
    tip = data.site("rms_end_effector").xpos
    for joint in ("rms_shoulder_yaw", "rms_shoulder_pitch"):
        shoulder = data.xanchor[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, joint)]
        assert np.linalg.norm(tip - shoulder) == pytest.approx(15.2, abs=0.1)  # 50 ft: TR-02
    np.testing.assert_allclose(data.xanchor[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, "rms_shoulder_yaw")],
                               [-0.7, 2.2, 0.3], atol=1e-9)
    # Stowed straight aft, end-effector axis (site z) along -x.
    np.testing.assert_allclose(data.site("rms_end_effector").xmat.reshape(3, 3)[:, 2], [-1.0, 0.0, 0.0],
                               atol=1e-9)
    assert scene.body_subtreemass[_id(scene, mujoco.mjtObj.mjOBJ_BODY, "rms_shoulder_yaw_link")] == \
        pytest.approx(410.0 + 450.0)  # RMS 410 kg (public) + FTS 450 kg (assumption)


def test_rms_joint_senses(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)
    for joint in RMS_JOINTS:
        data.qpos[scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, joint)]] = 0.0
    mujoco.mj_kinematics(scene, data)
    stowed = data.site("rms_end_effector").xpos.copy()
    pitch = scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, "rms_shoulder_pitch")]
    data.qpos[pitch] = 0.3
    mujoco.mj_kinematics(scene, data)
    assert data.site("rms_end_effector").xpos[2] > stowed[2] + 3.0, "positive shoulder pitch lifts the arm"
    elbow_range = scene.jnt_range[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, "rms_elbow_pitch")]
    assert elbow_range[0] < -2.5 and elbow_range[1] < 0.1, "elbow up is negative"


def test_bay_is_18_3_by_4_6_m(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    mujoco.mj_kinematics(scene, data)
    corner = {n: data.site(f"bay_{n}_corner").xpos for n in ("fwd_port", "fwd_stbd", "aft_port", "aft_stbd")}
    assert np.linalg.norm(corner["fwd_port"] - corner["aft_port"]) == pytest.approx(18.3, abs=0.1)
    assert np.linalg.norm(corner["fwd_stbd"] - corner["aft_stbd"]) == pytest.approx(18.3, abs=0.1)
    assert np.linalg.norm(corner["fwd_port"] - corner["fwd_stbd"]) == pytest.approx(4.6, abs=0.1)
    assert np.linalg.norm(corner["aft_port"] - corner["aft_stbd"]) == pytest.approx(4.6, abs=0.1)
    np.testing.assert_allclose(corner["fwd_port"], [0.0, 2.3, 0.0])  # the world-frame convention


def test_fts_moves_with_the_rms(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)
    mujoco.mj_kinematics(scene, data)
    before = data.site("fts_body").xpos.copy()
    np.testing.assert_allclose(data.body("fts_base").xpos, data.body("rms_ee_attach").xpos, atol=1e-12)
    np.testing.assert_allclose(data.body("fts_base").xmat, data.body("rms_ee_attach").xmat, atol=1e-12)
    data.qpos[scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, "rms_shoulder_yaw")]] += 0.1
    mujoco.mj_kinematics(scene, data)
    assert np.linalg.norm(data.site("fts_body").xpos - before) > 0.5


def test_cameras_ride_on_their_links(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)  # mj_forward: cameras posed
    before = {c: data.cam(c).xmat.copy() for c in ("fts_head", "fts_left_wrist", "rms_wrist", "bay_aft_port")}
    for joint in ("fts_head_pan", "fts_left_wrist_yaw", "rms_wrist_roll"):
        data.qpos[scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, joint)]] += 0.3
    mujoco.mj_kinematics(scene, data)
    mujoco.mj_comPos(scene, data)
    mujoco.mj_camlight(scene, data)  # camera poses are not part of mj_kinematics
    for cam in ("fts_head", "fts_left_wrist", "rms_wrist"):
        assert not np.allclose(data.cam(cam).xmat, before[cam]), f"{cam} does not follow its joint"
    np.testing.assert_allclose(data.cam("bay_aft_port").xmat, before["bay_aft_port"])
    # fts_head looks along head +x (a MuJoCo camera looks down its -z).
    head = data.body("fts_head_link").xmat.reshape(3, 3)
    np.testing.assert_allclose(-data.cam("fts_head").xmat.reshape(3, 3)[:, 2], head[:, 0], atol=1e-9)


def test_home_pose(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)
    key = _id(scene, mujoco.mjtObj.mjOBJ_KEY, "home")
    # Servo setpoints equal the home joint positions, so "home" is an equilibrium.
    for a in range(scene.nu):
        joint = scene.actuator_trnid[a, 0]
        assert scene.key_ctrl[key, a] == pytest.approx(data.qpos[scene.jnt_qposadr[joint]])
    # ORUs exactly on their targets.
    for body, site in (("oru", "receptacle_target"), ("oru_spare", "stow_target")):
        np.testing.assert_allclose(data.body(body).xpos, data.site(site).xpos, atol=1e-9)
        np.testing.assert_allclose(data.body(body).xmat, data.site(site).xmat, atol=1e-9)
    # FTS above the worksite, facing aft, tools well above the ORU handles.
    panel_top = data.body("worksite").xpos[2]
    assert data.site("fts_body").xpos[2] > panel_top + 0.8
    assert data.site("fts_body").xmat.reshape(3, 3)[0, 0] == pytest.approx(-1.0, abs=1e-6)  # FTS x = world -x
    for tool in ("fts_left_tool", "fts_right_tool"):
        pos = data.site(tool).xpos
        assert abs(pos[0] - data.body("worksite").xpos[0]) < 0.6
        assert pos[2] > data.geom("oru_handle").xpos[2] + 0.3
    # Nothing touches anything at home; every robot geom keeps clear of the structure.
    assert data.ncon == 0
    fromto = np.zeros(6)
    structure = [g for g in range(scene.ngeom) if scene.geom_contype[g] == 1]
    for g in range(scene.ngeom):
        name = scene.geom(g).name
        if scene.geom_group[g] != 3 or not name.startswith(("rms_", "fts_")):
            continue
        clearance = min(mujoco.mj_geomDistance(scene, data, g, s, 5.0, fromto) for s in structure)
        assert clearance > (0.5 if name.startswith("rms_") else 0.3), name


def test_orus_stay_put_at_home(scene: mujoco.MjModel) -> None:
    data = mujoco.MjData(scene)
    _reset_home(scene, data)
    oru_geoms = {g for g in range(scene.ngeom) if scene.geom(g).name.startswith("oru")}
    for c in data.contact[: data.ncon]:
        if c.geom1 in oru_geoms or c.geom2 in oru_geoms:
            assert c.dist > -1e-3, "an ORU starts interpenetrating"
    start = {b: data.body(b).xpos.copy() for b in ("oru", "oru_spare")}
    for _ in range(STEPS):
        mujoco.mj_step(scene, data)
    for body, pos in start.items():
        assert np.linalg.norm(data.body(body).xpos - pos) < 1e-3, body
    assert not _warnings(data)


# Step sizes the servos must track without overshoot: RMS 1 deg (the servo saturates above ~1.5 mrad, so
# this is a saturated step; the primitive level's rate limits keep real commands smaller), FTS 10 deg,
# grippers 2 cm.
def _step_response(model: mujoco.MjModel, actuator: int, delta: float, seconds: float) -> tuple[float, float]:
    data = mujoco.MjData(model)
    _reset_home(model, data)
    qadr = model.jnt_qposadr[model.actuator_trnid[actuator, 0]]
    start = data.qpos[qadr]
    if start + delta > model.actuator_ctrlrange[actuator, 1]:
        delta = -delta
    target = start + delta
    data.ctrl[actuator] = target
    worst = 0.0
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
        worst = max(worst, (data.qpos[qadr] - target) * np.sign(delta))
    return worst / abs(delta), abs(data.qpos[qadr] - target) / abs(delta)


def test_servos_track_steps_without_overshoot() -> None:
    from server.sim.world import BRAKE_SOLIMP, BRAKE_SOLREF

    # On the RMS's brakes, as the sim sets them (server/sim/servo.py): with its rate servos idle and nothing
    # holding it, the flexible RMS swings under an FTS arm's step and the upper-arm roll, the softest FTS
    # servo, had 3 % of its step left at 1.5 s.
    scene = robots.load_scene_model()
    for joint in robots.load_control("spar_srms")["joints"]:
        dof = scene.jnt_dofadr[scene.joint(joint["name"]).id]
        scene.dof_frictionloss[dof] = joint["brake_torque"]
        scene.dof_solref[dof] = BRAKE_SOLREF
        scene.dof_solimp[dof, :3] = BRAKE_SOLIMP
    for a in range(scene.nu):
        name = scene.actuator(a).name
        if name.startswith("rms_"):
            continue  # rate servos: their ctrl is a rate; the hold loop's step is the next test's
        if name.endswith("gripper"):
            delta, seconds = 0.02, 0.5
        else:
            delta, seconds = np.radians(10.0), 1.5
        overshoot, final_error = _step_response(scene, a, delta, seconds)
        assert overshoot < 0.05, f"{name} overshoots {overshoot:.1%}"
        assert final_error < 0.02, f"{name} has not settled: {final_error:.1%} of the step left"


def test_rms_hold_loop_settles_a_step_without_overshoot() -> None:
    """The RMS's rate servos under the sim's position-hold loop (server/sim/servo.py): a 1 deg step of a held
    setpoint closes at the hold gain kp/kv (1/s at the shoulder) without overshoot, each joint in turn."""
    from server.sim.servo import Servos
    from server.sim.world import World

    world = World(flex=False)
    servos = Servos(world)
    period = world.controls["spar_srms"].primitive_period_s
    steps = int(round(period / world.dt))
    for i, joint in enumerate(world.joints):
        if joint.group != "rms":
            continue
        world.reset()
        servos.hold(world.q())
        start = world.q()[i]
        delta = np.radians(1.0) * (1.0 if start + np.radians(1.0) < joint.upper else -1.0)
        servos.target[i] = servos.setpoint[i] = start + delta
        worst = 0.0
        for _ in range(int(8.0 / period)):
            servos.primitive("rms", period)
            mujoco.mj_step(world.model, world.data, nstep=steps)
            worst = max(worst, (world.q()[i] - start - delta) * np.sign(delta))
        left = abs(world.q()[i] - start - delta) / abs(delta)
        assert worst / abs(delta) < 0.02, f"{joint.name} overshoots {worst / abs(delta):.1%}"
        assert left < 0.02, f"{joint.name} has not settled: {left:.1%} of the step left"
