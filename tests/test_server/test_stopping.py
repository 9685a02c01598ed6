"""Controlled stops (issue 13 item 5): when an arm's input stream goes stale or its operator is lost, every
joint of the arm comes to rest within ``STOP_WITHIN_S`` of that moment, per arm and mode; the arm then holds
where it stopped, the caution stays while the stream is dead, and a live stream flies it again."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.loop import STOP_WITHIN_S
from server.sim.modes import ARM_JOINTS, RMS_JOINTS
from server.sim.servo import BRAKE_LATCH_RATE

DT = 0.01
Feed = Callable[[SimLoop, float], None]


def arm_index(loop: SimLoop, arm: str) -> np.ndarray:
    names = RMS_JOINTS if arm == "rms" else tuple(f"{arm}_{j}" for j in ARM_JOINTS)
    return np.array([loop.world.joint_index[n] for n in names])


def hand_controllers(v: tuple[float, float, float], w: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Feed:
    def feed(loop: SimLoop, t: float) -> None:
        loop.hand_input("thc", np.array(v))
        loop.hand_input("rhc", np.array(w))
    return feed


def rms_joint(joint: str, rate: float) -> Feed:
    return lambda loop, t: loop.hand_input("rms_joint", np.array([rate]), joint=joint)


def master(arm: str) -> Feed:
    start: list[np.ndarray] = []

    def feed(loop: SimLoop, t: float) -> None:
        if not start:  # where the arm is: inside the alignment guard
            cfg = loop.teleop[arm].config
            start.append((loop.servos.setpoint[loop._arm_joints[arm]] - cfg.offset) / cfg.scale)
        q = start[0].copy()
        q[3] += 0.6 * t  # the elbow, swinging at its rate limit by the end of the run
        loop.teleop_input(arm, q, False, None)
    return feed


def fly(loop: SimLoop, arm: str, mode: str, feed: Feed, seconds: float = 3.0) -> float:
    """Puts ``arm`` in ``mode`` flown by ``feed`` at 100 Hz for ``seconds``; returns its fastest joint rate."""
    loop.set_mode(arm, mode)
    if mode in ("cartesian", "orbiter_unloaded"):
        loop.set_hand_controller(arm=arm)
    t0 = loop.sim_time
    for _ in range(int(seconds / DT)):
        feed(loop, loop.sim_time - t0)
        loop.tick(DT)
    return float(np.max(np.abs(loop.world.qd()[arm_index(loop, arm)])))


def time_to_rest(loop: SimLoop, arm: str, limit: float = 6.0) -> float:
    """Sim seconds until every joint of ``arm`` is below the latch rate for good (within ``limit``)."""
    idx = arm_index(loop, arm)
    rest_at, t = None, 0.0
    while t < limit:
        loop.tick(DT)
        t += DT
        moving = float(np.max(np.abs(loop.world.qd()[idx]))) >= BRAKE_LATCH_RATE
        rest_at = None if moving else (t if rest_at is None else rest_at)
    assert rest_at is not None, f"{arm} still moving {limit} s after the stop began"
    return rest_at


CASES = [
    ("rms", "single_joint", rms_joint("rms_shoulder_pitch", 0.04)),
    ("rms", "orbiter_unloaded", hand_controllers((0.0, 1.0, 0.0))),
    ("fts_left", "cartesian", hand_controllers((0.0, 1.0, 0.5), (0.5, 0.0, 0.0))),
    ("fts_right", "cartesian", hand_controllers((1.0, 0.0, -0.5))),
    ("fts_left", "teleop", master("fts_left")),
]


@pytest.fixture
def loop(world):
    world.reset()
    return SimLoop(world)


@pytest.mark.parametrize(("arm", "mode", "feed"), CASES, ids=[f"{a}-{m}" for a, m, _ in CASES])
def test_a_stale_stream_brings_the_arm_to_rest_within_its_stop_time(loop: SimLoop, arm: str, mode: str,
                                                                    feed: Feed) -> None:
    v0 = fly(loop, arm, mode, feed)
    limit = loop.rate_modes.rms.stale_after_s if arm == "rms" else loop.rate_modes.fts.stale_after_s
    if mode == "teleop":
        limit = loop.teleop[arm].config.stale_after
    assert v0 > 10 * BRAKE_LATCH_RATE, "the arm was moving when its stream stopped"
    # The stream stops: the arm flies on until the stream is stale, then stops.
    rest = time_to_rest(loop, arm)
    assert rest <= limit + DT + STOP_WITHIN_S[arm], f"{arm} in {mode} at rest {rest:.2f} s after its last sample"
    assert arm not in loop.stopping
    assert any(c.id.startswith("input_stale/") for c in loop.snapshot().cautions), "the dead stream stays shown"


@pytest.mark.parametrize(("arm", "mode", "feed"), CASES, ids=[f"{a}-{m}" for a, m, _ in CASES])
def test_a_lost_operator_brings_every_arm_to_rest_within_its_stop_time(loop: SimLoop, arm: str, mode: str,
                                                                      feed: Feed) -> None:
    fly(loop, arm, mode, feed)
    loop.hold_all()  # what the robot side does when the holder station goes silent (server/bridge/node.py)
    assert time_to_rest(loop, arm) <= STOP_WITHIN_S[arm] + DT
    assert loop.modes[arm] == "hold"
    idx = arm_index(loop, arm)
    q, setpoint = loop.world.q(), loop.servos.setpoint.copy()
    loop.tick(1.0)
    assert np.max(np.abs(loop.world.q()[idx] - q[idx])) < 1e-3, "it holds where it stopped: no creep back or on"
    # Every arm holds: no setpoint moves. The other arms' joints are not compared: a stopped RMS's booms ring on its
    # brakes for many seconds (spar_srms README, "Joint brakes"), and the FTS's position servos give a few mrad
    # to that shaking of their base, which is no creep.
    assert np.array_equal(loop.servos.setpoint, setpoint), "every arm holds its setpoints"


def test_a_live_stream_flies_the_arm_again_after_its_stop(loop: SimLoop) -> None:
    feed = hand_controllers((0.0, 1.0, 0.0))
    fly(loop, "fts_left", "cartesian", feed)
    time_to_rest(loop, "fts_left", limit=1.0)
    q = loop.world.q()
    fly(loop, "fts_left", "cartesian", feed, seconds=0.5)
    assert np.max(np.abs(loop.world.q() - q)) > 0.01
    assert not any(c.id.startswith("input_stale/") for c in loop.snapshot().cautions)


def test_a_stop_ends_at_rest_without_a_jump_back_in_cartesian(loop: SimLoop) -> None:
    """The resolver resumes from where the arm stopped, not from the pose it was commanded to before."""
    fly(loop, "fts_left", "cartesian", hand_controllers((0.0, 1.0, 0.0)))
    time_to_rest(loop, "fts_left", limit=1.0)
    q = loop.world.q()
    loop.tick(2.0)
    assert np.max(np.abs(loop.world.q() - q)) < 1e-3


def test_a_stopped_rms_sits_on_its_brakes_while_its_booms_ring_and_releases_them_to_move(loop: SimLoop) -> None:
    """The flexible booms ring on after the stop; the braked joints do not follow them (a servo hold alone was
    back-driven by the ringing for 5 s and more), and the next command releases the brakes and moves the arm."""
    rms = arm_index(loop, "rms")
    dofs = loop.world.dof_adr[rms]
    fly(loop, "rms", "single_joint", rms_joint("rms_shoulder_pitch", 0.04))
    time_to_rest(loop, "rms")
    assert loop.servos.braked[rms].all()
    assert np.all(loop.world.model.dof_frictionloss[dofs] == loop.servos.brake_torque[rms])
    q = loop.world.q()[rms]
    loop.tick(2.0)
    assert loop.tip.amplitude > loop.tip.threshold_m, "the booms still ring"
    assert np.max(np.abs(loop.world.q()[rms] - q)) < 1e-4, "on the brakes"
    fly(loop, "rms", "single_joint", rms_joint("rms_shoulder_pitch", -0.04), seconds=1.0)
    assert not loop.servos.braked[rms].any()
    assert np.all(loop.world.model.dof_frictionloss[dofs] == 0.0)
    shoulder = loop.world.joint_index["rms_shoulder_pitch"]
    assert loop.world.q()[shoulder] < q[list(rms).index(shoulder)] - 0.005, "released, it moves"
