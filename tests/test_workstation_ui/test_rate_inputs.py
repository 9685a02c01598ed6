"""The station's rate-commanded inputs, pure model: hand-controller settings from POS CTL, the RMS JNT page
and its rms_joint stream, the hand-controller gizmo's thc/rhc stream, the fly-to target, grippers."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.cw import CautionWarning
from workstation_ui.model.hand_controllers import quat_to_matrix
from workstation_ui.model.panel_config import load_panel_config
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel

RMS_RATES = {"rms_shoulder_yaw": 0.02, "rms_shoulder_pitch": 0.02, "rms_elbow_pitch": 0.03,
             "rms_wrist_pitch": 0.04, "rms_wrist_yaw": 0.04, "rms_wrist_roll": 0.05}
INFO = m.Info(
    version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(),
    joints=(*(m.JointInfo(n, "rms", "hinge", -3.0, 3.0, r) for n, r in RMS_RATES.items()),
            m.JointInfo("fts_left_gripper", "fts_left", "slide", 0.0, 0.04, 0.05),
            m.JointInfo("fts_right_gripper", "fts_right", "slide", 0.001, 0.05, 0.05)),
    cartesian={"rms": m.CartesianInfo(0.6, 0.04, 0.1, 0.02, 0.2),
               "fts_left": m.CartesianInfo(0.15, 0.26, 0.25, 0.02, 0.2)},
)
# A hand-controller frame yawed 90 deg: its x is the world's y.
YAWED = (0.5, 1.0, 2.0, math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))
EE = (-3.0, 2.0, 4.0, 1.0, 0.0, 0.0, 0.0)


@pytest.fixture
def served():
    """A model whose robot side accepts every command and records (verb, body without discretes)."""
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        body.pop("discretes")
        sent.append((Keys().verb_of(req.key), body))
        req.reply(b'{"ok": true}')

    bus.serve("fts/station/*/cmd/*", serve)
    clock = Clock()
    model = StationModel("afd", BusCommandSink(bus), clock=clock)
    model.clock = clock  # type: ignore[attr-defined]
    return model, sent


def telemetry(model: StationModel, rms: str = "hold", left: str = "hold", estop: bool = False,
              hc: m.HcState | None = m.HcState("rms", "tool", None, "coarse"), **extra) -> m.State:
    """The next state after the model's last, applied; ``extra`` sets any other State field."""
    seq = model.state.seq + 1 if model.state else 1
    fields: dict = dict(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq, joints={},
                        mode={"fts_left": left, "fts_right": "hold", "rms": rms}, estop=estop, hc=hc,
                        poses={"hc_frame": YAWED, "rms_end_effector": EE})
    s = m.State(**{**fields, **extra})
    model.apply_state(s)
    return s


def find(model: StationModel, *legend: str) -> tuple[int, int]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend == legend:
                return r, c
    raise AssertionError(f"no switch {legend} on page {model.page}")


def state_of(model: StationModel, *legend: str) -> str:
    r, c = find(model, *legend)
    return model.panel_state().switches[r][c].state


def samples(model: StationModel) -> dict[str, object]:
    return dict(model.input_samples())


# --- POS CTL: the hand-controller setting --------------------------------------------------------------


def test_frame_and_rate_switches_send_hand_controller_commands(served) -> None:
    model, sent = served
    model.page = "POS CTL"
    for legend in (("FRAME", "TOOL"), ("VERNIER",), ("FRAME", "CAMERA"), ("COARSE",), ("FRAME", "BODY")):
        assert model.press(*find(model, *legend)) is None
    assert sent == [("hand_controller", {"frame": "tool", "station": "afd"}),
                    ("hand_controller", {"scale": "vernier", "station": "afd"}),
                    # the camera frame is the camera on the primary monitor
                    ("hand_controller", {"frame": "camera", "camera": "fts_head", "station": "afd"}),
                    ("hand_controller", {"scale": "coarse", "station": "afd"}),
                    ("hand_controller", {"frame": "body", "station": "afd"})]


def test_frame_camera_is_disabled_while_the_primary_monitor_shows_nothing(served) -> None:
    model, sent = served
    model.cameras.route("primary", None)
    model.page = "POS CTL"
    assert state_of(model, "FRAME", "CAMERA") == "disabled"
    assert "disabled" in (model.press(*find(model, "FRAME", "CAMERA")) or "")
    assert sent == []
    model.cameras.route("primary", "bay_aft_port")
    assert model.press(*find(model, "FRAME", "CAMERA")) is None
    assert sent[-1] == ("hand_controller", {"frame": "camera", "camera": "bay_aft_port", "station": "afd"})


