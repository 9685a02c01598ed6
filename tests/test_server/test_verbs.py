"""The verb registry (issue 11 item 2): every verb declared once, with a handler for each robot-served one, a
request and reply schema for each, and replies on the wire exactly as their reply types describe them."""

from __future__ import annotations

import json
from collections.abc import Iterator

import jsonschema
import pytest

from server.bridge import SimNode
from server.bridge import verbs as handlers
from server.bridge.authority import AuthorityConfig
from server.bridge.video import VideoSettings
from server.link import LinkModel, LinkParams
from server.protocol import Keys, MemoryBus, codec, schema, verbs
from server.protocol import messages as m
from server.sim import SimLoop
from server.sim.world import World
from tests.test_server.conftest import ManualClock, send


@pytest.fixture
def node(world: World, clock: ManualClock) -> Iterator[SimNode]:
    world.reset()
    n = SimNode(SimLoop(world), MemoryBus(), Keys(), clock=lambda: 1.7e9, video=VideoSettings(), monotonic=clock,
                authority=AuthorityConfig(), link=LinkModel(LinkParams()))
    n.video.sink = lambda job: None  # no render thread here: frames are not the point
    yield n
    n.close()


def schema_of(cls: type) -> dict:
    return json.loads((schema.SCHEMA_DIR / f"{cls.__name__}.json").read_text())


def test_info_lists_exactly_the_registrys_robot_verbs_each_with_a_handler_and_schemas(node: SimNode) -> None:
    info = codec.decode(m.Info, node.bus.request("fts/info", b""))
    assert info.verbs == verbs.robot_verbs()
    assert info.authority is not None and set(info.authority.free_verbs) == {"estop", "authority", "video_request"}
    assert info.authority.free_verbs == verbs.free_verbs()
    assert set(verbs.served_by("station")) == {"pdp_press", "experiment", "say"}
    assert set(verbs.served_by("procedures")) == {"procedure"}
    assert set(verbs.served_by("player")) == {"replay"}
    for name in info.verbs:
        spec = verbs.VERBS[name]
        assert spec.served_by == "robot" and name in handlers.HANDLERS
        assert (schema.SCHEMA_DIR / f"{spec.request.__name__}.json").exists(), spec.request.__name__
        assert (schema.SCHEMA_DIR / f"{spec.reply.__name__}.json").exists(), spec.reply.__name__
    assert set(handlers.HANDLERS) == set(verbs.robot_verbs())
    assert set(handlers.INPUT_APPLY) == set(m.INPUTS)
    handlers.check_registry()
    for spec in verbs.VERBS.values():
        assert spec.payload and spec.effect, f"{spec.name} needs its docs/bus.md columns"


def test_every_robot_verbs_live_reply_is_its_reply_type_and_validates(node: SimNode) -> None:
    """One accepted command per robot-served verb (grasp: a refusal is enough, it needs a handle in reach)."""
    ee = node.loop.snapshot().poses["rms_end_effector"]
    tool = node.loop.snapshot().poses["fts_left_tool"]
    commands = [
        ("estop", {}), ("reset", {}), ("joint_target", {"joint": "fts_head_pan", "q": 0.1}),
        ("camera_ptz", {"camera": "bay_aft_port", "pan": 10.0}),
        ("light", {"light": "fts_worklight_left", "level": 0.3}),
        ("video_request", {"cameras": ["fts_head"], "ttl_s": 5.0}),
        ("discretes", {"discretes": {"direct_drive_enable": True}}),
        ("hand_controller", {"arm": "fts_right"}),
        ("input_source", {"source": "afd/spacemouse", "devices": ["thc", "rhc"]}),
        ("shaping", {"shaper": "zvd", "freq_hz": 0.5, "zeta": 0.02, "option": "joint"}),
        ("link", {"delay_up_s": 0.5}),
        ("mode", {"arm": "rms", "mode": "auto_sequence", "station": "afd"}),
        ("fly_to", {"position": [ee[0], ee[1], ee[2] + 0.3], "quat": list(ee[3:]), "station": "afd"}),
        ("mode", {"arm": "fts_left", "mode": "auto", "station": "afd"}),
        ("move_tool", {"arm": "fts_left", "position": [tool[0], tool[1], tool[2] + 0.02], "quat": list(tool[3:]),
                       "station": "afd"}),
        ("release", {"arm": "fts_left", "station": "afd"}),
        ("tare", {"sensor": "fts_left", "station": "afd"}),
        ("comply", {"arm": "fts_right", "on": True, "stiffness": [200.0, 200.0, 800.0, 20.0, 20.0, 20.0],
                    "station": "afd"}),
        ("authority", {"station": "afd", "action": "request"}),
        ("authority", {"station": "ssf", "action": "request"}),  # pending: the reply carries it
    ]
    served = set()
    for verb, body in commands:
        reply = send(node, verb, body)
        assert reply["ok"] is True, (verb, reply)
        spec = verbs.VERBS[verb]
        jsonschema.validate(reply, schema_of(spec.reply))
        jsonschema.validate(reply, json.loads((schema.SCHEMA_DIR / "Reply.json").read_text()))
        # The reply is exactly its type's fields beside "ok": nothing more, nothing less.
        fields = {k: v for k, v in reply.items() if k != "ok"}
        assert codec.to_data(codec.from_data(spec.reply, fields)) == fields
        # The request round-trips too: this list is every robot verb's round-trip sample (test_codec.py
        # leaves their types to it, so a new verb adds one line here and no sample there).
        request = spec.decode({k: v for k, v in body.items() if k != "discretes"})
        assert codec.decode(spec.request, codec.encode(request)) == request
        served.add(verb)
    refused = send(node, "grasp", {"arm": "fts_left", "object": "oru", "station": "afd"})
    assert refused["ok"] is False and refused["error"]
    assert served | {"grasp"} == set(verbs.robot_verbs()), "a new verb adds one accepted command to this list"


