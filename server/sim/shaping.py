"""Command shaping for the flexible RMS (seed SS-01..SS-10): impulse sequences that move an idealised
second-order mode without residual vibration, and the convolution that applies one to a live command.

A shaper is impulses ``A_j`` at times ``t_j`` (amplitudes summing to 1, linearity, SS-02). Convolving any
command with it (:class:`ShapedCommand`) gives a command with the same end value and, on a mode of the design
frequency and damping, no vibration after the sequence ends (SS-01). Pure functions of numpy (scipy only for
the linear program of :func:`digital_robust`); no sim state.

- :func:`zv`, :func:`zvd`: the closed forms that solve the seed's Eq. 1 (two impulses) and Eq. 1 + Eq. 2 (three
  impulses, zero slope of the residual against frequency, SS-03). The digest notes the seed does not print
  them; :func:`constraint_residuals` evaluates the seed's equations so tests check the forms against them.
- :func:`ei`: the extra-insensitive shaper (Singhose, Seering and Singer 1994; as written in Klipper's
  ``shaper_defs.py``): it lets the residual rise to ``vtol`` at the design frequency in exchange for zeros at
  two frequencies either side, so it tolerates a larger frequency error than ZVD for the same duration.
- :func:`digital_robust`: the seed's digital sequence (SS-07): one amplitude per servo sample (0.08 s on the
  RMS, SS-06), found by linear programming with Eq. 1 and Eq. 2 as equality constraints, ``|A_j| <= limit``,
  ``sum A_j = 1``, minimising the magnitude of Eq. 3 (the second derivative), shortened until infeasible.
- :func:`digitisation_error`: SS-06's rule ``dt / (4 dT)`` for rounding a continuous sequence to the sample
  grid (acceptable below 5-10 %).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

RMS_SERVO_PERIOD_S = 0.08
"""The RMS servo period (seed SS-06): impulses of a digital sequence fall on multiples of it."""
DEFAULT_FREQ_HZ = 0.57
"""The first-mode estimate AUTO designs for until a mode table is loaded (assumption: the seed's 22-sample
sequence at 0.08 s implies a design mode near 0.57 Hz, DIGEST SS-07; the frequency itself is not in the seed)."""
EI_VTOL = 0.05
"""Residual allowed at the design frequency by :func:`ei`: the seed's "settled" level (SS-02, 5 %)."""


@dataclass(frozen=True)
class Shaper:
    """An impulse sequence: ``amplitudes[j]`` at ``times_s[j]`` (seconds from the first, ascending)."""

    name: str
    amplitudes: np.ndarray
    times_s: np.ndarray
    freq_hz: float
    zeta: float

    @property
    def duration_s(self) -> float:
        """How long the shaper delays the end of a move (the time of its last impulse)."""
        return float(self.times_s[-1])

    def residual(self, freq_hz: float | np.ndarray, zeta: float | None = None) -> np.ndarray:
        """Residual vibration of a mode at ``freq_hz`` (and ``zeta``, default the design damping) after the
        sequence, as a fraction of what one unit impulse leaves: ``sqrt(V1^2 + V2^2)`` of Eq. 1 (SS-02)."""
        return residual_vibration(self.amplitudes, self.times_s, freq_hz, self.zeta if zeta is None else zeta)

    def on_grid(self, period_s: float) -> Shaper:
        """The sequence with each impulse moved to the nearest multiple of ``period_s`` (impulses landing on
        one sample add up): what a digital servo can apply; SS-06 says when that is good enough."""
        idx = np.rint(self.times_s / period_s).astype(int)
        amps = np.zeros(idx.max() + 1)
        np.add.at(amps, idx, self.amplitudes)
        keep = np.nonzero(amps)[0]
        return Shaper(self.name, amps[keep], keep * period_s, self.freq_hz, self.zeta)


