"""A :class:`Bus` wrapper that puts the link between the robot side and everyone else.

The robot side talks to the bus through a :class:`LinkedBus`: what it publishes (state, video, the
command log, replies) leaves after the downlink delay, and what reaches it (commands, inputs, station
panels) arrives after the uplink delay, with jitter and loss. Each key keeps its order (jitter stretches
a stream, it does not shuffle it), and with an ideal link every call passes straight through.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future

from server.link.model import LinkModel
from server.protocol.bus import Bus, Request, Sample, Subscription


class _DelayLine:
    """One thread that runs callables at their due times (monotonic clock), in due order."""

    def __init__(self, name: str) -> None:
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def at(self, due: float, fn: Callable[[], None]) -> None:
        with self._cond:
            if self._closed:
                return
            heapq.heappush(self._heap, (due, next(self._seq), fn))
            self._cond.notify()

    def pending(self) -> int:
        with self._cond:
            return len(self._heap)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._heap.clear()
            self._cond.notify()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._closed and (not self._heap or self._heap[0][0] > time.monotonic()):
                    timeout = self._heap[0][0] - time.monotonic() if self._heap else None
                    self._cond.wait(timeout)
                if self._closed:
                    return
                _, _, fn = heapq.heappop(self._heap)
            try:
                fn()
            except Exception:  # one bad delivery must not stop the link
                import logging

                logging.getLogger(__name__).exception("delayed delivery failed")


class LinkedBus(Bus):
    """The robot side's view of ``inner`` through the link ``model``.

    Args:
        inner: The real bus (shared with others in the embedded workstation).
        model: The link parameters; change them at any time (the ``link`` verb).
        video_prefix: Puts under this prefix are video and count against the bandwidth cap.
    """

    def __init__(self, inner: Bus, model: LinkModel, video_prefix: str = "fts/video/") -> None:
        self.inner = inner
        self.model = model
        self._video_prefix = video_prefix
        self._line = _DelayLine("link")
        self._last_due: dict[tuple[str, str], float] = {}
        self._lock = threading.Lock()

    def _due(self, direction: str, key: str) -> float | None:
        delay = self.model.delay(direction)
        if delay is None:
            return None
        now = time.monotonic()
        with self._lock:
            due = max(now + delay, self._last_due.get((direction, key), 0.0))
            self._last_due[(direction, key)] = due
            if len(self._last_due) > 4096:  # a flood of made-up keys must not grow this without bound
                self._last_due = {k: v for k, v in self._last_due.items() if v > now}
        return due

    def _send(self, direction: str, key: str, fn: Callable[[], None]) -> None:
        if self.model.params.ideal:
            fn()
            return
        due = self._due(direction, key)
        if due is not None:
            self._line.at(due, fn)

    @property
    def in_flight(self) -> int:
        """Messages on the link now, both directions."""
        return self._line.pending()

    # --- downlink -------------------------------------------------------------------------------------

    def put(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        if key.startswith(self._video_prefix) and not self.model.admit_video(len(payload), time.monotonic()):
            return
        self._send("down", key, lambda: self.inner.put(key, payload, attachment))

    # --- uplink ---------------------------------------------------------------------------------------

    def subscribe(self, key_expr: str, callback: Callable[[Sample], None]) -> Subscription:
        return self.inner.subscribe(key_expr, lambda s: self._send("up", s.key, lambda: callback(s)))

    def serve(self, key_expr: str, callback: Callable[[Request], None]) -> Subscription:
        def on_request(req: Request) -> None:
            # The reply goes back down the link; a declined request needs no trip.
            delayed = Request(req.key, req.payload,
                              lambda payload: self._send("down", "reply:" + req.key, lambda: req.reply(payload)),
                              req.decline)
            self._send("up", "request:" + req.key, lambda: callback(delayed))

        return self.inner.serve(key_expr, on_request)

    def request_async(self, key: str, payload: bytes = b"", timeout: float = 2.0) -> Future[bytes]:
        return self.inner.request_async(key, payload, timeout)

    def close(self) -> None:
        """Stops the delay line; the inner bus belongs to whoever made it."""
        self._line.close()