def test_the_node_declines_exactly_the_verbs_other_servers_answer(node: SimNode) -> None:
    for verb in verbs.VERBS:
        assert verbs.declined_by_robot(verb) == (verb in ("pdp_press", "experiment", "say", "procedure", "replay"))
    node.bus.put("fts/station/afd/panel", b"{}")  # afd is on the bus: its presses are its own to answer
    future = node.bus.request_async("fts/station/afd/cmd/pdp_press",
                                    b'{"station": "afd", "row": 0, "col": 0}', timeout=0.5)
    node.step(0.01)
    with pytest.raises(Exception, match="declined"):
        future.result(1.0)
    # A press to a station not on the bus is the robot side's to refuse, so it still gets its one reply.
    future = node.bus.request_async("fts/station/ssf/cmd/pdp_press", b'{"row": 0, "col": 0}', timeout=0.5)
    assert "no station 'ssf' on the bus" in json.loads(future.result(1.0))["error"]
    # So is a station's other own verb: the experiment of a station that is there is its to answer, not ours.
    future = node.bus.request_async("fts/station/afd/cmd/experiment", b'{"action": "status"}', timeout=0.5)
    node.step(0.01)
    with pytest.raises(Exception, match="declined"):
        future.result(1.0)
    future = node.bus.request_async("fts/station/ssf/cmd/experiment", b'{"action": "status"}', timeout=0.5)
    assert "no station 'ssf' on the bus" in json.loads(future.result(1.0))["error"]
    reply = node.handle("fts/station/afd/cmd/teleport", b"{}")
    assert reply.error == f"unknown verb 'teleport'; known verbs: {', '.join(verbs.robot_verbs())}"


def test_the_registries_refuse_duplicates_and_orphans() -> None:
    with pytest.raises(ValueError, match="already declared"):
        verbs.register(verbs.VerbSpec("estop", m.Estop, m.EstopReply))
    with pytest.raises(ValueError, match="single key chunk"):
        verbs.register(verbs.VerbSpec("cmd/extra", m.Estop, m.EstopReply))
    with pytest.raises(ValueError, match="already has a handler"):
        handlers.register_handler("estop", lambda ctx, cmd: m.EstopReply(True))
    with pytest.raises(ValueError, match="no such verb"):
        handlers.register_handler("teleport", lambda ctx, cmd: None)
    with pytest.raises(ValueError, match="procedures serve it"):
        handlers.register_handler("procedure", lambda ctx, cmd: None)
    verbs.register(verbs.VerbSpec("unhandled", m.Estop, m.EstopReply))
    try:
        with pytest.raises(RuntimeError, match="verb 'unhandled' has no handler"):
            handlers.check_registry()
    finally:
        verbs.unregister("unhandled")
    handlers.check_registry()


def test_a_reply_of_another_type_is_a_handler_bug_not_a_wire_change() -> None:
    spec = verbs.VERBS["reset"]
    with pytest.raises(TypeError, match="reset replies EstopReply"):
        spec.reply_data({"estop": False})
