"""Command shaping on the flexible RMS in the sim itself (issue 15 item 7): the composed scene with the booms
flexible (the FTS on the end effector, AUTO shaping from the committed mode table), flown in single-joint mode
through SimLoop, the servos, the physics and the tip monitor, exactly as an operator's rate step would be.

Measured when written (shoulder pitch at its rate limit for 3 s, then 0; residual = the largest tip deflection
from 2 s after the sequence ends): unshaped 20.6 mm, ZV 3.6, ZVD 0.85, EI 0.98, digital 0.53 (39x less).
"""

from __future__ import annotations

import numpy as np
import pytest

from server.sim.flex import THRESHOLD_M
from server.sim.loop import SimLoop
from server.sim.world import World

DT = 0.02
MOVE_S = 3.0
JOINT = "rms_shoulder_pitch"  # swings the arm in its plane: its first bending modes


@pytest.fixture(scope="module")
def world() -> World:
    return World(flex=True)


def _step(world: World, shaper: str) -> tuple[SimLoop, np.ndarray, list[bool], float]:
    """A rate step to the joint's limit and back to zero; the tip deflection and the RMS OSCILLATION caution
    each tick, and when the shaped command ended (s)."""
    world.reset()
    loop = SimLoop(world)
    # The step carries the FTS inside 5 ft of structure, where the clearance rules would slow it (and so shape it
    # themselves): this is about the booms' ringing under the step as commanded.
    loop.set_clearance_inhibit(True)
    if shaper != "off":
        loop.set_shaping(shaper=shaper, auto=True)
    loop.set_mode("rms", "single_joint")
    rate = float(loop.servos.rate_limit[world.joint_index[JOINT]])
    amplitude, caution = [], []
    for k in range(int((MOVE_S + 14.0) / DT)):
        loop.hand_input("rms_joint", [rate if k * DT < MOVE_S else 0.0], joint=JOINT)
        loop.tick(DT)
        amplitude.append(float(np.linalg.norm(loop.tip.deflection)))
        caution.append(any(c.id == "rms_oscillation" for c in loop.tip.cautions()))
    duration = float(loop.rate_modes.shaping.state()["duration_s"] or 0.0)
    return loop, np.array(amplitude), caution, MOVE_S + duration


def test_an_unshaped_rate_step_rings_above_the_caution_threshold_and_lights_rms_oscillation(world: World) -> None:
    loop, amplitude, caution, ended = _step(world, "off")
    after = amplitude[int((ended + 2.0) / DT):]
    assert after.max() > THRESHOLD_M, f"rings {after.max() * 1000:.1f} mm"
    assert not any(caution[:int(MOVE_S / DT)]), "no caution while the arm is commanded to move"
    assert any(caution[int(ended / DT):]), "RMS OSCILLATION lights while it rings with the arm commanded still"
    assert not caution[-1], "and goes out once the ringing has decayed under the threshold"


@pytest.mark.parametrize("shaper", ["digital", "zvd"])
def test_a_shaped_step_leaves_at_least_ten_times_less_residual_vibration(world: World, shaper: str) -> None:
    _, plain, _, plain_end = _step(world, "off")
    loop, shaped, caution, shaped_end = _step(world, shaper)
    state = loop.rate_modes.shaping.state()
    assert state["auto"] and state["shaper"] == shaper
    residual_plain = plain[int((plain_end + 2.0) / DT):].max()
    residual_shaped = shaped[int((shaped_end + 2.0) / DT):].max()
    assert residual_shaped * 10.0 < residual_plain, (residual_shaped, residual_plain)
    assert not any(caution), "a shaped move never rings enough to light RMS OSCILLATION"
    i = world.joint_index[JOINT]
    assert loop.servos.setpoint_rate[i] == 0.0


def test_a_fly_to_on_the_flexible_arm_arrives_only_once_the_ringing_tip_is_inside_the_tolerance(world: World) -> None:
    """TR-07: arrived means inside 2 in / 1 deg, vibration included: from the arrival on the tip stays inside."""
    import mujoco

    from server.sim.rate_modes import FLY_TO_TOLERANCE

    world.reset()
    loop = SimLoop(world)
    loop.set_mode("rms", "auto_sequence")
    site = world.model.site("rms_end_effector").id
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, world.data.site_xmat[site])
    goal_p = world.data.site_xpos[site] + np.array([-0.7, 0.0, -0.4])
    goal = loop.set_fly_to(goal_p, quat)
    arrived_at = None
    worst_after = 0.0
    for k in range(int(40.0 / DT)):
        loop.tick(DT)
        if goal.status == "arrived" and arrived_at is None:
            arrived_at = k * DT
            assert np.linalg.norm(world.data.site_xpos[site] - goal_p) + loop.tip.amplitude < FLY_TO_TOLERANCE[0]
        if arrived_at is not None:
            worst_after = max(worst_after, float(np.linalg.norm(world.data.site_xpos[site] - goal_p)))
            if k * DT > arrived_at + 4.0:
                break
        assert goal.status in ("flying", "settling", "arrived"), goal.status
    assert arrived_at is not None, "the fly-to arrives"
    assert worst_after < FLY_TO_TOLERANCE[0], f"the tip left the tolerance after arriving: {worst_after * 1000:.0f} mm"
