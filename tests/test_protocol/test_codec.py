"""Every contract message round-trips through the codec, and bad input is refused with a reason."""

from __future__ import annotations

import json
import math

import msgspec
import pytest
from hypothesis import given
from hypothesis import strategies as st

from server.protocol import ProtocolError, codec, verbs
from server.protocol import messages as m

SAMPLES = [
    m.JointSample(q=0.25, qd=-0.5),
    m.Annunciation(id="estop", level="warning", text="EMERGENCY STOP"),
    m.State(
        seq=7, sim_time=1.25, wall_time=1.7e9, joints={"rms_shoulder_yaw": m.JointSample(0.1, 0.0)},
        mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=True,
        cw=(m.Annunciation("estop", "warning", "EMERGENCY STOP"),), authority="afd",
    ),
    m.Estop(), m.Estop(station="ssf"), m.Reset(station="afd"),
    m.JointTarget(joint="rms_elbow_pitch", q=-0.5, station="afd"),
    m.MinimasterInput(q=(0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6), freeze=True, grip="close"),
    m.TranslationInput(v=(0.1, 0.0, -1.0), source="spacemouse"),
    m.RmsTip(deflection=(0.01, -0.002, 0.03), deflection_m=0.0317, vibration_m=0.012),
    m.ClearancePair(a="fts_left_hand", b="payloads", object="receptacle", distance_m=0.04,
                    point_a=(-9.8, 0.6, -0.3), point_b=(-9.8, 0.6, -0.34), level="caution", rule="hand_contact",
                    caution_m=0.1, stop_m=0.02),
    m.ClearanceState(range_m=2.0, pairs=(m.ClearancePair(a="rms_booms", b="orbiter", object="bay_longeron_port",
                                                         distance_m=0.55, point_a=(0.0, 2.2, 0.5),
                                                         point_b=(0.0, 2.3, 0.0)),),
                     min_m={"rms": 0.55}, scale={"rms": 0.4}, inhibit=True),
    m.Region(name="overhead_stay_out", kind="keep_out", shape="box", position=(-6.0, 0.0, 4.0),
             quat=(1.0, 0.0, 0.0, 0.0), size=(1.0, 1.0, 0.5)),
    m.InputStatus(source="afd/onscreen", rate_hz=50.0, age_s=0.01, selected=None,
                  heard={"afd/onscreen": 50.0, "ops/replay": 30.0}, refused={"ops/replay": 120}),
    m.RotationInput(w=(0.0, 0.5, 0.0), station="afd"),
    m.Switch(legend=("CAM", "SEL"), state="latched"),
    m.PdpPress(station="afd", row=2, col=4),
    m.SetDiscretes(station="afd"),
    m.SetMode(arm="rms", mode="orbiter_loaded", station="afd"),
    m.PanelState(station="afd", page="MAIN",
                 switches=tuple(tuple(m.Switch(legend=(f"R{r}C{c}",)) for c in range(5)) for r in range(4)),
                 monitors={"primary": "fts_head", "secondary_1": None, "secondary_2": "rms_wrist"},
                 master_alarm=True, seq=4, wall_time=1.0),
    m.JointInfo(name="fts_left_gripper", group="fts_left", kind="slide", lower=0.0, upper=0.05, rate_limit=0.05),
    m.PtzSample(pan=-12.5, tilt=3.0, fovy=40.0),
    m.CameraPtz(camera="bay_aft_port", pan=10.0, fovy=20.0, station="afd"),
    m.LightLevel(light="bay_flood_aft_port", level=m.LIGHT_DIM_LEVEL),
    m.VideoRequest(cameras=("fts_head", "rms_wrist"), ttl_s=10.0),
    m.VideoFrame(seq=3, sim_time=1.5, camera="fts_head", width=320, height=240, wall_time=1.7e9),
    m.PtzInfo(pan=(-170.0, 170.0), tilt=(-80.0, 80.0), fovy=(8.0, 60.0), pan_rate=15.0, tilt_rate=15.0,
              zoom_rate=10.0),
    m.VideoInfo(rate_hz=10.0, width=320, height=240, cameras=("fts_head",)),
    # issue 20 (cameras): a neck camera's PTZ info names the joints that point it
    m.PtzInfo(pan=(-170.0, 170.0), tilt=(-90.0, 45.0), fovy=(10.0, 60.0), pan_rate=30.0, tilt_rate=30.0,
              zoom_rate=10.0, joints=("fts_head_pan", "fts_head_tilt")),
    m.MoveTool(arm="fts_right", position=(0.0, 0.0, 0.1), quat=(1.0, 0.0, 0.0, 0.0), frame="receptacle_target",
               until_contact=25.0),
    m.GraspCommand(arm="fts_left", object="oru_spare", station="afd"),
    m.ProcedureCommand(action="start", name="oru_changeout", station="afd"),
    m.ProcedureStatus(name="oru_changeout", title="ORU changeout", state="confirm", step=3, steps=36,
                      emove="Take the spare", step_title="Grasp", message="confirm", progress=3 / 36),
    m.LinkState(delay_up_s=2.0, delay_down_s=2.0, jitter_s=0.1, loss=0.01, video_bps=2e5, in_flight=12),
    m.LinkCommand(delay_up_s=4.0, station="afd"),
    m.AuthorityPending(station="ssf", action="takeover", expires_in_s=4.5),
    m.AuthorityCommand(station="afd", action="request"),
    m.CommandLogEntry(seq=3, wall_time=1.7e9, sim_time=2.0, verb="mode", station="afd",
                      args={"arm": "rms", "mode": "hold"}, ok=False, error="why"),
    m.Heartbeat(station="script", wall_time=1.7e9),
    m.AuthorityInfo(required=False, takeover_timeout_s=10.0, request_timeout_s=30.0, holder_timeout_s=5.0,
                    free_verbs=("estop",)),
    m.HcState(arm="fts_left", frame="camera", camera="fts_head", scale="vernier"),
    m.FlyToState(position=(-5.0, 1.0, 3.0), quat=(1.0, 0.0, 0.0, 0.0), status="settling"),
    m.HandController(frame="tool", scale="coarse", station="afd"),
    m.FlyToCommand(position=(-5.0, 1.0, 3.0), quat=(0.0, 1.0, 0.0, 0.0)),
    m.RmsJointInput(joint="rms_elbow_pitch", rate=-0.01),
    m.CartesianInfo(max_linear=0.6, max_angular=0.04, vernier=0.1, deadband=0.02, stale_after_s=0.2,
                    loaded_linear=0.06, loaded_angular=0.004),
    m.Info(version="0.1.0", contract=1, joints=(m.JointInfo("a", "rms", "hinge", -1.0, 1.0, 0.1),),
           cameras=("rms_wrist",), lights=("bay_flood_fwd_port",), modes={"rms": ("hold",)},
           verbs=("estop",), procedures=(), link={"delay_up_s": 0.0}, state_rate_hz=60.0, physics_dt=0.002),
    # command replies (the fields beside "ok": true)
    m.EstopReply(estop=True),
    m.JointTargetReply(joint="rms_elbow_pitch", q=-0.5),
    m.CameraPtzReply(camera="bay_aft_port", pan=10.0, tilt=0.0, fovy=20.0),
    m.LightReply(light="bay_flood_aft_port", level=m.LIGHT_DIM_LEVEL),
    m.VideoRequestReply(cameras=("fts_head",), ttl_s=5.0, rate_hz=10.0, width=320, height=240),
    m.DiscretesReply(discretes={"direct_drive_enable": True}),
    m.ModeReply(arm="rms", mode="single_joint"),
    m.HandControllerReply(arm="rms", frame="body", camera=None, scale="coarse"),
    m.FlyToReply(position=(-5.0, 1.0, 3.0), status="flying"),
    m.MoveToolReply(arm="fts_left", position=(0.1, 0.2, 0.3), status="flying"),
    m.GraspReply(arm="fts_left", object="oru"),
    m.ReleaseReply(arm="fts_left", released=None),
    m.AuthorityReply(holder="afd", outcome="granted", pending=m.AuthorityPending("ssf", "request", 29.0)),
    m.LinkReply(delay_up_s=1.0, delay_down_s=1.0, jitter_s=0.0, loss=0.0, video_bps=0.0),
    m.ProcedureReply(status=m.ProcedureStatus(name="oru_changeout", state="running", steps=36)),
    m.ProcedureReply(procedures=(m.ProcedureInfo("oru_changeout", "ORU changeout", "swap it", ("estop clear",),
                                                 (m.ProcedureStepInfo("Approach", "Fly", "move_tool", False),)),)),
    m.ProcedureStepInfo("Seat", "Seat the ORU", "move_tool", True),
    m.ProcedureInfo("stow", "Stow", "both arms home", (), ()),
    m.PdpPressReply(page="MAIN"),
    m.Wrench(force=(1.0, -2.0, -30.5), torque=(0.1, 0.0, -0.2), level="limit", limiting=True),
    m.ForceSensorInfo(arm="fts_left", frame="fts_left_tool", force_limit_n=67.0, torque_limit_nm=10.0,
                      force_overload_n=89.0, torque_overload_nm=15.0, force_range_n=445.0, torque_range_nm=50.0,
                      filter_hz=10.0, source="JL-02"),
    m.ComplianceGains(stiffness=(300.0, 300.0, 1000.0, 30.0, 30.0, 30.0)),
    m.MoveTool(arm="fts_left", position=(0.1, 0.2, 0.3), quat=(1.0, 0.0, 0.0, 0.0), until_contact=30.0,
               comply=m.ComplianceGains(damping=(1.0, 2.0, 3.0, 4.0, 5.0, 6.0))),
    m.ForceFeedback(device="minimaster/left", seq=12, sim_time=3.5, wall_time=1.7e9, sensor="fts_left",
                    force=(0.2, 0.0, -6.1), torque=(0.0, 0.01, 0.0), scale=0.2, torque_scale=0.2, saturated=False),
    m.TareReply(sensors=("fts_left",), bias={"fts_left": (0.8, -0.5, 1.1, 0.02, -0.03, 0.01)}),
    m.FeedbackDeviceInfo(force_scale=0.2, torque_scale=0.2, max_force_n=10.0, max_torque_nm=1.0, axes="body"),
    m.ReplayCommand(action="seek", t=12.5),
    m.RecordingStatus(recorder="fts-afd", recording=False, path="runs/fts-afd-20261218-041500-001.mcap", files=1,
                      bytes=5_000_000, messages=12_000, error="recording stopped: No space left on device",
                      live_port=8765, wall_time=1.7e9),
    m.ReplayEvent(t=41.0, kind="procedure", label="step 3: Seat the ORU"),
    m.StepTime(step=2, emove="Grasp", title="Grasp the ORU", seconds=4.5),
    m.PeakWrench(force_n=12.0, torque_nm=0.5),
    m.ProcedureMetrics(name="stow", outcome="aborted", seconds=7.0, start_wall_time=1.7e9, message="operator abort",
                       move_and_wait_fraction=0.25, wait_s=1.0, move_s=3.0),
    m.ReplayStatus(file="run.mcap", duration_s=60.0, position_s=12.5, playing=True, speed=2.0,
                   start_wall_time=1.7e9, events=(m.ReplayEvent(t=3.0, kind="cw", label="PROXIMITY"),), seq=4),
    m.RunMetrics(start_wall_time=1.7e9, end_wall_time=1.7e9 + 60.0, task_time_s=60.0, move_and_wait_fraction=0.4,
                 wait_s=12.0, move_s=18.0, limit_time_s={"rate": 1.5}, cw_counts={"proximity": 2},
                 min_clearance_m={"rms": 0.8}, peak_wrench={"fts_left": m.PeakWrench(force_n=30.0, torque_nm=2.0)},
                 procedures=(m.ProcedureMetrics(name="oru_changeout", outcome="completed", seconds=50.0,
                                                steps=(m.StepTime(step=1, emove="Approach", title="Fly",
                                                                  seconds=10.0),)),), states=3600),
    m.ExperimentCommand(action="rate", rating="marginal", comment="lost it twice"),
    m.ExperimentSample(station="afd", run=3, t=12.5, target_seen_m=0.04, tool_seen_m=0.035, command=-0.5,
                       wall_time=1.7e9),
    m.ExperimentStatus(
        station="afd", phase="rating", protocol="ms05", subject="s01", session_dir="sessions/s01-20261218T080000",
        run=2, runs=10, elapsed_s=120.0, command=0.0, message="run 2: rate it", wall_time=1.7e9,
        condition=(c := m.ExperimentCondition(condition=1, attempt=2, attempts=2, loop_delay_s=2.0, predictor=True,
                                              filter=False, rate_limit=False, max_hz=0.03, duration_s=120.0,
                                              input="keys")),
        results=(m.ExperimentRun(run=1, condition=c, rating="satisfactory", kept=True, csv="run-01.csv",
                                 bound_hz=0.096, filter_corner_hz=0.32, start_wall_time=1.7e9,
                                 end_wall_time=1.7e9 + 120.0,
                                 metrics=m.TrackingMetrics(rms_error_m=0.03, lag_removed_error_m=0.01, lag_s=2.4,
                                                           move_and_wait_fraction=0.6, wait_s=30.0, move_s=20.0,
                                                           limit_s=0.0, limit_fraction=0.0, scored_s=110.0,
                                                           samples=3300)),)),
]
_status = SAMPLES[-1]
assert isinstance(_status, m.ExperimentStatus) and _status.results[0].metrics is not None
SAMPLES += [_status.results[0], _status.results[0].condition, _status.results[0].metrics]
# Issue 20, the RMS's D&C readouts.
SAMPLES += [m.RmsReadout(frame="end_effector", point="rms_end_effector", position=(-8.0, 0.0, 0.55),
                         attitude=(-1.57, 0.01, -0.02), linear_rate=(0.05, 0.0, -0.01), angular_rate=(0.0, 0.002, 0.0),
                         reach_m=7.63, envelope_m=10.668, payload_kg=450.0)]
