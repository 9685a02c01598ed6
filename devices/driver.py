"""The drive loop: device state to input samples and commands (docs/devices.md).

evdev reports only changes, and the robot side holds an arm whose stream has been quiet for its stale time, so
the driver keeps each device's axes as state and streams every input device its mapping drives at a steady
rate while the device is present: a held stick keeps flying the arm, a centred one streams zeros. A device
that unplugs stops its streams at once (the robot side then holds the arm); the nodes are rescanned every
second and a device that comes back is opened again (hot-plug). Buttons are edges: a press asks for a command
(``estop``, ``hand_controller`` scale, ``pdp_press``, a gripper ``joint_target``), except a mini-master's
freeze and grip, which are fields of its samples.

:class:`Driver` is single-threaded and takes its clock, its device source and its outputs as arguments, so the
tests feed it synthetic :class:`evdev.InputEvent` values and read what it sends on a ``MemoryBus``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

from evdev import AbsInfo, InputEvent, ecodes

from devices import shaping
from devices.evdev_io import DeviceError, DeviceSource, InputDeviceLike, abs_info, codes_of
from devices.mapping import AxisMap, ButtonAction, ButtonMap, Mapping
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import BusTimeout, CommandRefused, ProtocolError

if TYPE_CHECKING:
    from server.protocol.client import Client

_log = logging.getLogger(__name__)

RESCAN_S = 1.0
"""How often the device nodes are scanned for devices that appeared (hot-plug)."""
DEFAULT_RATE_HZ = 50.0

Sample = msg.TranslationInput | msg.RotationInput | msg.MinimasterInput | msg.RmsJointInput


RATE_DEVICES = ("thc", "rhc", "rms_joint")
"""Devices streamed only once deflected (:attr:`Channel.engaged`); a mini-master is an absolute position, so
it streams from the moment its device is present."""


class Outputs(Protocol):
    """Where the driver's samples and commands go (:class:`ClientOutputs` on a bus)."""

    def send(self, device: str, sample: Sample) -> None: ...

    def perform(self, action: ButtonAction) -> None: ...


@dataclass
class _Axis:
    """One mapped axis of one open device: its mapping, its absinfo (ABS) and its latest raw value."""

    map: AxisMap
    info: AbsInfo | None
    raw: float = 0.0

    @property
    def rest(self) -> float:
        if self.info is None:
            return 0.0
        return float(self.info.min) if self.map.unipolar else (self.info.min + self.info.max) / 2.0

    def normalised(self) -> float:
        if self.info is None:
            return shaping.normalise_rel(self.raw, self.map.range or 0.0)
        return shaping.normalise_abs(self.raw, self.info.min, self.info.max, self.info.flat, self.map.unipolar)

    def value(self) -> float:
        m = self.map
        return shaping.shape(self.normalised(), m.deadband, m.expo, m.sign, m.scale)