def test_hc_switches_pick_the_arm_the_hand_controllers_fly(served) -> None:
    model, sent = served
    model.page = "POS CTL"
    model.press(*find(model, "HC L"))
    model.press(*find(model, "HC RMS"))
    model.press(*find(model, "HC R"))
    assert [b for _, b in sent] == [{"arm": a, "station": "afd"} for a in ("fts_left", "rms", "fts_right")]
    assert {v for v, _ in sent} == {"hand_controller"}


def test_switch_states_follow_the_robot_sides_hc_once_it_reports_it(served) -> None:
    model, _ = served
    model.page = "POS CTL"
    model.press(*find(model, "FRAME", "TOOL"))
    model.press(*find(model, "VERNIER"))
    # No state yet: the local settings show.
    assert state_of(model, "FRAME", "TOOL") == "latched" and state_of(model, "VERNIER") == "latched"
    assert state_of(model, "HC RMS") == "latched"
    # The robot side reports otherwise (its command was refused, or another station changed it): truth wins.
    telemetry(model, hc=m.HcState("fts_right", "body", None, "coarse"))
    assert state_of(model, "FRAME", "BODY") == "latched" and state_of(model, "FRAME", "TOOL") == "unlit"
    assert state_of(model, "COARSE") == "latched" and state_of(model, "VERNIER") == "unlit"
    assert state_of(model, "HC R") == "latched" and state_of(model, "HC RMS") == "unlit"
    assert state_of(model, "HC L") == "unlit"
    # A camera frame on the primary's camera is latched; on another camera (primary re-routed) only lit.
    telemetry(model, hc=m.HcState("fts_right", "camera", "fts_head", "vernier"))
    assert state_of(model, "FRAME", "CAMERA") == "latched" and state_of(model, "VERNIER") == "latched"
    model.cameras.route("primary", "bay_fwd_port")
    assert state_of(model, "FRAME", "CAMERA") == "lit"


def test_status_line_shows_the_hc_setting_and_the_fly_to(served) -> None:
    model, _ = served
    telemetry(model, left="cartesian", hc=m.HcState("fts_left", "camera", "bay_aft_port", "vernier"))
    # In a hand-controller mode with nothing touching the gizmo it is not "flying" (issue 20's walk-through).
    assert model.arms.hc_status() == "fts_left · camera AFT P · vernier (centred)"
    model.arms.gizmo_grab()
    assert model.arms.hc_activity() == "centred", "grabbed but not yet moved off centre"
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + (0.0, 0.05, 0.0), YAWED[3:])
    assert model.arms.hc_status() == "fts_left · camera AFT P · vernier (flying)"
    model.arms.gizmo_release()
    assert model.arms.hc_activity() == "centred"
    telemetry(model, left="cartesian", hc=m.HcState("fts_left", "tool", None, "coarse"),
              inputs={"thc": m.InputStatus(source="ssf/driver")})
    assert model.arms.hc_activity() == "driven by ssf/driver"
    assert model.rms.fly_to_status() is None
    telemetry(model, rms="auto_sequence", hc=m.HcState("fts_left", "tool", None, "coarse"))
    assert model.arms.hc_status() == "fts_left · tool · coarse (idle)" and model.rms.fly_to_status() == "target placed"
    telemetry(model, rms="auto_sequence", fly_to=m.FlyToState((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), "settling"))
    assert model.rms.fly_to_status() == "settling"


# --- grippers ----------------------------------------------------------------------------------------------