# Command authority split by function (issue 20): the fields each message gained.
SAMPLES += [
    m.AuthorityCommand(action="takeover", station="ssf", functions=("rms", "cameras")),
    m.AuthorityReply(holder=None, outcome="granted rms; pending fts_left", pending=None,
                     functions={"rms": "granted", "fts_left": "pending"},
                     holders={"rms": "ssf", "fts_left": "afd", "fts_right": None, "cameras": None},
                     pending_functions={"fts_left": m.AuthorityPending("ssf", "request", 29.0)}),
    m.AuthorityInfo(required=False, takeover_timeout_s=10.0, request_timeout_s=30.0, holder_timeout_s=5.0,
                    free_verbs=("estop",), functions=("rms", "fts_left", "fts_right", "cameras"),
                    rules={"fly_to": "`rms`", "estop": "no"}),
    m.State(seq=8, sim_time=1.5, wall_time=1.7e9, joints={}, mode={"rms": "hold"}, estop=False,
            authority_functions={"rms": "afd", "fts_left": "ssf", "fts_right": None, "cameras": None},
            authority_pending_functions={"rms": m.AuthorityPending("ssf", "takeover", 4.0)}),
]
# Voice and typed commands (docs/voice.md).
SAMPLES += [m.SayCommand(text="flex right elbow 30 degrees"), m.SayCommand(run=3, station="afd"),
            m.SayReply(run=3, heard="flex right elbow 30 degrees", meaning="flex right elbow 30 degrees", state="echo",
                       finished=True, replies=("ready to flex right elbow 30 degrees; say execute",),
                       spoken=("ready to flex right elbow 30 degrees; say execute",),
                       pending="flex right elbow 30 degrees")]


