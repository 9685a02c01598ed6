"""Input devices: finding and opening ``/dev/input/event*`` through evdev, describing them, and replaying a
file of events as virtual devices (``--events``), behind one small device protocol the driver reads.

The protocol is what :class:`evdev.InputDevice` already offers (``path``, ``name``, ``capabilities()``,
non-blocking ``read()``, ``close()``), so tests and the replay feed the driver the library's own
:class:`evdev.InputEvent` values without ``/dev/input``.
"""

from __future__ import annotations

import errno
import json
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from evdev import AbsInfo, InputEvent, ecodes

INPUT_GROUP_HINT = ("add your user to the 'input' group (sudo usermod -aG input $USER, then log in again) "
                    "or install a udev rule for the device (docs/devices.md)")


class DeviceError(Exception):
    """A device node that cannot be used; the message is one line naming it and what to do."""


class InputDeviceLike(Protocol):
    """What the driver needs of a device (:class:`evdev.InputDevice` is one).

    ``read()`` yields the events pending now and raises :class:`BlockingIOError` when there are none, an
    :class:`OSError` once the device is gone (unplugged: ``ENODEV``) and :class:`EOFError` once a replayed
    device has no more events.
    """

    path: str
    name: str

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict[int, list[Any]]: ...

    def read(self) -> Iterable[InputEvent]: ...

    def close(self) -> None: ...


class DeviceSource(Protocol):
    """Where devices come from: the nodes present now, each one's name, and opening one.

    ``finite``: the devices do not come back once gone (a replayed file), so the driver ends with them.
    """

    finite: bool

    def scan(self) -> list[str]: ...

    def name(self, path: str) -> str | None: ...

    def open(self, path: str) -> InputDeviceLike: ...


def abs_info(device: InputDeviceLike) -> dict[int, AbsInfo]:
    """Every ABS axis of ``device`` with its absinfo."""
    return {code: info for code, info in device.capabilities(absinfo=True).get(ecodes.EV_ABS, [])}


def codes_of(device: InputDeviceLike) -> set[tuple[int, int]]:
    """Every (event type, code) ``device`` reports."""
    out: set[tuple[int, int]] = set()
    for etype, codes in device.capabilities(absinfo=True).items():
        for code in codes:
            out.add((etype, code[0] if isinstance(code, tuple) else code))
    return out


def code_name(etype: int, code: int) -> str:
    """The evdev name of a code (the first of its aliases: ``BTN_A`` for ``BTN_SOUTH``'s code)."""
    table = {ecodes.EV_ABS: ecodes.ABS, ecodes.EV_REL: ecodes.REL, ecodes.EV_KEY: ecodes.bytype[ecodes.EV_KEY]}
    name = table.get(etype, {}).get(code, f"{etype}:{code}")
    return name if isinstance(name, str) else "/".join(name)


def describe(device: InputDeviceLike) -> list[str]:
    """``--list`` lines of one device: path and name, its axes with ranges, its buttons."""
    caps = device.capabilities(absinfo=True)
    axes = [f"{code_name(ecodes.EV_ABS, code)} {info.min}..{info.max}" + (f" flat {info.flat}" if info.flat else "")
            for code, info in caps.get(ecodes.EV_ABS, [])]
    axes += [f"{code_name(ecodes.EV_REL, code)} (relative)" for code in caps.get(ecodes.EV_REL, [])]
    buttons = [code_name(ecodes.EV_KEY, code) for code in caps.get(ecodes.EV_KEY, [])]
    return [f"{device.path}  {device.name}",
            f"  axes: {', '.join(axes) or '-'}",
            f"  buttons: {', '.join(buttons) or '-'}"]


# --- real devices --------------------------------------------------------------------------------------------


def _event_number(path: Path) -> int:
    digits = path.name.removeprefix("event")
    return int(digits) if digits.isdigit() else 1 << 30


