"""Procedures as data: a task made of E-moves made of primitive steps (seed DIGEST 4.1, the NASREM
hierarchy: Service > Replace a module > Sub-ORU changeout > Seat > ...).

A procedure file (``procedures/library/*.toml``) says what it is for, what must hold before it may start,
and its steps. It is validated on load: an unknown verb, a missing argument or a bad value names the file
and the step. Written against the bus contract only (``server.protocol``): procedures drive the robot
exactly as an operator or a remote script does.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

LIBRARY = Path(__file__).resolve().parent / "library"

VERBS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    # verb: (required arguments, optional arguments)
    "mode": (("arm", "mode"), ()),
    "move_tool": (("arm", "position"), ("frame", "rpy_deg", "quat", "until_contact", "speed")),
    "approach": (("arm", "object"), ("height", "yaw_deg")),
    "grasp": (("arm", "object"), ()),
    "release": (("arm",), ()),
    "lift": (("arm",), ("height",)),
    "place": (("arm", "target"), ("height", "speed")),
    "seat": (("arm", "target"), ("until_contact", "depth", "speed")),
    "fly_to": (("position",), ("frame", "rpy_deg", "quat")),
    "rms_offset": (("offset",), ()),
    "point_camera": (("camera",), ("pan", "tilt", "fovy")),
    "lights": (("levels",), ()),
    "confirm": (("prompt",), ()),
    "check": (("condition",), ()),
    "verify": (("object", "target"), ("tolerance_mm", "tolerance_deg")),
    "wait": (("seconds",), ()),
    "stow": (("arm",), ()),
}
"""What a step may do (docs/procedures.md describes each)."""

CONDITIONS = ("estop_clear", "arm_mode", "hand_empty", "holding", "object_at", "link_ok")


class ProcedureError(ValueError):
    """A procedure file that does not validate; the message names the file and the step."""


@dataclass(frozen=True)
class Step:
    verb: str
    args: dict[str, Any]
    title: str
    confirm: bool = False
    """Pause for the operator's confirmation before this step runs (a marked point)."""

    @property
    def arms(self) -> tuple[str, ...]:
        """The arms this step drives: an operator taking one of them over suspends the step."""
        if self.verb in ("fly_to", "rms_offset"):
            return ("rms",)
        arm = self.args.get("arm")
        return (arm,) if isinstance(arm, str) and self.verb not in ("mode", "stow") else ()


@dataclass(frozen=True)
class EMove:
    name: str
    steps: tuple[Step, ...]


@dataclass(frozen=True)
class Condition:
    kind: str
    args: tuple[str, ...]
    text: str


@dataclass(frozen=True)
class Procedure:
    name: str
    title: str
    purpose: str
    preconditions: tuple[Condition, ...]
    emoves: tuple[EMove, ...]
    source: Path | None = field(default=None, compare=False)

    @property
    def steps(self) -> tuple[tuple[int, Step], ...]:
        """Every step in order, with the index of its E-move."""
        return tuple((i, s) for i, e in enumerate(self.emoves) for s in e.steps)


def parse_condition(text: str, where: str) -> Condition:
    """``"estop_clear"``, ``"arm_mode rms hold"``, ``"hand_empty fts_left"``, ``"holding fts_left oru"``,
    ``"object_at oru receptacle_target"``, ``"link_ok"``."""
    parts = text.split()
    if not parts or parts[0] not in CONDITIONS:
        raise ProcedureError(f"{where}: unknown condition {text!r}; conditions: {', '.join(CONDITIONS)}")
    need = {"estop_clear": 0, "link_ok": 0, "arm_mode": 2, "hand_empty": 1, "holding": 2, "object_at": 2}[parts[0]]
    if len(parts) - 1 != need:
        raise ProcedureError(f"{where}: condition {parts[0]} takes {need} argument(s), got {text!r}")
    return Condition(parts[0], tuple(parts[1:]), text)


def _check_step(d: dict[str, Any], where: str) -> Step:
    verb = d.get("verb")
    if verb not in VERBS:
        raise ProcedureError(f"{where}: unknown verb {verb!r}; verbs: {', '.join(VERBS)}")
    required, optional = VERBS[verb]
    args = {k: v for k, v in d.items() if k not in ("verb", "title", "confirm")}
    missing = [k for k in required if k not in args]
    unknown = [k for k in args if k not in required + optional]
    if missing or unknown:
        raise ProcedureError(f"{where} ({verb}): missing {missing} / unknown {unknown} argument(s)")
    for key in ("position", "offset", "rpy_deg"):
        if key in args:
            v = args[key]
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, int | float) and math.isfinite(x)
                                                                 for x in v)):
                raise ProcedureError(f"{where} ({verb}): {key} must be 3 finite numbers, got {v!r}")
    if verb == "check":
        parse_condition(str(args["condition"]), where)
    return Step(verb=verb, args=args, title=str(d.get("title", verb)), confirm=bool(d.get("confirm", False)))


def load(path: Path) -> Procedure:
    """Loads and validates one procedure file.

    Raises:
        ProcedureError: Naming the file and the first problem.
    """
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ProcedureError(f"{path}: {exc}") from None
    head = data.get("procedure", {})
    for key in ("name", "title", "purpose"):
        if not isinstance(head.get(key), str) or not head[key]:
            raise ProcedureError(f"{path}: [procedure] needs a {key}")
    pre = tuple(parse_condition(c, f"{path} precondition") for c in head.get("preconditions", []))
    emoves = []
    for i, e in enumerate(data.get("emoves", [])):
        steps = tuple(_check_step(s, f"{path} emove {i + 1} step {j + 1}") for j, s in enumerate(e.get("steps", [])))
        if not steps:
            raise ProcedureError(f"{path}: emove {i + 1} has no steps")
        emoves.append(EMove(str(e.get("name", f"E-move {i + 1}")), steps))
    if not emoves:
        raise ProcedureError(f"{path}: no [[emoves]]")
    return Procedure(head["name"], head["title"], head["purpose"], pre, tuple(emoves), Path(path))


def load_library(folder: Path = LIBRARY) -> dict[str, Procedure]:
    """Every procedure in ``folder`` by name.

    Raises:
        ProcedureError: For an invalid file or two procedures with one name.
    """
    out: dict[str, Procedure] = {}
    for path in sorted(folder.glob("*.toml")):
        proc = load(path)
        if proc.name in out:
            raise ProcedureError(f"{path}: procedure name {proc.name!r} is already used by {out[proc.name].source}")
        out[proc.name] = proc
    return out
