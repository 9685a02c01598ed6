"""What every recording test checks of a file: each JSON channel carries its committed contract schema and a
sample of its messages validates against it; no key went unschema'd; every protobuf channel is a Foxglove
well-known message that decodes (camera frames as the JPEG sent)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from server.protocol.keys import Keys
from server.protocol.schema import SCHEMA_DIR


def validator(schema: bytes) -> jsonschema.protocols.Validator:
    doc = json.loads(schema)
    return jsonschema.validators.validator_for(doc)(doc)


def samples(items: list) -> list:
    return [items[0], items[len(items) // 2], items[-1]] if len(items) > 3 else items


def validate_channels(path: Path, keys: Keys) -> dict[str, int]:
    """Checks every channel of ``path``; returns how many messages each protobuf channel decoded."""
    # A sample of every JSON channel against the committed schema, which the channel carries as written.
    protobuf: dict[str, list] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        by_topic: dict[str, list] = {}
        schemas: dict[str, object] = {}
        for schema, channel, message in reader.iter_messages():
            by_topic.setdefault(channel.topic, []).append(message)
            schemas[channel.topic] = (schema, channel)
        for topic, messages in by_topic.items():
            schema, channel = schemas[topic]
            if schema.encoding == "jsonschema":
                assert channel.message_encoding == "json"
                name = schema.name.removeprefix("fts.")
                committed = Path(SCHEMA_DIR) / f"{name}.json"
                if name != "Unspecified":
                    assert schema.data == committed.read_bytes(), topic
                check = validator(schema.data)
                for message in samples(messages):
                    check.validate(json.loads(message.data))
            else:
                assert schema.encoding == "protobuf" and schema.name.startswith("foxglove."), (topic, schema.name)
                protobuf[topic] = [schema.name]
        unspecified = [t for t, (s, _) in schemas.items() if s.name == "fts.Unspecified"]
        assert not unspecified, f"keys without a contract schema: {unspecified}"
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = {t: 0 for t in protobuf}
        for _, channel, _, proto in reader.iter_decoded_messages(topics=list(protobuf)):
            assert proto is not None
            decoded[channel.topic] += 1
            if channel.topic.startswith(f"{keys.prefix}/video/"):
                assert bytes(proto.data[:2]) == b"\xff\xd8" and proto.format == "jpeg"  # a JPEG as sent
    return decoded