class EvdevSource:
    """The event nodes under ``root`` (``/dev/input``), or only ``paths`` (``--device``), through evdev."""

    finite = False

    def __init__(self, root: str = "/dev/input", paths: Sequence[str] = (), sysfs: str = "/sys/class/input") -> None:
        self.root = Path(root)
        self.paths = tuple(paths)
        self.sysfs = Path(sysfs)

    def scan(self) -> list[str]:
        if self.paths:
            return [p for p in self.paths if Path(p).exists()]
        if not self.root.is_dir():
            return []
        return [str(p) for p in sorted(self.root.glob("event*"), key=_event_number)]

    def name(self, path: str) -> str | None:
        """The kernel's name of the device, from sysfs (readable without permission on the node itself)."""
        try:
            return (self.sysfs / Path(path).name / "device" / "name").read_text(encoding="utf-8").strip()
        except OSError:
            return None

    def open(self, path: str) -> InputDeviceLike:
        """Opens ``path`` with evdev.

        Raises:
            DeviceError: Naming the node: missing, not readable (with what to do) or not an input device.
        """
        from evdev import InputDevice

        try:
            return InputDevice(path)
        except FileNotFoundError:
            raise DeviceError(f"{path}: no such device node") from None
        except PermissionError:
            raise DeviceError(f"{path}: permission denied; {INPUT_GROUP_HINT}") from None
        except OSError as exc:
            what = "not an input device" if exc.errno in (errno.ENOTTY, errno.EINVAL) else exc.strerror
            raise DeviceError(f"{path}: cannot open it: {what}") from None


def list_lines(source: DeviceSource) -> list[str]:
    """``--list``: every device found, or one line saying there is none."""
    lines: list[str] = []
    for path in source.scan():
        try:
            device = source.open(path)
        except DeviceError as exc:
            name = source.name(path)
            lines += [f"{path}  {name or '?'}", f"  not readable: {exc}"]
            continue
        try:
            lines += describe(device)
        finally:
            device.close()
    return lines or ["no input devices found"]


# --- replayed events (``--events FILE``) ----------------------------------------------------------------------

EVENT_TYPES = {"EV_SYN": ("SYN_",), "EV_KEY": ("KEY_", "BTN_"), "EV_REL": ("REL_",), "EV_ABS": ("ABS_",)}
LINE_KEYS = {"t", "type", "code", "value", "device", "min", "max", "flat"}
DEFAULT_ABS = AbsInfo(value=0, min=-32768, max=32767, fuzz=0, flat=0, resolution=0)
"""The absinfo of a replayed ABS axis whose lines give no ``min``/``max``: a signed 16-bit stick, as xpad's."""


@dataclass(frozen=True)
class FileEvent:
    t: float
    type: int
    code: int
    value: int


@dataclass
class _Timeline:
    """One start time for every device of a file, set by the first read of any: they replay together."""

    clock: Callable[[], float]
    start: float | None = None

    def elapsed(self) -> float:
        now = self.clock()
        if self.start is None:
            self.start = now
        return now - self.start


@dataclass
class ReplayDevice:
    """A virtual device that yields its file's events at their times (``t`` after the first read)."""

    path: str
    name: str
    events: list[FileEvent]
    absinfo: dict[int, AbsInfo]
    timeline: _Timeline
    _next: int = 0
    _caps: dict[int, list[Any]] = field(default_factory=dict)
    closed: bool = False

    def __post_init__(self) -> None:
        rel = sorted({e.code for e in self.events if e.type == ecodes.EV_REL})
        keys = sorted({e.code for e in self.events if e.type == ecodes.EV_KEY})
        self._caps = {ecodes.EV_ABS: sorted(self.absinfo.items()), ecodes.EV_REL: rel, ecodes.EV_KEY: keys}
        self._caps = {k: v for k, v in self._caps.items() if v}

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict[int, list[Any]]:
        return dict(self._caps)

    def read(self) -> Iterable[InputEvent]:
        if self.closed:
            raise OSError(errno.ENODEV, "device closed")
        if self._next >= len(self.events):
            raise EOFError(f"{self.path}: replayed")
        now = self.timeline.elapsed()
        due: list[InputEvent] = []
        while self._next < len(self.events) and self.events[self._next].t <= now:
            e = self.events[self._next]
            sec = int(e.t)
            due.append(InputEvent(sec, int(round((e.t - sec) * 1e6)), e.type, e.code, e.value))
            self._next += 1
        if not due:
            raise BlockingIOError(errno.EAGAIN, "no events pending")
        return due

    def close(self) -> None:
        self.closed = True


