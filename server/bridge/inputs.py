"""One owner per input device: which source's samples fly an arm (docs/bus.md, "Input ownership").

Every input sample names its source, ``<station>/<source>`` (the station from its key, the source from its
``source`` field: ``afd/onscreen``, ``afd/spacemouse``, ``ops/replay``). Two sources on one device made the arm
jump between them each tick (a station's on-screen master at 50 Hz and a hardware driver on the same key), so
the robot side lets one source drive a device at a time:

- If the holder of the device's authority function selected a source for the device (``input_source``), only
  that source drives it. The holder may select another station's source (a driver running under its own
  identity); a new holder of that function starts from the first-come rule again.
- Otherwise the first eligible source to stream after the device was idle owns it until it goes quiet for the
  device's stale time (the same time after which the sim holds the arm, so ownership never outlives the
  stream that flew the arm); a source already waiting takes over at 3/4 of it (:data:`HANDOVER_FRACTION`).
  Eligible: any source of the station holding the function the device drives (a mini-master its arm's,
  ``rms_joint`` ``rms``, the THC and RHC the arm the hand controllers fly), or of any station while nobody holds
  that function (unless authority is required).
- An owner that lost eligibility (another station took authority) gives the device up to the first eligible
  sample.

Samples from every other source are refused and counted per source. The node re-indexes on a hand-over
(:meth:`server.sim.loop.SimLoop.input_owner_changed`), so the arm does not jump to where the new source's
master happens to be. Pure: times are the caller's (sim seconds), no bus and no locks; the loop thread owns it.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Literal

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.protocol.keys import Route, station_of_source

_log = logging.getLogger(__name__)

INPUT_SAMPLES_KEPT = 8
"""Newest samples kept per input key and tick. Sources of one station share a key (``afd/onscreen`` and
``afd/spacemouse`` both on ``fts/station/afd/input/thc``), so latest-wins per key could drop the owner's
sample for another's; eight a tick (800 Hz at 100 Hz) keeps every source of an ordinary set-up, and a flood
still costs at most eight decodes per key and tick."""

HANDOVER_FRACTION = 0.75
"""A source waiting for a device takes it once the owner has been quiet for this share of the stale time: the
hand-over then lands before the sim holds the arm for a stale stream (a driver at 50 Hz has a sample in every
50 ms), so yielding a device does not light INPUT STALE and stop the arm each time. With nobody waiting,
the owner keeps the device for the whole stale time (:meth:`InputOwnership.expire`)."""
MAX_SOURCES = 16
"""Sources named per device in the counters; more (a client inventing a source per sample) count as ``other``,
so a hostile stream cannot grow the state message."""
RATE_WINDOW_S = 1.0
"""Window of the measured sample rate."""
HEARD_WITHIN_S = 1.0
"""A source heard this recently is listed in ``heard`` (a candidate of the station's SOURCE choice)."""
FORGET_AFTER_S = 10.0
"""A source's rate statistics are dropped this long after its last sample (its refused count stays)."""
OTHER = "other"
_IDLE: dict[str, object] = {"source": None, "rate_hz": 0.0, "age_s": None, "selected": None, "heard": {},
                            "refused": {}}

Refusal = Literal["no_authority", "not_selected", "not_owner", "too_many_sources"]
ChangeReason = Literal["idle", "quiet", "authority", "selected"]


@dataclass(frozen=True)
class OwnerChange:
    """The device changed hands: ``previous`` is the last owner (also after it went quiet), ``owner`` the new
    one (None: released). ``reason``: ``idle`` (taken while nobody drove it), ``quiet`` (the owner stopped
    streaming), ``authority`` (the owner's station lost the right to drive), ``selected`` (the holder chose)."""

    device: str
    previous: str | None
    owner: str | None
    reason: ChangeReason

    @property
    def rebase(self) -> bool:
        """Whether the arm must re-index: another source than the one that last flew it takes over."""
        return self.owner is not None and self.previous is not None and self.previous != self.owner

    def sentence(self) -> str:
        why = {"idle": "the device was idle", "quiet": f"{self.previous} went quiet",
               "authority": f"{self.previous} lost command authority", "selected": "selected by the holder"}
        if self.owner is None:
            return f"{self.device}: {self.previous} released it ({why[self.reason]})"
        return f"{self.device}: {self.owner} drives it ({why[self.reason]})"


@dataclass
class _Rate:
    """A source's samples per second: counted over windows of :data:`RATE_WINDOW_S`, the estimate kept current
    at each sample (the state asks for it at 60 Hz, samples come at 50 Hz: the work goes where it is cheaper)."""

    last: float
    window_start: float
    count: int = 0
    current: float = 0.0
    measured: bool = False

    def add(self, n: int, now: float) -> None:
        self.last = now
        self.count += n
        elapsed = now - self.window_start
        if elapsed >= RATE_WINDOW_S:
            self.current, self.measured = self.count / elapsed, True
            self.window_start, self.count = now, 0
        elif not self.measured:
            self.current = self.count / elapsed if elapsed >= 0.25 else 0.0

    def value(self, now: float) -> float:
        return 0.0 if now - self.last > RATE_WINDOW_S else self.current


@dataclass
class DeviceOwner:
    """Who drives one device."""

    device: str
    stale_after_s: float
    owner: str | None = None
    last_owner: str | None = None
    selected: str | None = None
    rates: dict[str, _Rate] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)

    def heard(self, source: str, n: int, now: float) -> bool:
        """Counts ``n`` samples of ``source``; False if the source cannot be tracked (too many)."""
        rate = self.rates.get(source)
        if rate is None:
            if len(self.rates) >= MAX_SOURCES:
                self.forget(now)
                if len(self.rates) >= MAX_SOURCES:
                    return False
            rate = self.rates[source] = _Rate(last=now, window_start=now)
        rate.add(n, now)
        return True

    def refuse(self, source: str, n: int) -> None:
        name = source if source in self.refused or len(self.refused) < MAX_SOURCES else OTHER
        self.refused[name] = self.refused.get(name, 0) + n

    def quiet(self, now: float, fraction: float = 1.0) -> bool:
        return self.owner is not None and now - self.rates[self.owner].last > fraction * self.stale_after_s

    def give(self, owner: str | None, reason: ChangeReason) -> OwnerChange:
        change = OwnerChange(self.device, self.owner or self.last_owner, owner, reason)
        if self.owner is not None:
            self.last_owner = self.owner
        self.owner = owner
        return change

    def forget(self, now: float) -> None:
        """Drops the rate statistics of sources not heard for :data:`FORGET_AFTER_S` (their refusals stay)."""
        for name in [s for s, r in self.rates.items() if now - r.last > FORGET_AFTER_S and s != self.owner]:
            del self.rates[name]

    def status(self, now: float) -> dict[str, object]:
        # Built at the state rate on the loop thread, so plain (no rounding: JSON carries the floats as they
        # are) and shared for an idle device.
        if not self.rates and self.selected is None and not self.refused:
            return _IDLE
        owner, rate_hz, age_s = self.owner, 0.0, None
        heard = {}
        for name, rate in self.rates.items():
            if now - rate.last <= HEARD_WITHIN_S:
                heard[name] = rate.current
            if name == owner:
                rate_hz, age_s = rate.value(now), now - rate.last
        return {"source": owner, "rate_hz": rate_hz, "age_s": age_s, "selected": self.selected, "heard": heard,
                "refused": dict(self.refused) if self.refused else {}}


