"""Scripted operators for the tracking task (seed MS-05): what a subject does with what the display shows.

Each operator sees the error on the display (the target as shown minus the tool as shown, along the task's axis,
m) and returns a command, -1..1 of full deflection. It acts on what it saw ``reaction_s`` ago, as a person does.
Two strategies:

- :class:`FixedGain`, the continuous compensatory tracker ``bench/delay_tracking.py`` always had: a rate of
  ``gain`` x the error it sees, clipped at full deflection. Its loop's bandwidth is ``gain`` rad/s whatever the
  delay, so past the MS-04 bound (``experiments.bound``) it goes unstable.
- :class:`MoveAndWait`, the strategy the seed saw its operators fall back to at 2 and 4 s (MS-05): while the error
  it sees is large it makes one move sized to that error (at a fixed deflection, for as long as that error takes
  at that rate: an open-loop push, as a practised operator learns in the practice runs), then lets go and waits
  until the display shows where the move ended (the display's lag: the loop delay without the predictor, little
  with it) before it looks again. It never corrects during a move or a wait, so it does not chase the stale
  picture: the loop's bandwidth falls with the delay and it stays stable.

:class:`TwoKeys` turns a command into presses of the two-key discrete velocity input (protocol ``input = "keys"``,
one press = ``key_step``). :func:`rate_run` is the scripted subject's own rating rule (not the seed's: the seed's
ratings were its operators' judgement).

Pure: no bus, no clock of its own (time is passed in), so the bench, ``fts-client experiment run`` and the tests
drive the same code.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections import deque
from typing import Literal

from server.protocol import messages as msg

OperatorName = Literal["move-and-wait", "fixed-gain"]
OPERATORS: tuple[OperatorName, ...] = ("move-and-wait", "fixed-gain")

REACTION_S = 0.3
"""A person's visual reaction time (the bench's operator always had it)."""
SETTLE_S = 0.25
"""After a move is let go the tool coasts to rest over the hand controller's ramp (``ramp_time_s``, 0.25 s at
full deflection, ``robots/nasa_fts/control.toml``): the move-and-wait operator looks again only after that."""

Key = Literal["-", "+"]


def clip(x: float, limit: float = 1.0) -> float:
    return max(-limit, min(limit, x))


def display_lag_s(loop_delay_s: float, predictor: bool) -> float:
    """How long after a command the display shows its effect: a whole loop delay on delayed telemetry, none on
    the predictor's phantom (MS-07: it shows the tool as the commands will leave it)."""
    return 0.0 if predictor else loop_delay_s


class Operator(ABC):
    """A scripted subject: :meth:`command` is called at each refresh of the display, in time order.

    Args:
        reaction_s: It acts on the error it saw this long ago.
    """

    name: OperatorName

    def __init__(self, reaction_s: float = REACTION_S) -> None:
        if not (math.isfinite(reaction_s) and reaction_s >= 0.0):
            raise ValueError(f"reaction_s must be a finite number >= 0, got {reaction_s!r}")
        self.reaction_s = reaction_s
        self._seen: deque[tuple[float, float]] = deque()

    def reset(self) -> None:
        """A new run: nothing seen yet, no move under way."""
        self._seen.clear()

    def command(self, t: float, error_seen: float) -> float:
        """The command (-1..1) at ``t`` (s, any origin, rising) given the error the display shows now (m)."""
        if math.isfinite(error_seen):
            self._seen.append((t, error_seen))
        # Keep the newest sample at or before t - reaction: that is what the operator is acting on now.
        while len(self._seen) > 1 and self._seen[1][0] <= t - self.reaction_s + 1e-9:
            self._seen.popleft()
        perceived = self._seen[0][1] if self._seen and self._seen[0][0] <= t - self.reaction_s + 1e-9 else None
        return clip(self._decide(t, perceived))

    @abstractmethod
    def _decide(self, t: float, error: float | None) -> float:
        """The command at ``t`` from the error perceived (None: nothing seen long enough ago)."""


