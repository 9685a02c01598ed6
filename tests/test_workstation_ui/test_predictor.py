"""The station's predictor (issue 6 items 2 and 4) against the real sim core behind a simulated delay:
it leads the delayed robot during motion, predicts where the robot will be, converges at rest, and
re-synchronises after an unmodelled disturbance within one round trip. It dispatches through the robot
side's verb registry (issue 11 item 2): the same validation and refusals as the node, each refusal counted."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from server.bridge import SimNode
from server.bridge import verbs as handlers
from server.bridge.mapping import state_message
from server.protocol import Keys, MemoryBus, codec, schema, verbs
from server.protocol import messages as m
from server.sim import SimLoop
from server.sim.world import World
from workstation_ui.delay_study import DelayedRobot as Harness
from workstation_ui.predictor import Predictor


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


# --- the plant and the re-sync's seed (issue 12 item 5) -------------------------------------------------------


def prediction_errors(h: Harness, predictions: list[tuple[float, float]], i: int) -> list[float]:
    """|predicted - actual| of joint ``i`` for every prediction whose robot time has come."""
    return [abs(q - h.truth_at(t)[i]) for t, q in predictions if t <= h.t]


@pytest.mark.parametrize("joint", ["fts_left_elbow_pitch", "fts_head_pan", "rms_wrist_roll"])
def test_a_joint_step_is_predicted_as_the_real_servo_moves_it(world, joint: str) -> None:  # noqa: ANN001
    """A joint target is a trapezoidal setpoint profile that a PD servo on the arm's inertia follows (the RMS
    on its torque limit): one delay ahead, the prediction is within 0.02 deg of the real sim all the way.
    The first-order lag ``kv / kp`` missed by 0.3 deg (FTS) to 0.6 deg (RMS wrist), and its re-syncs on the
    RMS's tight tolerance made it worse."""
    h = Harness(world, d_up=1.0, d_down=1.0)
    h.run(2.5)  # the station has heard the link's delay
    i = idx(h, joint)
    start = h.robot.world.q()[i]
    step = 0.15 if joint.startswith("rms") else 0.3
    h.command("joint_target", {"joint": joint, "q": start + step})
    predictions: list[tuple[float, float]] = []
    h.run(4.0, lambda: predictions.append((h.t + h.d_up, h.pred.joint_q()[joint])))
    errors = prediction_errors(h, predictions, i)
    assert len(errors) > 250
    assert abs(h.truth_at(h.t)[i] - start) > 0.5 * step, "the joint really moved"
    assert math.degrees(max(errors)) < 0.02


def tool_position(world: World, q: np.ndarray, site: str = "fts_left_tool") -> np.ndarray:
    """Where ``site`` is with the actuated joints at ``q`` (the rest of the scene as ``world`` has it)."""
    data = mujoco.MjData(world.model)
    data.qpos[:] = world.data.qpos
    data.qpos[world.qpos_adr] = q
    mujoco.mj_kinematics(world.model, data)
    return data.site_xpos[world.model.site(site).id].copy()


def test_a_resync_mid_push_keeps_the_tool_prediction_within_a_few_millimetres(world) -> None:  # noqa: ANN001
    """Cartesian rate control, a hand-controller push at 5 cm/s and re-syncs every 0.25 s: the phantom's tool
    one delay ahead stays within 3 mm of where the tool gets. A re-sync that kept the run-ahead's input
    samples (fresh on the model's clock) flew the replay on them before they were sent, and one that
    restarted the shaped twist from rest fell behind: 15 mm."""
    h = Harness(world, d_up=1.0, d_down=1.0)
    h.pred.resync_interval_s = 0.25
    h.command("mode", {"arm": "fts_left", "mode": "cartesian"})
    h.run(2.5)
    start = h.t
    predictions: list[tuple[float, np.ndarray]] = []

    def push() -> None:
        deflection = 0.5 if h.t - start < 2.0 else 0.0
        h.send_input("thc", {"v": [0.0, deflection, 0.3 * deflection]})
        h.send_input("rhc", {"w": [0.0, 0.0, 0.0]})
        predictions.append((h.t + h.d_up, h.pred.pose("fts_left_tool")[1]))

    resyncs = h.pred.resyncs
    h.run(4.0, push)
    assert h.pred.resyncs - resyncs >= 10
    errors = [float(np.linalg.norm(p - tool_position(h.robot.world, h.truth_at(t)))) for t, p in predictions
              if t <= h.t]
    travel = np.linalg.norm(tool_position(h.robot.world, h.truth_at(h.t)) - predictions[0][1])
    assert travel > 0.1, "the tool really moved"
    assert max(errors) < 0.003