class ReplaySource:
    """The virtual devices of an events file (one per ``device`` name), present from the start, never back."""

    finite = True

    def __init__(self, devices: Sequence[ReplayDevice]) -> None:
        self.devices = {d.path: d for d in devices}
        self._opened: set[str] = set()

    def scan(self) -> list[str]:
        return [p for p in self.devices if p not in self._opened]

    def name(self, path: str) -> str | None:
        return self.devices[path].name

    def open(self, path: str) -> InputDeviceLike:
        self._opened.add(path)
        return self.devices[path]


def parse_events(lines: Iterable[str], where: str = "events",
                 clock: Callable[[], float] = time.monotonic) -> ReplaySource:
    """Parses a JSON-lines events file: ``{"t": s, "type": "EV_ABS", "code": "ABS_X", "value": v}`` per line,
    optionally ``"device": NAME`` (one virtual device per name, default ``events``) and, on an EV_ABS line,
    ``"min"``/``"max"``/``"flat"`` (that axis's absinfo; default a signed 16-bit stick).

    Raises:
        DeviceError: Naming the line and the problem.
    """
    per_device: dict[str, list[FileEvent]] = {}
    infos: dict[str, dict[int, AbsInfo]] = {}
    last_t = 0.0
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        at = f"{where}:{number}"
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DeviceError(f"{at}: not JSON: {exc.msg}") from None
        if not isinstance(obj, dict) or not {"t", "type", "code", "value"} <= set(obj):
            raise DeviceError(f'{at}: each line is {{"t": s, "type": "EV_ABS", "code": "ABS_X", "value": v}}')
        unknown = set(obj) - LINE_KEYS
        if unknown:
            raise DeviceError(f"{at}: unknown key {sorted(unknown)[0]!r}; keys: {', '.join(sorted(LINE_KEYS))}")
        t = obj["t"]
        if isinstance(t, bool) or not isinstance(t, int | float) or not t >= 0 or t == float("inf"):
            raise DeviceError(f"{at}: t must be a number of seconds >= 0, got {t!r}")
        if t < last_t:
            raise DeviceError(f"{at}: t={t} goes back in time (previous {last_t})")
        last_t = float(t)
        etype = obj["type"]
        if etype not in EVENT_TYPES:
            raise DeviceError(f"{at}: unknown type {etype!r}; types: {', '.join(EVENT_TYPES)}")
        name = obj["code"]
        code = ecodes.ecodes.get(name) if isinstance(name, str) and name.startswith(EVENT_TYPES[etype]) else None
        if not isinstance(code, int):
            raise DeviceError(f"{at}: unknown {etype} code {name!r}")
        value = obj["value"]
        if isinstance(value, bool) or not isinstance(value, int):
            raise DeviceError(f"{at}: value must be an integer, got {value!r}")
        device = obj.get("device", "events")
        if not isinstance(device, str) or not device:
            raise DeviceError(f"{at}: device must be a non-empty name")
        info = infos.setdefault(device, {})
        if etype == "EV_ABS":
            base = info.get(code, DEFAULT_ABS)
            limits = {k: obj[k] for k in ("min", "max", "flat") if k in obj}
            for k, v in limits.items():
                if isinstance(v, bool) or not isinstance(v, int):
                    raise DeviceError(f"{at}: {k} must be an integer, got {v!r}")
            info[code] = base._replace(**limits)
            if info[code].max <= info[code].min:
                raise DeviceError(f"{at}: {name}: max must be above min")
        elif {"min", "max", "flat"} & set(obj):
            raise DeviceError(f"{at}: min/max/flat are for EV_ABS lines")
        per_device.setdefault(device, []).append(FileEvent(float(t), ecodes.ecodes[etype], code, value))
    if not per_device:
        raise DeviceError(f"{where}: no events")
    for info in infos.values():
        for code, axis in info.items():  # a virtual axis starts at rest until its first event
            info[code] = axis._replace(value=(axis.min + axis.max) // 2)
    timeline = _Timeline(clock)
    return ReplaySource([ReplayDevice(f"{where}#{name}", name, events, infos[name], timeline)
                         for name, events in per_device.items()])


def load_events(path: str, clock: Callable[[], float] = time.monotonic) -> ReplaySource:
    """:func:`parse_events` of a file.

    Raises:
        DeviceError: The file is missing or unreadable, or a line is bad.
    """
    try:
        with open(path, encoding="utf-8") as f:
            return parse_events(f.readlines(), path, clock)
    except FileNotFoundError:
        raise DeviceError(f"events file {path!r} not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DeviceError(f"events file {path!r}: cannot read it: {exc}") from None