@dataclass(frozen=True)
class Verdict:
    """What to do with a sample: apply it or not (``refusal`` says why), and the hand-over it caused."""

    apply: bool
    refusal: Refusal | None = None
    change: OwnerChange | None = None


_APPLY = Verdict(True)
_REFUSED: dict[Refusal, Verdict] = {r: Verdict(False, r) for r in
                                    ("no_authority", "not_selected", "not_owner", "too_many_sources")}


class InputOwnership:
    """The owners of every input device.

    Args:
        stale_after_s: Per device, how long a source may be quiet before it loses the device (sim seconds).
        may_input: Whether a station may drive the arms now (the whole-station rule, for callers without
            ``may_drive``).
        may_drive: Whether a station may drive one device now (``may_drive(station, device)``: the command
            authority of the function the device drives, docs/bus.md "Command authority"); overrides ``may_input``.
    """

    def __init__(self, stale_after_s: Mapping[str, float], may_input: Callable[[str], bool],
                 may_drive: Callable[[str, str], bool] | None = None) -> None:
        self.devices = {device: DeviceOwner(device, s) for device, s in stale_after_s.items()}
        self._may_drive = may_drive or (lambda station, device: may_input(station))
        self._next_forget = 0.0
        self.owned = 0
        """How many devices have an owner: with none, :meth:`expire` has nothing to look at."""
        self.changes: list[OwnerChange] = []
        """Every hand-over since the caller last took them (:meth:`take_changes`), for the command log."""

    def take_changes(self) -> list[OwnerChange]:
        changes, self.changes = self.changes, []
        return changes

    def _give(self, dev: DeviceOwner, owner: str | None, reason: ChangeReason) -> OwnerChange:
        self.owned += (owner is not None) - (dev.owner is not None)
        change = dev.give(owner, reason)
        self.changes.append(change)
        return change

    def offer(self, device: str, station: str, source: str, n: int, now: float) -> Verdict:
        """Judges the newest of ``n`` samples ``source`` (a full id) sent on ``device`` since the last call.

        Raises:
            KeyError: For a device this ownership does not know (the node checks devices first).
        """
        dev = self.devices[device]
        if not dev.heard(source, n, now):
            dev.refuse(source, n)
            return _REFUSED["too_many_sources"]
        if dev.selected is not None:
            if source != dev.selected:
                dev.refuse(source, n)
                return _REFUSED["not_selected"]
            return Verdict(True, None, self._give(dev, source, "selected")) if dev.owner != source else _APPLY
        if not self._may_drive(station, device):
            dev.refuse(source, n)
            return _REFUSED["no_authority"]
        if dev.owner == source:
            return _APPLY  # every sample of a driving source but the first: no allocation on this path
        if dev.owner is None:
            return Verdict(True, None, self._give(dev, source, "idle"))
        if dev.quiet(now, HANDOVER_FRACTION):
            return Verdict(True, None, self._give(dev, source, "quiet"))
        if not self._may_drive(station_of_source(dev.owner), device):
            return Verdict(True, None, self._give(dev, source, "authority"))
        dev.refuse(source, n)
        return _REFUSED["not_owner"]

    def expire(self, now: float) -> list[OwnerChange]:
        """Releases every device whose owner went quiet (call once a tick, after the samples), and once a second
        forgets sources long silent."""
        if not self.owned and now < self._next_forget:
            return []
        if now >= self._next_forget:
            self._next_forget = now + 1.0
            for dev in self.devices.values():
                dev.forget(now)
        return [self._give(dev, None, "quiet") for dev in self.devices.values() if dev.quiet(now)]

    def select(self, source: str | None, devices: tuple[str, ...] = ()) -> list[OwnerChange]:
        """Makes ``source`` (a full id, or None for first come) the only one that drives ``devices`` (all when
        empty); an owner that is not the selected source loses its device at once.

        Raises:
            KeyError: Naming an unknown device.
        """
        unknown = [d for d in devices if d not in self.devices]
        if unknown:
            raise KeyError(f"unknown input device {unknown[0]!r}; devices: {', '.join(self.devices)}")
        changes = []
        for device in devices or tuple(self.devices):
            dev = self.devices[device]
            dev.selected = source
            if source is not None and dev.owner is not None and dev.owner != source:
                changes.append(self._give(dev, None, "selected"))
        return changes

    def clear_selection(self, devices: tuple[str, ...] | None = None) -> None:
        """A new holder of the functions ``devices`` drive (every device when None): their selections go; owners
        keep their devices while eligible."""
        for device in self.devices if devices is None else devices:
            self.devices[device].selected = None

    def selected(self) -> dict[str, str | None]:
        return {device: dev.selected for device, dev in self.devices.items()}

    def owner(self, device: str) -> str | None:
        return self.devices[device].owner

    def status(self, now: float) -> dict[str, dict[str, object]]:
        """``fts/state`` ``inputs``: per device its owner, rate, age, selection, heard sources and refusals."""
        return {device: dev.status(now) for device, dev in self.devices.items()}


