"""Runs a procedure against the robot side through the bus contract, step by step (seed DIGEST 2.10: an
operator can superpose manual control on an autonomous sequence).

:class:`Runner` is a non-blocking state machine: :meth:`Runner.tick` takes the latest ``fts/state`` and
sends whatever the current step needs through ``send`` (a function returning a Future of the reply). The
same runner therefore drives the live robot (procedures/service.py, ``fts-client run-procedure``) and a
local model faster than real time (the graphical review, and the tests).

- Each step sends its commands once, then waits for its completion condition in telemetry (a tool goal
  ``arrived``, an object held, a camera pointed). A refused command or a ``stalled`` goal fails the run
  with the reason; every arm is then put in hold.
- ``confirm`` steps, and steps marked ``confirm = true``, wait for the operator's :meth:`confirm`.
- :meth:`pause` holds before the next command; :meth:`resume` carries on; :meth:`abort` puts every arm in
  hold and ends the run.
- Manual superposition: if the operator takes an arm the current step drives out of the mode the step
  needs (say, into ``cartesian`` to nudge it with the hand controllers), the runner waits (``manual``);
  when the arm is handed back (its mode restored), the step starts again from where the arm actually is.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from procedures.conditions import Sites, condition_holds
from procedures.model import Procedure, Step
from procedures.verbs import VERBS, Blocked
from server.protocol import messages as msg
from server.protocol.vocabulary import ARMS

Send = Callable[[str, dict[str, Any]], "Future[msg.Reply]"]

GOAL_VERBS = ("move_tool", "fly_to")
"""Bus commands whose reply names the goal a step then waits for in telemetry."""


@dataclass
class Status:
    """What ``fts/procedure/status`` and ``fts/state`` ``procedure`` report."""

    name: str
    title: str
    state: str = "idle"  # idle | running | paused | confirm | manual | done | failed | aborted
    step: int = 0
    steps: int = 0
    emove: str = ""
    step_title: str = ""
    message: str = ""
    log: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "title": self.title, "state": self.state, "step": self.step, "steps": self.steps,
                "emove": self.emove, "step_title": self.step_title, "message": self.message,
                "progress": self.step / self.steps if self.steps else 0.0}


class Runner:
    """One run of one procedure.

    Args:
        procedure: What to run.
        send: Sends a command (verb, body) and returns a Future of its reply; the runner adds nothing to
            the body, so the caller stamps ``station``.
        sites: World poses (R, p) of the scene's sites the procedure names (fixed structure: receptacle,
            stow slot), from the robot side's ``Info.sites``.
        clock: Seconds, for ``wait`` steps.
    """

    def __init__(self, procedure: Procedure, send: Send, sites: Sites,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.procedure = procedure
        self._send = send
        self.sites = sites
        self._clock = clock
        self._steps = procedure.steps
        self.status = Status(procedure.name, procedure.title, steps=len(self._steps))
        self._started = False
        self._pending: list[Future[msg.Reply]] = []
        self._step_started_at = 0.0
        self._confirmed = False
        self._ask = False  # a clearance rule blocked the step: it waits for CONFIRM as a confirmation point does
        self._goal_position: np.ndarray | None = None

    # --- operator controls (call from the thread that ticks) ----------------------------------------------

    def start(self, state: msg.State) -> None:
        """Checks the preconditions and starts.

        Raises:
            RuntimeError: If a precondition does not hold (the message says which and why).
        """
        for cond in self.procedure.preconditions:
            why = condition_holds(cond, state, self.sites)
            if why is not None:
                raise RuntimeError(f"precondition {cond.text!r} does not hold: {why}")
        self.status.state = "running"
        self.log(f"started {self.procedure.name}")

    def pause(self) -> None:
        if self.status.state in ("running", "confirm", "manual"):
            self.status.state = "paused"

    def resume(self) -> None:
        if self.status.state == "paused":
            self.status.state = "running"

    def confirm(self) -> None:
        if self.status.state == "confirm":
            self._confirmed = True
            self.status.state = "running"

    def abort(self, why: str = "aborted by the operator") -> None:
        if self.status.state in ("done", "failed", "aborted"):
            return
        self._hold_all()
        self.status.state = "aborted"
        self.status.message = why
        self.log(why)

    @property
    def finished(self) -> bool:
        return self.status.state in ("done", "failed", "aborted", "idle")

    @property
    def blocked(self) -> bool:
        """Whether the run waits for the operator because a clearance rule stopped its step."""
        return self._ask and self.status.state == "confirm"

    # --- the state machine -------------------------------------------------------------------------------

    def tick(self, state: msg.State) -> None:
        """Advances the run on the latest telemetry; never blocks."""
        st = self.status
        if st.state in ("idle", "done", "failed", "aborted", "paused"):
            return
        if state.estop:
            self.fail("emergency stop")
            return
        for fut in list(self._pending):
            if fut.done():
                self._pending.remove(fut)
                reply = fut.result() if fut.exception() is None else msg.Reply(ok=False, error=str(fut.exception()))
                if not reply.ok:
                    self.fail(f"{st.step_title}: {reply.error}")
                    return
        if st.step >= len(self._steps):
            st.state = "done"
            st.message = "complete"
            self.log("complete")
            return
        emove_index, step = self._steps[st.step]
        st.emove = self.procedure.emoves[emove_index].name
        st.step_title = step.title
        verb = VERBS.get(step.verb)
        if verb is None:  # a Step built by hand; the loader refuses unknown verbs
            self.fail(f"{step.title}: unknown verb {step.verb}")
            return
        if not self._started:
            if (step.waits_for_operator or self._ask) and not self._confirmed:
                st.state = "confirm"
                if not self._ask:  # a blocked step keeps the reason it was stopped for
                    st.message = str(step.args.get("prompt", f"confirm: {step.title}"))
                return
            self._confirmed = False
            self._ask = False
            st.state = "running"
            st.message = ""
            self._begin(step, state)
            return
        # Manual superposition: the operator took an arm out of the step's mode.
        needed = verb.mode
        if needed is not None:
            taken = [a for a in step.arms if state.mode.get(a) != needed]
            if taken:
                if st.state != "manual":
                    st.state = "manual"
                    st.message = f"{', '.join(taken)} under manual control; hand back by selecting {needed}"
                return
            if st.state == "manual":
                st.state = "running"
                st.message = "handed back: resuming from the arm's actual state"
                self.log(st.message)
                self._begin(step, state)  # from where the arm is now
                return
        if self._pending:
            return
        verdict = verb.done(self, step, state)
        if isinstance(verdict, Blocked):
            # The arm holds where the rule stopped it; CONFIRM begins the step again from there (the operator may
            # have cleared the way, or set CLEARANCE INHIBIT), ABORT ends the run.
            st.state = "confirm"
            st.message = f"{step.title}: {verdict}; confirm to try the step again, or abort"
            self.log(f"blocked: {st.message}")
            self._started = False
            self._confirmed = False
            self._ask = True
            return
        if verdict is True:
            self.log(f"done: {step.title}")
            st.step += 1
            self._started = False
        elif isinstance(verdict, str):
            self.fail(f"{step.title}: {verdict}")

    def _begin(self, step: Step, state: msg.State) -> None:
        self._started = True
        self._step_started_at = self._clock()
        VERBS[step.verb].begin(self, step, state)

    # --- what a step verb may use (procedures.verbs.StepContext) -----------------------------------------

    def cmd(self, verb: str, **body: Any) -> None:
        """Sends one bus command for the current step; a refusal fails the run at the next tick."""
        future = self._send(verb, body)
        if verb in GOAL_VERBS:
            # The goal this step waits for is the one the reply names: until telemetry shows that goal, a
            # status in it is the previous goal's (a state published before the command took effect).
            self._goal_position = None
            future.add_done_callback(self._note_goal)
        self._pending.append(future)

    def elapsed(self) -> float:
        return self._clock() - self._step_started_at

    def is_current(self, position: tuple[float, ...]) -> bool:
        goal = self._goal_position
        return goal is not None and float(np.max(np.abs(np.asarray(position) - goal))) < 1e-6

    def fail(self, why: str) -> None:
        self._hold_all()
        self.status.state = "failed"
        self.status.message = why
        self.log(f"failed: {why}")

    def log(self, text: str) -> None:
        self.status.log.append(text)
        del self.status.log[:-50]

    # --- helpers -------------------------------------------------------------------------------------------

    def _note_goal(self, future: Future[msg.Reply]) -> None:
        reply = future.result() if future.exception() is None else None
        if reply is not None and reply.ok and "position" in reply.data:
            self._goal_position = np.asarray(reply.data["position"], float)

    def _hold_all(self) -> None:
        for arm in ARMS:
            self._send("mode", {"arm": arm, "mode": "hold"})