def test_grip_switches_drive_the_gripper_to_its_limits_from_info(served) -> None:
    model, sent = served
    model.page = "POS CTL"
    assert state_of(model, "L GRIP", "OPEN") == "disabled"  # limits unknown until fts/info
    assert "disabled" in (model.press(*find(model, "L GRIP", "OPEN")) or "") and sent == []
    model.apply_info(INFO)
    model.press(*find(model, "L GRIP", "OPEN"))
    model.press(*find(model, "R GRIP", "CLOSE"))
    assert sent == [("joint_target", {"joint": "fts_left_gripper", "q": 0.04, "station": "afd"}),
                    ("joint_target", {"joint": "fts_right_gripper", "q": 0.001, "station": "afd"})]
    telemetry(model, joints={"fts_left_gripper": m.JointSample(0.039, 0.0),
                             "fts_right_gripper": m.JointSample(0.03, 0.0)})
    assert state_of(model, "L GRIP", "OPEN") == "latched" and state_of(model, "L GRIP", "CLOSE") == "unlit"
    assert state_of(model, "R GRIP", "CLOSE") == "unlit"  # half way: neither


# --- RMS JNT: single joint, direct and backup drive ----------------------------------------------------------


def test_rms_jnt_is_reached_from_main_and_by_the_joint_drive_modes_on_mode(served) -> None:
    model, sent = served
    assert model.press(*find(model, "RMS", "JNT")) is None and model.page == "RMS JNT"
    model.press(*find(model, "MAIN"))
    model.press(*find(model, "MODE"))
    assert model.press(*find(model, "SINGLE", "JOINT")) is None
    assert sent[-1] == ("mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})
    assert model.page == "RMS JNT"
    model.page = "MODE"
    model.press(*find(model, "ORB", "UNLD"))
    assert model.page == "MODE"  # other modes stay on MODE


def test_rms_joint_streams_the_selected_joint_at_its_rate_limit_while_driving(served) -> None:
    model, sent = served
    model.apply_info(INFO)
    model.page = "RMS JNT"
    telemetry(model, rms="single_joint")
    assert samples(model) == {}  # no joint selected: nothing to drive
    assert state_of(model, "DRIVE", "+") == "disabled"
    model.press(*find(model, "ELBOW", "PITCH"))
    assert state_of(model, "ELBOW", "PITCH") == "latched" and state_of(model, "SHLDR", "YAW") == "unlit"
    assert samples(model) == {"rms_joint": m.RmsJointInput("rms_elbow_pitch", 0.0, "afd", "onscreen")}  # at rest: zeros
    model.press(*find(model, "DRIVE", "+"))
    assert samples(model)["rms_joint"] == m.RmsJointInput("rms_elbow_pitch", 0.03, "afd", "onscreen")
    assert state_of(model, "DRIVE", "+") == "latched" and state_of(model, "DRIVE", "-") == "unlit"
    model.press(*find(model, "DRIVE", "-"))
    assert samples(model)["rms_joint"].rate == pytest.approx(-0.03)
    model.press(*find(model, "STOP"))
    assert samples(model)["rms_joint"].rate == 0.0 and state_of(model, "DRIVE", "-") == "unlit"
    assert {v for v, _ in sent} == set()  # the drive is a stream, never a command


def test_vernier_scales_the_joint_drive_by_the_rms_vernier_factor(served) -> None:
    model, _ = served
    model.apply_info(INFO)
    telemetry(model, rms="single_joint", hc=m.HcState("rms", "tool", None, "vernier"))
    model.rms.select_rms_joint("rms_wrist_roll")
    model.rms.drive_rms_joint(-1)
    assert samples(model)["rms_joint"].rate == pytest.approx(-0.05 * 0.1)
    telemetry(model, rms="single_joint", hc=m.HcState("rms", "tool", None, "coarse"))
    assert samples(model)["rms_joint"].rate == pytest.approx(-0.05)


def test_changing_the_joint_stops_the_drive(served) -> None:
    model, _ = served
    model.apply_info(INFO)
    model.page = "RMS JNT"
    telemetry(model, rms="direct_drive")
    model.press(*find(model, "SHLDR", "PITCH"))
    model.press(*find(model, "DRIVE", "-"))
    assert samples(model)["rms_joint"].rate == pytest.approx(-0.02)
    model.press(*find(model, "SHLDR", "PITCH"))  # the same joint again: keeps driving
    assert samples(model)["rms_joint"].rate == pytest.approx(-0.02)
    model.press(*find(model, "WRIST", "YAW"))
    assert samples(model)["rms_joint"] == m.RmsJointInput("rms_wrist_yaw", 0.0, "afd", "onscreen")


def test_leaving_the_joint_drive_modes_stops_the_drive_and_the_stream(served) -> None:
    model, _ = served
    model.apply_info(INFO)
    telemetry(model, rms="single_joint")
    model.rms.select_rms_joint("rms_elbow_pitch")
    model.rms.drive_rms_joint(1)
    telemetry(model, rms="hold")
    assert "rms_joint" not in samples(model)
    model.rms.drive_rms_joint(1)  # DRIVE outside the modes does nothing
    telemetry(model, rms="single_joint")
    assert samples(model)["rms_joint"].rate == 0.0  # back in the mode: at rest, not resuming
    model.rms.drive_rms_joint(1)
    telemetry(model, rms="backup_drive")  # one joint-drive mode to another also stops it
    assert samples(model)["rms_joint"].rate == 0.0


def test_estop_stops_the_drive_at_once_and_while_latched(served) -> None:
    model, sent = served
    model.apply_info(INFO)
    telemetry(model, rms="single_joint")
    model.rms.select_rms_joint("rms_elbow_pitch")
    model.rms.drive_rms_joint(1)
    model.press_estop()
    assert sent[-1][0] == "estop" and samples(model)["rms_joint"].rate == 0.0
    model.rms.drive_rms_joint(1)
    telemetry(model, rms="single_joint", estop=True)
    model.rms.drive_rms_joint(1)
    assert model.rms.rms_drive == 0


def test_joint_drive_needs_the_rate_limits_from_info(served) -> None:
    model, _ = served
    telemetry(model, rms="single_joint")
    model.rms.select_rms_joint("rms_elbow_pitch")
    model.rms.drive_rms_joint(1)
    assert samples(model)["rms_joint"].rate == 0.0 and not model.rms.joint_drive_ready()


# --- the hand-controller gizmo's stream ----------------------------------------------------------------------


def test_thc_and_rhc_stream_while_the_hc_arm_is_in_a_hand_controller_mode(served) -> None:
    model, _ = served
    telemetry(model, left="cartesian", hc=m.HcState("rms", "tool", None, "coarse"))
    assert samples(model) == {}  # the hand controllers fly the RMS, which holds
    telemetry(model, left="cartesian", hc=m.HcState("fts_left", "tool", None, "coarse"))
    assert samples(model) == {"thc": m.TranslationInput((0.0, 0.0, 0.0), "afd", "onscreen"),
                              "rhc": m.RotationInput((0.0, 0.0, 0.0), "afd", "onscreen")}
    assert model.arms.gizmo.anchor == YAWED
    r = quat_to_matrix(YAWED[3:])
    model.arms.gizmo_grab()
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + r @ (0.075, 0.0, -0.03), YAWED[3:])
    np.testing.assert_allclose(samples(model)["thc"].v, (0.5, 0.0, -0.2), atol=1e-12)
    assert samples(model)["rhc"].w == (0.0, 0.0, 0.0)
    model.arms.gizmo_release()
    assert samples(model)["thc"].v == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("mode", ["orbiter_unloaded", "orbiter_loaded", "end_effector", "payload"])