@dataclass
class Channel:
    """An open device driven through one mapping as one source."""

    device: InputDeviceLike
    mapping: Mapping
    source: str
    last_event: float
    axes: dict[tuple[int, int], list[_Axis]] = field(default_factory=dict)
    buttons: dict[int, ButtonMap] = field(default_factory=dict)
    freeze: dict[str, bool] = field(default_factory=dict)
    grips: dict[str, str] = field(default_factory=dict)
    rms_joint: str | None = None
    centred_by_stale: bool = False
    engaged: set[str] = field(default_factory=set)
    """The rate devices (``thc``, ``rhc``, ``rms_joint``) this device has deflected since it was opened: only
    those are streamed. The robot side gives a device to the first source that streams it, and a station's
    screen yields to a driver it hears, so a gamepad plugged in and left alone must claim nothing; once used,
    a device streams (zeros when centred) until it is unplugged, so letting go holds the arm instead of
    lighting INPUT STALE."""

    @classmethod
    def open(cls, device: InputDeviceLike, mapping: Mapping, source: str, now: float) -> Channel:
        channel = cls(device, mapping, source, now)
        infos = abs_info(device)
        present = codes_of(device)
        for m in mapping.axes:
            if (m.type, m.code) not in present:
                continue  # a 6-DOF mouse mapping names both its REL and its ABS codes; a device has one set
            info = infos.get(m.code) if m.type == ecodes.EV_ABS else None
            if m.type == ecodes.EV_ABS and info is None:
                continue
            axis = _Axis(m, info)
            axis.raw = float(info.value) if info is not None else 0.0
            channel.axes.setdefault((m.type, m.code), []).append(axis)
        channel.buttons = {b.code: b for b in mapping.buttons if (ecodes.EV_KEY, b.code) in present}
        channel.freeze = {side: False for side in mapping.master_sides()}
        channel.rms_joint = next((a.target.joint for a in mapping.axes if a.target.device == "rms_joint"), None)
        return channel

    @property
    def used(self) -> bool:
        """Whether the device has any axis or button of the mapping."""
        return bool(self.axes or self.buttons)

    def all_axes(self) -> list[_Axis]:
        return [a for axes in self.axes.values() for a in axes]

    def feed(self, event: InputEvent, now: float) -> list[ButtonAction]:
        """Applies one event; returns the commands a button press asks for."""
        self.last_event = now
        self.centred_by_stale = False
        axes = self.axes.get((event.type, event.code))
        if axes is not None:
            for axis in axes:
                axis.raw = float(event.value)
            return []
        if event.type != ecodes.EV_KEY or event.code not in self.buttons or event.value == 2:  # 2: autorepeat
            return []
        action = self.buttons[event.code].action
        pressed = event.value == 1
        if action.kind == "freeze":
            assert action.side is not None
            self.freeze[action.side] = pressed
            return []
        if not pressed:
            return []
        if action.kind == "grip" and action.side in self.freeze:
            assert action.grip is not None
            self.grips[action.side] = action.grip  # goes with the next mini-master sample
            return []
        return [action]

    def check_stale(self, now: float) -> None:
        """The stale rule: nothing heard for ``stale_after_s`` while deflected reads as centred (a 6-DOF mouse
        reports continuously while deflected, so silence means it was let go)."""
        stale = self.mapping.stale_after_s
        if stale is None or self.centred_by_stale or now - self.last_event < stale:
            return
        for axis in self.all_axes():
            axis.raw = axis.rest
        self.centred_by_stale = True

    def samples(self) -> list[tuple[str, Sample]]:
        """One sample of every input device the mapping drives, from the axes as they are now."""
        values: dict[str, dict[Any, float]] = {}
        for axis in self.all_axes():
            t = axis.map.target
            key = t.joint if t.device == "rms_joint" else t.index
            per = values.setdefault(t.device, {})
            per[key] = per.get(key, 0.0) + axis.value()
        out: list[tuple[str, Sample]] = []
        for device in self.mapping.devices:
            per = values.get(device, {})
            if device in RATE_DEVICES and device not in self.engaged:
                if not any(per.values()):
                    continue
                self.engaged.add(device)
            if device in ("thc", "rhc"):
                vec = tuple(shaping.clip(per.get(i, 0.0)) for i in range(3))
                sample: Sample = (msg.TranslationInput(v=vec, source=self.source) if device == "thc"  # type: ignore[arg-type]
                                  else msg.RotationInput(w=vec, source=self.source))  # type: ignore[arg-type]
            elif device == "rms_joint":
                rates = {j: r for j, r in per.items() if r != 0.0}
                if rates:
                    self.rms_joint = max(rates, key=lambda j: abs(rates[j]))
                assert self.rms_joint is not None
                sample = msg.RmsJointInput(joint=self.rms_joint, rate=rates.get(self.rms_joint, 0.0),
                                           source=self.source)
            else:
                side = device.partition("/")[2]
                offsets = {a.map.target.index: a.map.offset for a in self.all_axes() if a.map.target.device == device}
                q = tuple(per.get(i, 0.0) + offsets.get(i, 0.0) for i in range(7))
                sample = msg.MinimasterInput(q=q, freeze=self.freeze.get(side, False),  # type: ignore[arg-type]
                                             grip=self.grips.pop(side, None), source=self.source)  # type: ignore[arg-type]
            out.append((device, sample))
        return out


