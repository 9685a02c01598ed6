"""Runs a :class:`~voice.language.Plan` against a :class:`Port` (the station's model; a script's client), without
blocking: :meth:`Execution.step` is called on a clock, as the station's refresh does.

- ``then``: the next group starts once every command of this one is accepted and each motion is done (the joint at
  its target or stopped, the tool's goal or the fly-to arrived), within :data:`SETTLE_TIMEOUT_S`;
- ``while``: a group's branches are sent together;
- ``on contact``: the branch waits until an FTS hand touches something (:func:`in_contact`), within
  :data:`CONTACT_TIMEOUT_S`, else the plan stops there, saying so.

A command refused (no authority, a limit, the E-STOP latched) stops the plan: nothing after it is sent, and the
reply says why in the seed's style (ER-05: "command refused: no authority"). Each command's relative target is
resolved from the telemetry of the moment it is sent.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Protocol

from server.protocol import messages as msg
from voice.language import Branch, Command, Plan, Refusal

SETTLE_TIMEOUT_S = 60.0
"""A motion that a ``then`` waits on and that is not done after this long stops the plan (assumption)."""
CONTACT_TIMEOUT_S = 60.0
"""An ``on contact`` branch waits this long for a touch, then the plan stops (assumption)."""
CONTACT_N = 5.0
"""Force (N) on an FTS wrist sensor, tared, that counts as contact (assumption; the load limit is far above)."""
JOINT_TOL = 0.01
"""A joint within this of its target (rad, or m for a gripper) is there."""
STILL_QD = 0.002
"""A joint slower than this (rad/s) half a second after its command has stopped (a gripper closed on a handle)."""


@dataclass(frozen=True)
class Said:
    """One reply: ``text`` for the panel log and a script, ``spoken`` for the speaker (ER-05's short form)."""

    text: str
    spoken: str
    ok: bool = True


class Port(Protocol):
    """What an execution needs of the station (or client) it runs on."""

    def send(self, verb: str, payload: dict[str, Any]) -> Future[msg.Reply]:
        """Sends one bus command as this station (authority, discretes and logging as a PDP key's)."""
        ...

    def local(self, verb: str, payload: Mapping[str, Any]) -> str | None:
        """Does a station function (``route``, ``ack``, ``review``, ``select``); why not, or None."""
        ...

    def telemetry(self) -> tuple[msg.State | None, msg.Info | None]:
        """The latest state and ``fts/info``."""
        ...


def in_contact(state: msg.State | None) -> bool:
    """An FTS hand touches something: a guarded move stopped on contact, a wrist sensor reads :data:`CONTACT_N`, or
    the robot side reports a contact."""
    if state is None:
        return False
    if any(goal.status == "contact" for goal in state.goals.values()):
        return True
    for sensor in ("fts_left", "fts_right"):
        w = state.wrench.get(sensor)
        if w is not None and math.sqrt(sum(f * f for f in w.force)) >= CONTACT_N:
            return True
    return any(a.id.startswith("contact/fts") for a in state.cw)


def short_reason(error: str) -> str:
    """A robot side's refusal as a speaker says it (ER-05: "command refused: no authority")."""
    low = error.lower()
    for needle, spoken in (("authority", "no authority"), ("emergency stop", "emergency stop latched"),
                           ("outside its limits", "beyond the joint limit"), ("rate limited", "too many commands"),
                           ("mode", "wrong mode"), ("reach", "out of reach"), ("timed out", "no reply"),
                           ("no reply", "no reply"), ("at most", "too many lights")):
        if needle in low:
            return spoken
    return "refused"


@dataclass
class _Branch:
    branch: Branch
    started: float
    sent: list[tuple[Command, dict[str, Any], Future[msg.Reply] | None]] = field(default_factory=list)
    accepted_at: float | None = None
    done: bool = False


class Execution:
    """One plan running on a port.

    Args:
        plan: What to run (already compiled; its commands are resolved again as they are sent).
        port: Where commands go and telemetry comes from.
        now: The clock's time at the start.
        reply: Called with each reply as it happens.
    """

    def __init__(self, plan: Plan, port: Port, now: float, reply: Callable[[Said], None] | None = None) -> None:
        self.plan = plan
        self.port = port
        self.replies: list[Said] = []
        self._reply = reply
        self._group = -1
        self._branches: list[_Branch] = []
        self.finished = False
        self.ok = True
        self._next_group(now)

    def _say(self, said: Said) -> None:
        self.replies.append(said)
        if self._reply is not None:
            self._reply(said)

    def _fail(self, text: str, spoken: str) -> None:
        rest = self._group < len(self.plan.steps) - 1
        self._say(Said(f"command refused: {text}" + ("; the rest of the command was dropped" if rest else ""),
                       f"command refused: {spoken}", ok=False))
        self.finished, self.ok = True, False

    def _next_group(self, now: float) -> None:
        self._group += 1
        if self._group >= len(self.plan.steps):
            self.finished = True
            if len(self.plan.steps) > 1:
                self._say(Said(f"{self.plan.meaning}: complete", "complete"))
            return
        self._branches = [_Branch(b, now) for b in self.plan.steps[self._group]]
        for b in self._branches:
            if not b.branch.on_contact:
                self._send(b, now)
                if self.finished:
                    return
            else:
                self._say(Said(f"{b.branch.meaning}: waiting for contact", "waiting"))

    def _send(self, b: _Branch, now: float) -> None:
        state, info = self.port.telemetry()
        try:
            resolved = [(c, c.resolve(state, info)) for c in b.branch.commands]
        except Refusal as exc:
            self._fail(exc.reason, exc.spoken)
            return
        for command, payload in resolved:
            if command.local:
                why = self.port.local(command.verb, payload)
                if why is not None:
                    self._fail(f"{command.meaning}: {why}", short_reason(why))
                    return
                b.sent.append((command, payload, None))
            else:
                b.sent.append((command, payload, self.port.send(command.verb, payload)))

    def step(self, now: float) -> None:
        """Advances the plan: replies that arrived, contact, motions done, the next group."""
        if self.finished:
            return
        state, _ = self.port.telemetry()
        last_group = self._group == len(self.plan.steps) - 1
        for b in self._branches:
            if b.done:
                continue
            if not b.sent:
                if in_contact(state):
                    self._say(Said(f"{b.branch.meaning}: contact", "contact"))
                    self._send(b, now)
                    if self.finished:
                        return
                elif now - b.started >= CONTACT_TIMEOUT_S:
                    self._fail(f"no contact within {CONTACT_TIMEOUT_S:g} s for {b.branch.meaning}", "no contact")
                    return
                continue
            if b.accepted_at is None:
                futures = [f for _, _, f in b.sent if f is not None]
                if not all(f.done() for f in futures):
                    continue
                for command, _, f in b.sent:
                    if f is not None and not f.result().ok:
                        error = f.result().error or "refused"
                        self._fail(f"{command.meaning}: {error}", short_reason(error))
                        return
                b.accepted_at = now
                for text in dict.fromkeys(c.reply for c, _, _ in b.sent):
                    self._say(Said(f"{b.branch.meaning}: {text}", text))
            if last_group or all(_settled(c, p, state, now - (b.accepted_at or now)) for c, p, _ in b.sent):
                b.done = True
            elif now - b.accepted_at >= SETTLE_TIMEOUT_S:
                self._fail(f"{b.branch.meaning} not done within {SETTLE_TIMEOUT_S:g} s", "motion not complete")
                return
        if all(b.done for b in self._branches):
            self._next_group(now)
            if not self.finished:
                self.step(now)


def _settled(command: Command, payload: Mapping[str, Any], state: msg.State | None, since_s: float) -> bool:
    if not command.settle:
        return True
    if state is None:
        return False
    if command.verb == "joint_target":
        sample = state.joints.get(payload["joint"])
        if sample is None:
            return True
        return abs(sample.q - payload["q"]) <= JOINT_TOL or (since_s >= 0.5 and abs(sample.qd) < STILL_QD)
    if command.verb == "move_tool":
        goal = state.goals.get(payload["arm"])
        return goal is not None and goal.status in ("arrived", "contact", "stalled", "blocked")
    if command.verb == "fly_to":
        return state.fly_to is not None and state.fly_to.status == "arrived"
    return True