def test_every_rms_hand_controller_mode_streams(served, mode: str) -> None:
    model, _ = served
    telemetry(model, rms=mode)
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + quat_to_matrix(YAWED[3:]) @ (0.0, 0.75, 0.0), YAWED[3:])
    np.testing.assert_allclose(samples(model)["thc"].v, (0.0, 0.5, 0.0), atol=1e-12)  # RMS: 1.5 m full scale


def test_leaving_the_hand_controller_mode_or_estop_lets_go(served) -> None:
    model, _ = served
    telemetry(model, rms="end_effector")
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + (0.0, 0.3, 0.0), YAWED[3:])
    assert model.arms.gizmo.dragging
    telemetry(model, rms="auto_sequence")
    assert not model.arms.gizmo.dragging and "thc" not in samples(model)
    telemetry(model, rms="end_effector")
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + (0.0, 0.3, 0.0), YAWED[3:])
    model.press_estop()
    assert samples(model)["thc"].v == (0.0, 0.0, 0.0)


def test_stale_telemetry_zeroes_every_rate_input(served) -> None:
    model, _ = served
    model.apply_info(INFO)
    telemetry(model, rms="single_joint", left="cartesian", hc=m.HcState("fts_left", "tool", None, "coarse"))
    model.arms.gizmo_drag(np.asarray(YAWED[:3]) + (0.0, 0.03, 0.0), YAWED[3:])
    model.rms.select_rms_joint("rms_wrist_pitch")
    model.rms.drive_rms_joint(1)
    assert samples(model)["thc"].v != (0.0, 0.0, 0.0) and samples(model)["rms_joint"].rate > 0.0
    model.clock.t += 1.0  # type: ignore[attr-defined]
    assert not model.core.link_ok()
    out = samples(model)
    assert out["thc"].v == (0.0, 0.0, 0.0) and out["rms_joint"].rate == 0.0


