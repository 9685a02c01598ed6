"""The confirmation rules, a pure state machine on a passed clock (issue 21 item 2; seed WH-26, ER-05).

- A plan that moves an arm is echoed ("ready to flex right elbow 30 degrees; say execute") and waits for
  "execute"; after :data:`CONFIRM_TIMEOUT_S` without it, it is cancelled. Only the newest one waits: a second
  motion replaces it.
- A plan that only changes state (cameras, lights, freeze, the hand controllers' setting, authority, C&W) acts at
  once; a motion that waits stays waiting meanwhile, so an operator may look before saying "execute".
- "stop" and "all stop" act at once in every state and drop what waits: nothing said before a stop can still
  start after it.
- "cancel" drops what waits; "execute" or "cancel" with nothing waiting is refused, saying so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from voice.language import Plan

CONFIRM_TIMEOUT_S = 10.0
"""How long a motion waits for "execute" (assumption; ``--voice-confirm-timeout`` would set it per station)."""

Outcome = Literal["run", "echo", "cancelled", "refused"]


@dataclass(frozen=True)
class Decision:
    """What to do with what was heard: ``run`` ``plan`` now, ``echo`` it and wait, or nothing (``cancelled``,
    ``refused``); ``reply`` is what the station says (written and spoken)."""

    outcome: Outcome
    reply: str
    plan: Plan | None = None


class Confirmation:
    """The one motion waiting for "execute", if any.

    Args:
        timeout_s: How long a motion waits for "execute" before it is cancelled.
    """

    def __init__(self, timeout_s: float = CONFIRM_TIMEOUT_S) -> None:
        if not timeout_s > 0:
            raise ValueError(f"the confirmation timeout must be positive, got {timeout_s!r}")
        self.timeout_s = timeout_s
        self.pending: Plan | None = None
        self._since = 0.0

    def left_s(self, now: float) -> float | None:
        """Seconds until the waiting motion is cancelled, or None with nothing waiting."""
        return None if self.pending is None else max(0.0, self._since + self.timeout_s - now)

    def hear(self, plan: Plan, now: float) -> Decision:
        """Decides on a compiled sentence heard at ``now``."""
        expired = self.tick(now)
        if plan.stop:
            self.pending = None
            return Decision("run", "all stop", plan)
        if plan.kind == "execute":
            if self.pending is None:
                why = "the motion waited too long and was cancelled" if expired else "nothing waits for execute"
                return Decision("refused", f"command refused: {why}")
            pending, self.pending = self.pending, None
            return Decision("run", "moving", pending)
        if plan.kind == "cancel":
            if self.pending is None:
                return Decision("refused", "command refused: nothing to cancel")
            self.pending = None
            return Decision("cancelled", "command cancelled")
        if plan.motion:
            self.pending, self._since = plan, now
            return Decision("echo", f"ready to {plan.meaning}; say execute", plan)
        return Decision("run", plan.commands[0].reply if len(set(c.reply for c in plan.commands)) == 1
                        else plan.meaning, plan)

    def tick(self, now: float) -> Decision | None:
        """Cancels the waiting motion once its time is up; the decision says so (once)."""
        if self.pending is not None and now - self._since >= self.timeout_s:
            self.pending = None
            return Decision("cancelled", f"command cancelled: no execute within {self.timeout_s:g} s")
        return None

    def drop(self) -> None:
        """Forgets what waits (an E-STOP pressed on the panel: nothing said before it may start after it)."""
        self.pending = None
