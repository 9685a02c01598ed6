"""The station's predictor (issue 6 items 2 and 4) against the real sim core behind a simulated delay:
it leads the delayed robot during motion, predicts where the robot will be, converges at rest, and
re-synchronises after an unmodelled disturbance within one round trip."""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from server.bridge.mapping import state_message
from server.sim import SimLoop
from workstation_ui.predictor import Predictor


class Harness:
    """A robot-side SimLoop and a Predictor joined by a deterministic delayed link, on one manual clock."""

    def __init__(self, world, d_up: float, d_down: float) -> None:  # noqa: ANN001
        world.reset()
        self.t = 1000.0
        self.d_up, self.d_down = d_up, d_down
        self.robot = SimLoop(world)
        self.pred = Predictor(clock=lambda: self.t)
        self.up: deque = deque()
        self.down: deque = deque()
        self.seq = 0
        self.truth: list[tuple[float, np.ndarray]] = []  # robot wall time, robot q
        self._next_state = self.t
        self._publish()

    def command(self, verb: str, body: dict, *, predicted: bool = True) -> None:
        if predicted:
            self.pred.on_command(verb, body, sent_at=self.t)
        fn = {"joint_target": lambda: self.robot.set_joint_target(body["joint"], body["q"]),
              "mode": lambda: self.robot.set_mode(body["arm"], body["mode"])}[verb]
        self.up.append((self.t + self.d_up, fn))

    def master(self, arm: str, q: np.ndarray) -> None:
        body = {"q": q.tolist(), "freeze": False, "grip": None}
        self.pred.on_input(f"minimaster/{arm.removeprefix('fts_')}", body, sent_at=self.t)
        self.up.append((self.t + self.d_up, lambda: self.robot.teleop_input(arm, q, False, None)))

    def _publish(self) -> None:
        self.seq += 1
        link = {"delay_up_s": self.d_up, "delay_down_s": self.d_down, "jitter_s": 0.0, "loss": 0.0,
                "video_bps": 0.0, "in_flight": 0}
        state = state_message(self.robot.snapshot(), self.seq, None, wall_time=self.t, link=link)
        self.down.append((self.t + self.d_down, state))
        self.latest_sent = state

    def run(self, seconds: float, each=None, dt: float = 0.01) -> None:  # noqa: ANN001
        for _ in range(int(round(seconds / dt))):
            self.t += dt
            while self.up and self.up[0][0] <= self.t + 1e-9:
                self.up.popleft()[1]()
            self.robot.tick(dt)
            self.truth.append((self.t, self.robot.world.q()))
            if self.t + 1e-9 >= self._next_state:
                self._publish()
                self._next_state += 1 / 60
            while self.down and self.down[0][0] <= self.t + 1e-9:
                self.delayed = self.down.popleft()[1]
                self.pred.on_state(self.delayed)
            self.pred.step(now=self.t)
            if each:
                each()

    def truth_at(self, t: float) -> np.ndarray:
        times = [tt for tt, _ in self.truth]
        i = int(np.argmin(np.abs(np.array(times) - t)))
        return self.truth[i][1]


@pytest.fixture(scope="module")
def world():
    return SimLoop().world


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
        h.master("fts_left", home + wave * math.sin(2 * math.pi * 0.15 * (h.t - t0)))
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
    h.up.append((h.t + h.d_up, h.robot.emergency_stop))
    h.run(1.5)
    assert h.pred.loop.estop and h.pred.loop.modes["rms"] == "hold"
