"""Synthetic devices for the driver tests: the device protocol of devices/evdev_io.py fed with the library's
own :class:`evdev.InputEvent` values, with no /dev/input."""

from __future__ import annotations

import errno
from collections.abc import Iterable
from typing import Any

from evdev import AbsInfo, InputEvent, ecodes

from devices.evdev_io import DeviceError

STICK = AbsInfo(value=0, min=-32768, max=32767, fuzz=16, flat=128, resolution=0)
TRIGGER = AbsInfo(value=0, min=0, max=255, fuzz=0, flat=0, resolution=0)
HAT = AbsInfo(value=0, min=-1, max=1, fuzz=0, flat=0, resolution=0)


def abs_event(code: str, value: int, t: float = 0.0) -> InputEvent:
    return InputEvent(int(t), 0, ecodes.EV_ABS, ecodes.ecodes[code], value)


def rel_event(code: str, value: int) -> InputEvent:
    return InputEvent(0, 0, ecodes.EV_REL, ecodes.ecodes[code], value)


def key_event(code: str, value: int) -> InputEvent:
    return InputEvent(0, 0, ecodes.EV_KEY, ecodes.ecodes[code], value)


def syn() -> InputEvent:
    return InputEvent(0, 0, ecodes.EV_SYN, ecodes.SYN_REPORT, 0)


class FakeDevice:
    """An input device whose events the test pushes; ``unplug()`` makes its next read fail as the kernel's
    does for a removed device (ENODEV)."""

    def __init__(self, path: str, name: str, absinfo: dict[str, AbsInfo] | None = None, rel: Iterable[str] = (),
                 keys: Iterable[str] = ()) -> None:
        self.path, self.name = path, name
        self._abs = {ecodes.ecodes[c]: i for c, i in (absinfo or {}).items()}
        self._rel = [ecodes.ecodes[c] for c in rel]
        self._keys = [ecodes.ecodes[c] for c in keys]
        self.pending: list[InputEvent] = []
        self.gone = False
        self.closed = False

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict[int, list[Any]]:
        caps: dict[int, list[Any]] = {}
        if self._abs:
            caps[ecodes.EV_ABS] = sorted(self._abs.items())
        if self._rel:
            caps[ecodes.EV_REL] = self._rel
        if self._keys:
            caps[ecodes.EV_KEY] = self._keys
        return caps

    def push(self, *events: InputEvent) -> None:
        self.pending.extend([*events, syn()])

    def unplug(self) -> None:
        self.gone = True

    def read(self) -> list[InputEvent]:
        if self.gone:
            raise OSError(errno.ENODEV, "No such device")
        if not self.pending:
            raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")
        out, self.pending = self.pending, []
        return out

    def close(self) -> None:
        self.closed = True


class FakeSource:
    """Device nodes that come and go as the test says; ``unreadable`` nodes refuse to open (permission)."""

    finite = False

    def __init__(self, *devices: FakeDevice) -> None:
        self.present: dict[str, FakeDevice] = {d.path: d for d in devices}
        self.unreadable: set[str] = set()
        self.opened: list[str] = []

    def plug(self, device: FakeDevice) -> None:
        self.present[device.path] = device

    def remove(self, path: str) -> None:
        self.present.pop(path).unplug()

    def scan(self) -> list[str]:
        return sorted(self.present)

    def name(self, path: str) -> str | None:
        return self.present[path].name if path in self.present else None

    def open(self, path: str) -> FakeDevice:
        if path in self.unreadable:
            raise DeviceError(f"{path}: permission denied; add your user to the 'input' group")
        self.opened.append(path)
        return self.present[path]


def gamepad(path: str = "/dev/input/event7") -> FakeDevice:
    return FakeDevice(path, "Microsoft X-Box 360 pad",
                      {"ABS_X": STICK, "ABS_Y": STICK, "ABS_RX": STICK, "ABS_RY": STICK, "ABS_Z": TRIGGER,
                       "ABS_RZ": TRIGGER, "ABS_HAT0X": HAT, "ABS_HAT0Y": HAT},
                      keys=("BTN_SOUTH", "BTN_EAST", "BTN_NORTH", "BTN_WEST", "BTN_TL", "BTN_TR", "BTN_SELECT",
                            "BTN_START", "BTN_MODE"))


def spacemouse(path: str = "/dev/input/event9") -> FakeDevice:
    return FakeDevice(path, "3Dconnexion SpaceNavigator", rel=("REL_X", "REL_Y", "REL_Z", "REL_RX", "REL_RY",
                                                                "REL_RZ"), keys=("BTN_0", "BTN_1"))


class Clock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class Recorder:
    """The driver's outputs, kept: every sample sent and every command asked for."""

    def __init__(self) -> None:
        self.samples: list[tuple[str, Any]] = []
        self.actions: list[Any] = []

    def send(self, device: str, sample: Any) -> None:
        self.samples.append((device, sample))

    def perform(self, action: Any) -> None:
        self.actions.append(action)

    def take(self) -> dict[str, Any]:
        """The samples since the last take, the last per device."""
        out = dict(self.samples)
        self.samples.clear()
        return out
