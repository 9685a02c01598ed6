"""JSON codec of the contract's messages (:mod:`server.protocol.messages`, msgspec Structs), on msgspec.

Decoding is where bad input from a client is caught, and msgspec does the parsing and validation: malformed
JSON, wrong types (strict: no ``"1"`` for a number, no ``true`` for an integer), NaN or infinity (the
literals are not JSON, and numbers beyond the float range are refused: ``q: number too large``),
integers beyond 64 bits, missing or unknown fields. Each raises :class:`ProtocolError` with a message naming
the field (``JointTarget.q: expected a number, got a string``), so the robot side can answer ``{"ok": false,
"error": ...}`` and carry on. This module only words msgspec's errors the contract's way, and checks
finiteness on encode, which msgspec does not (it writes NaN as ``null``).
"""

from __future__ import annotations

import json
import math
import re
import types
from functools import cache
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

import msgspec

from server.protocol.errors import ProtocolError

T = TypeVar("T")

MAX_PAYLOAD_BYTES = 256 * 1024
"""Largest message the decoder accepts; bigger ones are refused before parsing."""

def _enc_hook(obj: Any) -> Any:
    """numpy scalars and arrays (``np.float64`` is what numpy arithmetic hands callers) as plain numbers and
    lists, without importing numpy into the protocol package."""
    if hasattr(obj, "dtype") and hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"cannot encode objects of type {type(obj).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=_enc_hook)
_DECODERS: dict[Any, msgspec.json.Decoder] = {}
_ANY = msgspec.json.Decoder()


TOO_LARGE = "number too large (beyond the float range, about 1.8e308; JSON has no infinity)"


def _check_size(data: bytes | str) -> None:
    if len(data) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"payload of {len(data)} bytes exceeds the {MAX_PAYLOAD_BYTES} byte (256 KiB) limit")


def loads(data: bytes | str) -> Any:
    """Parses JSON strictly into plain data: no NaN/Infinity, numbers within the float range, size-bounded.

    Raises:
        ProtocolError: If the payload is too large, not UTF-8 or not JSON.
    """
    _check_size(data)
    try:
        return _ANY.decode(data)
    except msgspec.ValidationError:  # untyped, this is only "Number out of range" (1e999)
        raise ProtocolError(f"{_too_large_at(data)}: {TOO_LARGE}") from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(_malformed(exc, data)) from None
    except RecursionError:
        # "[[[[..." a few thousand deep exhausts the parser's stack; found by the fuzz tests.
        raise ProtocolError("malformed JSON: nested too deeply") from None


def decode(cls: type[T], data: bytes | str) -> T:
    """Decodes and validates JSON bytes as an instance of ``cls`` (a message, or a type like ``dict[str, bool]``).

    Raises:
        ProtocolError: Naming the field and the problem.
    """
    _check_size(data)
    decoder = _DECODERS.get(cls)
    if decoder is None:
        decoder = _DECODERS[cls] = msgspec.json.Decoder(cls)
    try:
        return decoder.decode(data)
    except msgspec.ValidationError as exc:
        raise ProtocolError(_explain(exc, _name(cls), cls, lambda: _ANY.decode(data))) from None
    except msgspec.DecodeError as exc:
        raise ProtocolError(_malformed(exc, data)) from None
    except RecursionError:
        raise ProtocolError("malformed JSON: nested too deeply") from None


def from_data(cls: type[T], obj: Any) -> T:
    """Validates already-parsed JSON data (what :func:`loads` returns) as an instance of ``cls``.

    Raises:
        ProtocolError: Naming the field and the problem.
    """
    try:
        return msgspec.convert(obj, cls, strict=True)
    except msgspec.ValidationError:
        pass
    except RecursionError:
        raise ProtocolError("nested too deeply") from None
    # A Python caller's data may hold numpy numbers (np.float64 is a float to the json module, not to
    # msgspec): validate it once more as its JSON reads, which also refuses NaN and infinity.
    try:
        plain = to_data(obj)
    except ProtocolError as exc:
        raise ProtocolError(f"{_name(cls)}: {exc}") from None
    try:
        return msgspec.convert(plain, cls, strict=True)
    except msgspec.ValidationError as exc:
        raise ProtocolError(_explain(exc, _name(cls), cls, lambda: plain)) from None
    except RecursionError:
        raise ProtocolError("nested too deeply") from None


