"""Procedures on the PROC page (issue 7; seed WH: "graphics generated review of task sequences"): the robot
side's listing, the selection, the local REVIEW and the run's controls. The PROC page's logic is
:class:`~workstation_ui.model.procedures.ProcedureControls`; this model holds what it is derived from."""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future
from typing import Any, ClassVar

from server.protocol import messages as msg
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import COLS, ROWS, PanelFacts
from workstation_ui.model.procedures import (
    ACTIVE,
    PROC_ACTIONS,
    ProcedureControls,
    ProcedureDisplay,
    ProcedureInfo,
    Reviewer,
    ReviewSeed,
    ReviewStatus,
    build_display,
    procedure_label,
)

LIST_RETRY_S = 10.0
"""A procedure listing that failed (no service yet, a lost reply) is asked for again this much later."""


class Procedures(Feature):
    """The procedures this station can select, review and run.

    Args:
        core: The station's shared core.
        reviewer: Plays a procedure on the station's local model (REVIEW); None: no review, so no RUN.
        labels: Legends of the procedure switches by name (``[procedure_labels]``).
    """

    ACTIONS: ClassVar[tuple[type[Action[Procedures]], ...]]

    def __init__(self, core: StationCore, reviewer: Reviewer | None = None,
                 labels: dict[str, tuple[str, ...]] | None = None) -> None:
        self.core = core
        self._reviewer = reviewer
        self.labels = dict(labels or {})
        self.listing: dict[str, ProcedureInfo] | None = None
        self._listing_asked_at: float | None = None
        self._listing_in_flight = False
        self.selected: str | None = None
        self.review: ReviewStatus | None = None
        """The latest review of the selected procedure (None once its run started: a review is used once)."""
        self._review_id = 0
        self._review_seed: ReviewSeed | None = None
        self.review_expected: dict[str, tuple[float, ...]] = {}
        """Review seconds per step of each procedure reviewed successfully: the run's step bar measure."""
        self._run_step: tuple[str, int, str] | None = None
        self._run_step_since: float | None = None
        self._controls_cache: tuple[tuple[Any, ...], ProcedureControls] | None = None

    def names(self) -> tuple[str, ...]:
        """The procedures the robot side offers, in PROC switch order (``fts/info`` ``procedures``)."""
        info = self.core.info
        names = tuple(info.procedures) if info is not None else ()
        return names or tuple(self.listing or ())

    def controls(self) -> ProcedureControls:
        """The PROC page's state now (cached while nothing it depends on changed: a page of switches asks
        for it several times per face)."""
        state = self.core.state
        key = (state, self.review, self.selected, self.listing, self.core.info, self._reviewer)
        cached = self._controls_cache
        if cached is not None and all(a is b for a, b in zip(cached[0], key, strict=True)):
            return cached[1]
        review = self.review
        changed = None
        if review is not None and review.state == "done" and state is not None and self._review_seed is not None:
            changed = self._review_seed.changed_in(state)
        controls = ProcedureControls(
            names=self.names(), listing=self.listing, selected=self.selected,
            run=state.procedure if state is not None else None, review=review, review_changed=changed,
            can_review=self._reviewer is not None and state is not None)
        self._controls_cache = (key, controls)
        return controls

    def display(self) -> ProcedureDisplay | None:
        """The step list and progress the primary display shows, or None with nothing selected or running."""
        return build_display(self.controls(), self.review_expected, self.run_step_elapsed_s())

    def run_step_elapsed_s(self) -> float | None:
        """Seconds since the run's current step began, as this station saw it begin."""
        return None if self._run_step_since is None else max(0.0, self.core.clock() - self._run_step_since)

    def select(self, name: str) -> None:
        """Selects a procedure on the PROC page; a review of another one is cancelled and dropped (its phantom
        would show a sequence that is no longer the one selected).

        Raises:
            KeyError: For a procedure the robot side does not offer.
        """
        if name not in self.names():
            raise KeyError(f"unknown procedure {name!r}; procedures: {', '.join(self.names())}")
        if name == self.selected:
            return
        self._drop_review()
        self.selected = name
        self.core.bump()

    def command(self, action: str) -> Future[msg.Reply] | None:
        """One PROC switch: ``review``, ``run``, ``pause``, ``resume``, ``confirm`` or ``abort``.

        Returns the command's future, or None when nothing was sent (a review is local; a press that would
        only be refused or repeated logs why instead).
        """
        controls = self.controls()
        note = self.core.note
        if action == "review":
            self.start_review()
            return None
        if action == "abort" and self.review is not None and self.review.busy:
            self.cancel_review()
        if action == "run":
            if controls.running_selected:
                return note(f"RUN: {self.selected} is already running")
            blocked = controls.run_blocked()
            if blocked is not None:
                return note(f"RUN: not sent: {blocked}")
            return self.core.send("procedure", {"action": "start", "name": self.selected})
        run = controls.run
        if run is None or not controls.enabled(action) or (action == "abort" and not controls.run_active):
            return None if action == "abort" else note(f"PROCEDURE {action.upper()}: nothing to {action}")
        if action == "pause" and run.state == "paused":
            return note(f"PAUSE: {run.name} is already paused")
        return self.core.send("procedure", {"action": action, "name": run.name})

    def start_review(self) -> None:
        """Plays the selected procedure on the station's local model from the robot as telemetry shows it now
        (REVIEW): one review at a time, a new one replacing any still playing."""
        name, listing, state = self.selected, self.listing, self.core.state
        why = None
        if self._reviewer is None:
            why = "no review on this station"
        elif state is None:
            why = "no telemetry yet"
        elif name is None:
            why = "select a procedure"
        elif listing is None or name not in listing:
            why = "the robot side's listing has not arrived"
        elif not self.controls().enabled("review"):
            why = "a procedure is running"
        if why is not None or self._reviewer is None or state is None or name is None or listing is None:
            self.core.note(f"REVIEW: not started: {why}")
            return
        info = listing[name]
        self._review_id += 1
        self.review = ReviewStatus(self._review_id, name, "starting", steps=len(info.steps),
                                   message="building the station's model of the robot")
        self._review_seed = ReviewSeed.of(state)
        self._reviewer.start(self._review_id, name, info, state)
        self.core.note(f"REVIEW {name}: playing it on the station's model", ok=True)

    def cancel_review(self) -> None:
        """Stops the review that plays (ABORT); what it showed so far stays, marked cancelled."""
        if self._reviewer is not None:
            self._reviewer.cancel()
        if self.review is not None and self.review.busy:
            self.review = dataclasses.replace(self.review, state="cancelled", message="review cancelled")
            self.core.note(f"REVIEW {self.review.name}: cancelled", ok=True)

    def apply_review(self, status: ReviewStatus | None) -> None:
        """Takes the review thread's latest status; one of an older review is ignored."""
        if status is None or self.review is None or status.review_id != self._review_id or status == self.review:
            return
        if self.review.state == "cancelled" and status.state != "cancelled":
            return  # the thread has not seen the cancel yet
        was_busy = self.review.busy
        self.review = status
        self.core.bump()
        if was_busy and not status.busy:
            if status.state == "done":
                self.review_expected[status.name] = status.durations
            self.core.note(f"REVIEW {status.name}: {status.message}", ok=status.state == "done")

    def review_phantom_wanted(self) -> bool:
        """The review phantom shows the selected procedure's review while no run holds the robot (it hides
        when the real run starts)."""
        return (self.review is not None and self.review.name == self.selected
                and self.review.state != "starting" and not self.controls().run_active)

    def _drop_review(self) -> None:
        if self.review is not None and self.review.busy and self._reviewer is not None:
            self._reviewer.cancel()
        self.review = None
        self._review_seed = None

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        p = state.procedure
        if p is not None and p.state in ACTIVE and self.review is not None and self.review.name == p.name:
            self._drop_review()  # the run has started: a review is good for one run, from where it was made
        key = (p.name, p.step, p.state) if p is not None else None
        last_key = self._run_step
        if key != last_key:
            # The step's clock starts when its index changes, or when a confirmation point is answered.
            if key is None or last_key is None or key[:2] != last_key[:2] or \
                    (last_key[2] == "confirm" and key[2] == "running"):
                self._run_step_since = self.core.clock() if key is not None else None
            self._run_step = key
        self._ask_listing()

    def on_info(self, info: msg.Info) -> None:
        self._ask_listing()

    def _ask_listing(self) -> None:
        """Asks the procedure service for its listing (titles, E-moves, steps) once the robot side says it
        offers procedures; again a while after a failure."""
        if self.listing is not None or self._listing_in_flight or not self.names():
            return
        now = self.core.clock()
        if self._listing_asked_at is not None and now - self._listing_asked_at < LIST_RETRY_S:
            return
        self._listing_asked_at = now
        self._listing_in_flight = True
        future = self.core.send("procedure", {"action": "list"})
        future.add_done_callback(lambda f: self.core.post(lambda: self._listed(f.result())))

    def _listed(self, reply: msg.Reply) -> None:
        self._listing_in_flight = False
        if not reply.ok:
            return  # logged with the reply; asked again after LIST_RETRY_S
        try:
            entries = [ProcedureInfo.from_listing(obj) for obj in reply.data.get("procedures", [])]
        except ValueError as exc:
            self.core.note(f"PROCEDURE LIST: malformed: {exc}")
            return
        self.listing = {p.name: p for p in entries}
        self.core.bump()

    def legend_fields(self) -> dict[str, str]:
        return {"proc": self.controls().status_label()}


