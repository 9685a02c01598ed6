"""Where the station's commands go: a sink that turns (verb, body) into a future reply."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from typing import Any, Protocol

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys

NO_REPLY = "no_reply"
"""Set in ``Reply.data`` of the ``ok: false`` reply a sink makes up when no reply came (timeout or transport
error), so a round-trip measurement can tell a lost command from a refused one."""


class CommandSink(Protocol):
    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[msg.Reply]:
        """Sends one command; the future holds its one reply (a timeout becomes an ``ok: false`` reply).
        ``timeout`` (s) overrides the sink's default for this command."""
        ...


class BusCommandSink:
    """Sends commands as requests on ``<prefix>/station/<id>/cmd/<verb>`` over a :class:`Bus`, ``<id>`` the
    ``station`` of the body (the station model stamps its own), else ``station``."""

    def __init__(self, bus: Bus, keys: Keys | None = None, timeout: float = 2.0, station: str | None = None) -> None:
        self._bus = bus
        self._keys = keys or Keys()
        self._timeout = timeout
        self._station = station

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[msg.Reply]:
        out: Future[msg.Reply] = Future()
        station = body.get("station") or self._station
        if not isinstance(station, str):
            out.set_result(msg.Reply(ok=False, error=f"{verb}: no station to send as (body or BusCommandSink)"))
            return out
        raw = self._bus.request_async(self._keys.station_cmd(station, verb), codec.dumps(body),
                                      self._timeout if timeout is None else timeout)

        def done(f: Future[bytes]) -> None:
            try:
                out.set_result(msg.Reply.from_obj(codec.loads(f.result())))
            except ProtocolError as exc:
                out.set_result(msg.Reply(ok=False, error=f"malformed reply: {exc}"))
            except Exception as exc:  # BusTimeout and transport errors become a refused reply
                out.set_result(msg.Reply(ok=False, error=str(exc), data={NO_REPLY: True}))

        raw.add_done_callback(done)
        return out


class ObservedSink:
    """A sink that tells ``observer`` about every command just before it goes out: the station's predictor
    sees exactly what the robot side will be sent, from every control that sends (panel, PDP, gizmos).

    Args:
        inner: The sink that sends.
        observer: Called with (verb, body) on the sending thread; it must be quick and thread-safe.
    """

    def __init__(self, inner: CommandSink, observer: Callable[[str, dict[str, Any]], None]) -> None:
        self._inner = inner
        self._observer = observer

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[msg.Reply]:
        self._observer(verb, body)
        return self._inner.send(verb, body, timeout)
