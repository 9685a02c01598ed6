"""Conditions a procedure can ask of the robot: its preconditions and its ``check`` steps, each declared once
with its arity and its test on telemetry (docs/procedures.md, "Conditions")."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from server.protocol import messages as msg
from server.protocol.poses import pose_rp

Sites = dict[str, tuple[np.ndarray, np.ndarray]]
"""World poses (R, p) of the scene's fixed sites by name."""

OBJECT_AT_TOLERANCE_M = 0.01


class ProcedureError(ValueError):
    """A procedure file that does not validate; the message names the file and the step."""


@dataclass(frozen=True)
class Condition:
    kind: str
    args: tuple[str, ...]
    text: str


def _estop_clear(c: Condition, state: msg.State, sites: Sites) -> str | None:
    return None if not state.estop else "the emergency stop is latched"


def _arm_mode(c: Condition, state: msg.State, sites: Sites) -> str | None:
    a = c.args
    return None if state.mode.get(a[0]) == a[1] else f"{a[0]} is in {state.mode.get(a[0])}, not {a[1]}"


def _hand_empty(c: Condition, state: msg.State, sites: Sites) -> str | None:
    a = c.args
    held = state.grasped.get(a[0])
    return None if held is None else f"{a[0]} holds {held}"


def _holding(c: Condition, state: msg.State, sites: Sites) -> str | None:
    a = c.args
    return None if state.grasped.get(a[0]) == a[1] else f"{a[0]} does not hold {a[1]}"


def _object_at(c: Condition, state: msg.State, sites: Sites) -> str | None:
    a = c.args
    if a[1] not in sites or a[0] not in state.poses:
        return f"unknown object or site in {c.text!r}"
    _, p_obj_world = pose_rp(state.poses[a[0]])
    dist = float(np.linalg.norm(p_obj_world - sites[a[1]][1]))
    return None if dist < OBJECT_AT_TOLERANCE_M else f"{a[0]} is {dist * 100:.1f} cm from {a[1]}"


Holds = Callable[[Condition, msg.State, Sites], "str | None"]

CONDITIONS: dict[str, tuple[int, Holds]] = {
    # kind: (number of arguments, None if it holds else why not)
    "estop_clear": (0, _estop_clear),
    "arm_mode": (2, _arm_mode),
    "hand_empty": (1, _hand_empty),
    "holding": (2, _holding),
    "object_at": (2, _object_at),
}
"""Every condition kind. (``link_ok`` was listed here and always held: the executive runs on the robot's side
of the link, local autonomy per seed MS-08, so the link's health is not its precondition; it was removed.)"""


def parse_condition(text: str, where: str) -> Condition:
    """``"estop_clear"``, ``"arm_mode rms hold"``, ``"hand_empty fts_left"``, ``"holding fts_left oru"``,
    ``"object_at oru receptacle_target"``.

    Raises:
        ProcedureError: An unknown condition or the wrong number of arguments, naming ``where``.
    """
    parts = text.split()
    if not parts or parts[0] not in CONDITIONS:
        raise ProcedureError(f"{where}: unknown condition {text!r}; conditions: {', '.join(CONDITIONS)}")
    need = CONDITIONS[parts[0]][0]
    if len(parts) - 1 != need:
        raise ProcedureError(f"{where}: condition {parts[0]} takes {need} argument(s), got {text!r}")
    return Condition(parts[0], tuple(parts[1:]), text)


def condition_holds(cond: Condition, state: msg.State, sites: Sites) -> str | None:
    """``None`` if ``cond`` holds in ``state``, else why not."""
    spec = CONDITIONS.get(cond.kind)
    if spec is None:
        return f"unknown condition {cond.text!r}"
    return spec[1](cond, state, sites)