@pytest.mark.parametrize("message", SAMPLES, ids=lambda s: type(s).__name__)
def test_every_message_round_trips(message: object) -> None:
    assert codec.decode(type(message), codec.encode(message)) == message


def test_every_message_class_has_a_round_trip_sample() -> None:
    classes = {obj for obj in vars(m).values() if isinstance(obj, type) and issubclass(obj, msgspec.Struct)}
    classes.discard(m.Reply)  # flattened on the wire; tested below
    classes.discard(m.Message)  # the base every message derives from
    # Robot verbs' requests and replies round-trip from live commands in tests/test_server/test_verbs.py.
    classes -= {t for spec in verbs.VERBS.values() if spec.served_by == "robot" for t in (spec.request, spec.reply)}
    assert classes <= {type(s) for s in SAMPLES}


def test_state_wire_format_matches_the_contract() -> None:
    data = json.loads(codec.encode(SAMPLES[2]))
    assert set(data) == {"seq", "sim_time", "wall_time", "joints", "mode", "estop", "cw", "authority", "cameras",
                         "lights", "discretes", "hc", "poses", "fly_to",
                         "authority_pending", "link", "goals", "grasped", "latched", "procedure", "shaping", "rms_tip",
                         "clearance", "inputs", "wrench", "compliance",
                         "rms_readout", "authority_functions", "authority_pending_functions"}
    assert data["joints"]["rms_shoulder_yaw"] == {"q": 0.1, "qd": 0.0}
    assert data["cw"][0] == {"id": "estop", "level": "warning", "text": "EMERGENCY STOP"}