# --- one dispatch for the node and the predictor (issue 11 item 2) ------------------------------------------


@pytest.fixture(scope="module")
def model_world() -> World:
    """The predictor's own model (a station has its own copy of the robot model)."""
    return World()


class Pair:
    """A robot-side node and a predictor synchronised to its first sample, on one manual clock."""

    def __init__(self, world: World, model_world: World) -> None:
        world.reset()
        model_world.reset()
        self.t = 1000.0
        self.node = SimNode(SimLoop(world), MemoryBus(), Keys(), clock=lambda: self.t)
        self.pred = Predictor(model_world, clock=lambda: self.t)
        self.pred.on_state(state_message(self.node.loop.snapshot(), 1, None, wall_time=self.t))
        self.pred.step(now=self.t)

    def command(self, verb: str, body: dict) -> tuple[m.Reply, str | None]:
        """The same command to both: the node's reply, and the predictor's refusal if it refused."""
        reply = self.node.handle(f"fts/station/afd/cmd/{verb}", json.dumps(body).encode())
        refused_before = sum(self.pred.refused.values())
        self.pred.on_command(verb, body, sent_at=self.t)
        self.t += 0.02
        self.pred.step(now=self.t)
        refused = sum(self.pred.refused.values()) > refused_before
        return reply, self.pred.last_refusal if refused else None


@pytest.fixture
def pair(world: World, model_world: World) -> Iterator[Pair]:
    p = Pair(world, model_world)
    yield p
    p.node.close()


MALFORMED = [
    ("joint_target", {"joint": "rms_elbow_pitch"}),
    ("joint_target", {"joint": "rms_elbow_pitch", "q": "0.5"}),
    ("joint_target", {"joint": "rms_elbow_pitch", "q": 0.1, "station": 7}),
    ("joint_target", {"joint": "rms_elbow", "q": 0.1}),
    ("joint_target", {"joint": "rms_elbow_pitch", "q": 40.0}),
    ("mode", {"arm": "rms", "mode": "hold", "force": True}),
    ("mode", {"arm": "rms", "mode": "warp"}),
    ("mode", {"arm": "rms", "mode": "direct_drive", "discretes": {"direct_drive_enable": False}}),
    ("mode", {"arm": "rms", "mode": "hold", "discretes": {"Bad Name": True}}),
    ("hand_controller", {"frame": "sideways"}),
    ("fly_to", {"position": [0.0, 0.0, 1.0], "quat": [1.0, 0.0, 0.0, 0.0]}),  # RMS not in auto_sequence
    ("move_tool", {"arm": "fts_left", "position": [0.0, 0.0, 1.0]}),
    ("grasp", {"arm": "fts_left"}),
    ("release", {"arm": "rms"}),
    ("teleport", {}),
]


@pytest.mark.parametrize(("verb", "body"), MALFORMED, ids=[f"{v}-{i}" for i, (v, _) in enumerate(MALFORMED)])
def test_node_and_predictor_refuse_the_same_commands_with_the_same_reason(pair: Pair, verb: str, body: dict) -> None:
    reply, refusal = pair.command(verb, body)
    assert not reply.ok and reply.error
    assert refusal == f"{verb}: {reply.error}"
    assert pair.pred.refused[verb] == 1


def test_the_contingency_enable_is_checked_alike_and_an_accepted_mode_is_predicted(pair: Pair) -> None:
    reply, refusal = pair.command("mode", {"arm": "rms", "mode": "direct_drive"})
    assert not reply.ok and refusal == f"mode: {reply.error}" and "DIRECT DRIVE ENABLE" in reply.error
    reply, refusal = pair.command("mode", {"arm": "rms", "mode": "direct_drive",
                                           "discretes": {"direct_drive_enable": True}})
    assert reply.ok and refusal is None
    assert pair.pred.loop.modes["rms"] == "direct_drive" and pair.node.loop.modes["rms"] == "direct_drive"
    assert pair.pred.discretes == {"direct_drive_enable": True}
    # The flags stay in force for a later block without its own, on both sides.
    reply, refusal = pair.command("mode", {"arm": "rms", "mode": "hold"})
    reply, refusal = pair.command("mode", {"arm": "rms", "mode": "direct_drive"})
    assert reply.ok and refusal is None and pair.pred.loop.modes["rms"] == "direct_drive"


