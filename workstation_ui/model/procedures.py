"""Procedures at the station (issue 7): the PROC page's switches, the graphical review's status and the step
list the primary display shows.

Everything here is derived, never stored, from three sources: the robot side's listing (the ``procedure``
verb's ``list`` action: titles, E-moves, steps, confirmation points), ``fts/state`` ``procedure`` (the run),
and the station's own graphical review (seed WH: "graphics generated review of task sequences": the whole
procedure played on the station's local model before it is executed; ``workstation_ui/review.py`` runs it,
this module only sees its :class:`ReviewStatus`). Pure: no viser, zenoh or mujoco.

The rule the seed's review exists for: **RUN is enabled only after a successful review of that procedure**,
from the robot's state as it still is (a review of a world that has since changed proves nothing).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from server.protocol import messages as msg
from workstation_ui.model.panel_types import MAX_LEGEND_CHARS

ACTIVE = ("running", "paused", "confirm", "manual")
"""Run states in which the procedure service holds the robot: pause, abort and (at a point) confirm apply."""
FINISHED = ("done", "failed", "aborted")
REVIEW_BUSY = ("starting", "running")
"""Review states while its thread still plays the procedure."""
PROC_ACTIONS = ("review", "run", "pause", "resume", "confirm", "abort")
"""``proc:`` arguments on the PROC page."""

REVIEW_JOINT_TOL_RAD = math.radians(0.3)
"""A review stands while no joint has moved more than this since it was seeded (assumption: servo jitter at
hold is far below it; 0.3 deg at the RMS shoulder is 8 cm at the tip, about the fly-to's arrival tolerance)."""
REVIEW_OBJECT_TOL_M = 0.01
"""Nor any ORU more than this (the ``object_at`` condition's own 1 cm)."""


@dataclass(frozen=True)
class StepInfo:
    """One step as the listing gives it."""

    emove: str
    title: str
    verb: str
    confirm: bool
    """A marked point: the run waits here for CONFIRM (``confirm = true``, or a ``confirm`` step)."""


DEFAULT_BAY = "Orbiter payload bay"
"""The service-bay level of a procedure whose file names none (every procedure of the library works in it)."""


@dataclass(frozen=True)
class ProcedureInfo:
    """One procedure of the robot side's listing (``procedure`` ``list``)."""

    name: str
    title: str
    purpose: str
    preconditions: tuple[str, ...]
    steps: tuple[StepInfo, ...]
    bay: str = DEFAULT_BAY
    """The NASREM service-bay level it works at (the procedure file's ``bay``; DIGEST 4.1)."""

    @classmethod
    def from_listing(cls, obj: Any) -> ProcedureInfo:
        """Reads one entry of the ``list`` reply.

        Raises:
            ValueError: For an entry that is not a procedure description (naming what is wrong).
        """
        if not isinstance(obj, dict) or not isinstance(obj.get("name"), str) or not obj["name"]:
            raise ValueError(f"a procedure listing entry needs a name: {obj!r:.80}")
        steps = obj.get("steps", [])
        if not isinstance(steps, list):
            raise ValueError(f"procedure {obj['name']}: steps must be a list")
        out = []
        for i, s in enumerate(steps):
            if not isinstance(s, dict):
                raise ValueError(f"procedure {obj['name']} step {i + 1}: not an object")
            # A confirm step waits for the operator whatever its flag says (procedures/runner.py).
            out.append(StepInfo(str(s.get("emove", "")), str(s.get("title", s.get("verb", ""))),
                                str(s.get("verb", "")), bool(s.get("confirm", False)) or s.get("verb") == "confirm"))
        pre = obj.get("preconditions", [])
        bay = obj.get("bay")
        return cls(obj["name"], str(obj.get("title", obj["name"])), str(obj.get("purpose", "")),
                   tuple(str(p) for p in pre) if isinstance(pre, list) else (), tuple(out),
                   bay if isinstance(bay, str) and bay else DEFAULT_BAY)

    def emoves(self) -> list[tuple[str, list[int]]]:
        """The E-moves in order, each with the indices of its steps (the NASREM E-move level, DIGEST 4.1)."""
        out: list[tuple[str, list[int]]] = []
        for i, step in enumerate(self.steps):
            if not out or out[-1][0] != step.emove:
                out.append((step.emove, []))
            out[-1][1].append(i)
        return out


@dataclass(frozen=True)
class ReviewStatus:
    """Where the station's graphical review of one procedure is (written by its thread, read by the model).

    ``state``: ``starting`` (building the local robot side), ``running``, ``done``, ``failed`` or
    ``cancelled``. Times are review (sim) seconds; ``wall_s`` is what the review itself took.
    """

    review_id: int
    name: str
    state: str = "starting"
    step: int = 0
    steps: int = 0
    emove: str = ""
    step_title: str = ""
    message: str = ""
    sim_s: float = 0.0
    wall_s: float = 0.0
    speed: float = 0.0
    step_elapsed_s: float = 0.0
    """Review seconds the current step has run."""
    durations: tuple[float, ...] = ()
    """Review seconds each finished step took: what the step bar of the real run is measured against."""
    confirms: int = 0
    """Confirmation points the review passed (it confirms each itself, the run will wait at each)."""
    min_clearance_m: float | None = None
    """The closest any part came to anything a clearance rule covers over the review (issue 16), and where:"""
    min_clearance_at: str = ""
    min_clearance_pair: tuple[str, str] | None = None
    """That approach's moving part and what it came close to (``("fts_body", "stow_slot")``), and the stop
    distance of the rule that covers it:"""
    min_clearance_stop_m: float | None = None
    refused: str = ""
    """Why a clearance rule refuses what was reviewed (a stop distance broken, or the motion blocked), without
    the step it happened at; empty while none does."""

    @property
    def busy(self) -> bool:
        return self.state in REVIEW_BUSY

    @property
    def progress(self) -> float:
        return 1.0 if self.state == "done" else (self.step / self.steps if self.steps else 0.0)


class Reviewer(Protocol):
    """What the model asks of the station's review (workstation_ui/review.py ``ProcedureReview``)."""

    def start(self, review_id: int, name: str, listed: ProcedureInfo, state: msg.State) -> None:
        """Plays procedure ``name`` on a local robot side seeded from ``state``; one review at a time, so a
        new one replaces any still running."""
        ...

    def cancel(self) -> None:
        """Stops the review that runs, if one does."""
        ...


@dataclass(frozen=True)
class ReviewSeed:
    """The robot as a review started from it: what must still hold for the review to stand."""

    q: Mapping[str, float]
    objects: Mapping[str, tuple[float, float, float]]
    grasped: Mapping[str, str | None]
    latched: Mapping[str, str | None]
    estop: bool

    @classmethod
    def of(cls, state: msg.State) -> ReviewSeed:
        objects = {name: (float(p[0]), float(p[1]), float(p[2])) for name, p in state.poses.items()
                   if name in ("oru", "oru_spare")}
        return cls({n: j.q for n, j in state.joints.items()}, objects, dict(state.grasped), dict(state.latched),
                   state.estop)

    def changed_in(self, state: msg.State) -> str | None:
        """None while ``state`` is still the world the review played, else what changed."""
        if state.estop != self.estop:
            return "the emergency stop changed"
        if dict(state.grasped) != dict(self.grasped) or dict(state.latched) != dict(self.latched):
            return "what the hands hold or the latches hold changed"
        worst, by = None, 0.0
        for name, q in self.q.items():
            sample = state.joints.get(name)
            if sample is not None and abs(sample.q - q) > max(by, REVIEW_JOINT_TOL_RAD):
                worst, by = name, abs(sample.q - q)
        if worst is not None:
            return f"{worst} moved {math.degrees(by):.1f} deg"
        for name, p in self.objects.items():
            pose = state.poses.get(name)
            if pose is not None:
                d = math.dist(p, pose[:3])
                if d > REVIEW_OBJECT_TOL_M:
                    return f"{name} moved {d * 100:.1f} cm"
        return None


def procedure_label(name: str, labels: Mapping[str, Sequence[str]] | None = None) -> tuple[str, ...]:
    """The legend of a procedure's switch: ``[procedure_labels]`` in panel.toml, else its name's words packed
    into at most 3 lines of 7 characters (a word longer than a line is cut)."""
    if labels and name in labels:
        return tuple(labels[name])
    lines: list[str] = []
    for whole in name.upper().replace("-", "_").split("_"):
        word = whole[:MAX_LEGEND_CHARS]
        if not word:
            continue
        if lines and len(lines[-1]) + 1 + len(word) <= MAX_LEGEND_CHARS:
            lines[-1] += f" {word}"
        elif len(lines) < 3:
            lines.append(word)
    return tuple(lines) or ("--",)


@dataclass(frozen=True)
class ProcedureControls:
    """The PROC page's switches derived from what the station knows (never stored; the PROC actions ask it).

    Args:
        names: The procedures in switch order (``fts/info`` ``procedures``).
        listing: The robot side's descriptions by name, None until the ``list`` reply came.
        selected: The procedure selected on the page.
        run: ``fts/state`` ``procedure`` (the run on the robot side, this station's or anyone's).
        review: The latest review (of the selected procedure; the model drops the others).
        review_changed: Why the selected procedure's successful review no longer stands, or None.
        can_review: A reviewer exists and telemetry is there to seed it from.
    """

    names: tuple[str, ...]
    listing: Mapping[str, ProcedureInfo] | None
    selected: str | None
    run: msg.ProcedureStatus | None
    review: ReviewStatus | None
    review_changed: str | None = None
    can_review: bool = True

    @property
    def run_active(self) -> bool:
        return self.run is not None and self.run.state in ACTIVE

    @property
    def running_selected(self) -> bool:
        return self.run_active and self.run is not None and self.run.name == self.selected

    @property
    def reviewing(self) -> bool:
        return self.review is not None and self.review.busy and self.review.name == self.selected

    @property
    def reviewed(self) -> bool:
        """The selected procedure has a successful review that still stands: RUN may start it."""
        return (self.review is not None and self.review.state == "done" and self.review.name == self.selected
                and self.review_changed is None)

    def slot(self, index: int) -> str | None:
        return self.names[index] if 0 <= index < len(self.names) else None

    def run_blocked(self) -> str | None:
        """Why RUN would not start the selected procedure now, or None if it would."""
        if self.selected is None:
            return "select a procedure"
        if self.run_active and not self.running_selected:
            return f"{self.run.name if self.run else ''} is running: abort it first"
        if self.running_selected:
            return None
        if self.reviewing:
            return "the review is still playing"
        if self.review is None or self.review.name != self.selected or self.review.state != "done":
            return "REVIEW it first (graphical review of the whole sequence before execution)"
        if self.review_changed is not None:
            return f"the robot changed since the review ({self.review_changed}): REVIEW again"
        return None

    def enabled(self, action: str) -> bool:
        state = self.run.state if self.run is not None else None
        if action == "review":
            return (self.can_review and self.selected is not None and self.listing is not None
                    and self.selected in self.listing and not self.run_active)
        if action == "run":
            return self.run_blocked() is None
        if action == "pause":
            return state in ACTIVE
        if action == "resume":
            return state == "paused"
        if action == "confirm":
            return state == "confirm"
        if action == "abort":
            return self.run_active or (self.review is not None and self.review.busy)
        return False

    def switch_state(self, action: str) -> str:
        """``latched``, ``lit``, ``unlit`` or ``disabled`` for a ``proc:`` switch."""
        if not self.enabled(action):
            return "disabled"
        state = self.run.state if self.run is not None else None
        if action == "review":
            return "latched" if self.reviewing else "lit" if self.reviewed else "unlit"
        if action == "run":
            return "latched" if self.running_selected else "unlit"
        if action == "pause":
            return "latched" if state == "paused" else "unlit"
        if action in ("resume", "confirm"):
            return "lit"  # only enabled when it is what the run waits for
        return "unlit"

    def select_state(self, index: int) -> str:
        """The state of the switch selecting the procedure in slot ``index``: latched while selected, lit
        while the robot side runs it (started here or anywhere), disabled for an empty slot."""
        name = self.slot(index)
        if name is None:
            return "disabled"
        if name == self.selected:
            return "latched"
        return "lit" if self.run_active and self.run is not None and self.run.name == name else "unlit"

    def status_label(self) -> str:
        """MAIN's PROC switch, second line (7 characters): the run's state, REVIEW while one plays, or --."""
        if self.run_active and self.run is not None:
            return self.run.state.upper()[:MAX_LEGEND_CHARS]
        if self.review is not None and self.review.busy:
            return "REVIEW"
        if self.run is not None and self.run.state in FINISHED:
            return self.run.state.upper()[:MAX_LEGEND_CHARS]
        return "--"


@dataclass(frozen=True)
class StepRow:
    index: int
    emove: str
    title: str
    verb: str
    confirm: bool
    status: str
    """``done``, ``current``, ``waiting`` (current, at a confirmation point or paused), ``failed``, ``pending``."""
    expected_s: float | None = None
    """How long the review took for it."""


@dataclass(frozen=True)
class ProcedureDisplay:
    """What the primary display shows beside the monitor while a procedure is selected, reviewed or run."""

    name: str
    title: str
    purpose: str
    preconditions: tuple[str, ...]
    source: str
    """``run`` (the robot side's run), ``review`` (the station's review) or ``selected`` (neither yet)."""
    state: str
    headline: str
    message: str
    steps: tuple[StepRow, ...]
    step: int
    progress: float
    step_progress: float | None
    step_label: str
    run_note: str
    """Whether RUN is enabled and why not."""
    failed: bool = False
    done: bool = False
    emoves: tuple[tuple[str, tuple[int, ...]], ...] = field(default=())
    bay: str = DEFAULT_BAY
    note_tone: str = "idle"
    """The run note's: ``ok`` when RUN may start it or it runs, ``idle`` otherwise (a next step, not an error)."""

    @property
    def tone(self) -> str:
        """How the headline reads (:func:`outcome_tone` of the state): ``ok`` (done), ``bad`` (failed, aborted),
        ``warn`` (cancelled, waiting for the operator), ``busy`` (under way), ``idle`` (selected only)."""
        return outcome_tone(self.state)

    def tree(self) -> TaskTree:
        """The step list as the NASREM levels (DIGEST 4.1): service bay > task > E-moves > primitives."""
        return task_tree(self)


def outcome_tone(state: str) -> str:
    """Green is for success only (issue 20: "REVIEW 6x · failed" was shown in green)."""
    if state == "done":
        return "ok"
    if state in ("failed", "aborted"):
        return "bad"
    if state in ("cancelled", "confirm", "paused", "manual"):
        return "warn"
    return "idle" if state == "selected" else "busy"


@dataclass(frozen=True)
class EMoveNode:
    """One E-move of the tree: its primitives (steps) and whether it shows them."""

    index: int
    name: str
    status: str
    """``done`` (every step), ``failed``, ``current`` (holds the current step), ``pending``."""
    steps: tuple[StepRow, ...]
    expanded: bool
    """Open in the list: the E-move at work and the next one, every one while only selected; the others fold to
    one line, so a long procedure (the ORU changeout's 36 steps) keeps the current step in view."""
    confirms: int


@dataclass(frozen=True)
class TaskTree:
    """The NASREM levels of the procedure shown: ``bay`` (service bay) > ``task`` (the procedure) > E-moves >
    primitives, each level with its status."""

    bay: str
    task: str
    status: str
    emoves: tuple[EMoveNode, ...]


def task_tree(d: ProcedureDisplay) -> TaskTree:
    groups = d.emoves or (("", tuple(r.index for r in d.steps)),)
    current = next((g for g, (_, ix) in enumerate(groups) if d.step in ix), len(groups))
    nodes = []
    for g, (name, indices) in enumerate(groups):
        rows = tuple(d.steps[i] for i in indices if i < len(d.steps))
        statuses = {r.status for r in rows}
        status = ("done" if statuses == {"done"} else "failed" if "failed" in statuses
                  else "current" if statuses & {"current", "waiting"} else "pending")
        expanded = d.source == "selected" or g in (current, current + 1) or status == "failed"
        nodes.append(EMoveNode(g, name, status, rows, expanded, sum(r.confirm for r in rows)))
    return TaskTree(d.bay, d.title, d.state, tuple(nodes))


def _rows(info: ProcedureInfo | None, status_steps: int, step: int, state: str,
          expected: Sequence[float] | None) -> tuple[StepRow, ...]:
    steps = info.steps if info is not None else tuple(StepInfo("", f"step {i + 1}", "", False)
                                                      for i in range(status_steps))
    rows = []
    for i, s in enumerate(steps):
        if state == "done" or i < step:
            status = "done"
        elif i == step:
            status = ("failed" if state in ("failed", "aborted")
                      else "waiting" if state in ("confirm", "paused", "manual")
                      else "current" if state == "running" else "pending")
        else:
            status = "pending"
        exp = float(expected[i]) if expected is not None and i < len(expected) else None
        rows.append(StepRow(i, s.emove, s.title, s.verb, s.confirm, status, exp))
    return tuple(rows)


def build_display(controls: ProcedureControls, expected: Mapping[str, Sequence[float]],
                  run_step_elapsed_s: float | None) -> ProcedureDisplay | None:
    """The step list and progress of the procedure to show: the run while one is active (whoever started
    it), else the selected procedure's review, else the selected procedure's last run or its bare list.

    Args:
        controls: The PROC page's state.
        expected: Review seconds per step of each procedure reviewed successfully (kept after its run
            consumed the review, so the run's step bar has something to measure against).
        run_step_elapsed_s: Seconds since the run's current step began, as this station saw it.
    """
    run, review, listing = controls.run, controls.review, controls.listing or {}
    if run is not None and run.state in ACTIVE:
        source, name = "run", run.name
    elif controls.selected is not None and review is not None and review.name == controls.selected:
        source, name = "review", controls.selected
    elif controls.selected is not None:
        source = "run" if run is not None and run.name == controls.selected and run.state in FINISHED else "selected"
        name = controls.selected
    else:
        return None
    info = listing.get(name)
    exp = expected.get(name)
    step_progress: float | None = None
    if source == "run" and run is not None:
        state, step, steps = run.state, run.step, run.steps
        progress = 1.0 if state == "done" else run.progress
        message = run.message
        headline = f"RUN · {state}"
        elapsed = run_step_elapsed_s if state in ("running", "manual") else None
        want = exp[step] if exp is not None and step < len(exp) else None
        if state == "confirm":
            step_label = "waiting for CONFIRM"
        elif state == "paused":
            step_label = "paused: RESUME to carry on"
        elif state == "manual":
            step_label = "under manual control: hand the arm back"
        elif state in FINISHED:
            step_label = state
        elif elapsed is not None and want:
            step_progress = min(1.0, elapsed / want)
            step_label = f"{elapsed:.1f} s of ~{want:.1f} s (as reviewed)"
        else:
            step_label = f"{elapsed or 0.0:.1f} s"
    elif source == "review" and review is not None:
        state, step, steps = review.state, review.step, review.steps
        progress = review.progress
        message = review.message
        headline = f"REVIEW {review.speed:g}x · {state}" if review.speed else f"REVIEW · {state}"
        want = exp[step] if exp is not None and step < len(exp) else None
        if review.busy and want:
            step_progress = min(1.0, review.step_elapsed_s / want)
            step_label = f"{review.step_elapsed_s:.1f} s of ~{want:.1f} s (review time)"
        elif review.busy:
            step_label = f"{review.step_elapsed_s:.1f} s (review time)"
        else:
            step_label = state
    else:
        state, step, steps, progress = "selected", 0, len(info.steps) if info else 0, 0.0
        message, headline, step_label = "", "SELECTED · not reviewed", ""
    blocked = controls.run_blocked() if name == controls.selected else "select it to run it"
    note_tone = "ok"
    if controls.running_selected:
        note = "running"
    elif blocked is None:
        note = "reviewed: RUN enabled"
    elif source == "review" and state in ("failed", "cancelled"):
        note, note_tone = f"review {state}: REVIEW again before RUN", "idle"
    elif source == "run" and state in FINISHED and (review is None or review.name != name):
        # The run is over and its review used up: what comes next, not an error (issue 20).
        note, note_tone = f"run {state}; REVIEW it again before the next run", "idle"
    else:
        note, note_tone = f"RUN disabled: {blocked}", "idle"
    rows = _rows(info, steps, step, state, exp)
    return ProcedureDisplay(
        name=name, title=info.title if info else (run.title if run is not None and run.name == name else name),
        purpose=info.purpose if info else "", preconditions=info.preconditions if info else (), source=source,
        state=state, headline=headline, message=message, steps=rows, step=step, progress=progress,
        step_progress=step_progress, step_label=step_label, run_note=note, failed=state in ("failed", "aborted"),
        done=state == "done", emoves=tuple((e, tuple(ix)) for e, ix in (info.emoves() if info else [])),
        bay=info.bay if info else DEFAULT_BAY, note_tone=note_tone)