def test_reply_flattens_data_and_reads_back() -> None:
    ok = m.Reply(ok=True, data={"joint": "x", "q": 1.0})
    assert ok.to_data() == {"ok": True, "joint": "x", "q": 1.0}
    assert m.Reply.from_obj(ok.to_data()) == ok
    bad = m.Reply(ok=False, error="unknown joint 'x'")
    assert bad.to_data() == {"ok": False, "error": "unknown joint 'x'"}
    assert m.Reply.from_obj(bad.to_data()) == bad
    assert not m.Reply.from_obj([1, 2]).ok


@pytest.mark.parametrize(
    ("payload", "fragment"),
    [
        (b"{", "malformed JSON"),
        (b'{"joint": "a", "q": NaN}', "non-finite"),
        (b'{"joint": "a", "q": Infinity}', "non-finite"),
        (b'{"joint": "a", "q": 1e999}', "number too large"),
        (b'{"joint": "a", "q": "1"}', "JointTarget.q: expected a number"),
        (b'{"joint": "a", "q": true}', "JointTarget.q: expected a number"),
        (b'{"joint": 3, "q": 1}', "JointTarget.joint: expected a string"),
        (b'{"joint": "a"}', "missing field 'q'"),
        (b'{"joint": "a", "q": 1, "speed": 2}', "unknown field 'speed'"),
        (b"[1, 2]", "expected an object"),
        (b"\xff\xfe", "not UTF-8"),
        (b" " * (codec.MAX_PAYLOAD_BYTES + 1), "exceeds"),
    ],
)
def test_bad_joint_target_payloads_are_refused_with_a_reason(payload: bytes, fragment: str) -> None:
    with pytest.raises(ProtocolError, match=fragment):
        codec.decode(m.JointTarget, payload)


