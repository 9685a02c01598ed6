"""Command authority split by function (issue 20; seed WH-05, SW-14): each of rms, fts_left, fts_right and cameras
has its own holder, pending request and timers; the contract's rule says which functions each command needs; the
node refuses a command naming the function and its holder, judges each input device by the arm it drives, holds
only a silent holder's arms, and counts each backup-switch flag from the stations that may command what it
concerns. Pure where it can be (time as an argument), the node on a manual clock otherwise."""

from __future__ import annotations

import json

import pytest

from server.bridge import SimNode
from server.bridge.authority import Authority, AuthorityConfig, AuthorityError
from server.protocol import Keys, MemoryBus, codec, verbs
from server.protocol import messages as m
from server.protocol.verbs import ANY_ARM, WHOLE, Needs
from server.protocol.vocabulary import ARM_FUNCTIONS, MINIMASTER_JOINTS
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS as FUNCTIONS
from server.sim import SimLoop
from tests.test_server.conftest import ManualClock, send

# --- the Authority, pure -------------------------------------------------------------------------------------


def test_one_request_for_several_functions_is_granted_per_function() -> None:
    a = Authority()
    assert a.act("afd", "request", 0.0, ["rms"]) == "granted"
    acted = a.decide("ssf", "request", 1.0, ["fts_left", "rms"])
    assert acted.functions == {"rms": "pending", "fts_left": "granted"}  # in FUNCTIONS order
    assert acted.outcome == "pending rms; granted fts_left"
    assert a.holders == {"rms": "afd", "fts_left": "ssf", "fts_right": None, "cameras": None}
    assert a.holder is None and a.pending is None, "split: no whole-station holder"
    assert a.pending_states(2.0) == {"rms": {"station": "ssf", "action": "request", "expires_in_s": 29.0}}
    # The holder of rms answers for rms only; ssf's fts_left is not afd's to grant.
    assert a.decide("afd", "grant", 3.0).functions == {"rms": "granted to ssf", "fts_left": "no request",
                                                        "fts_right": "no request", "cameras": "no request"}
    assert a.held_by("ssf") == ("rms", "fts_left") and a.held_by("afd") == ()


def test_the_whole_station_is_all_four_functions_as_before_the_split() -> None:
    a = Authority()
    assert a.act("afd", "request", 0.0) == "granted" and a.holder == "afd"
    assert a.act("ssf", "takeover", 1.0) == "pending"
    assert a.pending is not None and a.pending.takeover and a.pending_state(1.0)["action"] == "takeover"
    assert a.act("afd", "release", 2.0) == "released to ssf" and a.holder == "ssf"
    assert a.act("ssf", "release", 3.0, ["cameras"]) == "released"
    assert a.holder is None and a.holders["cameras"] is None
    assert a.decide("ssf", "release", 4.0).functions == {"rms": "released", "fts_left": "released",
                                                          "fts_right": "released", "cameras": "not held"}


@pytest.mark.parametrize(("functions", "fragment"), [
    (["rms", "crane"], "functions: unknown function 'crane'; functions: rms, fts_left, fts_right, cameras"),
    ([], "functions: name at least one"),
])
def test_an_unknown_function_is_refused_naming_the_field_and_changes_nothing(functions, fragment) -> None:
    a = Authority()
    with pytest.raises(AuthorityError, match=fragment):
        a.act("afd", "request", 0.0, functions)
    assert a.holders == dict.fromkeys(FUNCTIONS)


def test_a_request_blocked_on_one_function_changes_none() -> None:
    a = Authority()
    a.act("afd", "request", 0.0, ["rms"])
    a.act("gnd", "request", 0.0, ["rms"])  # gnd already waits for rms
    with pytest.raises(AuthorityError, match="gnd is already waiting for authority over rms from afd"):
        a.act("ssf", "request", 1.0, ["cameras", "rms"])
    assert a.holders["cameras"] is None, "cameras was not granted either"
    with pytest.raises(AuthorityError, match=r"ssf does not hold authority over rms \(holder: afd\)"):
        a.act("ssf", "release", 1.0, ["rms"])
    with pytest.raises(AuthorityError, match="only the holder"):
        a.act("ssf", "deny", 1.0, ["rms"])