def _omega(freq_hz: float | np.ndarray, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    if not 0.0 <= zeta < 1.0:
        raise ValueError(f"damping ratio must be in [0, 1), got {zeta!r}")
    w = 2.0 * np.pi * np.asarray(freq_hz, float)
    return w, w * math.sqrt(1.0 - zeta * zeta)


def constraint_residuals(amplitudes: np.ndarray, times_s: np.ndarray, freq_hz: float, zeta: float,
                         order: int) -> tuple[float, float]:
    """The sine and cosine sums of the seed's equations: ``order`` 0 is Eq. 1, 1 Eq. 2, 2 Eq. 3, i.e.
    ``sum A_j t_j^order exp(-zeta w (t_end - t_j)) sin|cos(t_j w sqrt(1 - zeta^2))``."""
    w, wd = _omega(freq_hz, zeta)
    t = np.asarray(times_s, float)
    a = np.asarray(amplitudes, float) * t**order * np.exp(-zeta * w * (t[-1] - t))
    return float(np.sum(a * np.sin(wd * t))), float(np.sum(a * np.cos(wd * t)))


def residual_vibration(amplitudes: np.ndarray, times_s: np.ndarray, freq_hz: float | np.ndarray,
                       zeta: float) -> np.ndarray:
    """``sqrt(V1^2 + V2^2)`` of Eq. 1 for every frequency in ``freq_hz`` (amplitudes summing to 1: the share of
    a unit impulse's residual vibration that is left)."""
    w, wd = _omega(freq_hz, zeta)
    w, wd = np.atleast_1d(w)[:, None], np.atleast_1d(wd)[:, None]
    t = np.asarray(times_s, float)[None, :]
    a = np.asarray(amplitudes, float)[None, :] * np.exp(-zeta * w * (t[0, -1] - t))
    out = np.hypot(np.sum(a * np.sin(wd * t), axis=1), np.sum(a * np.cos(wd * t), axis=1))
    return out if np.ndim(freq_hz) else out[0]


def _check(freq_hz: float) -> None:
    if not (math.isfinite(freq_hz) and freq_hz > 0):
        raise ValueError(f"shaper frequency must be a positive number of Hz, got {freq_hz!r}")


def _decay_and_half_period(freq_hz: float, zeta: float) -> tuple[float, float]:
    """What the closed forms are built from: ``K = exp(-zeta pi / sqrt(1 - zeta^2))``, the mode's decay over
    half a damped period, and that half period (s).

    Raises:
        ValueError: For a bad frequency or damping.
    """
    _check(freq_hz)
    _, wd = _omega(freq_hz, zeta)
    return math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta)), math.pi / float(wd)


def zv(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """Two impulses half a damped period apart: Eq. 1 with N = 2 (SS-02)."""
    k, half = _decay_and_half_period(freq_hz, zeta)
    return Shaper("zv", np.array([1.0, k]) / (1.0 + k), np.array([0.0, half]), freq_hz, zeta)


def zvd(freq_hz: float, zeta: float = 0.0) -> Shaper:
    """Three impulses over one damped period: Eq. 1 and Eq. 2 with N = 3 (SS-03)."""
    k, half = _decay_and_half_period(freq_hz, zeta)
    return Shaper("zvd", np.array([1.0, 2.0 * k, k * k]) / (1.0 + k) ** 2, np.array([0.0, half, 2.0 * half]),
                  freq_hz, zeta)


def ei(freq_hz: float, zeta: float = 0.0, vtol: float = EI_VTOL) -> Shaper:
    """Extra-insensitive: three impulses over one damped period with ``vtol`` residual at ``freq_hz`` and zeros
    either side (the damped form Klipper uses, exact for zeta = 0)."""
    if not 0.0 < vtol < 1.0:
        raise ValueError(f"vtol must be in (0, 1), got {vtol!r}")
    k, half = _decay_and_half_period(freq_hz, zeta)
    a1 = 0.25 * (1.0 + vtol)
    amps = np.array([a1, 0.5 * (1.0 - vtol) * k, a1 * k * k])
    return Shaper("ei", amps / amps.sum(), np.array([0.0, half, 2.0 * half]), freq_hz, zeta)


def digitisation_error(freq_hz: float, zeta: float = 0.0, period_s: float = RMS_SERVO_PERIOD_S) -> float:
    """SS-06: the residual that rounding a sequence's impulses to a ``period_s`` grid costs, ``dt / (4 dT)``
    with ``dT`` the half-period of the damped mode (below 0.05-0.10 rounding is acceptable, L1462)."""
    _check(freq_hz)
    _, wd = _omega(freq_hz, zeta)
    return period_s / (4.0 * math.pi / float(wd))


@dataclass(frozen=True)
class DigitalDesign:
    """What :func:`digital_robust` found: the sequence, how many sample periods it spans (the seed's "length
    22" is 1.76 s at 0.08 s, SS-07), and the bound on Eq. 3's sine and cosine sums it reached."""

    shaper: Shaper
    periods: int
    eq3: float


def _digital_lp(n: int, freq_hz: float, zeta: float, period_s: float, limit: float,
                allow_negative: bool) -> tuple[np.ndarray, float] | None:
    from scipy.optimize import linprog

    t = np.arange(n) * period_s
    w, wd = _omega(freq_hz, zeta)
    decay = np.exp(-zeta * float(w) * (t[-1] - t))
    sin, cos = decay * np.sin(float(wd) * t), decay * np.cos(float(wd) * t)
    # Variables: A_0..A_{n-1}, then s (the bound on |Eq. 3 sin| and |Eq. 3 cos|), minimised.
    a_eq = np.zeros((5, n + 1))
    a_eq[0, :n], a_eq[1, :n] = sin, cos  # Eq. 1
    a_eq[2, :n], a_eq[3, :n] = t * sin, t * cos  # Eq. 2
    a_eq[4, :n] = 1.0  # the amplitudes sum to 1
    b_eq = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    t2 = t * t
    a_ub = np.zeros((4, n + 1))
    for row, (coeff, sign) in enumerate(((sin, 1), (sin, -1), (cos, 1), (cos, -1))):
        a_ub[row, :n] = sign * t2 * coeff
        a_ub[row, n] = -1.0
    c = np.zeros(n + 1)
    c[n] = 1.0
    lower = -limit if allow_negative else 0.0
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(4), A_eq=a_eq, b_eq=b_eq,
                  bounds=[(lower, limit)] * n + [(0.0, None)], method="highs")
    if res.status != 0:
        return None
    return res.x[:n], float(res.x[n])


