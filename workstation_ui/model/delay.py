"""The loop delay at the station: measured, shown and compensated (seed DIGEST 2.2, McLaughlin and Staunton).

- MS-06 (c): a display of the time delay. The station measures it two ways: the **downlink** delay from
  the age of time-tagged telemetry (receive time - ``wall_time``; one clock on one machine, NTP across
  machines), and the **round trip** from its own commands (time sent -> reply). :class:`DelayMonitor`
  keeps both and the commands still in flight.
- MS-06 (a, d): telemetry low-pass filtered with a bandwidth set by the measured delay (:class:`LowPass`,
  :func:`filter_tau_s`).
- MS-06 (b, d): hand-controller inputs impeded in proportion to the delay (:func:`rate_limit_scale`).
- The reply timeout the link needs (docs/bus.md, "The link"): :func:`reply_timeout_s`.

Pure: the clocks are passed in, so tests run on a manual clock.
"""

from __future__ import annotations

import math
import statistics
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from server.protocol import messages as msg

ROUND_TRIP_SAMPLES = 5
"""The measured round trip is the median of this many latest replies: one lost or jittered reply does not
swing it, and a changed link shows within a few commands."""
DOWNLINK_SAMPLES = 30
"""The measured downlink delay is the median age of this many latest states (about 1 s at the refresh rate)."""
AGE_PLAUSIBLE_S = (-0.5, 30.0)
"""State ages outside this range mean the two clocks disagree (no NTP across machines), not a delay: the
longest loop the link allows is 2 x 10 s plus jitter. Such samples are counted, not used."""
REPLY_MARGIN_S = 2.0
"""The reply timeout beyond the link's round trip and jitter: what a station waited with no link at all."""
FILTER_TAU_PER_RTT = 0.25
"""FILTER rule (MS-06 a, d): time constant = 0.25 x the measured round trip, i.e. a corner of
1 / (2 pi 0.25 T) = 0.64 / T Hz. The MS-04 stability bound is 1/T .. pi/(2T) rad/s, which in Hz is
0.16 / T .. 0.25 / T (``experiments/bound.py``), so the corner sits 2.5 to 4 times above it: the filter takes
out only motion well beyond what the operator can track stably at that delay and passes the band they can
still close the loop in (at the bound it keeps 93 to 97 % of the amplitude, with 14 to 21 deg of phase lag).
The factor is our choice; the seed gives the principle, not a number."""
RATE_LIMIT_REF_S = 1.0
"""RATE LIM rule (MS-06 b, d): hand-controller commands are scaled by 1 / (1 + T / 1 s): full rate with no
delay, half at a 1 s round trip, a fifth at 4 s. Slower commands at longer delay replace move-and-wait
(MS-05) with smooth motion (our choice of reference time; the seed gives the principle)."""
SETTING_TOL = 1e-3
"""Two link settings within this (s) are the same setting."""

VERB_NAMES = {"estop": "E-STOP"}
"""Verbs named as their control is labelled, where that differs from the verb."""

LinkKey = tuple[float, float, float]
"""(delay_up_s, delay_down_s, jitter_s): the link setting a measurement was taken under."""


def link_key(link: msg.LinkState | None) -> LinkKey | None:
    if link is None:
        return None
    return (round(link.delay_up_s, 3), round(link.delay_down_s, 3), round(link.jitter_s, 3))


def loop_delay_configured(link: msg.LinkState | None) -> float | None:
    """The round trip the link is set to (both delays), or None before telemetry reports a link."""
    return None if link is None else link.delay_up_s + link.delay_down_s


def reply_timeout_s(*links: msg.LinkState | None) -> float | None:
    """How long a command waits for its reply: delay_up + delay_down + 2 x jitter + 2 s, taken over the
    worst of the given settings (a ``link`` command's reply comes back down the link it set); None while
    no setting is known, which leaves the sink's own default."""
    known = [lk for lk in links if lk is not None]
    if not known:
        return None
    return max(lk.delay_up_s + lk.delay_down_s + 2.0 * lk.jitter_s for lk in known) + REPLY_MARGIN_S


def filter_tau_s(round_trip_s: float | None) -> float:
    """The FILTER time constant for a measured round trip (:data:`FILTER_TAU_PER_RTT`); 0 = no filtering."""
    return 0.0 if round_trip_s is None or round_trip_s <= 0.0 else FILTER_TAU_PER_RTT * round_trip_s


