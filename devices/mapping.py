"""Device mappings: a TOML file naming what each axis and button of a device drives (docs/devices.md), pure.

A mapping is checked whole when it is loaded: every mistake is a :class:`MappingError` whose one line names
the file, the table and the key, so ``fts-client drive`` can print it and exit 2 before it touches a device or
the bus.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from evdev import ecodes

from server.protocol.keys import ID_PATTERN
from server.protocol.vocabulary import RMS_JOINTS

SHIPPED = ("gamepad", "spacemouse")
"""The mappings in ``devices/mappings/``, chosen by name on the command line."""

PDP_ROWS, PDP_COLS = 4, 5
"""The aft-deck PDP matrix (docs/panel.md); ``pdp.<row>.<col>`` presses a key of the page it shows."""

SOURCE_ID = re.compile(rf"^{ID_PATTERN}$")
"""The contract's ``SourceId`` (server/protocol/messages.py): one key chunk."""

TOP_KEYS = ("source", "description", "match", "stale_after_s", "axes", "buttons")
AXIS_KEYS = ("target", "deadband", "expo", "sign", "scale", "offset", "range", "unipolar")
DEFAULT_DEADBAND = 0.05
SIDES = {"left": "left", "right": "right", "fts_left": "left", "fts_right": "right"}
TARGETS_HELP = "thc.x|y|z, rhc.x|y|z, minimaster.left|right.0..6, rms_joint.<joint> (" + ", ".join(RMS_JOINTS) + ")"
BUTTONS_HELP = ("freeze.left|right, grip.left|right.open|close, vernier, estop, "
                f"pdp.<row 0..{PDP_ROWS - 1}>.<col 0..{PDP_COLS - 1}>")

Device = Literal["thc", "rhc", "minimaster/left", "minimaster/right", "rms_joint"]


class MappingError(ValueError):
    """A mapping that cannot be used; the message is one line naming the file and the key."""


@dataclass(frozen=True)
class Target:
    """What an axis drives: an axis (``index``) of ``thc``/``rhc``, a mini-master joint, or an RMS joint's rate."""

    device: Device
    index: int = 0
    joint: str | None = None

    @property
    def text(self) -> str:
        if self.device == "rms_joint":
            return f"rms_joint.{self.joint}"
        if self.device in ("thc", "rhc"):
            return f"{self.device}.{'xyz'[self.index]}"
        return f"{self.device.replace('/', '.')}.{self.index}"


@dataclass(frozen=True)
class AxisMap:
    """One axis: its evdev code, target and shaping (docs/devices.md, "Axes")."""

    name: str
    type: int
    code: int
    target: Target
    deadband: float = DEFAULT_DEADBAND
    expo: float = 0.0
    sign: float = 1.0
    scale: float = 1.0
    offset: float = 0.0
    range: float | None = None
    unipolar: bool = False


@dataclass(frozen=True)
class ButtonAction:
    """What a button does when pressed: ``freeze`` (held), ``grip``, ``vernier``, ``estop`` or ``pdp``."""

    kind: Literal["freeze", "grip", "vernier", "estop", "pdp"]
    side: str | None = None
    grip: Literal["open", "close"] | None = None
    row: int = 0
    col: int = 0

    @property
    def text(self) -> str:
        if self.kind == "freeze":
            return f"freeze.{self.side}"
        if self.kind == "grip":
            return f"grip.{self.side}.{self.grip}"
        if self.kind == "pdp":
            return f"pdp.{self.row}.{self.col}"
        return self.kind


@dataclass(frozen=True)
class ButtonMap:
    name: str
    code: int
    action: ButtonAction


@dataclass(frozen=True)
class Mapping:
    """A checked mapping. ``match``: substrings of device names it is for (case-insensitive)."""

    name: str
    source: str
    axes: tuple[AxisMap, ...]
    buttons: tuple[ButtonMap, ...] = ()
    match: tuple[str, ...] = ()
    stale_after_s: float | None = None
    description: str = ""

    @property
    def devices(self) -> tuple[Device, ...]:
        """The input devices its axes drive, in a fixed order: the streams it sends."""
        order: tuple[Device, ...] = ("thc", "rhc", "minimaster/left", "minimaster/right", "rms_joint")
        used = {a.target.device for a in self.axes}
        return tuple(d for d in order if d in used)

    def master_sides(self) -> frozenset[str]:
        """The sides whose mini-master this mapping streams (their freeze and grip go in the samples)."""
        return frozenset(a.target.device.partition("/")[2] for a in self.axes
                         if a.target.device.startswith("minimaster/"))

    def matches(self, device_name: str) -> bool:
        low = device_name.lower()
        return any(m.lower() in low for m in self.match)

    def codes(self) -> set[tuple[int, int]]:
        """Every (event type, code) it reads."""
        return {(a.type, a.code) for a in self.axes} | {(ecodes.EV_KEY, b.code) for b in self.buttons}


