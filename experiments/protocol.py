"""An experiment's protocol file (TOML; docs/experiments.md, "Protocol"): the conditions, the target's motion,
the input device, the practice runs, the order and the subject.

Loaded into frozen msgspec Structs that refuse what they do not declare; a bad file is refused with the field's
path (``$.trials[1].loop_delay_s``) and the problem, and nothing else of the station changes.
"""

from __future__ import annotations

import math
import random
import re
import tomllib
from pathlib import Path
from typing import Annotated, Literal

import msgspec

from server.protocol import messages as msg

LIBRARY = Path(__file__).parent / "protocols"
"""The protocols a station offers by name (``experiment`` ``load`` with ``protocol``, the page's list)."""

MAX_LOOP_DELAY_S = 20.0
"""The link's longest loop delay (2 x 10 s, docs/bus.md "The link")."""
MAX_RUNS = 200
"""Runs in one session, practice included: a typing slip (``repeats = 1000``) is refused, not run for a week."""
SUBJECT_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$")
"""A subject id names the session's folder: letters, digits, ``_ . -``, at most 40."""

Positive = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Fraction = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]
Count = Annotated[int, msgspec.Meta(ge=0, le=MAX_RUNS)]


class _Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    pass


class TargetMotion(_Table):
    """The target's side-to-side motion (MS-05): half-cycles from peak to peak, each peak's amplitude drawn at
    random from ``amplitude_m`` (so the operator cannot predict it, and the midpoint between peaks moves: no fixed
    zero-crossing cue), each half-cycle's frequency drawn from ``[(1 - spread) cap, cap]``, the cap rising from
    ``start_hz`` to ``max_hz`` over the run."""

    max_hz: Positive = 0.03
    """The frequency cap at the run's end (the seed's Fig. 4 runs are at 0.03 Hz)."""
    start_hz: Positive | None = None
    """The cap at the run's start; None: ``max_hz`` throughout."""
    amplitude_m: tuple[Positive, Positive] = (0.04, 0.10)
    """The range of the peaks' amplitudes (m), low then high."""
    spread: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.3
    still_s: NonNegative = 2.0
    """The target holds still this long at the run's start, so the first motion is not a jump."""

    def __post_init__(self) -> None:
        lo, hi = self.amplitude_m
        if lo > hi:
            raise ValueError(f"amplitude_m must be [low, high], got [{lo}, {hi}]")
        if hi > 0.5:
            raise ValueError(f"amplitude_m up to {hi} m: the FTS tool's reach along one axis allows at most 0.5 m")
        if self.max_hz > 0.5 or (self.start_hz is not None and self.start_hz > 0.5):
            raise ValueError("a frequency cap above 0.5 Hz is faster than the arm's rate limits can follow")

    @property
    def first_hz(self) -> float:
        return self.max_hz if self.start_hz is None else self.start_hz


class TargetOverride(_Table):
    """A trial's changes to the protocol's ``[target]`` (any field left out keeps the protocol's)."""

    max_hz: Positive | None = None
    start_hz: Positive | None = None
    amplitude_m: tuple[Positive, Positive] | None = None
    spread: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] | None = None
    still_s: NonNegative | None = None


class Trial(_Table):
    """One condition (``[[trials]]``): a loop delay and the compensations on (MS-06, MS-07), run ``repeats``
    times, each time after ``practice`` practice runs."""

    loop_delay_s: Annotated[float, msgspec.Meta(ge=0.0, le=MAX_LOOP_DELAY_S)]
    """Round trip, split evenly up and down (only the total matters, MS-03)."""
    predictor: bool = False
    """The predictive phantom (MS-07): the display shows the tool where it will be."""
    filter: bool = False
    """The FILTER on the displayed telemetry (MS-06 a)."""
    rate_limit: bool = False
    """RATE LIM on the hand controllers (MS-06 b)."""
    repeats: Annotated[int, msgspec.Meta(ge=1, le=MAX_RUNS)] = 1
    practice: Count | None = None
    """Practice runs before each repeat; None: the protocol's ``practice``."""
    duration_s: Annotated[float, msgspec.Meta(ge=3.0, le=1800.0)] | None = None
    target: TargetOverride | None = None
    label: str = ""


