"""Robot-side caution and warning: rate limit, contact with Orbiter structure, self-collision."""

from __future__ import annotations

import mujoco
import pytest

from server.sim import SimLoop

# Found by sampling the FTS joint ranges: the left forearm crosses the right upper arm.
ARMS_CROSSED = {"fts_left_shoulder_yaw": -1.65, "fts_left_shoulder_pitch": 0.31, "fts_left_upper_arm_roll": 1.71,
                "fts_left_elbow_pitch": 0.03, "fts_left_forearm_roll": -1.07, "fts_left_wrist_pitch": -0.42,
                "fts_left_wrist_yaw": 1.4, "fts_right_shoulder_yaw": 0.02, "fts_right_shoulder_pitch": 1.76,
                "fts_right_upper_arm_roll": 1.11, "fts_right_elbow_pitch": 1.71, "fts_right_forearm_roll": 1.26,
                "fts_right_wrist_pitch": 0.15, "fts_right_wrist_yaw": -0.11}


@pytest.fixture(scope="module")
def shared():
    return SimLoop()


@pytest.fixture
def loop(shared):
    shared.world.reset()
    return SimLoop(shared.world)


def posed(loop: SimLoop, **q: float) -> dict[str, str]:
    w = loop.world
    for name, value in q.items():
        w.data.qpos[w.joint(name).qpos_adr] = value
    mujoco.mj_forward(w.model, w.data)
    return {c.id: c.level for c in loop.snapshot().cautions}


def test_home_raises_no_contact_or_collision(loop: SimLoop) -> None:
    ids = posed(loop)
    assert not [i for i in ids if i.startswith(("contact/", "self_collision/"))]


def test_the_rms_lower_boom_on_the_bay_structure_is_a_warning_naming_the_parts(loop: SimLoop) -> None:
    ids = posed(loop, rms_shoulder_yaw=0.0, rms_shoulder_pitch=0.3, rms_elbow_pitch=-1.0)
    # The lower boom is three segments (its flex hinges between them, robots/spar_srms): the ones touching.
    assert ids.get("contact/rms_lower_arm_3:bay") == "warning"


def test_crossed_fts_arms_are_a_self_collision(loop: SimLoop) -> None:
    ids = posed(loop, **ARMS_CROSSED)
    assert ids.get("self_collision/fts_left_forearm_link:fts_right_upper_arm_link") == "warning"


def test_a_long_move_is_rate_limited_and_the_caution_clears_on_arrival(loop: SimLoop) -> None:
    j = loop.world.joint("fts_head_pan")
    loop.set_joint_target(j.name, 0.8)
    loop.tick(0.6)  # past the 0.25 s ramp: cruising at the rate limit
    assert {c.id: c.level for c in loop.snapshot().cautions}.get(f"rate_limit/{j.name}") == "caution"
    loop.tick(0.8 / j.control.rate_limit + 1.0)
    assert f"rate_limit/{j.name}" not in {c.id for c in loop.snapshot().cautions}
