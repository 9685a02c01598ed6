"""The RMS's D&C readouts against forward kinematics, the reach envelope refusing a fly-to past it, and the
loaded/unloaded caution (issue 20; seed ES-03, TR-02, TR-07). Sim core on a manual clock."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from robots import load_control
from server.sim import SimLoop
from server.sim.exceptions import OutOfRangeError
from server.sim.modes import RMS_JOINTS
from server.sim.rms_readout import pitch_yaw_roll, rotation_pyr

POSE = {"rms_shoulder_yaw": 0.3, "rms_shoulder_pitch": 0.8, "rms_elbow_pitch": -1.4, "rms_wrist_pitch": 0.5,
        "rms_wrist_yaw": -0.4, "rms_wrist_roll": 1.1}
RATES = {"rms_shoulder_yaw": 0.02, "rms_shoulder_pitch": -0.03, "rms_elbow_pitch": 0.05, "rms_wrist_pitch": 0.08,
         "rms_wrist_yaw": -0.06, "rms_wrist_roll": 0.1}


def test_pitch_yaw_roll_is_the_inverse_of_its_rotation() -> None:
    for angles in ((0.3, -0.4, 1.2), (-2.5, 1.1, -3.0), (0.0, 0.0, 0.0), (1.0, -1.5, 0.2)):
        assert pitch_yaw_roll(rotation_pyr(*angles)) == pytest.approx(angles, abs=1e-9)
    # Each angle alone turns about its own Orbiter axis, right-handed: pitch about y, yaw about z, roll about x.
    up = rotation_pyr(0.1, 0.0, 0.0) @ np.array([1.0, 0.0, 0.0])
    assert up[2] < 0  # +pitch about +y turns x down toward -z
    assert (rotation_pyr(0.0, 0.1, 0.0) @ np.array([1.0, 0.0, 0.0]))[1] > 0  # +yaw turns x toward +y (port)
    assert (rotation_pyr(0.0, 0.0, 0.1) @ np.array([0.0, 1.0, 0.0]))[2] > 0  # +roll turns y toward +z


def _posed(loop: SimLoop, mode: str) -> mujoco.MjData:
    """The RMS at POSE moving at RATES (the booms' flex joints straight), ``mode`` set; returns an independent
    MjData at the same state with its kinematics and Jacobians computed from scratch."""
    loop.set_mode("rms", mode)
    w = loop.world
    m, d = w.model, w.data
    for name in RMS_JOINTS:
        j = m.joint(name)
        d.qpos[j.qposadr[0]] = POSE[name]
        d.qvel[j.dofadr[0]] = RATES[name]
    mujoco.mj_forward(m, d)
    ref = mujoco.MjData(m)
    ref.qpos[:] = d.qpos
    ref.qvel[:] = d.qvel
    mujoco.mj_forward(m, ref)
    return ref


@pytest.mark.parametrize(("mode", "frame", "site"), [("orbiter_unloaded", "orbiter", "rms_end_effector"),
                                                     ("end_effector", "end_effector", "rms_end_effector"),
                                                     ("payload", "payload", "fts_body")])
def test_the_readout_is_the_forward_kinematics_of_the_joints(loop: SimLoop, mode: str, frame: str, site: str) -> None:
    ref = _posed(loop, mode)
    m = loop.world.model
    out = loop.snapshot().rms_readout
    sid = m.site(site).id
    assert out["frame"] == frame and out["point"] == site
    assert out["position"] == pytest.approx(ref.site_xpos[sid].tolist(), abs=1e-9)
    r = ref.site_xmat[sid].reshape(3, 3)
    assert rotation_pyr(*out["attitude"]) == pytest.approx(r, abs=1e-9)
    # The rates: the site Jacobian times the joint rates (a computation of its own, not cvel's), in the frame's axes.
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, ref, jp, jr, sid)
    v, w = jp @ ref.qvel, jr @ ref.qvel
    axes = np.eye(3) if frame == "orbiter" else r
    assert out["linear_rate"] == pytest.approx((axes.T @ v).tolist(), abs=1e-9)
    assert out["angular_rate"] == pytest.approx((axes.T @ w).tolist(), abs=1e-9)
    assert np.linalg.norm(v) > 0.1  # the test means something: the point moves
    shoulder = ref.xpos[m.body("rms_shoulder_yaw_link").id]
    assert out["reach_m"] == pytest.approx(float(np.linalg.norm(ref.site_xpos[sid] - shoulder)), abs=1e-9)
    assert out["payload_kg"] == pytest.approx(450.0)


def test_the_envelope_is_the_seeds_35_ft_and_refuses_a_fly_to_past_it(loop: SimLoop) -> None:
    envelope = load_control("spar_srms")["envelope"]["reach_m"]
    assert envelope == pytest.approx(35 * 0.3048, abs=1e-3)  # TR-02, L7513: about 35 ft from the arm base
    assert loop.snapshot().rms_readout["envelope_m"] == envelope
    loop.set_mode("rms", "auto_sequence")
    w = loop.world
    shoulder = w.data.xpos[w.model.body("rms_shoulder_yaw_link").id].copy()
    quat = np.array(loop.snapshot().poses["rms_end_effector"][3:])
    out_dir = np.array([-1.0, -0.2, 0.1]) / np.linalg.norm([-1.0, -0.2, 0.1])
    past = shoulder + out_dir * 12.0  # inside the 15.2 m boom length the old check allowed, outside the envelope
    with pytest.raises(OutOfRangeError, match=r"fly_to target is 12\.00 m from the RMS shoulder, beyond its "
                                              r"10\.67 m reach envelope \(35 ft"):
        loop.set_fly_to(past, quat)
    assert loop.rate_modes.fly_to is None  # refused: nothing designated
    inside = loop.set_fly_to(shoulder + out_dir * 10.0, quat)
    assert inside.status == "flying"


def test_unloaded_rates_with_the_fts_on_the_end_effector_raise_the_load_caution(loop: SimLoop) -> None:
    def load() -> list[str]:
        return [c.text for c in loop.snapshot().cautions if c.id.startswith("rms_load/")]

    assert load() == []  # hold: no rates at all
    loop.set_mode("rms", "orbiter_unloaded")
    assert load() == ["RMS ORBITER UNLOADED RATES WITH 450 KG PAYLOAD: SELECT LOADED"]
    loop.set_mode("rms", "end_effector")  # "as Unloaded" (ES-03)
    assert len(load()) == 1
    for agreed in ("orbiter_loaded", "payload"):
        loop.set_mode("rms", agreed)
        assert load() == []
    loop.set_mode("rms", "orbiter_unloaded")
    loop.rate_modes.unloaded_payload_max_kg = 500.0  # the threshold decides, not the mode alone
    assert load() == []
    loop.grasping.held["fts_left"] = "oru"  # what the hands hold counts: 450 + 20 kg
    assert loop.snapshot().rms_readout["payload_kg"] == pytest.approx(470.0)
    loop.rate_modes.unloaded_payload_max_kg = 460.0
    assert load() == ["RMS ORBITER UNLOADED RATES WITH 470 KG PAYLOAD: SELECT LOADED"]
    loop.grasping.held["fts_left"] = None


def test_the_readout_stays_still_with_the_arm(loop: SimLoop) -> None:
    for _ in range(10):
        loop.tick(0.01)
    out = loop.snapshot().rms_readout
    assert max(map(abs, out["linear_rate"])) < 1e-3 and max(map(abs, out["angular_rate"])) < 1e-3
    assert all(math.isfinite(x) for x in out["attitude"])