def rate_limit_scale(round_trip_s: float | None) -> float:
    """The RATE LIM factor on hand-controller commands for a measured round trip (:data:`RATE_LIMIT_REF_S`)."""
    if round_trip_s is None or round_trip_s <= 0.0:
        return 1.0
    return 1.0 / (1.0 + round_trip_s / RATE_LIMIT_REF_S)


@dataclass(frozen=True)
class InFlight:
    """A command of this station's sent and not yet answered."""

    verb: str
    age_s: float
    expected_s: float | None
    """The round trip it should take (the configured loop delay when sent), None if unknown."""
    up_s: float | None = None
    """The uplink delay it was sent under: when it reaches the robot side; None if unknown."""
    origin: str | None = None
    """The control that sent it (``E-STOP``, ``PDP MAIN 1,2``), None if the sender did not say."""

    @property
    def arrives_in_s(self) -> float | None:
        """Seconds until it reaches the robot side (<= 0: it has), None with no link known."""
        return None if self.up_s is None else self.up_s - self.age_s

    @property
    def reply_in_s(self) -> float | None:
        """Seconds until its reply (and the telemetry showing it applied) is due, None if nothing is expected."""
        return None if self.expected_s is None else self.expected_s - self.age_s

    def text(self) -> str:
        """``E-STOP sent, arriving in 2.1 s`` while on its way up, then ``... applied, shown in 1.9 s`` until the
        reply is due (issue 20: under a 4 s loop an E-STOP pressed 3 s before showed nowhere but in a bar)."""
        head = VERB_NAMES.get(self.verb, self.verb.upper().replace("_", " "))
        if self.origin is not None and self.origin != head:
            head += f" ({self.origin})"
        arrives, reply = self.arrives_in_s, self.reply_in_s
        if arrives is not None and arrives > 0.0:
            return f"{head} sent, arriving in {arrives:.1f} s"
        if reply is not None and reply > 0.0:
            return f"{head} arrived, shown in {reply:.1f} s"
        return f"{head} sent {self.age_s:.1f} s ago, no reply yet"

    @property
    def progress(self) -> float | None:
        """age / expected round trip: 1 is when its reply is due; None if nothing is expected."""
        if self.expected_s is None:
            return None
        return self.age_s / self.expected_s if self.expected_s > 0.0 else 1.0


@dataclass
class _Sent:
    verb: str
    at: float
    key: LinkKey | None
    expected_s: float | None
    measure: bool
    up_s: float | None = None
    origin: str | None = None