class FixedGain(Operator):
    """A continuous compensatory tracker: a tool rate of ``gain`` x the error seen, as a deflection of the
    hand controller's full rate ``v_max_m_s``, clipped at full deflection.

    Args:
        v_max_m_s: The tool's rate at full deflection (``Info.cartesian[arm].max_linear``, times ``vernier``).
        gain_per_s: K (1/s); 1/s tracks well without delay.
        reaction_s: As :class:`Operator`.
    """

    name: OperatorName = "fixed-gain"

    def __init__(self, v_max_m_s: float, gain_per_s: float = 1.0, reaction_s: float = REACTION_S) -> None:
        super().__init__(reaction_s)
        if not v_max_m_s > 0.0:
            raise ValueError(f"v_max_m_s must be > 0, got {v_max_m_s!r}")
        self.v_max = v_max_m_s
        self.gain = gain_per_s

    @property
    def bandwidth_hz(self) -> float:
        """The loop's bandwidth (Hz) while it does not saturate: K / 2 pi, compared with the MS-04 bound."""
        return self.gain / (2.0 * math.pi)

    def _decide(self, t: float, error: float | None) -> float:
        return 0.0 if error is None else self.gain * error / self.v_max


class MoveAndWait(Operator):
    """Move while the error is large, then wait about one loop delay and re-assess (MS-05).

    When it looks (phase ``assess``) and the error it perceives is over ``threshold_m``, it pushes toward the
    target at ``level`` of full deflection for ``|error| / (level v_max)`` seconds (the time that error takes at
    that rate), lets go, and waits ``wait_s`` (the display's lag) + :data:`SETTLE_S` + its reaction time: only then
    does the error it perceives show the move's end. Below the threshold it holds still and keeps looking.

    Args:
        v_max_m_s: The tool's rate at full deflection.
        wait_s: The display's lag (:func:`display_lag_s`).
        reaction_s: As :class:`Operator`.
        threshold_m: The error it leaves alone.
        level: The deflection of a move (0.5: one press of the two keys at the ``ms05`` protocol's key step).
    """

    name: OperatorName = "move-and-wait"

    def __init__(self, v_max_m_s: float, wait_s: float, reaction_s: float = REACTION_S, threshold_m: float = 0.01,
                 level: float = 0.5) -> None:
        super().__init__(reaction_s)
        if not v_max_m_s > 0.0:
            raise ValueError(f"v_max_m_s must be > 0, got {v_max_m_s!r}")
        if not (math.isfinite(wait_s) and wait_s >= 0.0):
            raise ValueError(f"wait_s must be a finite number >= 0, got {wait_s!r}")
        if not 0.0 < level <= 1.0:
            raise ValueError(f"level must be within (0, 1], got {level!r}")
        if not threshold_m >= 0.0:
            raise ValueError(f"threshold_m must be >= 0, got {threshold_m!r}")
        self.v_max = v_max_m_s
        self.wait_s = wait_s
        self.threshold_m = threshold_m
        self.level = level
        self.phase: Literal["assess", "move", "wait"] = "assess"
        self._until = -math.inf
        self._direction = 0.0
        self.moves = 0
        """Moves made since the last :meth:`reset`."""

    def reset(self) -> None:
        super().reset()
        self.phase, self._until, self._direction, self.moves = "assess", -math.inf, 0.0, 0

    def _decide(self, t: float, error: float | None) -> float:
        if self.phase == "move":
            if t < self._until - 1e-9:
                return self._direction * self.level
            self.phase = "wait"
            self._until += self.wait_s + SETTLE_S + self.reaction_s
        if self.phase == "wait":
            if t < self._until - 1e-9:
                return 0.0
            self.phase = "assess"
        if error is None or abs(error) <= self.threshold_m:
            return 0.0
        self.phase = "move"
        self.moves += 1
        self._direction = 1.0 if error > 0.0 else -1.0
        self._until = t + abs(error) / (self.level * self.v_max)
        return self._direction * self.level


def make_operator(name: OperatorName, v_max_m_s: float, loop_delay_s: float, predictor: bool,
                  reaction_s: float = REACTION_S) -> Operator:
    """One of :data:`OPERATORS` set for a run's condition (the move-and-wait one waits the display's lag).

    Raises:
        ValueError: For an unknown name.
    """
    if name == "fixed-gain":
        return FixedGain(v_max_m_s, reaction_s=reaction_s)
    if name == "move-and-wait":
        return MoveAndWait(v_max_m_s, display_lag_s(loop_delay_s, predictor), reaction_s=reaction_s)
    raise ValueError(f"operator must be one of {', '.join(OPERATORS)}, got {name!r}")


