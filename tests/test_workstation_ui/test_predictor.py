"""The station's predictor (issue 6 items 2 and 4) against the real sim core behind a simulated delay:
it leads the delayed robot during motion, predicts where the robot will be, converges at rest, and
re-synchronises after an unmodelled disturbance within one round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.sim import SimLoop
from workstation_ui.delay_study import DelayedRobot as Harness


@pytest.fixture(scope="module")
def world():
    return SimLoop().world


def master(h: Harness, arm: str, q: np.ndarray) -> None:
    h.send_input(f"minimaster/{arm.removeprefix('fts_')}", {"q": q.tolist(), "freeze": False, "grip": None})


def idx(h: Harness, joint: str) -> int:
    return h.robot.world.joint_index[joint]


def test_the_phantom_leads_the_delayed_robot_and_they_coincide_at_rest(world) -> None:  # noqa: ANN001
    h = Harness(world, d_up=1.0, d_down=1.0)
    h.run(0.5)
    pan = idx(h, "fts_head_pan")
    start = h.robot.world.q()[pan]
    h.command("joint_target", {"joint": "fts_head_pan", "q": start + 0.3})
    h.run(0.6)
    predicted = h.pred.joint_q()["fts_head_pan"]
    seen = h.delayed.joints["fts_head_pan"].q
    assert predicted > start + 0.1, "the phantom moves as soon as the operator commands"
    assert abs(seen - start) < 1e-3, "the delayed robot has not even received it"
    h.run(6.0)
    seen = h.delayed.joints["fts_head_pan"].q
    assert seen == pytest.approx(start + 0.3, abs=math.radians(0.2))
    assert h.pred.joint_q()["fts_head_pan"] == pytest.approx(seen, abs=math.radians(0.2)), "coincide at rest"
    assert h.pred.lead_s == 2.0


def test_the_prediction_is_where_the_robot_will_be(world) -> None:  # noqa: ANN001
    """A scripted mini-master wave in teleop at 2 s each way: the phantom's joints at robot time T match the
    robot's actual joints when it gets to T."""
    h = Harness(world, d_up=2.0, d_down=2.0)
    h.command("mode", {"arm": "fts_left", "mode": "teleop"})
    h.run(0.2)
    names = [f"fts_left_{j}" for j in ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch",
                                        "forearm_roll", "wrist_pitch", "wrist_yaw")]
    home = np.array([h.robot.world.q()[idx(h, n)] for n in names])
    predictions: list[tuple[float, np.ndarray]] = []
    t0 = h.t

    def each() -> None:
        wave = np.zeros(7)
        wave[3], wave[1] = 0.25, 0.12
        master(h, "fts_left", home + wave * math.sin(2 * math.pi * 0.15 * (h.t - t0)))
        q = h.pred.joint_q()
        predictions.append((h.t + h.d_up, np.array([q[n] for n in names])))

    h.run(12.0, each)
    errors = [np.max(np.abs(q - h.truth_at(t)[[idx(h, n) for n in names]]))
              for t, q in predictions[600:] if t <= h.t]
    assert len(errors) > 300
    rms_deg = math.degrees(float(np.sqrt(np.mean(np.square(errors)))))
    print(f"prediction error RMS {rms_deg:.3f} deg over {len(errors)} samples")
    assert rms_deg < 1.0
    motion = max(np.max(np.abs(q - home)) for _, q in predictions)
    assert motion > 0.2, "the arm really moved"


def test_an_unmodelled_disturbance_is_taken_up_within_one_round_trip(world) -> None:  # noqa: ANN001
    h = Harness(world, d_up=1.5, d_down=1.5)
    h.run(1.0)
    roll = idx(h, "rms_wrist_roll")
    start = h.robot.world.q()[roll]
    before = h.pred.resyncs
    h.command("joint_target", {"joint": "rms_wrist_roll", "q": start + 0.15}, predicted=False)  # someone else
    h.run(h.d_up)  # the disturbance starts on the robot now
    t_disturbed = h.t
    h.run(8.0)  # it finishes moving (2 s ramp, lag) and settles
    final = h.robot.world.q()[roll]
    assert final == pytest.approx(start + 0.15, abs=math.radians(0.1))
    assert h.pred.resyncs > before
    # Within one round trip after the robot came to rest, the phantom shows where it really is.
    h.run(h.d_up + h.d_down)
    assert h.pred.joint_q()["rms_wrist_roll"] == pytest.approx(final, abs=math.radians(0.05))
    assert h.t - t_disturbed > 0


def test_estop_and_mode_changes_elsewhere_force_a_resync(world) -> None:  # noqa: ANN001
    h = Harness(world, d_up=0.5, d_down=0.5)
    h.run(0.5)
    h.command("estop", {}, predicted=False)
    h.run(1.5)
    assert h.pred.loop.estop and h.pred.loop.modes["rms"] == "hold"


def test_a_resync_during_a_slew_keeps_the_stations_joint_target(world) -> None:  # noqa: ANN001
    """Targets are not in telemetry: a re-sync from a sample taken mid-slew (timing jitter on a live link is
    enough to force one) must not stop the phantom short of where the station sent the joint."""
    h = Harness(world, d_up=0.75, d_down=0.75)
    h.pred.resync_interval_s = 0.25
    h.run(1.0)
    pan = idx(h, "fts_head_pan")
    start = h.robot.world.q()[pan]
    h.command("joint_target", {"joint": "fts_head_pan", "q": start + 0.3})
    h.run(1.75)
    seen = h.delayed.joints["fts_head_pan"]
    assert seen.qd > 0.1 and seen.q < start + 0.2, "the delayed robot is seen on its way"
    before = h.pred.resyncs
    h.run(0.3)
    assert h.pred.resyncs > before
    assert h.pred.joint_q()["fts_head_pan"] == pytest.approx(start + 0.3, abs=math.radians(0.2)), "still ahead"
    # Someone else sends it back: moving away from this station's target, the target is not re-applied.
    h.command("joint_target", {"joint": "fts_head_pan", "q": start}, predicted=False)
    h.run(6.0)
    assert h.delayed.joints["fts_head_pan"].q == pytest.approx(start, abs=math.radians(0.1))
    assert h.pred.joint_q()["fts_head_pan"] == pytest.approx(start, abs=math.radians(0.1))
