"""The RMS tip's deflection and vibration (server/sim/flex.py) on a small model with one passive hinge in an
``rms_`` chain, and on the project's rigid arm: the first-order deflection against the exact one, the window's
amplitude, RMS OSCILLATION only once the arm has been commanded still, and nothing on a rigid model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.flex import QUIET_S, TipVibration

BOOM = """
<mujoco>
  <option timestep="0.002" gravity="0 0 0"/>
  <worldbody>
    <body name="rms_upper">
      <joint name="rms_shoulder_pitch" axis="0 1 0"/>
      <geom type="capsule" fromto="0 0 0 3 0 0" size="0.1" mass="50"/>
      <body name="rms_lower" pos="3 0 0">
        <joint name="rms_upper_flex_bend_z" axis="0 0 1" stiffness="2000" damping="5"/>
        <geom type="capsule" fromto="0 0 0 3 0 0" size="0.1" mass="50"/>
        <site name="rms_end_effector" pos="3 0 0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


class _World:
    """The little of World that TipVibration reads: the model and its flex hinges (World.flex_joints)."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_string(BOOM)
        self.data = mujoco.MjData(self.model)
        self.flex_joints = ("rms_upper_flex_bend_z",)
        self.flex_qpos_adr = np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in self.flex_joints])


def test_the_deflection_is_the_tips_offset_from_the_rigid_arm_to_first_order() -> None:
    w = _World()
    tip = TipVibration(w, period_s=0.08)  # type: ignore[arg-type]
    assert list(tip.joint_ids) == [1], "only the passive rms_ hinge"
    w.data.qpos[1] = 0.01
    mujoco.mj_forward(w.model, w.data)
    tip.update(w.data, moving=False, now=0.0)
    exact = w.data.site_xpos[0] - np.array([6.0, 0.0, 0.0])
    assert np.allclose(tip.deflection, exact, atol=2e-4) and tip.deflection[1] == pytest.approx(0.03, rel=1e-3)
    assert tip.state()["deflection_m"] == pytest.approx(0.03, rel=1e-3)


def test_ringing_after_the_arm_is_commanded_still_lights_rms_oscillation() -> None:
    w = _World()
    tip = TipVibration(w, period_s=0.08, threshold_m=0.01)  # type: ignore[arg-type]
    w.data.qpos[1] = 0.01  # released bent: it rings at about 1 Hz, lightly damped
    t = 0.0
    lit_while_moving = False
    for k in range(int(4.0 / 0.08)):
        mujoco.mj_step(w.model, w.data, nstep=40)
        t += 0.08
        tip.update(w.data, moving=k < 10, now=t)
        lit_while_moving |= k < 10 and bool(tip.cautions())
    assert not lit_while_moving, "deflection during a commanded move is no caution"
    assert tip.amplitude > 0.01
    assert [c.id for c in tip.cautions()] == ["rms_oscillation"]
    w.data.qpos[1] = 0.0
    w.data.qvel[1] = 0.0
    for _ in range(int(2.5 / 0.08)):  # at rest: the window empties of the ringing
        t += 0.08
        mujoco.mj_step(w.model, w.data, nstep=40)
        tip.update(w.data, moving=False, now=t)
    assert tip.amplitude < 1e-6 and not tip.cautions()
    assert QUIET_S <= 2.0


def test_the_rigid_arm_reports_no_deflection_and_no_caution() -> None:
    from server.sim.world import World

    loop = SimLoop(World(flex=False))  # control.toml's [flex] enabled = false: the booms welded rigid
    assert not loop.tip.flexible
    loop.set_mode("rms", "single_joint")
    for _ in range(50):
        loop.hand_input("rms_joint", [0.04], joint="rms_shoulder_yaw")
        loop.tick(0.02)
    snap = loop.snapshot()
    assert snap.rms_tip["deflection_m"] == 0.0 and "rms_oscillation" not in {c.id for c in snap.cautions}