def test_literal_and_tuple_lengths_are_enforced() -> None:
    with pytest.raises(ProtocolError, match="not one of"):
        codec.decode(m.MinimasterInput, b'{"q": [0,0,0,0,0,0,0], "grip": "squeeze"}')
    with pytest.raises(ProtocolError, match="expected 7 items"):
        codec.decode(m.MinimasterInput, b'{"q": [0,0,0]}')


def test_encoding_refuses_non_finite_numbers() -> None:
    with pytest.raises(ProtocolError):
        codec.encode(m.JointSample(q=math.nan, qd=0.0))


def _containers(c: st.SearchStrategy) -> st.SearchStrategy:
    """A named function, not a lambda: tests/hostile.py json_bytes says why."""
    return st.lists(c) | st.dictionaries(st.text(), c)


@given(st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
                    _containers, max_leaves=20))
def test_arbitrary_json_never_escapes_as_anything_but_protocol_error(obj: object) -> None:
    for cls in (m.JointTarget, m.State, m.MinimasterInput, m.Estop):
        try:
            codec.decode(cls, json.dumps(obj).encode())
        except ProtocolError:
            pass


def test_a_dict_value_is_named_by_its_key_and_huge_integers_are_refused_by_field() -> None:
    bad_joint = (b'{"seq": 1, "sim_time": 0, "wall_time": 0, "mode": {}, "estop": false, '
                 b'"joints": {"a": {"q": 1, "qd": 0}, "rms_wrist_roll": {"q": "x", "qd": 0}}}')
    with pytest.raises(ProtocolError, match=r"State\.joints\.rms_wrist_roll\.q: expected a number, got a string"):
        codec.decode(m.State, bad_joint)
    with pytest.raises(ProtocolError, match=r"PdpPress\.row: integer out of range"):
        codec.decode(m.PdpPress, b'{"station": "afd", "row": 1' + b"0" * 400 + b', "col": 0}')
    with pytest.raises(ProtocolError, match=r"PdpPress\.col: integer out of range"):
        codec.from_data(m.PdpPress, {"station": "afd", "row": 0, "col": -(2**70)})
    with pytest.raises(ProtocolError, match=r"JointTarget\.q: number too large"):
        codec.decode(m.JointTarget, b'{"joint": "a", "q": 1' + b"0" * 400 + b"}")