def digital_robust(freq_hz: float, zeta: float = 0.0, period_s: float = RMS_SERVO_PERIOD_S, limit: float = 1.0,
                   allow_negative: bool = False, max_samples: int = 200) -> DigitalDesign:
    """The seed's digital robust sequence (SS-07): the shortest run of one amplitude per ``period_s`` sample
    that meets Eq. 1 and Eq. 2 exactly with ``|A_j| <= limit`` (``A_j >= 0`` unless ``allow_negative``: a
    negative impulse drives the joint against the command, past the rate a move asked for) and sums to 1,
    minimising Eq. 3's magnitude.

    Raises:
        ValueError: For a bad frequency, damping or limit, or no sequence within ``max_samples``.
    """
    _check(freq_hz)
    if not (0.0 < limit and math.isfinite(limit)):
        raise ValueError(f"limit must be a positive number, got {limit!r}")
    if not period_s > 0:
        raise ValueError(f"period must be > 0, got {period_s!r}")
    best = None
    # The shortest feasible length is searched upward. With non-negative amplitudes no sequence is shorter
    # than about one damped period (a ZVD's span: measured, the shortest is that period rounded up to the
    # grid), so the search starts just below it and takes a few 2 ms solves; negative amplitudes can be
    # shorter, so that search starts at half the period.
    _, wd = _omega(freq_hz, zeta)
    periods = 2.0 * math.pi / float(wd) / period_s
    start = max(2, int(periods * 0.5) if allow_negative else int(periods) - 2)
    for n in range(start, max_samples + 1):
        found = _digital_lp(n, freq_hz, zeta, period_s, limit, allow_negative)
        if found is not None:
            best = (n, *found)
            break
    if best is None:
        raise ValueError(f"no digital sequence of up to {max_samples} samples at {period_s} s meets the "
                         f"constraints for {freq_hz} Hz with |A| <= {limit}")
    n, amps, eq3 = best
    amps = np.where(np.abs(amps) < 1e-12, 0.0, amps)
    keep = np.nonzero(amps)[0]
    if keep[0] != 0:  # the LP may leave leading zeros; the sequence starts with its first impulse
        keep_times = (keep - keep[0]) * period_s
    else:
        keep_times = keep * period_s
    shaper = Shaper("digital", amps[keep] / amps[keep].sum(), keep_times, freq_hz, zeta)
    return DigitalDesign(shaper, int(keep[-1] - keep[0]), eq3)