def test_takeover_lapse_and_silence_run_per_function() -> None:
    a = Authority(AuthorityConfig(takeover_timeout_s=10.0, request_timeout_s=30.0, holder_timeout_s=5.0))
    a.act("afd", "request", 0.0, ["rms", "cameras"])
    a.act("ssf", "request", 0.0, ["fts_left"])
    a.act("ssf", "takeover", 1.0, ["rms"])
    a.act("gnd", "request", 2.0, ["cameras"])
    for t in (4.0, 8.0, 10.0):
        a.seen("afd", t)
        a.seen("ssf", t)
    events = a.tick(11.5)
    assert a.holders["rms"] == "ssf" and a.holders["cameras"] == "afd"
    assert events == [{"kind": "takeover", "from": "afd", "to": "ssf", "functions": ["rms"],
                       "event": "takeover over rms by ssf: afd did not answer"}]
    a.seen("afd", 30.0)
    a.seen("ssf", 30.0)
    assert a.tick(32.5)[0]["kind"] == "lapsed" and "cameras" not in a.pendings
    a.seen("afd", 40.0)
    events = a.tick(44.0)  # ssf last seen at 30: silent; afd at 40: alive
    assert events == [{"kind": "silent", "from": "ssf", "to": None, "functions": ["rms", "fts_left"],
                       "event": "ssf silent for 14.0 s: authority over rms, fts_left released, their arms hold"}]
    assert a.holders == {"rms": None, "fts_left": None, "fts_right": None, "cameras": "afd"}
    assert a.lost == {"rms": "ssf", "fts_left": "ssf"}
    a.act("afd", "request", 45.0, ["rms"])
    assert a.lost == {"fts_left": "ssf"}, "AUTH LOST stays for what nobody holds again"


def test_check_names_the_function_and_its_holder() -> None:
    a = Authority()
    a.act("afd", "request", 0.0, ["rms"])
    a.act("ssf", "request", 0.0, ["fts_left"])
    a.check("ssf", "mode", Needs(("fts_left",)))
    with pytest.raises(AuthorityError, match="^station ssf does not hold command authority over rms; afd does$"):
        a.check("ssf", "mode", Needs(("rms",)))
    a.check("ssf", "reset", ANY_ARM)  # fts_left is one arm function
    a.check("cam", "reset", ANY_ARM)  # fts_right: nobody holds it, the bench is open
    a.act("afd", "request", 0.0, ["fts_right", "cameras"])
    with pytest.raises(AuthorityError, match="station cam does not hold command authority over any of fts_left, "
                                             "fts_right, rms; reset needs one"):
        a.check("cam", "reset", ANY_ARM)
    a.check("cam", "estop", WHOLE)  # free
    with pytest.raises(AuthorityError, match="over fts_left; ssf does"):
        a.check("afd", "link", None)  # None: all four
    required = Authority(AuthorityConfig(required=True))
    with pytest.raises(AuthorityError, match="no station holds command authority over cameras"):
        required.check("afd", "light", Needs(("cameras",)))


def test_each_flag_counts_from_the_stations_that_may_command_what_it_concerns() -> None:
    a = Authority()
    a.act("afd", "request", 0.0, ["rms"])
    a.act("ssf", "request", 0.0, ["fts_left", "fts_right"])
    a.act("cam", "request", 0.0, ["cameras"])
    current = {"direct_drive_enable": True, "fts_power_safe": False, "clearance_inhibit": False}
    block = {"direct_drive_enable": False, "fts_power_safe": True, "clearance_inhibit": True, "rms_brakes": True}
    assert a.merge_discretes("ssf", block, current) == \
        {"direct_drive_enable": True, "fts_power_safe": True, "clearance_inhibit": True}
    assert a.merge_discretes("cam", block, current) == current, "cameras concern none of these"
    assert a.merge_discretes("cam", {"panel_test": True}, {}) == {"panel_test": True}, "unlisted: any function"
    whole = Authority()
    whole.act("afd", "request", 0.0)
    assert whole.merge_discretes("afd", {"rms_brakes": True}, current) == {"rms_brakes": True}, "replaces all"