class SelectProcedure(Action[Procedures]):
    """``proc_select:<slot>``: selects the procedure in that slot of ``fts/info``'s list and names it on the
    face (the procedures come from the robot side at run time); disabled for an empty slot."""

    kind, arity = "proc_select", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0].isdigit() and int(args[0]) < ROWS * COLS:
            return None
        return f"proc_select {args[0]!r} must be a procedure slot 0..{ROWS * COLS - 1}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.controls().slot(int(args[0])) is not None

    def state(self, args: tuple[str, ...]) -> str:
        return self.feature.controls().select_state(int(args[0]))

    def legend(self, args: tuple[str, ...]) -> tuple[str, ...] | None:
        name = self.feature.controls().slot(int(args[0]))
        return None if name is None else procedure_label(name, self.feature.labels)

    def press(self, args: tuple[str, ...]) -> None:
        name = self.feature.controls().slot(int(args[0]))
        if name is not None:
            self.feature.select(name)


class ProcedureSwitch(Action[Procedures]):
    """``proc:<action>``: REVIEW, RUN, PAUSE, RESUME, CONFIRM, ABORT (:meth:`ProcedureControls.switch_state`)."""

    kind, arity = "proc", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        if args[0] in PROC_ACTIONS:
            return None
        return f"unknown procedure action {args[0]!r}; actions: {', '.join(PROC_ACTIONS)}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.controls().enabled(args[0])

    def state(self, args: tuple[str, ...]) -> str:
        return self.feature.controls().switch_state(args[0])

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.command(args[0])


Procedures.ACTIONS = (SelectProcedure, ProcedureSwitch)