def test_a_refused_prediction_is_counted_and_logged_never_silent(pair: Pair, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.DEBUG, logger="workstation_ui.predictor"):
        pair.command("joint_target", {"joint": "fts_head_pan", "q": 99.0})
        pair.command("joint_target", {"joint": "fts_head_pan", "q": 99.0})
    assert pair.pred.refused["joint_target"] == 2
    pair.pred.resync_interval_s = 0.0  # every step re-syncs and replays what arrived since the sample
    # A newer sample from before the second refused command arrived: the re-sync replays that command.
    pair.pred.on_state(state_message(pair.node.loop.snapshot(), 2, None, wall_time=1000.01))
    pair.t += 0.02
    pair.pred.step(now=pair.t)
    assert pair.pred.resyncs >= 2 and pair.pred.refused["joint_target"] == 2, "a replay does not count it again"
    assert pair.pred.last_refusal is not None and pair.pred.last_refusal.startswith("joint_target: target 99")
    assert any("prediction refused joint_target" in r.getMessage() for r in caplog.records)
    pair.pred.on_input("joystick", {"v": [0.0, 0.0, 0.0]})
    assert pair.pred.refused["joystick"] == 1 and "unknown input device" in (pair.pred.last_refusal or "")
    pair.pred.on_input("thc", {"v": [0.0, 0.0]})
    pair.t += 0.02
    pair.pred.step(now=pair.t)
    assert pair.pred.refused["thc"] == 1 and "expected 3 items" in (pair.pred.last_refusal or "")


def test_verbs_the_predictor_does_not_model_are_skipped_by_their_spec_not_refused(pair: Pair) -> None:
    skipped = [("light", {"light": "fts_worklight_left", "level": 0.3}), ("camera_ptz", {"camera": "bay_aft_port",
               "pan": 5.0}), ("link", {"delay_up_s": 1.0}), ("authority", {"station": "afd", "action": "request"}),
               ("video_request", {"cameras": ["fts_head"]}), ("discretes", {"discretes": {"x": True}}),
               ("pdp_press", {"station": "afd", "row": 0, "col": 0}), ("procedure", {"action": "status"})]
    for verb, body in skipped:
        # camera_ptz is predicted since issue 20 (the head camera's pan/tilt move its neck); a bay camera's is
        # applied to the model's own rig, and refused no more than the others.
        assert verbs.VERBS[verb].predicted == (verb == "camera_ptz")
        pair.pred.on_command(verb, body, sent_at=pair.t)
    pair.t += 0.02
    pair.pred.step(now=pair.t)
    assert not pair.pred.refused and pair.pred.last_refusal is None


# A verb made up for the test: nudge a joint's target by dq.


@dataclass(frozen=True)
class Nudge:
    joint: str
    dq: float
    station: str | None = None


@dataclass(frozen=True)
class NudgeReply:
    joint: str
    q: float


@pytest.fixture
def toy_verb() -> Iterator[verbs.VerbSpec]:
    spec = verbs.register(verbs.VerbSpec("nudge", Nudge, NudgeReply, predicted=True, payload='`{"joint", "dq"}`',
                                         effect='`{"ok": true, "joint", "q"}`'))

    @handlers.handler("nudge")
    def _nudge(ctx: handlers.VerbContext, cmd: Nudge) -> NudgeReply:
        q = float(ctx.loop.servos.target[ctx.loop.world.joint_index[cmd.joint]]) + cmd.dq
        ctx.loop.set_joint_target(cmd.joint, q)
        return NudgeReply(cmd.joint, q)

    yield spec
    handlers.unregister_handler("nudge")
    verbs.unregister("nudge")
    handlers.check_registry()


def test_a_new_verb_registered_once_is_served_by_the_node_and_applied_by_the_predictor(
        toy_verb: verbs.VerbSpec, world: World, model_world: World) -> None:
    handlers.check_registry()
    pair = Pair(world, model_world)  # nodes made after the registration list it
    try:
        info = codec.decode(m.Info, pair.node.bus.request("fts/info", b""))
        assert "nudge" in info.verbs
        i = pair.node.loop.world.joint_index["fts_head_pan"]
        start = float(pair.node.loop.servos.target[i])
        reply, refusal = pair.command("nudge", {"joint": "fts_head_pan", "dq": 0.2, "station": "afd"})
        assert reply.ok and reply.data == {"joint": "fts_head_pan", "q": pytest.approx(start + 0.2)}
        assert refusal is None
        assert pair.pred.loop.servos.target[i] == pytest.approx(start + 0.2), "the predictor applied it too"
        reply, refusal = pair.command("nudge", {"joint": "fts_head_pan"})
        assert not reply.ok and refusal == f"nudge: {reply.error}" and "missing field 'dq'" in reply.error
        assert "| `nudge` |" in schema.verb_table()
    finally:
        pair.node.close()


