"""The RMS booms' flex joints: control.toml [flex] is what the model gets, the split booms keep the rigid
booms' mass and inertia, and ``enabled = false`` welds them back into the rigid arm."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest

import robots

RIGID_ABOUT_JOINT = {  # kg m^2 about the boom's own joint axis (y), the rigid booms' README values
    ("rms_upper_arm", "rms_upper_arm_2", "rms_upper_arm_3"): 445.0 + 130.0 * 3.2 ** 2,
    ("rms_lower_arm", "rms_lower_arm_2", "rms_lower_arm_3"): 590.0 + 140.0 * 3.55 ** 2,
    ("rms_wrist_roll_link", "rms_end_effector_link"): 2.5 + 50.0 * 0.6 ** 2,
}


@pytest.fixture(scope="module")
def flexible() -> mujoco.MjModel:
    return robots.load_scene_model(flex=True)


def _rms_passive_joints(model: mujoco.MjModel) -> set[str]:
    actuated = {int(model.actuator_trnid[a, 0]) for a in range(model.nu)}
    return {model.joint(j).name for j in range(model.njnt) if model.joint(j).name.startswith("rms_")
            and j not in actuated}


def test_every_passive_rms_joint_gets_its_control_toml_stiffness_and_damping(flexible: mujoco.MjModel) -> None:
    table = robots.flex_joints("spar_srms")
    assert _rms_passive_joints(flexible) == set(table)
    assert len(table) == 13  # 5 per long boom (SS-04: 2 bending planes x 2, torsion) and 3 at the end effector
    for model in (flexible, robots.load_model("spar_srms", flex=True)):
        for name, (stiffness, damping) in table.items():
            j = model.joint(name)
            assert model.jnt_stiffness[j.id] == stiffness and model.dof_damping[j.dofadr[0]] == damping
            assert not model.jnt_limited[j.id] and model.dof_armature[j.dofadr[0]] == 0.0


def test_the_split_booms_keep_the_rigid_booms_mass_and_inertia(flexible: mujoco.MjModel) -> None:
    data = mujoco.MjData(flexible)
    mujoco.mj_kinematics(flexible, data)  # qpos0: every body aligned with the world
    assert flexible.body_subtreemass[flexible.body("rms_shoulder_yaw_link").id] == pytest.approx(410.0 + 450.0)
    for bodies, rigid in RIGID_ABOUT_JOINT.items():
        ids = [flexible.body(b).id for b in bodies]
        pivot = data.xpos[ids[0]]
        about = sum(flexible.body_inertia[i][1] + flexible.body_mass[i] * np.sum((data.xipos[i] - pivot)[[0, 2]] ** 2)
                    for i in ids)
        assert about == pytest.approx(rigid, rel=0.01), bodies


def test_disabled_flex_welds_the_booms_into_the_rigid_arm(flexible: mujoco.MjModel) -> None:
    rigid = robots.load_scene_model(flex=False)
    assert not _rms_passive_joints(rigid)
    assert rigid.nv == flexible.nv - 13 and rigid.nbody == flexible.nbody
    # The same arm at home: the keyframes lose exactly the flex entries.
    for model in (rigid, flexible):
        data = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        mujoco.mj_kinematics(model, data)
        model_tip = data.site("rms_end_effector").xpos.copy()
        if model is rigid:
            rigid_tip = model_tip
    np.testing.assert_allclose(model_tip, rigid_tip, atol=1e-9)


def test_the_tip_accelerometer_is_on_the_end_effector(flexible: mujoco.MjModel) -> None:
    sensor = flexible.sensor("rms_tip_accel")
    assert sensor.type[0] == mujoco.mjtSensor.mjSENS_ACCELEROMETER
    site = flexible.site("rms_tip_accel")
    assert sensor.objid[0] == site.id
    data = mujoco.MjData(flexible)
    mujoco.mj_kinematics(flexible, data)
    np.testing.assert_allclose(data.site("rms_tip_accel").xpos, data.site("rms_end_effector").xpos, atol=1e-12)


@pytest.mark.parametrize(("table", "match"), [
    ({"upper": {"joints": ["rms_upper_flex1_bend_y"], "damping": 1.0}}, r"\[flex.upper\]: missing 'stiffness'"),
    ({"upper": {"joints": ["rms_upper_flex1_bend_y"], "stiffness": 0.0, "damping": 1.0}}, "stiffness must be"),
    ({"upper": {"joints": ["rms_upper_flex1_bend_y"], "stiffness": 1.0, "damping": -1.0}}, "damping must not"),
    ({"a": {"joints": ["j"], "stiffness": 1.0, "damping": 0.0},
      "b": {"joints": ["j"], "stiffness": 1.0, "damping": 0.0}}, "already in another"),
    ({"enabled": "yes"}, "enabled: expected true or false"),
])
def test_a_bad_flex_table_is_a_clear_error(monkeypatch: pytest.MonkeyPatch, table: dict[str, Any], match: str) -> None:
    monkeypatch.setattr(robots, "load_control", lambda name: {"flex": table})
    with pytest.raises(ValueError, match=match):
        robots.flex_joints("spar_srms")
        robots.flex_enabled("spar_srms")


def test_a_flex_joint_missing_from_the_scene_is_named(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = robots.load_spec("spar_srms", flex=True)
    monkeypatch.setattr(robots, "load_control",
                        lambda name: {"flex": {"x": {"joints": ["rms_no_such"], "stiffness": 1.0, "damping": 0.0}}})
    with pytest.raises(ValueError, match="rms_no_such"):
        robots.apply_flex(spec, ("spar_srms",))


@pytest.mark.parametrize("value", [0.0, -5.0, "9000", True])
def test_a_bad_brake_torque_is_refused_naming_the_field(value: object) -> None:
    from server.sim.config import JointControl

    joint = {"name": "rms_shoulder_yaw", "kp": 1.0, "kv": 1.0, "torque_limit": 1.0, "rate_limit": 1.0,
             "brake_torque": value}
    with pytest.raises(ValueError, match="rms_shoulder_yaw.*brake_torque"):
        JointControl.from_dict(joint)
