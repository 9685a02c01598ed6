"""The contract's vocabulary and the sim core's own copy of it name the same things."""

from __future__ import annotations

from server.protocol import vocabulary as v
from server.sim import grasp, modes


def test_the_sim_copy_agrees_with_the_contract() -> None:
    assert modes.ARMS == v.ARMS
    assert modes.FTS_MODES == v.FTS_MODES
    assert modes.RMS_MODES == v.RMS_MODES
    assert modes.MODES == v.MODES
    assert modes.HC_MODES == v.HC_MODES
    assert modes.LOADED_MODES == v.LOADED_MODES
    assert modes.JOINT_DRIVE_MODES == v.JOINT_DRIVE_MODES
    assert modes.BYPASS_MODES == v.BYPASS_MODES
    assert modes.FLY_TO_MODE == v.FLY_TO_MODE
    assert modes.FRAMES == v.FRAMES
    assert modes.SCALES == v.SCALES
    assert modes.RMS_JOINTS == v.RMS_JOINTS
    assert modes.ARM_JOINTS == v.MINIMASTER_JOINTS
    assert modes.ORUS == v.ORUS == grasp.OBJECTS
    assert modes.POSE_SITES == v.POSE_SITES


def test_the_names_are_those_of_the_model() -> None:
    from server.sim.world import World

    world = World()
    joints = {j.name for j in world.joints}
    assert set(v.RMS_JOINTS) <= joints
    assert {f"{arm}_{j}" for arm in v.FTS_ARMS for j in v.MINIMASTER_JOINTS} <= joints
    m = world.model
    assert all(m.body(name).id >= 0 for name in v.ORUS)
    assert all(m.site(name).id >= 0 for name in v.POSE_SITES)


def test_the_link_limits_are_the_link_models() -> None:
    from server.link import model

    assert model.MAX_DELAY_S == v.MAX_DELAY_S and model.MAX_JITTER_S == v.MAX_JITTER_S
    assert v.MAX_LOOP_DELAY_S == 2 * v.MAX_DELAY_S