class Driver:
    """Every device present, each through its mapping, stepped by the caller (:func:`run`).

    Args:
        mappings: The mappings to use; a device is matched to the first whose ``match`` names it. A device
            given by path (``forced``) or replayed from a file that none names takes the first mapping.
        source: Where devices come from.
        outputs: Where samples and commands go.
        source_id: The ``source`` of every sample (default each mapping's); a second device on the same id gets
            ``-2`` appended (then ``-3``...), so the robot side tells them apart.
        forced: Paths to drive whatever their name (``--device``).
        clock: Monotonic seconds.
        say: Where the driver reports devices opened, lost and refused (one line each).
    """

    def __init__(self, mappings: Sequence[Mapping], source: DeviceSource, outputs: Outputs, *,
                 source_id: str | None = None, forced: Sequence[str] = (), clock: Callable[[], float] = time.monotonic,
                 say: Callable[[str], None] = print, rescan_s: float = RESCAN_S) -> None:
        if not mappings:
            raise ValueError("the driver needs at least one mapping")
        self.mappings = tuple(mappings)
        self.source = source
        self.outputs = outputs
        self.source_id = source_id
        self.forced = frozenset(forced)
        self.clock = clock
        self.say = say
        self.rescan_s = rescan_s
        self.channels: dict[str, Channel] = {}
        self._next_scan: float | None = None
        self._told: dict[str, str] = {}
        self._names: dict[str, str] = {}
        self._scanned = False
        self.lost = 0

    def mapping_for(self, path: str, name: str | None) -> Mapping | None:
        for mapping in self.mappings:
            if name is not None and mapping.matches(name):
                return mapping
        return self.mappings[0] if path in self.forced or self.source.finite else None

    def _tell(self, path: str, line: str) -> None:
        if self._told.get(path) != line:
            self._told[path] = line
            self.say(line)

    def _source_for(self, mapping: Mapping) -> str:
        base = self.source_id or mapping.source
        taken = {c.source for c in self.channels.values()}
        candidate, n = base, 1
        while candidate in taken:
            n += 1
            candidate = f"{base}-{n}"
        return candidate

    def rescan(self, now: float) -> None:
        """Opens every device present that a mapping is for and is not open yet."""
        self._scanned = True
        present = self.source.scan()
        self._names = {p: n for p, n in self._names.items() if p in present}
        for path in present:
            if path in self.channels:
                continue
            name = self.source.name(path) or self._names.get(path)
            mapping = self.mapping_for(path, name)
            if mapping is None and name is not None:
                continue
            try:
                device = self.source.open(path)
            except DeviceError as exc:
                if mapping is not None:
                    self._tell(path, f"drive: {exc}")
                continue
            if mapping is None:  # no name without opening it (no sysfs, as in some containers)
                self._names[path] = device.name
                mapping = self.mapping_for(path, device.name)
                if mapping is None:
                    device.close()
                    continue
            channel = Channel.open(device, mapping, self._source_for(mapping), now)
            if not channel.used:
                device.close()
                self._tell(path, f"drive: {path} ({device.name}): has no axis or button of mapping {mapping.name}")
                continue
            self.channels[path] = channel
            self._told.pop(path, None)
            streams = ", ".join(mapping.devices) or "no stream (buttons only)"
            self.say(f"drive: {path} ({device.name}): mapping {mapping.name}, source {channel.source}: {streams}")

    def step(self) -> bool:
        """One period: rescan if due, read every device, send one sample per stream and the commands pressed.
        False once a finite source (a replayed file) has no device left: the drive is over."""
        now = self.clock()
        if self._next_scan is None or now >= self._next_scan:
            self._next_scan = now + self.rescan_s
            self.rescan(now)
        actions: list[ButtonAction] = []
        for path, channel in list(self.channels.items()):
            try:
                events = list(channel.device.read())
            except BlockingIOError:
                events = []
            except EOFError:
                self._drop(path, "replayed to its end")
                continue
            except OSError as exc:
                self._drop(path, f"lost ({exc.strerror or exc}): its streams stopped; the robot side holds the arm")
                self.lost += 1
                continue
            for event in events:
                actions += channel.feed(event, now)
            channel.check_stale(now)
            for device, sample in channel.samples():
                self.outputs.send(device, sample)
        for action in actions:
            self.outputs.perform(action)
        return not (self.source.finite and self._scanned and not self.channels and not self.source.scan())

    def _drop(self, path: str, why: str) -> None:
        channel = self.channels.pop(path)
        try:
            channel.device.close()
        except OSError:
            pass
        self.say(f"drive: {path} ({channel.device.name}): {why}")

    def close(self) -> None:
        for path in list(self.channels):
            channel = self.channels.pop(path)
            try:
                channel.device.close()
            except OSError:
                pass