# --- the rule per verb, table-driven ---------------------------------------------------------------------------

RULES = [  # (verb, request, the arm the hand controllers fly, what it needs)
    ("reset", m.Reset(), "rms", ANY_ARM),
    ("joint_target", m.JointTarget("rms_elbow_pitch", 0.1), "rms", Needs(("rms",))),
    ("joint_target", m.JointTarget("fts_left_gripper", 0.1), "rms", Needs(("fts_left",))),
    ("joint_target", m.JointTarget("fts_right_wrist_yaw", 0.1), "rms", Needs(("fts_right",))),
    ("joint_target", m.JointTarget("fts_head_tilt", 0.1), "rms", Needs(("cameras",))),
    ("joint_target", m.JointTarget("no_such_joint", 0.1), "rms", Needs(())),  # the handler refuses it
    ("camera_ptz", m.CameraPtz("bay_fwd_port", pan=3.0), "rms", Needs(("cameras",))),
    ("light", m.LightLevel("bay_flood_fwd_port", 1.0), "rms", Needs(("cameras",))),
    ("discretes", m.SetDiscretes(), "rms", Needs(FUNCTIONS, any_of=True)),
    ("mode", m.SetMode("fts_right", "cartesian"), "rms", Needs(("fts_right",))),
    ("mode", m.SetMode("crane", "hold"), "rms", Needs(())),
    ("hand_controller", m.HandController(arm="fts_left"), "rms", Needs(("fts_left",))),
    ("hand_controller", m.HandController(scale="vernier"), "fts_right", Needs(("fts_right",))),
    ("shaping", m.ShapingCommand(shaper="zv"), "rms", Needs(("rms",))),
    ("input_source", m.InputSourceCommand("afd/gamepad"), "rms", ANY_ARM),
    ("input_source", m.InputSourceCommand("afd/gamepad", ("thc", "minimaster/right")), "fts_left",
     Needs(("fts_left", "fts_right"))),
    ("input_source", m.InputSourceCommand("afd/gamepad", ("rms_joint",)), "fts_left", Needs(("rms",))),
    ("fly_to", m.FlyToCommand((1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)), "rms", Needs(("rms",))),
    ("link", m.LinkCommand(delay_up_s=1.0), "rms", WHOLE),
    ("move_tool", m.MoveTool("fts_left", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)), "rms", Needs(("fts_left",))),
    ("grasp", m.GraspCommand("fts_right", "oru"), "rms", Needs(("fts_right",))),
    ("release", m.GraspCommand("fts_left"), "rms", Needs(("fts_left",))),
    ("tare", m.TareCommand("rms"), "fts_left", Needs(("rms",))),
    ("tare", m.TareCommand(), "rms", Needs(ARM_FUNCTIONS)),
    ("comply", m.ComplyCommand("fts_right", True), "rms", Needs(("fts_right",))),
    ("estop", m.Estop(), "rms", Needs(())),
    ("video_request", m.VideoRequest(("fts_head",)), "rms", Needs(())),
    ("authority", m.AuthorityCommand("request"), "rms", Needs(())),
    ("procedure", m.ProcedureCommand("list"), "rms", Needs(())),  # the service's; its commands are checked
    ("pdp_press", m.PdpPress(0, 0), "rms", Needs(())),
]


@pytest.mark.parametrize(("verb", "cmd", "hc_arm", "needs"), RULES, ids=lambda v: v if isinstance(v, str)
                         else None)
def test_each_verb_needs_the_functions_of_what_it_touches(verb: str, cmd: object, hc_arm: str, needs: Needs) -> None:
    assert verbs.needs_of(verb, cmd, hc_arm) == needs


def test_every_verb_has_a_rule_and_every_joint_a_function(world) -> None:
    covered = {verb for verb, *_ in RULES}
    for verb, spec in verbs.VERBS.items():
        rule = verbs.authority_rule(verb)
        assert rule and "|" not in rule, verb  # a cell of the docs table
        if verb not in covered and spec.served_by == "robot" and not spec.free:
            # A verb without an entry in AUTHORITY_RULES needs the whole station: safe until it gets one.
            assert verbs.needs_of(verb, None, "rms") == WHOLE and rule == verbs.WHOLE_RULE, verb
    assert {joint: verbs.joint_function(joint) for joint in world.joint_index if verbs.joint_function(joint)
            is None} == {}