# --- loading -----------------------------------------------------------------------------------------------------


def shipped_path(name: str) -> Path:
    return Path(str(resources.files("devices") / "mappings" / f"{name}.toml"))


def load_mapping(spec: str) -> Mapping:
    """A mapping by shipped NAME (``gamepad``, ``spacemouse``) or by FILE path.

    Raises:
        MappingError: No such file or name, unreadable, bad TOML (with its line), or a bad key or value.
    """
    path = Path(spec)
    if spec in SHIPPED and not path.exists():
        path = shipped_path(spec)
    if not path.is_file():
        raise MappingError(f"mapping {spec!r}: no such file, and no shipped mapping of that name "
                           f"(shipped: {', '.join(SHIPPED)})")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MappingError(f"mapping {spec}: cannot read it: {exc}") from None
    return parse_mapping(text, spec)


def parse_mapping(text: str, where: str = "mapping") -> Mapping:
    """Parses and checks a mapping's TOML text; ``where`` names it in errors.

    Raises:
        MappingError: Naming ``where``, the table and the key.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MappingError(f"{where}: TOML syntax error: {exc}") from None
    _known(data, TOP_KEYS, where, "")
    source = data.get("source")
    if not isinstance(source, str) or not SOURCE_ID.match(source):
        raise MappingError(f"{where}: source must be a source id of letters, digits, '_', '-' or '.' "
                           f"(e.g. \"gamepad\"), got {source!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise MappingError(f"{where}: description must be a string")
    match = data.get("match", [])
    if not isinstance(match, list) or not all(isinstance(m, str) and m for m in match):
        raise MappingError(f"{where}: match must be a list of non-empty strings (parts of device names)")
    stale = data.get("stale_after_s")
    if stale is not None:
        stale = _number(stale, where, "stale_after_s")
        if not 0.0 < stale <= 60.0:
            raise MappingError(f"{where}: stale_after_s must be in (0, 60] s, got {stale!r}")
    axes_data = data.get("axes", {})
    if not isinstance(axes_data, dict):
        raise MappingError(f"{where}: axes must be a table of [axes.CODE] tables")
    axes = tuple(_axis(name, spec, where) for name, spec in axes_data.items())
    buttons_data = data.get("buttons", {})
    if not isinstance(buttons_data, dict):
        raise MappingError(f"{where}: buttons must be a table of CODE = \"action\"")
    buttons = tuple(_button(name, action, where) for name, action in buttons_data.items())
    if not axes and not buttons:
        raise MappingError(f"{where}: maps no axis and no button")
    mapping = Mapping(name=where, source=source, axes=axes, buttons=buttons, match=tuple(match),
                      stale_after_s=stale, description=description)
    sides = mapping.master_sides()
    for b in buttons:
        if b.action.kind == "freeze" and b.action.side not in sides:
            raise MappingError(f"{where}: [buttons] {b.name} = {b.action.text!r}: freeze needs a "
                               f"minimaster.{b.action.side} axis in the mapping (it is a field of that stream)")
    return mapping


def _known(table: dict[str, Any], keys: tuple[str, ...], where: str, section: str) -> None:
    for key in table:
        if key not in keys:
            place = f"[{section}] " if section else ""
            raise MappingError(f"{where}: {place}unknown key {key!r}; keys: {', '.join(keys)}")


def _number(value: Any, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MappingError(f"{where}: {what} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise MappingError(f"{where}: {what} must be finite, got {value!r}")
    return float(value)


def _code(name: str, prefixes: tuple[str, ...]) -> int | None:
    if not name.startswith(prefixes):
        return None
    code = ecodes.ecodes.get(name)
    return code if isinstance(code, int) else None


def _axis(name: str, spec: Any, where: str) -> AxisMap:
    section = f"axes.{name}"
    code = _code(name, ("ABS_", "REL_"))
    if code is None:
        raise MappingError(f"{where}: [{section}]: unknown axis code {name!r} (an ABS_* or REL_* name, e.g. "
                           "ABS_X, ABS_RY, REL_RX; `fts-client drive --list` shows a device's)")
    if not isinstance(spec, dict):
        raise MappingError(f"{where}: [{section}] must be a table with a target")
    _known(spec, AXIS_KEYS, where, section)
    rel = name.startswith("REL_")
    if "target" not in spec:
        raise MappingError(f"{where}: [{section}]: target missing; targets: {TARGETS_HELP}")
    target = _target(spec["target"], where, section)
    values: dict[str, Any] = {}
    for key in ("deadband", "expo", "sign", "scale", "offset", "range"):
        if key in spec:
            values[key] = _number(spec[key], where, f"[{section}] {key}")
    band = values.get("deadband", DEFAULT_DEADBAND)
    if not 0.0 <= band < 1.0:
        raise MappingError(f"{where}: [{section}] deadband must be in [0, 1), got {band!r}")
    if not 0.0 <= values.get("expo", 0.0) <= 1.0:
        raise MappingError(f"{where}: [{section}] expo must be in [0, 1], got {values['expo']!r}")
    if values.get("sign", 1.0) not in (1.0, -1.0):
        raise MappingError(f"{where}: [{section}] sign must be 1 or -1, got {values['sign']!r}")
    if "offset" in values and not target.device.startswith("minimaster/"):
        raise MappingError(f"{where}: [{section}] offset is only for minimaster targets (absolute joint angles)")
    if rel and "range" not in values:
        raise MappingError(f"{where}: [{section}] a REL axis needs range (raw units at full deflection): "
                           "REL axes have no absinfo")
    if not rel and "range" in values:
        raise MappingError(f"{where}: [{section}] range is for REL axes; an ABS axis is normalised from "
                           "the device's absinfo")
    if "range" in values and not values["range"] > 0.0:
        raise MappingError(f"{where}: [{section}] range must be > 0, got {values['range']!r}")
    unipolar = spec.get("unipolar", False)
    if not isinstance(unipolar, bool):
        raise MappingError(f"{where}: [{section}] unipolar must be true or false")
    if unipolar and rel:
        raise MappingError(f"{where}: [{section}] unipolar is for ABS axes (analogue triggers)")
    return AxisMap(name=name, type=ecodes.EV_REL if rel else ecodes.EV_ABS, code=code, target=target,
                   unipolar=unipolar, **values)


def _target(text: Any, where: str, section: str) -> Target:
    bad = MappingError(f"{where}: [{section}] unknown target {text!r}; targets: {TARGETS_HELP}")
    if not isinstance(text, str):
        raise bad
    parts = text.split(".")
    if len(parts) == 2 and parts[0] in ("thc", "rhc") and parts[1] in ("x", "y", "z"):
        return Target(parts[0], "xyz".index(parts[1]))  # type: ignore[arg-type]
    if len(parts) == 3 and parts[0] == "minimaster" and parts[1] in ("left", "right") \
            and parts[2] in tuple("0123456"):
        return Target(f"minimaster/{parts[1]}", int(parts[2]))  # type: ignore[arg-type]
    if len(parts) == 2 and parts[0] == "rms_joint" and parts[1] in RMS_JOINTS:
        return Target("rms_joint", joint=parts[1])
    raise bad


def _button(name: str, action: Any, where: str) -> ButtonMap:
    code = _code(name, ("BTN_", "KEY_"))
    if code is None:
        raise MappingError(f"{where}: [buttons] unknown button {name!r} (a BTN_* or KEY_* name, e.g. BTN_SOUTH, "
                           "BTN_0; `fts-client drive --list` shows a device's)")
    bad = MappingError(f"{where}: [buttons] {name} = {action!r}: unknown action; actions: {BUTTONS_HELP}")
    if not isinstance(action, str):
        raise bad
    parts = action.split(".")
    if parts == ["vernier"] or parts == ["estop"]:
        return ButtonMap(name, code, ButtonAction(parts[0]))  # type: ignore[arg-type]
    if len(parts) == 2 and parts[0] == "freeze" and parts[1] in ("left", "right"):
        return ButtonMap(name, code, ButtonAction("freeze", side=parts[1]))
    if len(parts) == 3 and parts[0] == "grip" and parts[1] in SIDES and parts[2] in ("open", "close"):
        return ButtonMap(name, code, ButtonAction("grip", side=SIDES[parts[1]], grip=parts[2]))  # type: ignore[arg-type]
    if len(parts) == 3 and parts[0] == "pdp" and all(p.isdigit() for p in parts[1:]):
        row, col = int(parts[1]), int(parts[2])
        if not (0 <= row < PDP_ROWS and 0 <= col < PDP_COLS):
            raise MappingError(f"{where}: [buttons] {name} = {action!r}: the PDP is {PDP_ROWS} x {PDP_COLS}: "
                               f"row 0..{PDP_ROWS - 1}, col 0..{PDP_COLS - 1}")
        return ButtonMap(name, code, ButtonAction("pdp", row=row, col=col))
    raise bad