def test_parsed_data_is_validated_as_strictly_as_json() -> None:
    with pytest.raises(ProtocolError, match=r"JointTarget\.q: expected a number, got a boolean"):
        codec.from_data(m.JointTarget, {"joint": "a", "q": True})
    with pytest.raises(ProtocolError, match="MoveTool.position: expected 3 items, got 2"):
        codec.from_data(m.MoveTool, {"arm": "fts_left", "position": [0, 0], "quat": [1, 0, 0, 0]})
    with pytest.raises(ProtocolError, match="unknown field 'x'"):
        codec.from_data(m.Estop, {"x": 1})
    assert codec.from_data(m.JointTarget, {"joint": "a", "q": 1}).q == 1.0  # an integer is a number


def test_to_data_is_what_a_client_decoding_the_json_sees() -> None:
    data = codec.to_data(m.MoveToolReply(arm="fts_left", position=(0.1, 0.2, 0.3), status="flying"))
    assert data == {"arm": "fts_left", "position": [0.1, 0.2, 0.3], "status": "flying"}
    assert json.loads(codec.encode(m.ReleaseReply(arm="fts_left", released=None))) == {"arm": "fts_left",
                                                                                         "released": None}
    with pytest.raises(ProtocolError, match=r"\$\.joints\.a\.qd"):
        codec.encode(m.State(seq=1, sim_time=0.0, wall_time=0.0, joints={"a": m.JointSample(0.0, math.inf)},
                             mode={}, estop=False))


def test_numpy_numbers_encode_as_plain_json_and_a_numpy_nan_is_refused() -> None:
    import numpy as np

    assert json.loads(codec.dumps({"q": np.float64(0.5), "v": np.arange(3), "n": np.int64(2)})) == {
        "q": 0.5, "v": [0, 1, 2], "n": 2}
    with pytest.raises(ProtocolError, match="non-finite"):
        codec.dumps({"quat": [1.0, np.float64("nan")]})