def to_data(msg: Any) -> Any:
    """A message (recursively) as JSON-ready plain data: dicts, lists (tuples too), strings, numbers,
    booleans, None; exactly what a client decoding its JSON sees.

    Raises:
        ProtocolError: As :func:`encode`.
    """
    return _ANY.decode(encode(msg))


def encode(msg: Any, *, assume_finite: bool = False) -> bytes:
    """Encodes a message (or plain data) as compact JSON bytes.

    Args:
        msg: What to encode.
        assume_finite: The caller has checked every float is finite (the state builder does it for the
            60 Hz state in one vectorised step), so skip the check here.

    Raises:
        ProtocolError: For NaN or infinity (JSON has neither; msgspec would write ``null``), a value
            JSON cannot carry, or nesting deeper than the stack allows.
    """
    try:
        out = _ENCODER.encode(msg)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ProtocolError(f"cannot encode: {exc}") from None
    except RecursionError:
        # A payload nested just under the parser's limit decodes, then overflows the stack when it is
        # written back (the command log echoes a refused command's arguments); found by the fuzz tests.
        raise ProtocolError("cannot encode: nested too deeply") from None
    # msgspec writes NaN and infinity as null; only a payload with a null can hide one.
    if not assume_finite and b"null" in out:
        try:
            where = non_finite(msg, "$")
        except RecursionError:  # the walk takes more stack per level than msgspec's encoder
            raise ProtocolError("cannot encode: nested too deeply") from None
        if where is not None:
            raise ProtocolError(f"cannot encode: non-finite number at {where} (JSON has no NaN or infinity)")
    return out


dumps = encode
"""Plain data to compact JSON bytes; the same encoder as :func:`encode`."""


