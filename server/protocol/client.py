"""A typed Python client of the bus contract, for scripts, device drivers and tests.

Example::

    from server.protocol.client import Client

    with Client(connect=["tcp/127.0.0.1:7447"]) as fts:
        state = fts.wait_for_state()
        fts.cmd("joint_target", joint="rms_shoulder_yaw", q=0.1)
"""

from __future__ import annotations

import logging
import secrets
import threading
from collections.abc import Callable, Sequence
from typing import Any

import msgspec

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Sample, Subscription
from server.protocol.errors import BusTimeout, CommandRefused, ProtocolError
from server.protocol.keys import DEFAULT_PREFIX, Keys

DEFAULT_CONNECT = ("tcp/127.0.0.1:7447",)
LINK_MARGIN_S = 2.0
"""What a reply may take beyond the link's round trip and twice its jitter (the station's own margin,
workstation_ui/model/delay.py REPLY_MARGIN_S): the robot side's tick and the bus threads."""

_log = logging.getLogger(__name__)


class Client:
    """Connects to the robot side and keeps the latest ``state``.

    Args:
        connect: Zenoh endpoints to connect to (ignored when ``bus`` is given).
        prefix: Key prefix of the contract.
        station: The station this client speaks as: its commands and inputs go on that station's keys
            (``<prefix>/station/<id>/...``), which the robot side takes as the sender and a Zenoh ACL
            grants only to that station's user. None: an anonymous ``client-<hex>`` id of its own, which
            commands only while nobody holds authority (as an unstamped v1 command did) and cannot take it.
        bus: An existing bus to use instead of opening a Zenoh session; the caller then owns it.
        timeout: Default reply timeout for commands, in seconds; under a delayed link a request without a
            timeout of its own waits longer, as the link needs (:meth:`reply_timeout`).
    """

    def __init__(self, connect: Sequence[str] = DEFAULT_CONNECT, *, prefix: str = DEFAULT_PREFIX,
                 station: str | None = None, bus: Bus | None = None, timeout: float = 2.0) -> None:
        if bus is None:
            from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

            bus = ZenohBus(ZenohSettings(connect=tuple(connect)))
            self._owns_bus = True
        else:
            self._owns_bus = False
        self.bus = bus
        self.keys = Keys(prefix)
        self.station = station
        # Every command needs a sending station now (contract v2): one nobody else uses, not a real one's.
        self.sender = station if station is not None else f"client-{secrets.token_hex(4)}"
        self.timeout = timeout
        self._cond = threading.Condition()
        self._state: msg.State | None = None
        self._info_link: dict[str, float] = {}
        self.bad_states = 0
        self.bad_log_entries = 0
        """Command-log entries that did not decode (logged at warning level, then dropped)."""
        self._closing = threading.Event()
        self._heartbeat: threading.Thread | None = None
        self._subs: list[Subscription] = [bus.subscribe(self.keys.state, self._on_state)]

    @property
    def latest_state(self) -> msg.State | None:
        return self._state

    def wait_for_state(self, timeout: float = 5.0, newer_than: int | None = None) -> msg.State:
        """Waits for a state (with ``seq`` above ``newer_than`` if given).

        Raises:
            BusTimeout: If none arrives in time.
        """
        def ready() -> bool:
            return self._state is not None and (newer_than is None or self._state.seq > newer_than)

        with self._cond:
            if not self._cond.wait_for(ready, timeout):
                raise BusTimeout(f"no state on {self.keys.state!r} within {timeout} s")
            assert self._state is not None
            return self._state

    def wait_until(self, predicate: Callable[[msg.State], bool], timeout: float = 5.0) -> msg.State:
        """Waits until a state satisfies ``predicate``.

        Raises:
            BusTimeout: If none does in time.
        """
        with self._cond:
            ok = self._cond.wait_for(lambda: self._state is not None and predicate(self._state), timeout)
            if not ok:
                raise BusTimeout(f"condition not met within {timeout} s (last seq {getattr(self._state, 'seq', None)})")
            assert self._state is not None
            return self._state

    def on_state(self, callback: Callable[[msg.State], None]) -> Subscription:
        """Calls ``callback`` with every decoded state, on the bus's thread."""
        def on_sample(sample: Sample) -> None:
            try:
                callback(codec.decode(msg.State, sample.payload))
            except ProtocolError:
                self.bad_states += 1

        sub = self.bus.subscribe(self.keys.state, on_sample)
        self._subs.append(sub)
        return sub

    def link_round_trip(self) -> tuple[float, str] | None:
        """The link's round trip plus twice its jitter (s) and where it was read: the newest state's ``link``
        (live), else the ``link`` section of the last ``fts/info`` (as at start-up); None if neither says."""
        state = self._state
        if state is not None and state.link is not None:
            lk = state.link
            return lk.delay_up_s + lk.delay_down_s + 2.0 * lk.jitter_s, "fts/state"
        if self._info_link:
            lk = self._info_link
            return (float(lk.get("delay_up_s", 0.0)) + float(lk.get("delay_down_s", 0.0))
                    + 2.0 * float(lk.get("jitter_s", 0.0))), "fts/info"
        return None

    def reply_timeout(self) -> float:
        """How long a request without a timeout of its own waits: the default, or under a delayed link the
        link's round trip + 2 x jitter + :data:`LINK_MARGIN_S` if that is longer (issue 20: a 4 s loop timed out
        at the default 3 s although the robot side had handled the command)."""
        link = self.link_round_trip()
        if link is None or link[0] <= 0.0:
            return self.timeout
        return max(self.timeout, link[0] + LINK_MARGIN_S)

    def _request(self, key: str, payload: bytes, timeout: float | None) -> bytes:
        """One bus request; a timeout says how long it waited and why that long."""
        waited = self.reply_timeout() if timeout is None else timeout
        try:
            return self.bus.request(key, payload, waited)
        except BusTimeout as exc:
            link = self.link_round_trip()
            if timeout is not None:
                why = "the timeout asked for"
            elif link is None or waited == self.timeout:
                why = "the default timeout"
            else:
                why = f"the link's round trip {link[0]:.1f} s (from {link[1]}) + {LINK_MARGIN_S:g} s"
            seen = ("; state arrives, so the robot side runs" if self._state is not None
                    else "; no state seen either")
            raise BusTimeout(f"{exc} (waited {waited:.1f} s: {why}{seen})") from None

    def info(self, timeout: float | None = None) -> msg.Info:
        """Queries ``<prefix>/info``; its ``link`` section sets :meth:`reply_timeout` until a state says more."""
        info = codec.decode(msg.Info, self._request(self.keys.info, b"", timeout))
        self._info_link = dict(info.link)
        return info

    def diagnostics(self, timeout: float | None = None) -> dict[str, Any]:
        """Queries ``<prefix>/diagnostics``: rejected-message counters, sequence numbers, pacing."""
        return codec.loads(self._request(self.keys.diagnostics, b"", timeout))

    def request(self, verb: str, payload: bytes, timeout: float | None = None, *,
                sender: str | None = None) -> msg.Reply:
        """Sends raw payload bytes to a verb, as this client's station (or ``sender``'s: a station's own verb is
        served only on its own key), and returns the reply, whatever it says."""
        raw = self._request(self.keys.station_cmd(sender or self.sender, verb), payload, timeout)
        try:
            return msg.Reply.from_obj(codec.loads(raw))
        except ProtocolError as exc:
            return msg.Reply(ok=False, error=f"malformed reply: {exc}")

    def cmd(self, verb: str, timeout: float | None = None, **args: Any) -> dict[str, Any]:
        """Sends a command and returns the reply's data.

        Raises:
            CommandRefused: If the reply is ``ok: false``; its ``error`` is the server's reason.
            BusTimeout: If nothing replied.
        """
        if self.station is not None:
            args.setdefault("station", self.station)
        reply = self.request(verb, codec.dumps(args), timeout)
        if not reply.ok:
            raise CommandRefused(verb, reply.error or "refused")
        return reply.data

    def on_command_log(self, callback: Callable[[msg.CommandLogEntry], None]) -> Subscription:
        """Calls ``callback`` with every command the robot side handles, from any station or client."""
        def on_sample(sample: Sample) -> None:
            try:
                entry = codec.decode(msg.CommandLogEntry, sample.payload)
            except ProtocolError as exc:
                # A robot side speaking another contract version, or a corrupted entry: say so, count it.
                self.bad_log_entries += 1
                _log.warning("dropped a command-log entry on %s: %s", sample.key, exc)
                return
            callback(entry)

        sub = self.bus.subscribe(self.keys.command_log, on_sample)
        self._subs.append(sub)
        return sub

    def on_video(self, camera: str, callback: Callable[[msg.VideoFrame, bytes], None]) -> Subscription:
        """Calls ``callback(meta, jpeg)`` for every frame of ``camera``. The robot side renders a camera only
        while a station routes it or a ``video_request`` asked for it (see :meth:`request_video`)."""
        def on_sample(sample: Sample) -> None:
            try:
                meta = codec.decode(msg.VideoFrame, sample.attachment or b"")
            except ProtocolError:
                return
            callback(meta, sample.payload)

        sub = self.bus.subscribe(self.keys.video(camera), on_sample)
        self._subs.append(sub)
        return sub

    def request_video(self, *cameras: str, ttl_s: float = 5.0) -> dict[str, Any]:
        """Asks the robot side to render ``cameras`` for ``ttl_s`` seconds (renew before it runs out)."""
        return self.cmd("video_request", cameras=list(cameras), ttl_s=ttl_s)

    def authority(self, action: str, functions: Sequence[str] | None = None) -> dict[str, Any]:
        """``request``, ``release``, ``grant``, ``deny`` or ``takeover`` command authority over ``functions``
        (``rms``, ``fts_left``, ``fts_right``, ``cameras``; None: all four) for this client's station id. While this
        client might hold authority it sends a heartbeat once a second, so the robot side does not release it as
        silent.

        Raises:
            ValueError: Without a station id.
            CommandRefused: If the authority rules refuse the action, with the reason.
        """
        if self.station is None:
            raise ValueError("authority needs a station id: Client(..., station=ID)")
        data = self.cmd("authority", action=action, **({} if functions is None else {"functions": list(functions)}))
        if action in ("request", "takeover"):
            self._start_heartbeat()
        return data

    def _start_heartbeat(self, period_s: float = 1.0) -> None:
        if self._heartbeat is not None:
            return
        assert self.station is not None
        key = self.keys.station(self.station, "alive")
        beat = codec.encode(msg.Heartbeat(station=self.station))

        def run() -> None:
            while not self._closing.wait(period_s):
                self.bus.put(key, beat)

        self.bus.put(key, beat)
        self._heartbeat = threading.Thread(target=run, name=f"heartbeat-{self.station}", daemon=True)
        self._heartbeat.start()

    def send_input(self, device: str, sample: object, *, sender: str | None = None) -> None:
        """Publishes one input sample (a ``messages.INPUTS`` dataclass) on
        ``<prefix>/station/<id>/input/<device>``, ``<id>`` this client's station or ``sender``.

        Hand-controller streams are latest-wins and go stale after ``Info.cartesian[arm].stale_after_s``,
        so a driver sends at a steady rate (20 Hz or more), zeros at rest.

        Raises:
            ProtocolError: For an unknown device or a sample of the wrong type.
        """
        kind = msg.INPUTS.get(device)
        if kind is None:
            raise ProtocolError(f"unknown input device {device!r}; devices: {', '.join(msg.INPUTS)}")
        if not isinstance(sample, kind):
            raise ProtocolError(f"{device} takes {kind.__name__}, got {type(sample).__name__}")
        if self.station is not None and getattr(sample, "station", None) is None:
            sample = msgspec.structs.replace(sample, station=self.station)  # type: ignore[type-var]
        self.bus.put(self.keys.station_input(sender or self.sender, device), codec.encode(sample))

    def close(self) -> None:
        self._closing.set()
        if self._heartbeat is not None:
            self._heartbeat.join(timeout=2.0)
            self._heartbeat = None
        for sub in self._subs:
            sub.close()
        self._subs.clear()
        if self._owns_bus:
            self.bus.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _on_state(self, sample: Sample) -> None:
        try:
            state = codec.decode(msg.State, sample.payload)
        except ProtocolError:
            self.bad_states += 1
            return
        with self._cond:
            self._state = state
            self._cond.notify_all()