class DelayMonitor:
    """Round trips of this station's commands, downlink delay of its telemetry, commands in flight.

    Single-threaded like the model it belongs to: reply callbacks stamp the time they arrive and post it.

    Args:
        clock: Monotonic clock for round trips and ages in flight.
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._next = 0
        self._sent: dict[int, _Sent] = {}
        self._round_trips: deque[tuple[LinkKey | None, float]] = deque(maxlen=4 * ROUND_TRIP_SAMPLES)
        self._ages: deque[float] = deque(maxlen=DOWNLINK_SAMPLES)
        self.last_round_trip: tuple[str, float] | None = None
        self.last_round_trip_key: LinkKey | None = None
        """The link setting :attr:`last_round_trip` was measured under."""
        self.lost = 0
        """Commands that got no reply in time (lost on the link, or nobody serves them)."""
        self.implausible_ages = 0

    def sent(self, verb: str, link: msg.LinkState | None, measure: bool = True, at: float | None = None,
             expected_s: float | None = None, origin: str | None = None) -> int:
        """Records a command going out under ``link`` (the setting telemetry reports now); returns its token.

        ``measure=False`` keeps its round trip out of the statistics (a ``link`` command goes up the old
        link and its reply comes down the new one); ``expected_s`` overrides the round trip it is expected
        to take (the link's loop delay); ``origin`` names the control that sent it.
        """
        token = self._next
        self._next += 1
        expected = loop_delay_configured(link) if expected_s is None else expected_s
        self._sent[token] = _Sent(verb, self._clock() if at is None else at, link_key(link), expected, measure,
                                  None if link is None else link.delay_up_s, origin)
        return token

    def replied(self, token: int, at: float, answered: bool = True) -> float | None:
        """The reply to ``token`` arrived at ``at`` (``answered=False``: the wait timed out). Returns the
        round trip, or None for a timeout or an unknown token."""
        sent = self._sent.pop(token, None)
        if sent is None:
            return None
        if not answered:
            self.lost += 1
            return None
        rtt = max(0.0, at - sent.at)
        if sent.measure:
            self._round_trips.append((sent.key, rtt))
            self.last_round_trip = (sent.verb, rtt)
            self.last_round_trip_key = sent.key
        return rtt

    def state_age(self, age_s: float) -> None:
        """One telemetry sample's age at reception (receive wall time - its ``wall_time``)."""
        lo, hi = AGE_PLAUSIBLE_S
        if not (math.isfinite(age_s) and lo <= age_s <= hi):
            self.implausible_ages += 1
            return
        self._ages.append(max(0.0, age_s))

    def round_trip_s(self, key: LinkKey | None = None, *, any_setting: bool = False) -> float | None:
        """Median of the latest measured round trips taken under link setting ``key`` (all of them with
        ``any_setting``); None if there are none."""
        samples = [rtt for k, rtt in self._round_trips if any_setting or _same(k, key)][-ROUND_TRIP_SAMPLES:]
        return statistics.median(samples) if samples else None

    def round_trip_count(self, key: LinkKey | None) -> int:
        """How many of the kept round trips were measured under ``key`` (at most :data:`ROUND_TRIP_SAMPLES`
        count in the median)."""
        return min(ROUND_TRIP_SAMPLES, sum(1 for k, _ in self._round_trips if _same(k, key)))

    def downlink_s(self) -> float | None:
        """Median age of the latest telemetry: the downlink delay (plus half the jitter, on average)."""
        return statistics.median(self._ages) if self._ages else None

    def downlink_range_s(self) -> tuple[float, float] | None:
        return (min(self._ages), max(self._ages)) if self._ages else None

    def in_flight(self, now: float | None = None) -> list[InFlight]:
        """Commands sent and not yet answered, oldest first."""
        now = self._clock() if now is None else now
        return [InFlight(s.verb, max(0.0, now - s.at), s.expected_s, s.up_s, s.origin)
                for _, s in sorted(self._sent.items())]


def _same(a: LinkKey | None, b: LinkKey | None) -> bool:
    if a is None or b is None:
        return a is b
    return all(abs(x - y) <= SETTING_TOL for x, y in zip(a, b, strict=True))


class LowPass:
    """A first-order low-pass filter per named channel (joint positions): y += (1 - e^(-dt/tau)) (x - y).

    Exact for any sample spacing, so irregular telemetry (jitter, a stalled refresh) filters the same.
    With ``tau`` 0 it passes the input through and keeps its state there, so switching the filter on, or
    a delay appearing, starts from the value shown, without a jump.
    """

    def __init__(self) -> None:
        self._y: dict[str, float] = {}
        self._t: float | None = None

    def reset(self) -> None:
        self._y = {}
        self._t = None

    def update(self, x: Mapping[str, float], t: float, tau: float) -> dict[str, float]:
        """Filters one sample taken at ``t`` (s); returns the filtered value of every channel in ``x``."""
        if tau <= 0.0 or self._t is None:
            self._y.update({k: v for k, v in x.items() if math.isfinite(v)})
        else:
            a = 1.0 - math.exp(-max(0.0, t - self._t) / tau)
            for name, v in x.items():
                y = self._y.get(name)
                if not math.isfinite(v):
                    continue  # one bad sample must not poison the filter for ever
                self._y[name] = v if y is None else y + a * (v - y)
        self._t = t
        return {name: self._y.get(name, v) for name, v in x.items()}


@dataclass
class CostMeter:
    """Durations of a repeated job (a predictor step, a video composite): last, mean, max, count."""

    count: int = 0
    total_s: float = 0.0
    max_s: float = 0.0
    last_s: float = 0.0

    def add(self, seconds: float) -> None:
        self.count += 1
        self.total_s += seconds
        self.max_s = max(self.max_s, seconds)
        self.last_s = seconds

    @property
    def mean_s(self) -> float:
        return self.total_s / self.count if self.count else 0.0

    def describe(self) -> str:
        if not self.count:
            return "not run yet"
        return (f"{1000 * self.mean_s:.1f} ms mean, {1000 * self.max_s:.1f} ms max, "
                f"{1000 * self.last_s:.1f} ms last ({self.count} runs)")


def link_preset(kind: str, value: str) -> dict[str, float]:
    """The ``link`` change a LINK page switch asks for: ``link_delay`` is a loop delay, half each way (only
    the sum matters to a closed loop, MS-03), ``link_jitter`` the jitter.

    Raises:
        ValueError: For another kind, or a value that is not a number.
    """
    v = float(value)
    if kind == "link_delay":
        return {"delay_up_s": 0.5 * v, "delay_down_s": 0.5 * v}
    if kind == "link_jitter":
        return {"jitter_s": v}
    raise ValueError(f"{kind!r} is not a link preset")
