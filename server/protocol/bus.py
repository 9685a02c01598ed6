"""The Bus interface and an in-memory implementation for unit tests and single-process runs.

Everything that talks on the bus gets a :class:`Bus` injected rather than opening sessions itself, so the
same code runs on :class:`MemoryBus` in tests and on :class:`~server.protocol.zenoh_bus.ZenohBus` in
production. Callbacks run on the bus's threads: they must only enqueue (ARCHITECTURE.md section 2).
"""

from __future__ import annotations

import abc
import threading
from collections.abc import Callable
from concurrent.futures import Future, InvalidStateError
from dataclasses import dataclass

from server.protocol.errors import BusTimeout


@dataclass(frozen=True)
class Sample:
    """One put received by a subscriber."""

    key: str
    payload: bytes
    attachment: bytes | None = None


class Request:
    """One query received by a server; answer it exactly once with :meth:`reply`, from any thread.

    A server that is not the addressee (a station seeing a command for another station, the robot side
    seeing a station's verb) calls :meth:`decline` instead, so the requester gets exactly one reply: the
    addressee's.
    """

    def __init__(self, key: str, payload: bytes, respond: Callable[[bytes], None],
                 decline: Callable[[], None] | None = None) -> None:
        self.key = key
        self.payload = payload
        self._respond = respond
        self._decline = decline
        self._lock = threading.Lock()
        self._answered = False

    @property
    def answered(self) -> bool:
        return self._answered

    def reply(self, payload: bytes) -> None:
        """Sends the reply. A second call raises, so a bug cannot answer one command twice."""
        with self._lock:
            if self._answered:
                raise RuntimeError(f"request on {self.key!r} already answered")
            self._answered = True
        self._respond(payload)

    def decline(self) -> None:
        """Finishes the request without replying to it."""
        with self._lock:
            if self._answered:
                raise RuntimeError(f"request on {self.key!r} already answered")
            self._answered = True
        if self._decline is not None:
            self._decline()


class Subscription(abc.ABC):
    """Handle of a subscriber or server; :meth:`close` stops its callbacks."""

    @abc.abstractmethod
    def close(self) -> None: ...


class Bus(abc.ABC):
    """Publish/subscribe plus request/reply over key expressions (``*`` one chunk, ``**`` any chunks)."""

    @abc.abstractmethod
    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        """Publishes ``payload`` on ``key``; never blocks on slow subscribers."""

    @abc.abstractmethod
    def subscribe(self, key_expr: str, callback: Callable[[Sample], None]) -> Subscription:
        """Calls ``callback`` for every put matching ``key_expr``."""

    @abc.abstractmethod
    def serve(self, key_expr: str, callback: Callable[[Request], None]) -> Subscription:
        """Calls ``callback`` for every request matching ``key_expr``; it may reply or decline later.

        Every server whose expression matches gets the request (Zenoh's ``QueryTarget.ALL``)."""

    @abc.abstractmethod
    def request_async(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> Future[bytes]:
        """Sends a request; the future holds the first reply or raises :class:`BusTimeout`."""

    def request(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> bytes:
        """Sends a request and waits for the first reply.

        Raises:
            BusTimeout: If nothing replied within ``timeout`` seconds.
        """
        return self.request_async(key, payload, timeout).result(timeout + 1.0)

    @abc.abstractmethod
    def close(self) -> None:
        """Stops every subscription and releases the transport."""

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def settle(future: Future[bytes], result: bytes | None = None, error: BaseException | None = None) -> None:
    """Completes ``future`` unless it already is (a reply and a timeout may race)."""
    try:
        if error is not None:
            future.set_exception(error)
        else:
            future.set_result(bytes(result or b""))
    except InvalidStateError:
        pass


def key_matches(key_expr: str, key: str) -> bool:
    """Whether concrete ``key`` matches ``key_expr`` (Zenoh semantics for ``*`` and ``**``)."""
    return _match(key_expr.split("/"), key.split("/"))


def _match(pattern: list[str], chunks: list[str]) -> bool:
    if not pattern:
        return not chunks
    head, rest = pattern[0], pattern[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    if head == "*" or head == chunks[0]:
        return _match(rest, chunks[1:])
    return False


class _MemorySubscription(Subscription):
    def __init__(self, registry: list, entry: tuple, lock: threading.Lock) -> None:
        self._registry, self._entry, self._lock = registry, entry, lock

    def close(self) -> None:
        with self._lock:
            if self._entry in self._registry:
                self._registry.remove(self._entry)


class MemoryBus(Bus):
    """An in-process bus. Callbacks run synchronously on the caller's thread.

    Requests are answered whenever the server calls :meth:`Request.reply`, so a server that queues
    requests for its tick loop works exactly as on Zenoh: the future completes after the next tick.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[tuple[str, Callable[[Sample], None]]] = []
        self._servers: list[tuple[str, Callable[[Request], None]]] = []

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        with self._lock:
            targets = [cb for expr, cb in self._subs if key_matches(expr, key)]
        sample = Sample(key, bytes(payload), attachment)
        for cb in targets:
            cb(sample)

    def subscribe(self, key_expr: str, callback: Callable[[Sample], None]) -> Subscription:
        entry = (key_expr, callback)
        with self._lock:
            self._subs.append(entry)
        return _MemorySubscription(self._subs, entry, self._lock)

    def serve(self, key_expr: str, callback: Callable[[Request], None]) -> Subscription:
        entry = (key_expr, callback)
        with self._lock:
            self._servers.append(entry)
        return _MemorySubscription(self._servers, entry, self._lock)

    def request_async(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> Future[bytes]:
        future: Future[bytes] = Future()
        with self._lock:
            servers = [cb for expr, cb in self._servers if key_matches(expr, key)]
        if not servers:
            settle(future, error=BusTimeout(f"no reply on {key!r}: nothing serves it"))
            return future
        pending = [len(servers)]
        pending_lock = threading.Lock()

        def respond(data: bytes) -> None:
            settle(future, data)

        def decline() -> None:
            with pending_lock:
                pending[0] -= 1
                last = pending[0] == 0
            if last:
                settle(future, error=BusTimeout(f"no reply on {key!r}: every server declined it"))

        timer = threading.Timer(
            timeout, lambda: settle(future, error=BusTimeout(f"no reply on {key!r} within {timeout} s"))
        )
        timer.daemon = True
        timer.start()
        future.add_done_callback(lambda _: timer.cancel())
        for server in servers:
            server(Request(key, bytes(payload), respond, decline))
        return future

    def close(self) -> None:
        with self._lock:
            self._subs.clear()
            self._servers.clear()
