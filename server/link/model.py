"""Link parameters and the per-message fate they give (seed DIGEST 2.2: ground control over a relay means
seconds of delay; ARCHITECTURE.md section 7).

Pure: randomness comes from an injected generator, so tests can fix it.
"""

from __future__ import annotations

import math
import random
import threading
from dataclasses import dataclass, replace

from server.protocol.vocabulary import MAX_DELAY_S, MAX_JITTER_S


class LinkError(ValueError):
    """Link parameters out of range; nothing changed."""


@dataclass(frozen=True)
class LinkParams:
    """One-way delays (s), jitter (s, uniform 0..jitter added per message), loss probability, and the
    downlink video bandwidth cap (bit/s, 0 = none)."""

    delay_up_s: float = 0.0
    delay_down_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    video_bps: float = 0.0

    def validated(self) -> LinkParams:
        for name in ("delay_up_s", "delay_down_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= MAX_DELAY_S):
                raise LinkError(f"{name} must be in [0, {MAX_DELAY_S}] s, got {v!r}")
        if not (math.isfinite(self.jitter_s) and 0.0 <= self.jitter_s <= MAX_JITTER_S):
            raise LinkError(f"jitter_s must be in [0, {MAX_JITTER_S}] s, got {self.jitter_s!r}")
        if not (math.isfinite(self.loss) and 0.0 <= self.loss < 1.0):
            raise LinkError(f"loss must be in [0, 1), got {self.loss!r}")
        if not (math.isfinite(self.video_bps) and self.video_bps >= 0.0):
            raise LinkError(f"video_bps must be >= 0, got {self.video_bps!r}")
        return self

    @property
    def ideal(self) -> bool:
        return self.delay_up_s == self.delay_down_s == self.jitter_s == self.loss == 0.0

    def as_dict(self) -> dict[str, float]:
        return {"delay_up_s": self.delay_up_s, "delay_down_s": self.delay_down_s, "jitter_s": self.jitter_s,
                "loss": self.loss, "video_bps": self.video_bps}


class LinkModel:
    """The current parameters plus counters; thread-safe (bus threads and the loop thread use it)."""

    def __init__(self, params: LinkParams | None = None, rng: random.Random | None = None) -> None:
        self._params = (params or LinkParams()).validated()
        self._rng = rng or random.Random()
        self._lock = threading.Lock()
        self.lost = {"up": 0, "down": 0}
        self.video_dropped = 0
        self._bucket = 0.0
        self._bucket_at: float | None = None

    @property
    def params(self) -> LinkParams:
        return self._params

    def update(self, **changes: float | None) -> LinkParams:
        """Changes any subset of the parameters (``None`` leaves one alone).

        Raises:
            LinkError: If the result is out of range; the link is unchanged.
        """
        unknown = set(changes) - set(LinkParams.__dataclass_fields__)
        if unknown:
            raise LinkError(f"unknown link parameter(s) {sorted(unknown)}")
        given = {k: float(v) for k, v in changes.items() if v is not None}
        with self._lock:
            self._params = replace(self._params, **given).validated()
            return self._params

    def delay(self, direction: str) -> float | None:
        """Seconds this message spends on the link, or ``None`` if it is lost."""
        with self._lock:
            p = self._params
            if p.loss > 0.0 and self._rng.random() < p.loss:
                self.lost[direction] += 1
                return None
            base = p.delay_up_s if direction == "up" else p.delay_down_s
            return base + (self._rng.uniform(0.0, p.jitter_s) if p.jitter_s > 0 else 0.0)

    def admit_video(self, size_bytes: int, now: float) -> bool:
        """Token bucket on the downlink video: a frame that does not fit the cap is dropped, never queued
        (a queue would only add delay to the newest picture)."""
        with self._lock:
            bps = self._params.video_bps
            if bps <= 0.0:
                return True
            if self._bucket_at is None:
                self._bucket_at, self._bucket = now, bps / 8.0  # start with one second's worth
            self._bucket = min(bps / 8.0, self._bucket + (now - self._bucket_at) * bps / 8.0)
            self._bucket_at = now
            if size_bytes > self._bucket:
                self.video_dropped += 1
                return False
            self._bucket -= size_bytes
            return True
