"""The hand-off of streamed input samples from the station's refresh thread to its input thread.

The station streams mini-master, THC, RHC and RMS joint samples (docs/bus.md, "Hand-controller inputs").
The robot side holds an arm whose stream goes quiet for 0.2 s (``stale_after_s``), and the refresh loop,
which redraws the page, stalled that long under load (headless chromium on 2 cores), so streaming has
its own thread. The model is mutated only on the refresh thread: each refresh offers an immutable
snapshot of frozen samples (:meth:`InputHandoff.offer`) and the input thread takes the newest one at its
own rate (:meth:`InputHandoff.take`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable

import msgspec

from server.protocol import messages as msg

StreamSample = msg.InputSample
Snapshot = tuple[tuple[str, StreamSample], ...]

ONSCREEN = "onscreen"
"""The ``source`` of every sample the station's own controls stream (the mini-master sliders, the hand
controller gizmo, the RMS joint drive): their full id is ``<station>/onscreen`` (docs/bus.md, "Input
ownership"), so a device driver under the station's name is told apart from the screen."""

INPUT_HZ = 50.0
"""How often the input thread streams (>= 20 Hz per docs/bus.md; 50 Hz leaves 10 periods inside the robot
side's 0.2 s stale-input hold)."""
SNAPSHOT_MAX_AGE_S = 0.5
"""A snapshot is streamed for at most this long after the refresh thread made it. A refresh thread that
hangs longer stops the stream, so the robot side's stale-input hold catches a stuck station as it would a
dead one, instead of the last deflection being repeated for ever (assumption; 15 refresh periods)."""


class InputHandoff:
    """Newest snapshot wins; thread safe.

    A mini-master ``grip`` is an edge, not a level (open or close once): it is kept apart from the
    snapshot and goes out with exactly one sample of its device, however many times the input thread
    repeats the snapshot and however many snapshots it misses.

    Args:
        clock: Monotonic clock, injectable for tests.
        max_age_s: See :data:`SNAPSHOT_MAX_AGE_S`.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic, max_age_s: float = SNAPSHOT_MAX_AGE_S) -> None:
        self._clock = clock
        self._max_age_s = max_age_s
        self._lock = threading.Lock()
        self._samples: Snapshot = ()
        self._made_at: float | None = None
        self._grips: dict[str, str] = {}

    def offer(self, samples: Iterable[tuple[str, StreamSample]]) -> None:
        """The refresh thread's newest samples (replacing the last ones)."""
        kept: list[tuple[str, StreamSample]] = []
        grips: dict[str, str] = {}
        for device, sample in samples:
            if isinstance(sample, msg.MinimasterInput) and sample.grip is not None:
                grips[device] = sample.grip
                kept.append((device, msgspec.structs.replace(sample, grip=None)))
            else:
                kept.append((device, sample))
        now = self._clock()
        with self._lock:
            streamed = {d for d, _ in kept}
            # A grip for a device no longer streamed (its arm left teleop) must not fire on re-entry.
            self._grips = {d: g for d, g in self._grips.items() if d in streamed}
            self._grips.update(grips)
            self._samples, self._made_at = tuple(kept), now

    def take(self) -> Snapshot:
        """The samples to stream now: the newest snapshot with any pending grip, or () once it is too old."""
        with self._lock:
            if self._made_at is None or self._clock() - self._made_at > self._max_age_s:
                return ()
            if not self._grips:
                return self._samples
            grips, self._grips = self._grips, {}
            return tuple((d, msgspec.structs.replace(s, grip=grips[d]) if d in grips else s)  # type: ignore[arg-type]
                         for d, s in self._samples)