def test_the_station_health_says_what_the_predictor_refused(pair: Pair) -> None:
    from workstation_ui.views.phantoms import refusals_text

    assert refusals_text(pair.pred.refused, pair.pred.last_refusal) == "none"
    pair.command("joint_target", {"joint": "fts_head_pan", "q": 99.0})
    pair.command("mode", {"arm": "rms", "mode": "direct_drive"})
    pair.command("joint_target", {"joint": "fts_head_pan", "q": 99.0})
    text = refusals_text(pair.pred.refused, pair.pred.last_refusal)
    assert text.startswith("3 (joint_target 2, mode 1) · last: joint_target: target 99"), text


@pytest.mark.parametrize("shaper", ["off", "digital"])
def test_a_shaped_rms_step_is_predicted_as_the_robot_will_fly_it(world, shaper: str) -> None:  # noqa: ANN001
    """Issue 15 item 4: the predictor applies the same command shaping to the station's RMS commands, so the
    phantom still leads the delayed arm: a single-joint rate step at 1.5 s each way, shaped or not, predicted at
    robot time T where the robot's joint is when it gets to T."""
    h = Harness(world, d_up=1.5, d_down=1.5)
    # The step raises the arm toward the overhead keep-out box, inside 5 ft of it, where the clearance rules would
    # slow it (tests/test_server/test_avoidance.py); this is about shaping: CLEARANCE INHIBIT, which the predictor
    # takes from telemetry.
    h.robot.set_clearance_inhibit(True)
    if shaper != "off":
        h.command("shaping", {"shaper": shaper, "freq_hz": 0.3})
    h.command("mode", {"arm": "rms", "mode": "single_joint"})
    h.run(2.0)  # the first telemetry is in: the predictor runs from it
    assert h.pred.loop.avoidance.inhibited
    joint = "rms_shoulder_pitch"
    i = idx(h, joint)
    start = h.robot.world.q()[i]
    rate = float(h.robot.servos.rate_limit[i])
    predictions: list[tuple[float, float]] = []
    lead: list[float] = []  # the phantom ahead of what the station sees
    t0 = h.t

    def each() -> None:
        h.send_input("rms_joint", {"joint": joint, "rate": rate if h.t - t0 < 3.0 else 0.0})
        predictions.append((h.t + h.d_up, h.pred.joint_q()[joint]))
        lead.append(predictions[-1][1] - h.delayed.joints[joint].q)

    h.run(12.0, each)
    assert h.robot.rate_modes.shaping.state()["shaper"] == shaper
    moved = h.robot.world.q()[i] - start
    assert moved == pytest.approx(rate * 3.0, rel=0.05), "the robot flew the step"
    errors = [abs(q - h.truth_at(t)[i]) for t, q in predictions if t <= h.t]
    assert len(errors) > 400
    worst = math.degrees(max(errors))
    print(f"{shaper}: worst prediction error {worst:.3f} deg over {len(errors)} samples, {h.pred.resyncs} re-syncs")
    assert worst < 0.01 * math.degrees(moved), "the phantom is where the arm will be, shaped tail included"
    # While the command plays out the phantom leads what the station sees by about the round trip's travel.
    assert max(lead) > 0.5 * rate * (h.d_up + h.d_down), "the phantom leads the delayed arm"
    assert abs(lead[-1]) < math.radians(0.01), "and they coincide at rest"


def test_shaping_chosen_elsewhere_is_taken_from_telemetry(world) -> None:  # noqa: ANN001
    """Another station sets the shaping (the predictor never saw the command): the first re-sync after
    telemetry shows it makes the model shape the same way; until then the model did not."""
    h = Harness(world, d_up=1.0, d_down=1.0)
    h.run(2.5)
    assert h.pred.loop.rate_modes.shaping.settings.shaper == "off"
    h.command("shaping", {"shaper": "zvd", "freq_hz": 0.4}, predicted=False)
    h.run(h.d_up + h.d_down + h.pred.resync_interval_s + 0.2)
    settings = h.pred.loop.rate_modes.shaping.settings
    assert (settings.shaper, settings.freq_hz) == ("zvd", 0.4)
    assert h.robot.rate_modes.shaping.settings == settings
