"""JSON codec for the contract's dataclasses, with strict validation on decode.

Decoding is where bad input from a client is caught: malformed JSON, wrong types, NaN or infinity,
missing or unknown fields all raise :class:`ProtocolError` with a message naming the field, so the
robot side can answer ``{"ok": false, "error": ...}`` and carry on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import types
from functools import cache
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

from server.protocol.errors import ProtocolError

T = TypeVar("T")

MAX_PAYLOAD_BYTES = 256 * 1024
"""Largest message the decoder accepts; bigger ones are refused before parsing."""


def _reject_constant(name: str) -> float:
    raise ProtocolError(f"non-finite number {name} is not allowed")


def loads(data: bytes | str) -> Any:
    """Parses JSON strictly: no NaN/Infinity literals, size-bounded.

    Raises:
        ProtocolError: If the payload is too large, not UTF-8 or not JSON.
    """
    if len(data) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(data)} bytes exceeds the {MAX_PAYLOAD_BYTES} byte (256 KiB) limit")
    if isinstance(data, bytes | bytearray | memoryview):
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ProtocolError(f"payload is not UTF-8: {exc}") from None
    try:
        return json.loads(data, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"malformed JSON: {exc}") from None
    except RecursionError:
        # "[[[[..." a few thousand deep exhausts the parser's stack; found by the fuzz tests.
        raise ProtocolError("malformed JSON: nested too deeply") from None


def dumps(obj: Any) -> bytes:
    """Serialises plain data to compact JSON bytes; NaN/inf are refused (they are not JSON)."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    except ValueError as exc:
        raise ProtocolError(f"cannot encode: {exc}") from None


_SCALARS = (str, int, float, bool, type(None))


@cache
def _field_names(cls: type) -> tuple[str, ...] | None:
    return tuple(f.name for f in dataclasses.fields(cls)) if dataclasses.is_dataclass(cls) else None


def to_data(msg: Any) -> Any:
    """Converts a contract dataclass (recursively) to JSON-ready plain data."""
    # State goes out at 60 Hz with a nested sample per joint; this is on the robot side's hot path.
    if isinstance(msg, _SCALARS):
        return msg
    names = _field_names(type(msg))
    if names is not None:
        return {n: to_data(getattr(msg, n)) for n in names}
    if isinstance(msg, dict):
        return {str(k): to_data(v) for k, v in msg.items()}
    if isinstance(msg, tuple | list):
        return [to_data(v) for v in msg]
    return msg


def encode(msg: Any) -> bytes:
    """Encodes a contract dataclass as JSON bytes."""
    return dumps(to_data(msg))


def decode(cls: type[T], data: bytes | str) -> T:
    """Decodes and validates JSON bytes as an instance of ``cls``.

    Raises:
        ProtocolError: Naming the field and the problem.
    """
    return from_data(cls, loads(data))


def from_data(cls: type[T], obj: Any) -> T:
    """Validates already-parsed JSON data as an instance of ``cls``."""
    return _convert(cls, obj, cls.__name__)


@cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls)


def _convert(tp: Any, obj: Any, where: str) -> Any:
    origin = get_origin(tp)
    if tp is Any or tp is object:
        return obj
    if dataclasses.is_dataclass(tp):
        return _convert_dataclass(tp, obj, where)
    if origin is Literal:
        allowed = get_args(tp)
        if obj not in allowed or isinstance(obj, bool) != any(isinstance(a, bool) for a in allowed):
            raise ProtocolError(f"{where}: {obj!r} is not one of {list(allowed)}")
        return obj
    if origin is Union or origin is types.UnionType:
        args = get_args(tp)
        if obj is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(arg, obj, where)
            except ProtocolError as exc:
                errors.append(str(exc))
        raise ProtocolError(errors[0] if len(errors) == 1 else f"{where}: {obj!r} matches none of {args}")
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(obj, list):
            raise ProtocolError(f"{where}: expected a list, got {_kind(obj)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(obj))
        if len(obj) != len(args):
            raise ProtocolError(f"{where}: expected {len(args)} items, got {len(obj)}")
        return tuple(_convert(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, obj, strict=True)))
    if origin is dict:
        key_tp, val_tp = get_args(tp)
        if not isinstance(obj, dict):
            raise ProtocolError(f"{where}: expected an object, got {_kind(obj)}")
        return {str(k): _convert(val_tp, v, f"{where}.{k}") for k, v in obj.items()}
    if tp is float:
        if isinstance(obj, bool) or not isinstance(obj, int | float):
            raise ProtocolError(f"{where}: expected a number, got {_kind(obj)}")
        value = float(obj)
        if not math.isfinite(value):
            raise ProtocolError(f"{where}: non-finite number {obj!r}")
        return value
    if tp is int:
        if isinstance(obj, bool) or not isinstance(obj, int):
            raise ProtocolError(f"{where}: expected an integer, got {_kind(obj)}")
        return obj
    if tp is bool:
        if not isinstance(obj, bool):
            raise ProtocolError(f"{where}: expected true or false, got {_kind(obj)}")
        return obj
    if tp is str:
        if not isinstance(obj, str):
            raise ProtocolError(f"{where}: expected a string, got {_kind(obj)}")
        return obj
    raise TypeError(f"codec cannot handle type {tp!r} at {where}")  # a contract bug, not bad input


def _convert_dataclass(cls: type, obj: Any, where: str) -> Any:
    if not isinstance(obj, dict):
        raise ProtocolError(f"{where}: expected an object, got {_kind(obj)}")
    hints = _hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(obj) - set(fields))
    if unknown:
        raise ProtocolError(f"{where}: unknown field {unknown[0]!r} (fields: {', '.join(fields)})")
    kwargs = {}
    for name, field in fields.items():
        if name in obj:
            kwargs[name] = _convert(hints[name], obj[name], f"{where}.{name}")
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ProtocolError(f"{where}: missing field {name!r}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ProtocolError(f"{where}: {exc}") from None


def _kind(obj: Any) -> str:
    if obj is None:
        return "null"
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "a list",
            dict: "an object"}.get(type(obj), type(obj).__name__)


__all__ = ["MAX_PAYLOAD_BYTES", "decode", "dumps", "encode", "from_data", "loads", "to_data"]