# --- the two-key discrete velocity input (MS-05) -------------------------------------------------------------


def key_levels(step: float) -> tuple[float, ...]:
    """Every level the two keys reach from rest, one press = ``step``, clipped at full deflection, ascending."""
    if not 0.0 < step <= 1.0:
        raise ValueError(f"key step must be within (0, 1], got {step!r}")
    n = math.ceil(1.0 / step - 1e-9)
    ups = sorted({min(1.0, round(k * step, 9)) for k in range(n + 1)})
    return tuple([-u for u in reversed(ups[1:])] + ups)


def key_level(command: float, step: float) -> float:
    """The reachable level nearest ``command`` (a tie goes to the smaller magnitude: a key held back)."""
    return min(key_levels(step), key=lambda level: (abs(level - command), abs(level)))


def key_presses(level: float, wanted: float, step: float) -> list[Key]:
    """The presses from ``level`` toward ``wanted``, each one ``step`` and clipped at +-1: as many as bring the
    level nearest ``wanted`` (a tie: the fewer presses)."""
    key_levels(step)
    wanted = clip(wanted)
    key: Key = "+" if wanted > level else "-"
    best, best_d, x = 0, abs(level - wanted), level
    for n in range(1, math.ceil(2.0 / step) + 2):
        x = clip(x + (step if key == "+" else -step))
        d = abs(x - wanted)
        if d < best_d - 1e-9:
            best, best_d = n, d
    return [key] * best


class TwoKeys:
    """The subject's hand on the two keys: where the level is, and the presses a new command takes.

    Args:
        step: The protocol's ``key_step``.
    """

    def __init__(self, step: float) -> None:
        key_levels(step)  # refuses a bad step here, not at the first press
        self.step = step
        self.level = 0.0

    def presses(self, command: float) -> list[Key]:
        """The presses that take the level to ``command``'s nearest; the level is then taken as there."""
        out = key_presses(self.level, command, self.step)
        for key in out:
            self.level = clip(self.level + (self.step if key == "+" else -self.step))
        return out

    def sync(self, level: float) -> None:
        """The station says where the level is (its reply to a press, a display sample)."""
        self.level = level


# --- the scripted subject's rating ---------------------------------------------------------------------------

SATISFACTORY_BELOW = 0.3
"""RMS error / the target's mean peak amplitude under which the script rates a run satisfactory."""
MARGINAL_BELOW = 0.7
"""... and under which marginal; anything else, or a run at the controller's limit, is unsatisfactory."""
LIMIT_UNSATISFACTORY = 0.10
"""A run with the command at full deflection this much of the time is unsatisfactory: the loop was unstable."""


def rate_run(seen: msg.TrackingMetrics | None, amplitude_m: float) -> tuple[msg.Rating, str]:
    """The scripted subject's rating of a run and the comment that says why: the script's rule, not the seed's
    (whose ratings were its operators' own judgement).

    It rates what it saw: ``seen`` are the metrics of the display's trace (the tool as shown against the target as
    shown), and the rule is their RMS error relative to the target's mean peak amplitude, with a run at the
    controller's limit unsatisfactory. Without the predictor the display shows both one downlink late, so the gap on
    the screen is the true gap of a moment before and the rule reads the true RMS error; the thresholds are set so
    the move-and-wait operator's 0 / 2 / 4 s runs of ``bench/delay_tracking.py`` (about 0.14, 0.51 and 0.92 of the
    amplitude) rate as the seed's subjects rated those delays. With the predictor the phantom is compared with the
    delayed target, so the gap seen is about the lag-removed error: the display looks better than the truth, and
    the script rates the look."""
    if seen is None:
        return "unsatisfactory", "nothing scored"
    ratio = seen.rms_error_m / amplitude_m if amplitude_m > 0.0 else math.inf
    why = (f"the gap seen: RMS {100 * seen.rms_error_m:.1f} cm = {ratio:.2f} of the target's "
           f"{100 * amplitude_m:.1f} cm amplitude, at limit {100 * seen.limit_fraction:.0f} %")
    if seen.limit_fraction >= LIMIT_UNSATISFACTORY or not math.isfinite(ratio) or ratio >= MARGINAL_BELOW:
        return "unsatisfactory", why
    return ("satisfactory" if ratio < SATISFACTORY_BELOW else "marginal"), why