def run(driver: Driver, rate_hz: float, stop: threading.Event) -> None:
    """Steps ``driver`` at ``rate_hz`` on a thread of its own until ``stop`` is set or the drive is over; then
    sets ``stop``. Returns once the thread has ended."""
    from server.threads import Periodic

    def step() -> None:
        if not driver.step():
            stop.set()

    loop = Periodic("drive", 1.0 / rate_hz, step, fixed_schedule=True, stop_event=stop)
    loop.start()
    try:
        while not stop.wait(0.2):
            pass
    finally:
        loop.stop()


# --- commands on the bus ---------------------------------------------------------------------------------------


class ClientOutputs:
    """Samples through :meth:`Client.send_input`; commands through :meth:`Client.request` on a thread of their
    own (a reply must not stall the streams), in the order pressed, except E-STOP, which goes at once.

    A refused command is reported through ``say`` and changes nothing else: the driver keeps streaming.
    """

    def __init__(self, client: Client, say: Callable[[str], None] = print) -> None:
        self.client = client
        self.say = say
        self._queue: queue.Queue[ButtonAction | None] = queue.Queue()
        self._grippers: dict[str, tuple[float, float]] | None = None
        self._scale: str | None = None
        self._thread = threading.Thread(target=self._work, name="drive-commands", daemon=True)
        self._thread.start()

    def send(self, device: str, sample: Sample) -> None:
        self.client.send_input(device, sample)

    def perform(self, action: ButtonAction) -> None:
        if action.kind == "estop":
            self._estop()
        else:
            self._queue.put(action)

    def flush(self, timeout: float = 5.0) -> None:
        """Waits until every command asked for so far has its reply (or timed out)."""
        deadline = time.monotonic() + timeout
        while self._queue.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.01)

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=10.0)

    def _payload(self, args: dict[str, Any]) -> bytes:
        if self.client.station is not None:
            args.setdefault("station", self.client.station)
        return codec.dumps(args)

    def _estop(self) -> None:
        key = self.client.keys.station_cmd(self.client.sender, "estop")
        future = self.client.bus.request_async(key, self._payload({}), self.client.timeout)

        def done(f: Any) -> None:
            try:
                reply = msg.Reply.from_obj(codec.loads(f.result()))
            except (BusTimeout, ProtocolError) as exc:
                self.say(f"drive: estop: no reply: {exc}")
                return
            self.say("drive: estop: applied" if reply.ok else f"drive: estop refused: {reply.error}")

        future.add_done_callback(done)

    def _work(self) -> None:
        while True:
            action = self._queue.get()
            try:
                if action is None:
                    return
                self._do(action)
            except (BusTimeout, CommandRefused, ProtocolError) as exc:
                self.say(f"drive: {action.text if action else ''}: {exc}")
            except Exception:  # a bug must not end the commands of a live driver
                _log.exception("drive: %s failed", action)
            finally:
                self._queue.task_done()

    def _request(self, verb: str, args: dict[str, Any], what: str) -> msg.Reply:
        reply = self.client.request(verb, self._payload(args))
        self.say(f"drive: {what}: ok" if reply.ok else f"drive: {what} refused: {reply.error}")
        return reply

    def _do(self, action: ButtonAction) -> None:
        if action.kind == "pdp":
            self._request("pdp_press", {"row": action.row, "col": action.col}, action.text)
        elif action.kind == "vernier":
            state = self.client.latest_state
            current = state.hc.scale if state is not None and state.hc is not None else self._scale or "coarse"
            new = "coarse" if current == "vernier" else "vernier"
            if self._request("hand_controller", {"scale": new}, f"vernier -> {new}").ok:
                self._scale = new
        elif action.kind == "grip":
            arm = f"fts_{action.side}"
            # As the panel's GRIP switches do: the gripper joint to its open (upper) or closed (lower) limit.
            if self._grippers is None:
                info = self.client.info()
                self._grippers = {j.name: (j.lower, j.upper) for j in info.joints if j.name.endswith("_gripper")}
            limits = self._grippers.get(f"{arm}_gripper")
            if limits is None:
                self.say(f"drive: {action.text}: fts/info has no {arm}_gripper joint")
                return
            q = limits[1] if action.grip == "open" else limits[0]
            self._request("joint_target", {"joint": f"{arm}_gripper", "q": q}, action.text)