# --- the node ------------------------------------------------------------------------------------------------


@pytest.fixture
def node(world):
    world.reset()
    bus = MemoryBus()
    clock = ManualClock()
    n = SimNode(SimLoop(world), bus, Keys(), clock=lambda: 1.7e9, monotonic=clock,
                authority=AuthorityConfig(holder_timeout_s=5.0))
    n.clock = clock  # type: ignore[attr-defined]
    n.states = []  # type: ignore[attr-defined]
    bus.subscribe("fts/state", lambda s: n.states.append(codec.decode(m.State, s.payload)))
    yield n
    n.close()


def auth(node: SimNode, station: str, action: str, *functions: str) -> dict:
    body: dict = {"station": station, "action": action}
    if functions:
        body["functions"] = list(functions)
    return send(node, "authority", body)


def test_the_node_refuses_a_command_for_a_function_another_station_holds(node: SimNode) -> None:
    assert auth(node, "afd", "request", "rms")["outcome"] == "granted"
    reply = auth(node, "ssf", "request", "fts_left", "fts_right")
    assert reply["functions"] == {"fts_left": "granted", "fts_right": "granted"} and reply["holder"] is None
    bad = auth(node, "ssf", "request", "arm")
    assert not bad["ok"] and bad["error"].startswith("functions: unknown function 'arm'")
    refused = send(node, "joint_target", {"joint": "rms_elbow_pitch", "q": 0.2, "station": "ssf"})
    assert refused == {"ok": False, "error": "station ssf does not hold command authority over rms; afd does"}
    assert send(node, "mode", {"arm": "fts_left", "mode": "cartesian", "station": "afd"})["error"] == \
        "station afd does not hold command authority over fts_left; ssf does"
    assert send(node, "mode", {"arm": "fts_left", "mode": "cartesian", "station": "ssf"})["ok"]
    assert send(node, "mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})["ok"]
    # Nobody holds cameras: open to both, as an unheld bench is.
    assert send(node, "camera_ptz", {"camera": "bay_fwd_port", "pan": 2.0, "station": "ssf"})["ok"]
    # Switching the hand controllers to an arm needs that arm's function.
    assert not send(node, "hand_controller", {"arm": "rms", "station": "ssf"})["ok"]
    assert send(node, "hand_controller", {"arm": "fts_left", "station": "ssf"})["ok"]
    node.step(0.05)
    s = node.states[-1]
    assert s.authority is None and s.authority_pending is None
    assert s.authority_functions == {"rms": "afd", "fts_left": "ssf", "fts_right": "ssf", "cameras": None}
    assert node.loop.modes == {"fts_left": "cartesian", "fts_right": "hold", "rms": "single_joint"}
    assert node.rejected["no_authority"] == 3


def test_each_input_device_needs_the_function_of_the_arm_it_drives(node: SimNode) -> None:
    auth(node, "afd", "request", "rms")
    auth(node, "ssf", "request", "fts_left", "fts_right")
    send(node, "mode", {"arm": "rms", "mode": "single_joint", "station": "afd"})
    send(node, "mode", {"arm": "fts_left", "mode": "teleop", "station": "ssf"})
    master = json.dumps({"q": [0.0] * len(MINIMASTER_JOINTS), "source": "onscreen"}).encode()
    joint = json.dumps({"joint": "rms_wrist_roll", "rate": 0.05, "source": "onscreen"}).encode()
    for _ in range(5):
        for station in ("afd", "ssf"):
            node.bus.put(f"fts/station/{station}/input/minimaster/left", master)
            node.bus.put(f"fts/station/{station}/input/rms_joint", joint)
        node.step(0.02)
    inputs = node.inputs
    assert inputs.owner("minimaster/left") == "ssf/onscreen" and inputs.owner("rms_joint") == "afd/onscreen"
    assert inputs.devices["minimaster/left"].refused == {"afd/onscreen": 5}
    assert inputs.devices["rms_joint"].refused == {"ssf/onscreen": 5}
    # THC and RHC go with the arm the hand controllers fly.
    thc = json.dumps({"v": [0.0, 0.0, 0.1], "source": "onscreen"}).encode()
    assert node.loop.rate_modes.hc.arm == "rms"
    node.bus.put("fts/station/ssf/input/thc", thc)
    node.step(0.02)
    assert inputs.owner("thc") is None and inputs.devices["thc"].refused == {"ssf/onscreen": 1}
    assert send(node, "hand_controller", {"arm": "fts_right", "station": "ssf"})["ok"]
    node.bus.put("fts/station/ssf/input/thc", thc)
    node.step(0.02)
    assert inputs.owner("thc") == "ssf/onscreen"
    # input_source without devices selects the devices the sender may drive, and no others.
    reply = send(node, "input_source", {"source": "afd/gamepad", "station": "afd"})
    assert reply["selected"] == {"minimaster/left": None, "minimaster/right": None, "thc": None, "rhc": None,
                                 "rms_joint": "afd/gamepad"}
    refused = send(node, "input_source", {"source": "afd/gamepad", "devices": ["thc"], "station": "afd"})
    assert refused["error"] == "station afd does not hold command authority over fts_right; ssf does"
    # A new holder of rms starts its devices from first come; the FTS's selections are not its business.
    send(node, "input_source", {"source": "ssf/gamepad", "devices": ["minimaster/left"], "station": "ssf"})
    auth(node, "afd", "release", "rms")
    assert inputs.selected()["rms_joint"] is None and inputs.selected()["minimaster/left"] == "ssf/gamepad"


def test_a_silent_holder_loses_its_functions_and_only_its_arms_hold(node: SimNode) -> None:
    auth(node, "afd", "request", "rms", "cameras")
    auth(node, "ssf", "request", "fts_left", "fts_right")
    assert send(node, "mode", {"arm": "rms", "mode": "orbiter_unloaded", "station": "afd"})["ok"]
    assert send(node, "mode", {"arm": "fts_left", "mode": "cartesian", "station": "ssf"})["ok"]
    for _ in range(6):
        node.clock.t += 1.0
        node.bus.put("fts/station/ssf/panel", b"{}")  # ssf is alive; afd says nothing
        node.step(0.01)
    assert node.authority.holders == {"rms": None, "fts_left": "ssf", "fts_right": "ssf", "cameras": None}
    assert node.loop.modes == {"fts_left": "cartesian", "fts_right": "hold", "rms": "hold"}
    node.step(0.05)
    lost = [a for a in node.states[-1].cw if a.id.startswith("authority_lost/")]
    assert [(a.id, a.text) for a in lost] == [("authority_lost/afd", "AUTHORITY LOST: AFD (RMS, CAMERAS)")]


def test_a_cameras_only_station_stops_everything_but_cannot_reset(node: SimNode) -> None:
    auth(node, "afd", "request", "rms", "fts_left", "fts_right")
    auth(node, "cam", "request", "cameras")
    send(node, "discretes", {"station": "afd", "discretes": {"direct_drive_enable": True}})
    assert send(node, "estop", {"station": "cam", "discretes": {"direct_drive_enable": False}})["ok"]
    assert node.loop.estop and node.discretes == {"direct_drive_enable": True}, "cam's flag concerns rms"
    refused = send(node, "reset", {"station": "cam"})
    assert not refused["ok"] and "does not hold command authority over any of" in refused["error"]
    assert send(node, "light", {"light": "bay_flood_fwd_port", "level": 1.0, "station": "cam"})["ok"]
    assert send(node, "reset", {"station": "afd"})["ok"] and not node.loop.estop


def test_info_lists_the_functions_and_the_rule_per_verb(node: SimNode) -> None:
    info = codec.decode(m.Info, node.bus.request("fts/info", b"", timeout=1.0))
    assert info.authority is not None and info.authority.functions == FUNCTIONS
    assert info.authority.rules["fly_to"] == "`rms`" and info.authority.rules["estop"] == "no"
    assert set(info.authority.rules) == set(info.verbs)
