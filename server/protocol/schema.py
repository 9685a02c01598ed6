"""JSON Schemas of the contract's messages, generated from the dataclasses in :mod:`messages`.

The dataclasses are the single source of truth; the schemas in ``server/protocol/schemas/`` are their
published form for clients in other languages. ``tests/test_protocol/test_schema.py`` regenerates them and
fails if the committed files differ, and validates real payloads against them. Regenerate with
``python -m server.protocol.schema --write``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import types
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

from server.protocol import messages as msg
from server.protocol.keys import CONTRACT_VERSION

SCHEMA_DIR = Path(__file__).resolve().parent / "schemas"
DIALECT = "https://json-schema.org/draft/2020-12/schema"


def _messages() -> dict[str, tuple[type, str]]:
    """Every top-level message: name -> (dataclass, where it travels)."""
    out: dict[str, tuple[type, str]] = {
        "State": (msg.State, "put on <prefix>/state"),
        "Info": (msg.Info, "reply to a get on <prefix>/info"),
        "PanelState": (msg.PanelState, "put on <prefix>/station/<id>/panel"),
        "VideoFrame": (msg.VideoFrame, "attachment of a put on <prefix>/video/<camera> (payload: JPEG)"),
        "CommandLogEntry": (msg.CommandLogEntry, "put on <prefix>/log/cmd"),
        "Heartbeat": (msg.Heartbeat, "put on <prefix>/station/<id>/alive"),
        "PdpPress": (msg.PdpPress, "get on <prefix>/cmd/pdp_press (answered by that station)"),
    }
    for verb, cls in msg.COMMANDS.items():
        out[cls.__name__] = (cls, f"get on <prefix>/cmd/{verb}")
    for device, cls in msg.INPUTS.items():
        where = out.get(cls.__name__, (cls, ""))[1]
        out[cls.__name__] = (cls, (where + " | " if where else "") + f"put on <prefix>/input/{device}")
    return out


def _reply_schema() -> dict[str, Any]:
    return {
        "$schema": DIALECT,
        "$id": f"fts-contract-v{CONTRACT_VERSION}/Reply.json",
        "title": "Reply",
        "description": "The one reply to every command: ok true with the verb's data fields beside it, or ok false "
                       "with the reason.",
        "type": "object",
        "properties": {"ok": {"type": "boolean"}, "error": {"type": "string"}},
        "required": ["ok"],
        "if": {"properties": {"ok": {"const": False}}},
        "then": {"required": ["ok", "error"]},
    }


class _Builder:
    def __init__(self) -> None:
        self.defs: dict[str, Any] = {}

    def dataclass_schema(self, cls: type) -> dict[str, Any]:
        hints = get_type_hints(cls)
        props: dict[str, Any] = {}
        required = []
        for f in dataclasses.fields(cls):
            props[f.name] = self.type_schema(hints[f.name])
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                required.append(f.name)
        out: dict[str, Any] = {"type": "object", "properties": props, "additionalProperties": False}
        if required:
            out["required"] = required
        doc = (cls.__doc__ or "").strip()
        if doc and not doc.startswith(cls.__name__ + "("):
            out["description"] = " ".join(doc.split())
        return out

    def type_schema(self, tp: Any) -> dict[str, Any]:
        origin = get_origin(tp)
        if tp is Any:
            return {}
        if tp is type(None):
            return {"type": "null"}
        if tp is bool:
            return {"type": "boolean"}
        if tp is int:
            return {"type": "integer"}
        if tp is float:
            return {"type": "number"}
        if tp is str:
            return {"type": "string"}
        if origin is Literal:
            return {"enum": list(get_args(tp))}
        if origin is Union or origin is types.UnionType:
            return {"anyOf": [self.type_schema(a) for a in get_args(tp)]}
        if origin is tuple:
            args = get_args(tp)
            if len(args) == 2 and args[1] is Ellipsis:
                return {"type": "array", "items": self.type_schema(args[0])}
            return {"type": "array", "prefixItems": [self.type_schema(a) for a in args], "minItems": len(args),
                    "maxItems": len(args)}
        if origin is dict:
            key, value = get_args(tp)
            return {"type": "object", "additionalProperties": self.type_schema(value)}
        if dataclasses.is_dataclass(tp):
            name = tp.__name__
            if name not in self.defs:
                self.defs[name] = {}  # reserve first: a message may refer to itself through a nested one
                self.defs[name] = self.dataclass_schema(tp)
            return {"$ref": f"#/$defs/{name}"}
        raise TypeError(f"no JSON Schema mapping for {tp!r}")


def generate() -> dict[str, dict[str, Any]]:
    """File name -> schema, for every top-level message and the reply."""
    out = {}
    for name, (cls, where) in sorted(_messages().items()):
        builder = _Builder()
        body = builder.dataclass_schema(cls)
        if cls in msg.COMMANDS.values():
            # Every command block may carry the station's backup-switch flags (seed WH-28).
            body["properties"]["discretes"] = {"type": "object", "additionalProperties": {"type": "boolean"},
                                               "maxProperties": msg.MAX_DISCRETES,
                                               "propertyNames": {"pattern": "^[a-z][a-z0-9_]{0,39}$"}}
        schema = {"$schema": DIALECT, "$id": f"fts-contract-v{CONTRACT_VERSION}/{name}.json", "title": name,
                  "x-travels": where, **body}
        if builder.defs:
            schema["$defs"] = dict(sorted(builder.defs.items()))
        out[f"{name}.json"] = schema
    out["Reply.json"] = _reply_schema()
    return out


def render(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write the schemas into {SCHEMA_DIR}")
    args = parser.parse_args(argv)
    schemas = generate()
    if not args.write:
        for name, schema in schemas.items():
            sys.stdout.write(f"# {name}\n{render(schema)}")
        return 0
    SCHEMA_DIR.mkdir(exist_ok=True)
    for stale in SCHEMA_DIR.glob("*.json"):
        if stale.name not in schemas:
            stale.unlink()
    for name, schema in schemas.items():
        (SCHEMA_DIR / name).write_text(render(schema))
    print(f"wrote {len(schemas)} schemas to {SCHEMA_DIR}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
