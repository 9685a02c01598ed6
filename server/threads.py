"""One helper for every thread that paces itself: the robot loop, a station's refresh, input, predictor and
overlay threads (docs/architecture.md, "Threads").

Standard library only, so any layer may use it. A step that raises is logged and the loop goes on: a bug in
one tick must never end the loop that keeps the arms safe or the page alive.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

_log = logging.getLogger(__name__)

T = TypeVar("T")


class Periodic:
    """Calls ``step()`` every ``period_s`` on a daemon thread named ``name`` until :meth:`stop`.

    Pacing sleeps (``Event.wait``), never spins: a spinning Python thread starves Zenoh's callback threads of
    the GIL (STACK-NOTES, Zenoh).

    Args:
        name: The thread's name, as the thread list in docs/architecture.md gives it.
        period_s: Target period; ``0`` calls ``step`` back to back (a step that blocks on its own work).
        step: One iteration.
        fixed_schedule: Keep the mean rate (deadlines advance by ``period_s``; after a stall they restart
            from now instead of bursting). Otherwise wait ``period_s`` minus the step's own duration.
        stop_event: Share a stop event with other threads (one ``set`` stops them all); a new one by default.
    """

    def __init__(self, name: str, period_s: float, step: Callable[[], object], fixed_schedule: bool = False,
                 stop_event: threading.Event | None = None) -> None:
        if not period_s >= 0.0:
            raise ValueError(f"{name}: period must be >= 0 s, got {period_s!r}")
        self.name = name
        self.period_s = period_s
        self._step = step
        self._fixed = fixed_schedule
        self.stop_event = stop_event or threading.Event()
        self._thread: threading.Thread | None = None
        self.failures = 0

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> Periodic:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stops and joins the thread; safe before :meth:`start` and twice."""
        self.stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout)

    def _run(self) -> None:
        period = self.period_s
        next_t = time.monotonic()
        while not self.stop_event.is_set():
            t0 = time.monotonic()
            try:
                self._step()
            except Exception:
                self.failures += 1
                _log.exception("%s: step failed", self.name)
            if self._fixed:
                next_t += period
                now = time.monotonic()
                if next_t < now:
                    next_t = now
                wait = next_t - now
            else:
                wait = period - (time.monotonic() - t0)
            if wait > 0.0:
                self.stop_event.wait(wait)


class NewestSlot(Generic[T]):
    """A one-item handoff between a producer and the thread that works its items: the newest item wins.

    An item the worker has not taken when a newer one arrives is replaced (and counted), so a slow worker
    (the robot side's renderer, a station's video overlay) lowers its own rate but never delays the producer
    or works through stale items.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self.closed = False
        self.replaced = 0

    def put(self, item: T) -> None:
        with self._cond:
            if self._item is not None:
                self.replaced += 1
            self._item = item
            self._cond.notify()

    def take(self, timeout: float) -> T | None:
        """The newest item, waiting up to ``timeout`` s; None on timeout or once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._item is not None or self.closed, timeout)
            item, self._item = self._item, None
            return None if self.closed else item

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()
