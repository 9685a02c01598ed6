"""The committed JSON Schemas are exactly what the dataclasses generate, and real payloads validate."""

from __future__ import annotations

import json

import jsonschema
import pytest

from server.protocol import codec, schema, verbs
from server.protocol import messages as m
from tests.test_protocol.test_codec import SAMPLES


def load(name: str) -> dict:
    return json.loads((schema.SCHEMA_DIR / f"{name}.json").read_text())


def test_the_committed_schemas_are_the_generated_ones() -> None:
    generated = schema.generate()
    committed = {p.name for p in schema.SCHEMA_DIR.glob("*.json")}
    assert committed == set(generated), "run: python -m server.protocol.schema --write"
    for name, body in generated.items():
        assert (schema.SCHEMA_DIR / name).read_text() == schema.render(body), f"{name} is stale"


def test_every_schema_is_valid_json_schema() -> None:
    for path in schema.SCHEMA_DIR.glob("*.json"):
        jsonschema.Draft202012Validator.check_schema(json.loads(path.read_text()))


@pytest.mark.parametrize("message", [s for s in SAMPLES if (schema.SCHEMA_DIR / f"{type(s).__name__}.json").exists()],
                         ids=lambda s: type(s).__name__)
def test_sample_messages_validate_against_their_schema(message: object) -> None:
    data = json.loads(codec.encode(message))
    if type(message) in {spec.reply for spec in verbs.VERBS.values()}:
        data = m.Reply(ok=True, data=data).to_data()  # a reply's fields sit beside "ok": true
    jsonschema.validate(data, load(type(message).__name__))


def test_live_state_info_and_log_payloads_validate() -> None:
    from server.bridge import SimNode
    from server.protocol import Keys, MemoryBus
    from server.sim import SimLoop

    bus = MemoryBus()
    seen: dict[str, list[bytes]] = {"state": [], "log": []}
    bus.subscribe("fts/state", lambda s: seen["state"].append(s.payload))
    bus.subscribe("fts/log/cmd", lambda s: seen["log"].append(s.payload))
    node = SimNode(SimLoop(), bus, Keys())
    try:
        future = bus.request_async("fts/station/afd/cmd/mode",
                                   b'{"arm": "rms", "mode": "auto_sequence", "station": "afd"}')
        node.step(0.05)
        assert json.loads(future.result(1.0))["ok"]
        node.step(0.05)
        jsonschema.validate(json.loads(seen["state"][-1]), load("State"))
        jsonschema.validate(json.loads(bus.request("fts/info", b"")), load("Info"))
        jsonschema.validate(json.loads(seen["log"][-1]), load("CommandLogEntry"))
        jsonschema.validate(json.loads(future.result(1.0)), load("Reply"))
    finally:
        node.close()


@pytest.mark.parametrize(("name", "payload"), [
    ("SetMode", {"arm": "rms"}),
    ("SetMode", {"arm": "rms", "mode": "hold", "force": True}),
    ("JointTarget", {"joint": "rms_elbow_pitch", "q": "0.5"}),
    ("TranslationInput", {"v": [0.0, 0.0]}),
    ("AuthorityCommand", {"station": "afd", "action": "steal"}),
    ("JointTarget", {"joint": "x", "q": 0.0, "discretes": {"Bad Name": True}}),
    ("Reply", {"ok": False}),
])
def test_the_schemas_refuse_what_the_codec_refuses(name: str, payload: dict) -> None:
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(payload, load(name))


def test_every_verb_and_device_has_a_schema() -> None:
    for cls in (*verbs.commands().values(), *(s.reply for s in verbs.VERBS.values()), *m.INPUTS.values()):
        assert (schema.SCHEMA_DIR / f"{cls.__name__}.json").exists(), cls.__name__


def test_the_committed_verb_table_of_bus_md_is_the_generated_one() -> None:
    doc = schema.BUS_MD.read_text()
    assert schema.with_verb_table(doc) == doc, "run: python -m server.protocol.schema --write"
    table = schema.verb_table()
    for name in verbs.VERBS:
        assert f"| `{name}` |" in table


def test_the_verb_table_needs_its_markers() -> None:
    with pytest.raises(ValueError, match="markers"):
        schema.with_verb_table("# Bus contract\n\nno table here\n")


def test_v2_station_keys_live_beside_v1_keys_without_cross_talk() -> None:
    from server.protocol import Keys, MemoryBus

    keys = Keys()
    bus = MemoryBus()
    heard: dict[str, list[str]] = {"v1": [], "v2": []}
    for expr in (keys.input_any, keys.cmd_any):
        bus.subscribe(expr, lambda s: heard["v1"].append(s.key))
    for expr in (keys.station_input_any, keys.station_cmd_any, keys.station_any("panel")):
        bus.subscribe(expr, lambda s: heard["v2"].append(s.key))
    bus.put(keys.station_input("afd", "minimaster/left"), b"{}")
    bus.put(keys.station_cmd("afd", "estop"), b"{}")
    bus.put(keys.station("afd", "panel"), b"{}")
    bus.put(keys.input("thc"), b"{}")
    assert heard == {"v1": ["fts/input/thc"], "v2": ["fts/station/afd/input/minimaster/left",
                                                     "fts/station/afd/cmd/estop", "fts/station/afd/panel"]}