class ShapedCommand:
    """Convolves a command sampled every ``period_s`` with a shaper (SS-01), per channel: the output at
    sample k is ``sum_j A_j u[k - n_j]`` with ``n_j`` the impulse's sample index (impulses rounded to the
    grid). Each joint gets the same sequence (SS-09)."""

    def __init__(self, shaper: Shaper, period_s: float, channels: int) -> None:
        grid = shaper.on_grid(period_s)
        self.shaper = grid
        self._lags = np.rint(grid.times_s / period_s).astype(int)
        self._amps = grid.amplitudes.copy()
        self._history = np.zeros((int(self._lags[-1]) + 1, channels))
        self._head = 0

    def reset(self, value: np.ndarray | float = 0.0) -> None:
        """Forgets the past: as if ``value`` had been commanded for ever (a bumpless start)."""
        self._history[:] = value

    def memory(self) -> tuple[np.ndarray, int]:
        """A copy of the commands it remembers and where it is in them (for :meth:`recall`)."""
        return self._history.copy(), self._head

    def recall(self, history: np.ndarray, head: int) -> None:
        """Puts back a :meth:`memory` of this very filter."""
        self._history[:] = history
        self._head = head

    def step(self, u: np.ndarray) -> np.ndarray:
        """Takes this sample's command and returns the shaped one."""
        size = len(self._history)
        self._head = (self._head + 1) % size
        self._history[self._head] = u
        return self._amps @ self._history[(self._head - self._lags) % size]

    @property
    def settled(self) -> bool:
        """Whether the whole history holds one value (the output has caught up with the command)."""
        return bool(np.all(self._history == self._history[self._head]))


# --- the RMS's command shaping at run time ------------------------------------------------------------------

SHAPERS = ("off", "zv", "zvd", "ei", "digital")
"""What the SHAPING page offers (issue 15): none, the two closed forms, extra-insensitive, the seed's digital."""
OPTIONS = ("joint", "cartesian")
"""Where a resolved (Cartesian) command is shaped (SS-10): ``joint``, the joint rates after resolution (a,
what the DRS used: the best vibration reduction), or ``cartesian``, the Cartesian command before it (b:
straighter paths)."""


@dataclass(frozen=True)
class ShapingSettings:
    """The operator's choice: which shaper, at which frequency (None: AUTO, from the configuration), the
    design damping and the SS-10 option."""

    shaper: str = "off"
    freq_hz: float | None = None
    zeta: float = 0.02
    option: str = "joint"


def design(shaper: str, freq_hz: float, zeta: float, period_s: float) -> Shaper:
    """The impulse sequence ``shaper`` names, designed for ``freq_hz`` and ``zeta`` at ``period_s``.

    Raises:
        ValueError: For an unknown shaper or a bad frequency or damping.
    """
    if shaper == "zv":
        return zv(freq_hz, zeta)
    if shaper == "zvd":
        return zvd(freq_hz, zeta)
    if shaper == "ei":
        return ei(freq_hz, zeta)
    if shaper == "digital":
        return digital_robust(freq_hz, zeta, period_s).shaper
    raise ValueError(f"unknown shaper {shaper!r}; shapers: {', '.join(SHAPERS)}")