def non_finite(obj: Any, where: str = "$") -> str | None:
    """The path (from ``where``) of the first NaN or infinity in ``obj``, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else where
    if isinstance(obj, msgspec.Struct):
        for name in obj.__struct_fields__:
            found = non_finite(getattr(obj, name), f"{where}.{name}")
            if found:
                return found
    elif isinstance(obj, dict):
        for key, value in obj.items():
            found = non_finite(value, f"{where}.{key}")
            if found:
                return found
    elif isinstance(obj, list | tuple):
        for i, value in enumerate(obj):
            found = non_finite(value, f"{where}[{i}]")
            if found:
                return found
    return None


# --- wording msgspec's errors the contract's way (error path only) ---------------------------------------

_KINDS = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false", "object": "an object",
          "array": "a list", "null": "null"}
_GOT = {**_KINDS, "bool": "a boolean"}
_AT = re.compile(r"^(?P<what>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)
_STEP = re.compile(r"\.(\w+)|\[(\d+)\]|\[\.\.\.\]")
_NON_FINITE = (b"-Infinity", b"Infinity", b"NaN")  # longest first: "-Infinity" contains "Infinity"


def _name(cls: Any) -> str:
    return getattr(cls, "__name__", None) or str(cls)


def _malformed(exc: msgspec.DecodeError, data: bytes | str) -> str:
    raw = data.encode() if isinstance(data, str) else bytes(data)
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as bad:
        return f"payload is not UTF-8: {bad}"
    text = str(exc)
    pos = re.search(r"\(byte (\d+)\)", text)
    if pos:
        at = int(pos.group(1))
        for literal in _NON_FINITE:
            for start in (at, at - 1):
                if start >= 0 and raw.startswith(literal, start):
                    return f"non-finite number {literal.decode()} is not allowed"
    text = text.removeprefix("JSON is malformed: ")
    return f"malformed JSON: {text[:1].lower()}{text[1:]}"


def _too_large_at(data: bytes | str) -> str:
    """Where the first number beyond the float range is (``q``, ``position[2]``), for an untyped payload.

    msgspec names a dict's key only as ``[...]``; the standard library's parser reads such a number as
    infinity, so the first infinity in its result is the number msgspec stopped at (a NaN or infinity
    literal before it would have been a decode error).
    """
    try:
        where = non_finite(json.loads(data), "$")
    except Exception:  # naming the field is a courtesy; never let it hide the error itself
        where = None
    if where is None or where == "$":
        return "payload"
    return where.removeprefix("$.").removeprefix("$")


def _explain(exc: msgspec.ValidationError, root: str, tp: Any, data: Any) -> str:
    """``exc`` as ``Where.field: problem``. msgspec writes a dict's key as ``[...]``; the key is found again in
    the parsed payload (``data()`` returns it) by validating each value of that dict."""
    match = _AT.match(str(exc))
    assert match is not None  # the pattern matches any text
    what, path = match["what"], match["path"] or ""
    where, here_tp, here = root, tp, None
    try:
        here = data()
        for step in _STEP.finditer(path):
            field, index = step.group(1), step.group(2)
            if field is not None:
                here_tp, here = _child(here_tp, "field", field), here.get(field) if isinstance(here, dict) else None
                where += f".{field}"
            elif index is not None:
                here_tp = _child(here_tp, "index", int(index))
                here = here[int(index)] if isinstance(here, list) and int(index) < len(here) else None
                where += f"[{index}]"
            else:
                value_tp = _child(here_tp, "value", None)
                key = _failing_key(here, value_tp)
                here_tp, here = value_tp, (here or {}).get(key) if isinstance(here, dict) else None
                where += f".{key}" if key is not None else "[...]"
    except Exception:  # naming the key is a courtesy; never let it hide the error itself
        where, here_tp, here = root + path, None, None
    return f"{where}: {_problem(what, here_tp, here)}"


def _problem(what: str, tp: Any, obj: Any) -> str:
    if m := re.fullmatch(r"Expected `(.+?)`, got `(\w+)`", what):
        expected = " or ".join(_KINDS.get(k.strip(), k.strip()) for k in m[1].split("|"))
        return f"expected {expected}, got {_GOT.get(m[2], m[2])}"
    if m := re.fullmatch(r"Object missing required field `(\w+)`", what):
        return f"missing field {m[1]!r}"
    if m := re.fullmatch(r"Object contains unknown field `(.+)`", what):
        fields = getattr(_bare(tp), "__struct_fields__", None)
        return f"unknown field {m[1]!r}" + (f" (fields: {', '.join(fields)})" if fields else "")
    if m := re.fullmatch(r"Expected `array` of length (\d+)(?:, got (\d+))?", what):
        got = m[2] if m[2] is not None else len(obj) if isinstance(obj, list) else None
        return f"expected {m[1]} items" + (f", got {got}" if got is not None else "")
    if m := re.fullmatch(r"Invalid enum value (.+)", what):
        allowed = _literal_values(tp)
        return f"{m[1]} is not one of {allowed}" if allowed else f"{m[1]} is not allowed"
    if what == "Number out of range":
        return TOO_LARGE
    if m := re.fullmatch(r"Expected `int` ([<>]=) (-?\d+)", what):
        return f"integer out of range: must be {m[1]} {m[2]} (64 bits)"
    return what


def _bare(tp: Any) -> Any:
    """``tp`` without ``Annotated`` and, for a union, its first member that is not None."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin is Union or origin is types.UnionType:
            members = [a for a in get_args(tp) if a is not type(None)]
            if not members:
                return tp
            tp = members[0]
        else:
            return tp


def _literal_values(tp: Any) -> list[Any]:
    values: list[Any] = []
    for member in (get_args(tp) if get_origin(tp) in (Union, types.UnionType) else (tp,)):
        if get_origin(member) is Literal:
            values += get_args(member)
    return values


def _child(tp: Any, kind: str, key: Any) -> Any:
    """The type one step into ``tp``: a Struct's field, a tuple's item or a dict's value."""
    members = get_args(tp) if get_origin(tp) in (Union, types.UnionType) else (tp,)
    for member in map(_bare, members):
        origin, args = get_origin(member), get_args(member)
        if kind == "field" and isinstance(member, type) and issubclass(member, msgspec.Struct):
            return _hints(member)[key]
        if kind == "index" and origin is tuple:
            return args[0] if len(args) == 2 and args[1] is Ellipsis else args[key]
        if kind == "value" and origin is dict:
            return args[1]
    raise LookupError(f"no {kind} {key!r} in {tp!r}")


@cache
def _hints(cls: type) -> dict[str, Any]:
    return get_type_hints(cls, include_extras=True)


def _failing_key(obj: Any, value_tp: Any) -> Any:
    """The first key of the dict ``obj`` whose value is not a ``value_tp``."""
    if not isinstance(obj, dict):
        return None
    for key, value in obj.items():
        try:
            msgspec.convert(value, value_tp, strict=True)
        except msgspec.ValidationError:
            return key
    return None


__all__ = ["MAX_PAYLOAD_BYTES", "decode", "dumps", "encode", "from_data", "loads", "non_finite", "to_data"]