Picked = tuple[str, str, str, str, "msg.InputSample", int]
"""(key, device, station, source, the source's newest sample, how many samples it sent since the last drain)."""


class InputIntake:
    """The input samples the bus threads hand in, until the loop thread drains them: per key its newest
    :data:`INPUT_SAMPLES_KEPT` payloads and how many arrived. The loop thread decodes them, so a flood costs
    the bus threads (and the GIL) next to nothing, and keeps the newest sample of each source.

    Args:
        rejected: The robot side's refusal counters (``input``, ``input_unknown_device``,
            ``input_station_mismatch`` are counted here, on the loop thread).
    """

    def __init__(self, rejected: Counter[str]) -> None:
        self._rejected = rejected
        self._lock = threading.Lock()
        self._keys: dict[str, tuple[Route, deque[bytes], list[int]]] = {}

    def offer(self, key: str, route: Route, payload: bytes) -> None:
        """One sample from a bus thread, on a v2 input key (``route`` names its station)."""
        with self._lock:
            entry = self._keys.get(key)
            if entry is None:
                self._keys[key] = (route, deque((payload,), maxlen=INPUT_SAMPLES_KEPT), [1])
            else:
                entry[1].append(payload)
                entry[2][0] += 1

    def drain(self) -> tuple[set[str], list[Picked]]:
        """Everything since the last drain: the stations that sent on a known device, and each source's newest
        valid sample (malformed ones, unknown devices and another station's name are counted and dropped)."""
        with self._lock:
            keys, self._keys = self._keys, {}
        stations: set[str] = set()
        picked: list[Picked] = []
        for key, (route, payloads, (arrived,)) in keys.items():
            station = route.station
            assert station is not None  # offer() takes v2 input keys only
            device = route.name
            kind = msg.INPUTS.get(device)
            if kind is None:
                self._rejected["input_unknown_device"] += 1
                continue
            stations.add(station)
            if len(payloads) == 1:  # one sample of the key this tick: the usual case, no grouping
                sample = self._decode(key, kind, payloads[0], station)
                if sample is not None:
                    picked.append((key, device, station, sample.source, sample, arrived))
                continue
            newest: dict[str, list] = {}  # source -> [its newest sample, how many]
            entry: list = []
            for payload in payloads:
                sample = self._decode(key, kind, payload, station)
                if sample is None:
                    continue
                entry = newest.setdefault(sample.source, [sample, 0])
                entry[0] = sample
                entry[1] += 1
            if newest and arrived > len(payloads):
                entry[1] += arrived - len(payloads)  # samples not kept: counted to the newest one's source
            picked += [(key, device, station, source, sample, n) for source, (sample, n) in newest.items()]
        return stations, picked

    def _decode(self, key: str, kind: type, payload: bytes, station: str) -> msg.InputSample | None:
        """One payload as its sample, or None (counted and logged) if it is malformed or names another station."""
        try:
            sample = codec.decode(kind, payload)
        except ProtocolError as exc:
            self._rejected["input"] += 1
            _log.info("refused input on %s: %s", key, exc)
            return None
        claimed = sample.station
        if claimed is not None and claimed != station:
            # Another station's name on this station's stream: an impersonation, never applied.
            self._rejected["input_station_mismatch"] += 1
            _log.info("refused input on %s: station %r in the payload is not the sender", key, claimed)
            return None
        return sample
