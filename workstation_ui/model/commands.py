"""Where the station's commands go: a sink that turns (verb, body) into a future reply."""

from __future__ import annotations

from concurrent.futures import Future
from typing import Any, Protocol

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys


class CommandSink(Protocol):
    def send(self, verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        """Sends one command; the future holds its one reply (a timeout becomes an ``ok: false`` reply)."""
        ...


class BusCommandSink:
    """Sends commands as requests on ``<prefix>/cmd/<verb>`` over a :class:`Bus`."""

    def __init__(self, bus: Bus, keys: Keys | None = None, timeout: float = 2.0) -> None:
        self._bus = bus
        self._keys = keys or Keys()
        self._timeout = timeout

    def send(self, verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        out: Future[msg.Reply] = Future()
        raw = self._bus.request_async(self._keys.cmd(verb), codec.dumps(body), self._timeout)

        def done(f: Future[bytes]) -> None:
            try:
                out.set_result(msg.Reply.from_obj(codec.loads(f.result())))
            except ProtocolError as exc:
                out.set_result(msg.Reply(ok=False, error=f"malformed reply: {exc}"))
            except Exception as exc:  # BusTimeout and transport errors become a refused reply
                out.set_result(msg.Reply(ok=False, error=str(exc)))

        raw.add_done_callback(done)
        return out