class CommandShaping:
    """The RMS's command shaping: one sequence on every joint (SS-09), run at the servo period.

    The rate modes hand it each period's command (single-joint rates, resolved joint rates, or the Cartesian
    twist) and drive with what :meth:`step` returns. With AUTO the design follows the configuration's
    first-mode estimate, but a new design is only taken while the command is at rest (the history one value):
    changing the sequence mid-move would break the convolution that cancels the vibration.

    Args:
        period_s: The servo period the sequence's impulses fall on (0.08 s, SS-06).
        channels: How many values each command has.
        estimate_hz: The configuration's first-mode estimate, for AUTO.
        settings: The starting choice.
    """

    AUTO_STEP_HZ = 0.01
    """AUTO designs at frequencies rounded to this (a new LP for every 1e-6 Hz of drift would be waste)."""

    def __init__(self, period_s: float, channels: int, estimate_hz: Callable[[], float],
                 settings: ShapingSettings | None = None) -> None:
        self.period_s = period_s
        self.channels = channels
        self.estimate_hz = estimate_hz
        self.settings = ShapingSettings()
        self.filter: ShapedCommand | None = None
        self._designs: dict[tuple[str, float, float], Shaper] = {}
        self._state: dict[str, object] | None = None
        self._state_of: ShapedCommand | None = None
        self.configure(settings or ShapingSettings())

    @property
    def active(self) -> bool:
        return self.filter is not None

    def design_freq_hz(self) -> float:
        """The frequency the sequence is designed for now (the set one, or the AUTO estimate)."""
        if self.settings.freq_hz is not None:
            return self.settings.freq_hz
        return round(self.estimate_hz() / self.AUTO_STEP_HZ) * self.AUTO_STEP_HZ

    def configure(self, settings: ShapingSettings) -> ShapingSettings:
        """Takes a new choice, designing its sequence first, so a refused one changes nothing.

        Raises:
            ValueError: For an unknown shaper or option, a bad frequency or damping.
        """
        if settings.shaper not in SHAPERS:
            raise ValueError(f"unknown shaper {settings.shaper!r}; shapers: {', '.join(SHAPERS)}")
        if settings.option not in OPTIONS:
            raise ValueError(f"unknown option {settings.option!r}; options: {', '.join(OPTIONS)}")
        if not (math.isfinite(settings.zeta) and 0.0 <= settings.zeta < 0.5):
            raise ValueError(f"zeta must be in [0, 0.5), got {settings.zeta!r}")
        if settings.freq_hz is not None and not (math.isfinite(settings.freq_hz) and 0.01 <= settings.freq_hz <= 5.0):
            raise ValueError(f"freq_hz must be in [0.01, 5] Hz or null for AUTO, got {settings.freq_hz!r}")
        old = self.settings
        self.settings = settings
        try:
            self.filter = self._build() if settings.shaper != "off" else None
        except ValueError:
            self.settings = old
            raise
        self._state = None
        return settings

    def _build(self) -> ShapedCommand:
        key = (self.settings.shaper, self.design_freq_hz(), self.settings.zeta)
        shaper = self._designs.get(key)
        if shaper is None:
            shaper = self._designs[key] = design(key[0], key[1], key[2], self.period_s)
        return ShapedCommand(shaper, self.period_s, self.channels)

    def reset(self) -> None:
        """A new mode or a stop: the shaper starts from rest (nothing of the last command is replayed)."""
        if self.filter is not None:
            if self.settings.freq_hz is None:
                self.filter = self._build()
            self.filter.reset(0.0)

    def prime(self, command: np.ndarray) -> None:
        """As if ``command`` had been given for the whole sequence: a model restarting mid-move (the station's
        predictor re-synchronising on telemetry, which has no shaper history) carries on at that command instead
        of re-accelerating through the sequence."""
        if self.filter is not None:
            self.filter.reset(np.asarray(command, dtype=float))

    def step(self, command: np.ndarray) -> np.ndarray:
        """This period's shaped command (the command itself with shaping off)."""
        f = self.filter
        if f is None:
            return command
        if self.settings.freq_hz is None and f.settled and not np.any(command) \
                and abs(self.design_freq_hz() - f.shaper.freq_hz) > 0.5 * self.AUTO_STEP_HZ:
            self.filter = f = self._build()  # AUTO at rest: the configuration moved, so does the design
        return f.step(command)

    @property
    def settled(self) -> bool:
        """Whether nothing of an earlier command is still coming out (always, with shaping off)."""
        return self.filter is None or self.filter.settled

    def state(self) -> dict[str, object]:
        """``fts/state`` ``shaping``: the choice, the frequency designed for, the sequence's length (a fresh
        dict; the state is built at 60 Hz, so it is made when the design changes, not at every call)."""
        f = self.filter
        if self._state is None or self._state_of is not f:
            s = self.settings
            self._state_of = f
            self._state = {"shaper": s.shaper, "auto": s.freq_hz is None,
                           "freq_hz": f.shaper.freq_hz if f is not None else self.design_freq_hz(), "zeta": s.zeta,
                           "option": s.option, "duration_s": f.shaper.duration_s if f is not None else 0.0,
                           "impulses": len(f.shaper.amplitudes) if f is not None else 0}
        return dict(self._state)