# --- fly-to -------------------------------------------------------------------------------------------------


def test_the_fly_to_target_starts_on_the_end_effector_and_fly_to_sends_it(served) -> None:
    model, sent = served
    model.page = "POS CTL"
    telemetry(model, rms="hold")
    assert model.rms.fly_target is None and state_of(model, "FLY TO") == "disabled"
    assert model.rms.fly_to_send() is None and sent == [] and "AUTO SEQ" in model.log[-1].text
    telemetry(model, rms="auto_sequence")
    assert model.rms.fly_target is not None and model.rms.fly_target.position == EE[:3]
    serial = model.rms.fly_target_serial
    turn = (math.cos(0.1), 0.0, math.sin(0.1), 0.0)
    model.rms.set_fly_target((-2.5, 2.0, 4.5), turn)
    telemetry(model, rms="auto_sequence", poses={"rms_end_effector": (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)})
    assert model.rms.fly_target.position == (-2.5, 2.0, 4.5)  # the arm moving does not move the operator's target
    assert model.rms.fly_target_serial == serial
    assert model.press(*find(model, "FLY TO")) is None
    verb, body = sent[-1]
    assert verb == "fly_to" and body["position"] == [-2.5, 2.0, 4.5]
    np.testing.assert_allclose(body["quat"], turn, atol=1e-12)
    assert codec.from_data(m.FlyToCommand, body).position == (-2.5, 2.0, 4.5)  # the contract's shape
    telemetry(model, rms="auto_sequence", fly_to=m.FlyToState((-2.5, 2.0, 4.5), turn, "flying"))
    assert state_of(model, "FLY TO") == "lit"
    telemetry(model, rms="auto_sequence", fly_to=m.FlyToState((-2.5, 2.0, 4.5), turn, "arrived"))
    assert state_of(model, "FLY TO") == "latched"
    telemetry(model, rms="hold")
    assert model.rms.fly_target is None
    telemetry(model, rms="auto_sequence")  # entering again starts from the end effector again
    assert model.rms.fly_target.position == EE[:3] and model.rms.fly_target_serial == serial + 1


def test_the_fly_to_target_ignores_drags_outside_auto_sequence_and_bad_poses(served) -> None:
    model, _ = served
    telemetry(model, rms="hold")
    model.rms.set_fly_target((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    assert model.rms.fly_target is None
    telemetry(model, rms="auto_sequence")
    model.rms.set_fly_target((math.inf, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0))
    assert model.rms.fly_target.position == EE[:3]


# --- caution and warning -----------------------------------------------------------------------------------


def test_drive_bypass_ik_failure_singularity_and_input_stale_have_annunciators() -> None:
    cw = CautionWarning(load_panel_config().annunciators)
    for t in (1.0, 1.5):  # INPUT STALE is debounced: it holds its minimum time (workstation_ui/model/cw.py)
        cw.update(["drive_bypass/direct_drive", "singularity/rms", "input_stale/rms_joint"], [], t)
    lit = {a.definition.legend: a.definition.level for a in cw.annunciators.values() if a.lit}
    assert lit == {"DRIVE BYPASS": "caution", "SINGULAR": "caution", "INPUT STALE": "caution"}
    assert not cw.audible
    cw.update(["ik_failure/fts_left"], [], 2.0)
    assert cw.annunciators["ik"].active and cw.audible  # the arm holds on an IK failure: a warning


def test_a_replaced_hc_state_keeps_the_gizmo_anchor_current(served) -> None:
    model, _ = served
    s = telemetry(model, rms="payload")
    moved = (*YAWED[:2], 5.0, *YAWED[3:])
    model.apply_state(msgspec.structs.replace(s, seq=s.seq + 1, wall_time=s.wall_time + 1, poses={"hc_frame": moved}))
    assert model.arms.gizmo.anchor == moved and model.arms.hc_active_arm() == "rms"