class Protocol(_Table):
    """A whole protocol file."""

    name: Annotated[str, msgspec.Meta(min_length=1, max_length=80)]
    trials: Annotated[tuple[Trial, ...], msgspec.Meta(min_length=1)]
    description: str = ""
    subject: str = ""
    """The default subject id (the page or ``experiment load`` may set another)."""
    seed: int = 0
    """Seeds the order and every target motion: the same file gives the same session."""
    randomise: bool = True
    """Shuffle the conditions (after repeats) from ``seed``; a condition's practice runs stay before it."""
    practice: Count = 0
    """Practice runs before each condition's run; every run is recorded and rated, the best one kept (MS-05)."""
    input: Literal["thc", "onscreen", "keys"] = "keys"
    """What the subject drives the tool with: the THC (any source that drives it: a device, the on-screen
    gizmo), the EXPERIMENT page's slider, or two keys of discrete velocity (MS-05)."""
    key_step: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.5
    """``keys``: one press changes the velocity command by this fraction of full deflection."""
    arm: Literal["fts_left", "fts_right"] = "fts_left"
    axis: Literal["x", "y", "z"] = "y"
    """The axis of the target's motion and of the command, in the FTS body frame."""
    scale: Literal["coarse", "vernier"] = "coarse"
    duration_s: Annotated[float, msgspec.Meta(ge=3.0, le=1800.0)] = 120.0
    """Each run's length (the seed's ran 100 to 300 s); a trial may set its own."""
    countdown_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0)] = 3.0
    """Between START and the run: the condition is set and its delay has reached the display."""
    scored_from_s: NonNegative = 5.0
    """The metrics leave out the run's first seconds (the start-up transient)."""
    zeta: Fraction = 0.5
    """The damping the MS-04 bound is reported at (the summary also draws 0.1, 0.5, 0.9)."""
    target: TargetMotion = TargetMotion()

    def __post_init__(self) -> None:
        if self.subject and not SUBJECT_PATTERN.match(self.subject):
            raise ValueError(f"subject {self.subject!r}: letters, digits and _ . - only, at most 40")
        if self.runs_total > MAX_RUNS:
            raise ValueError(f"the trials make {self.runs_total} runs, at most {MAX_RUNS}")
        for i, trial in enumerate(self.trials):
            if self.scored_from_s >= self.duration_for(trial):
                raise ValueError(f"scored_from_s ({self.scored_from_s} s) leaves nothing of trials[{i}]'s "
                                 f"{self.duration_for(trial)} s run to score")
            try:
                self.target_for(trial)  # a trial's override must make a valid motion too
            except ValueError as exc:
                raise ValueError(f"trials[{i}].target: {exc}") from None

    # --- what the file means -------------------------------------------------------------------------

    def practice_for(self, trial: Trial) -> int:
        return self.practice if trial.practice is None else trial.practice

    def duration_for(self, trial: Trial) -> float:
        return self.duration_s if trial.duration_s is None else trial.duration_s

    def target_for(self, trial: Trial) -> TargetMotion:
        """The protocol's target with the trial's changes.

        Raises:
            ValueError: If the combination is not a valid motion.
        """
        if trial.target is None:
            return self.target
        changes = {f: v for f in trial.target.__struct_fields__ if (v := getattr(trial.target, f)) is not None}
        return msgspec.structs.replace(self.target, **changes)

    @property
    def runs_total(self) -> int:
        return sum(t.repeats * (1 + self.practice_for(t)) for t in self.trials)

    def plan(self) -> tuple[PlannedRun, ...]:
        """Every run of a session, in order: the conditions (repeats expanded) shuffled from ``seed`` when
        ``randomise``, each preceded by its practice runs."""
        # Numbered before the shuffle: a condition's number names it in the protocol's order (the contract's
        # ExperimentCondition.condition), whatever order the seed runs it in.
        conditions = [(n, i, trial) for n, (i, trial) in
                      enumerate(((i, t) for i, t in enumerate(self.trials) for _ in range(t.repeats)), 1)]
        if self.randomise:
            random.Random(f"order/{self.seed}").shuffle(conditions)
        runs: list[PlannedRun] = []
        for number, index, trial in conditions:
            attempts = 1 + self.practice_for(trial)
            target = self.target_for(trial)
            for attempt in range(1, attempts + 1):
                condition = msg.ExperimentCondition(
                    condition=number, attempt=attempt, attempts=attempts, loop_delay_s=trial.loop_delay_s,
                    predictor=trial.predictor, filter=trial.filter, rate_limit=trial.rate_limit,
                    max_hz=target.max_hz, duration_s=self.duration_for(trial), input=self.input)
                runs.append(PlannedRun(len(runs) + 1, index, condition, target,
                                       motion_seed=f"target/{self.seed}/{len(runs) + 1}", label=trial.label))
        return tuple(runs)


class PlannedRun(msgspec.Struct, frozen=True):
    """One run of a session's plan."""

    run: int
    """1-based in session order."""
    trial: int
    """0-based index into the protocol's ``trials``."""
    condition: msg.ExperimentCondition
    target: TargetMotion
    motion_seed: str
    """Seeds the run's target motion (:class:`experiments.target.Motion`): every run has its own."""
    label: str = ""


class ProtocolFileError(ValueError):
    """A protocol file that cannot be run: the message names the field and the problem."""


def parse(text: str, source: str = "protocol") -> Protocol:
    """A protocol from TOML text.

    Raises:
        ProtocolFileError: For bad TOML or a field that is missing, unknown, of the wrong type or out of range.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolFileError(f"{source}: not TOML: {exc}") from None
    try:
        protocol = msgspec.convert(data, Protocol)
    except msgspec.ValidationError as exc:
        raise ProtocolFileError(f"{source}: {exc}") from None
    for i, trial in enumerate(protocol.trials):
        if not all(math.isfinite(v) for v in (trial.loop_delay_s, protocol.duration_for(trial))):
            raise ProtocolFileError(f"{source}: trials[{i}] has a value that is not finite")
    return protocol


def load(path: str | Path) -> Protocol:
    """A protocol file.

    Raises:
        ProtocolFileError: As :func:`parse`; also for a file that cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolFileError(f"{p}: cannot read it: {exc}") from None
    return parse(text, str(p))


def library() -> dict[str, Path]:
    """The protocols in :data:`LIBRARY`, by name (the file's stem), sorted."""
    return {p.stem: p for p in sorted(LIBRARY.glob("*.toml"))}
