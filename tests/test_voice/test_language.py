"""The command language, table-driven: every EV-04 example and every panel function to the bus commands a PDP key
sends (workstation_ui/model/features/*.py), and refusals that send nothing."""

from __future__ import annotations

import math
from typing import Any

import pytest

from server.protocol.vocabulary import LIGHT_DIM_LEVEL
from tests.test_voice.helpers import GRIPPER, SITES, context, language
from voice.language import AUTHORITY_FUNCTIONS, Language, Refusal

DEG = math.pi / 180
HOLD = {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
AUTO_SEQ = {**HOLD, "rms": "auto_sequence"}
AUTO_LEFT = {**HOLD, "fts_left": "auto"}


@pytest.fixture(scope="module")
def lang() -> Language:
    return language()


def _q(value: float) -> float:
    return round(value, 6)


# sentence, modes, [(verb, payload)], motion (waits for "execute")
CASES: list[tuple[str, dict[str, str], list[tuple[str, dict[str, Any]]], bool]] = [
    # --- EV-04's examples (seed L4964-L4974) ---
    ("move body forward slowly", AUTO_SEQ,
     [("fly_to", {"position": [-6.9, 0.0, 1.5], "quat": [1.0, 0.0, 0.0, 0.0]})], True),
    ("flex right elbow 30 degrees", HOLD,
     [("joint_target", {"joint": "fts_right_elbow_pitch", "q": _q(0.5 + 30 * DEG)})], True),
    ("rotate wrist clockwise", HOLD, [("joint_target", {"joint": "fts_right_forearm_roll", "q": _q(-10 * DEG)})], True),
    ("close hand", HOLD, [("joint_target", {"joint": "fts_right_gripper", "q": GRIPPER[0]})], True),
    ("extend left arm", HOLD, [("joint_target", {"joint": "fts_left_elbow_pitch", "q": _q(0.5 - 10 * DEG)})], True),
    ("extend both arms while opening both hands", HOLD,
     [("joint_target", {"joint": "fts_left_elbow_pitch", "q": _q(0.5 - 10 * DEG)}),
      ("joint_target", {"joint": "fts_right_elbow_pitch", "q": _q(0.5 - 10 * DEG)}),
      ("joint_target", {"joint": "fts_left_gripper", "q": GRIPPER[1]}),
      ("joint_target", {"joint": "fts_right_gripper", "q": GRIPPER[1]})], True),
    ("on contact close hands quickly", HOLD,
     [("joint_target", {"joint": "fts_left_gripper", "q": GRIPPER[0]}),
      ("joint_target", {"joint": "fts_right_gripper", "q": GRIPPER[0]})], True),
    # --- the examples ---
    ("camera two left wrist", HOLD, [("route", {"monitor": "secondary_1", "camera": "fts_left_wrist"})], False),
    ("freeze left", HOLD, [("mode", {"arm": "fts_left", "mode": "hold"})], False),
    ("lights worksite bright", HOLD, [("light", {"light": "fts_worklight_left", "level": 1.0}),
                                      ("light", {"light": "fts_worklight_right", "level": 1.0})], False),
    ("flex right elbow ten degrees", HOLD,
     [("joint_target", {"joint": "fts_right_elbow_pitch", "q": _q(0.5 + 10 * DEG)})], True),
    ("run procedure oru changeout", HOLD, [("procedure", {"action": "start", "name": "oru_changeout"})], True),
    ("all stop", HOLD, [("estop", {})], False),
    ("stop", AUTO_LEFT, [("estop", {})], False),
    # --- the panel's functions: CAMERA page ---
    ("monitor one head", HOLD, [("route", {"monitor": "primary", "camera": "fts_head"})], False),
    ("camera aft port to secondary two", HOLD,
     [("route", {"monitor": "secondary_2", "camera": "bay_aft_port"})], False),
    ("pan left", HOLD, [("camera_ptz", {"camera": "bay_aft_port", "pan": 5.0})], False),
    ("pan bay forward port right twenty degrees", HOLD, [("camera_ptz", {"camera": "bay_fwd_port", "pan": -20.0})],
     False),
    ("tilt rms elbow up 5 degrees", HOLD, [("camera_ptz", {"camera": "rms_elbow", "tilt": 5.0})], False),
    ("zoom in", HOLD, [("camera_ptz", {"camera": "bay_aft_port", "fovy": 35.0})], False),
    ("zoom aft port out 12.5 degrees", HOLD, [("camera_ptz", {"camera": "bay_aft_port", "fovy": 52.5})], False),
    # LIGHTS
    ("light flood forward port off", HOLD, [("light", {"light": "bay_flood_fwd_port", "level": 0.0})], False),
    ("lights work light left dim", HOLD, [("light", {"light": "fts_worklight_left", "level": LIGHT_DIM_LEVEL})], False),
    # MODE
    ("mode left teleop", HOLD, [("mode", {"arm": "fts_left", "mode": "teleop"})], True),
    ("mode rms orbiter unloaded", HOLD, [("mode", {"arm": "rms", "mode": "orbiter_unloaded"})], True),
    ("mode rms auto sequence", HOLD, [("mode", {"arm": "rms", "mode": "auto_sequence"})], True),
    ("mode right arm hold", AUTO_LEFT, [("mode", {"arm": "fts_right", "mode": "hold"})], False),
    ("freeze", AUTO_LEFT, [("mode", {"arm": a, "mode": "hold"}) for a in ("fts_left", "fts_right", "rms")], False),
    ("freeze both arms", AUTO_LEFT, [("mode", {"arm": a, "mode": "hold"}) for a in ("fts_left", "fts_right")], False),
    # POS CTL
    ("hand controllers left arm", HOLD, [("hand_controller", {"arm": "fts_left"})], False),
    ("controllers rms", HOLD, [("hand_controller", {"arm": "rms"})], False),
    ("rate vernier", HOLD, [("hand_controller", {"scale": "vernier"})], False),
    ("coarse", HOLD, [("hand_controller", {"scale": "coarse"})], False),
    ("frame tool", HOLD, [("hand_controller", {"frame": "tool"})], False),
    ("frame camera", HOLD, [("hand_controller", {"frame": "camera", "camera": "bay_aft_port"})], False),
    ("open left hand", HOLD, [("joint_target", {"joint": "fts_left_gripper", "q": GRIPPER[1]})], True),
    ("move left hand up 2 inches slowly", AUTO_LEFT,
     [("move_tool", {"arm": "fts_left", "frame": "world", "max_speed": 0.02, "position": [-8.0, 0.3, _q(0.5 + 0.0508)],
                     "quat": [1.0, 0.0, 0.0, 0.0]})], True),
    ("fly to receptacle", AUTO_SEQ,
     [("fly_to", {"position": list(SITES["receptacle_target"][:3]), "quat": list(SITES["receptacle_target"][3:])})],
     True),
    # RMS JNT
    ("rms shoulder pitch minus 5 degrees", HOLD, [("joint_target", {"joint": "rms_shoulder_pitch", "q": _q(-5 * DEG)})],
     True),
    ("rms wrist roll plus one hundred and five degrees", HOLD,
     [("joint_target", {"joint": "rms_wrist_roll", "q": _q(105 * DEG)})], True),
    # PROC
    ("review procedure oru change out", HOLD, [("review", {"name": "oru_changeout"})], False),
    ("select procedure camera survey", HOLD, [("select", {"name": "camera_survey"})], False),
    # AUTH
    ("take authority", HOLD, [("authority", {"action": "request"})], False),
    ("take over authority", HOLD, [("authority", {"action": "takeover"})], False),
    ("release authority", HOLD, [("authority", {"action": "release"})], False),
    ("grant authority", HOLD, [("authority", {"action": "grant"})], False),
    ("deny authority", HOLD, [("authority", {"action": "deny"})], False),
    # C&W, FORCE, RESET
    ("acknowledge caution", HOLD, [("ack", {})], False),
    ("tare right", HOLD, [("tare", {"sensor": "fts_right"})], False),
    ("tare", HOLD, [("tare", {})], False),
    ("reset", HOLD, [("reset", {})], True),
    # connectives
    ("flex left elbow 5 degrees then close left hand", HOLD,
     [("joint_target", {"joint": "fts_left_elbow_pitch", "q": _q(0.5 + 5 * DEG)}),
      ("joint_target", {"joint": "fts_left_gripper", "q": GRIPPER[0]})], True),
    ("Flex right elbow 30°, then camera one head.", HOLD,
     [("joint_target", {"joint": "fts_right_elbow_pitch", "q": _q(0.5 + 30 * DEG)}),
      ("route", {"monitor": "primary", "camera": "fts_head"})], True),
]


@pytest.mark.parametrize(("text", "modes", "expected", "motion"), CASES, ids=[c[0] for c in CASES])
def test_each_sentence_compiles_to_the_panels_commands(lang: Language, text: str, modes: dict[str, str],
                                                        expected: list[tuple[str, dict[str, Any]]],
                                                        motion: bool) -> None:
    ctx = context(mode=modes)
    plan = lang.compile(text, ctx)
    got = [(c.verb, c.resolve(ctx.state, ctx.info)) for c in plan.commands]
    assert got == expected
    assert plan.motion is motion


def test_the_connectives_make_sequences_groups_and_contact_waits(lang: Language) -> None:
    plan = lang.compile("extend both arms while opening both hands then on contact close hands", context())
    assert [len(group) for group in plan.steps] == [2, 1]
    assert [b.on_contact for b in plan.steps[0]] == [False, False]
    assert plan.steps[1][0].on_contact
    assert plan.meaning == ("extend both arms 10 degrees while open both hands then on contact close both hands")


def test_procedure_commands_name_the_run_under_way(lang: Language) -> None:
    from server.protocol import messages as m

    run = m.ProcedureStatus(name="oru_changeout", state="confirm")
    ctx = context(procedure=run)
    assert [(c.verb, dict(c.payload)) for c in lang.compile("confirm", ctx).commands] == [
        ("procedure", {"action": "confirm", "name": "oru_changeout"})]
    assert not lang.compile("pause procedure", ctx).motion
    assert lang.compile("abort", ctx).commands[0].payload == {"action": "abort", "name": "oru_changeout"}
    assert lang.compile("resume procedure", ctx).motion


REFUSALS = [
    ("", "nothing was said"),
    ("flex", "is not a whole command"),
    ("flex right elbow thirty", "is not a whole command"),
    ("camera two", "is not a whole command"),
    ("dance left", "'dance' is not a word"),
    ("close hand banana", "'banana' is not a word"),
    ("open the pod bay doors", "'the' is not a word"),
    ("flex right elbow 30 inches", "degrees, not 30 inches"),
    ("pan head left", "has no pan, tilt or zoom"),
    ("flex right elbow 180 degrees", "outside its limits"),
    ("rotate right elbow", "cannot rotate the elbow"),
    ("stop then close hand", "stop is said alone"),
    ("fly to receptacle", "needs the RMS in auto sequence"),
    ("move body forward", "the RMS is in hold"),
    ("move left hand up", "left arm is in hold"),
    ("mode rms teleop", "has no mode teleop"),
    ("confirm", "no procedure waits"),
    ("on contact camera one head", "station functions act at once"),
]


@pytest.mark.parametrize(("text", "why"), REFUSALS, ids=[r[0] or "empty" for r in REFUSALS])
def test_refusals_say_why(lang: Language, text: str, why: str) -> None:
    with pytest.raises(Refusal) as caught:
        lang.compile(text, context())
    assert why in caught.value.reason
    assert caught.value.spoken


def test_unsafe_in_the_arms_mode_refuses_a_joint_motion(lang: Language) -> None:
    with pytest.raises(Refusal, match="left arm is in teleop"):
        lang.compile("flex left elbow 5 degrees", context(mode={**HOLD, "fts_left": "teleop"}))
    with pytest.raises(Refusal, match="emergency stop is latched"):
        lang.compile("flex left elbow 5 degrees", context(estop=True))
    with pytest.raises(Refusal, match="which hand"):
        from server.protocol import messages as m
        lang.compile("close hand", context(hc=m.HcState("rms", "body", None, "coarse")))


def test_authority_by_function_where_the_contract_takes_it(lang: Language) -> None:
    if not AUTHORITY_FUNCTIONS:
        with pytest.raises(Refusal, match="not by function"):
            lang.compile("take authority rms", context())
        return
    plan = lang.compile("take authority left arm", context())
    assert dict(plan.commands[0].payload) == {"action": "request", "functions": ["fts_left"]}


def test_completion_offers_the_next_words_from_the_grammar(lang: Language) -> None:
    assert lang.complete("") [:3] == ["abort", "acknowledge", "all"]
    assert "wrist" in lang.complete("flex right ")
    assert lang.complete("flex right el") == ["elbow", "elbows"]
    assert "<number>" in lang.complete("flex right elbow ")
    assert "" in lang.complete("flex right elbow ")  # the sentence may end here
    assert {"one", "two", "three", "head", "left"} <= set(lang.complete("camera "))
    assert lang.complete("banana ") == []
