"""Procedures as data: a task made of E-moves made of primitive steps (seed DIGEST 4.1, the NASREM
hierarchy: Service > Replace a module > Sub-ORU changeout > Seat > ...): the service bay it works at
(``bay``), the task (the procedure), its E-moves and their primitive steps.

A procedure file (``procedures/library/*.toml``) says what it is for, what must hold before it may start,
and its steps. It is validated on load: an unknown verb, a missing argument or a bad value names the file
and the step. Written against the bus contract only (``server.protocol``): procedures drive the robot
exactly as an operator or a remote script does.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from procedures.conditions import CONDITIONS, Condition, ProcedureError, parse_condition
from procedures.verbs import VERBS

__all__ = ["CONDITIONS", "LIBRARY", "VERBS", "Condition", "EMove", "Procedure", "ProcedureError", "Step", "load",
           "load_library", "parse_condition"]

LIBRARY = Path(__file__).resolve().parent / "library"
STEP_KEYS = ("verb", "title", "confirm")
"""Keys of a step table that are not the verb's arguments."""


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
        spec = VERBS.get(self.verb)
        return spec.arms(self.args) if spec is not None else ()

    @property
    def waits_for_operator(self) -> bool:
        """A confirmation point: marked ``confirm = true``, or a verb that always is one (``confirm``)."""
        spec = VERBS.get(self.verb)
        return self.confirm or (spec is not None and spec.waits_for_operator)


@dataclass(frozen=True)
class EMove:
    name: str
    steps: tuple[Step, ...]


@dataclass(frozen=True)
class Procedure:
    name: str
    title: str
    purpose: str
    preconditions: tuple[Condition, ...]
    emoves: tuple[EMove, ...]
    source: Path | None = field(default=None, compare=False)
    bay: str = ""
    """The NASREM service-bay level the task works at (``bay`` in ``[procedure]``, optional; DIGEST 4.1):
    shown above the task in the station's step tree; empty: the station's default."""

    @property
    def steps(self) -> tuple[tuple[int, Step], ...]:
        """Every step in order, with the index of its E-move."""
        return tuple((i, s) for i, e in enumerate(self.emoves) for s in e.steps)


def _check_step(d: dict[str, Any], where: str) -> Step:
    verb = d.get("verb")
    spec = VERBS.get(verb) if isinstance(verb, str) else None
    if spec is None:
        raise ProcedureError(f"{where}: unknown verb {verb!r}; verbs: {', '.join(VERBS)}")
    args = {k: v for k, v in d.items() if k not in STEP_KEYS}
    spec.validate(args, where)
    return Step(verb=spec.name, args=args, title=str(d.get("title", verb)), confirm=bool(d.get("confirm", False)))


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
    bay = head.get("bay", "")
    if not isinstance(bay, str):
        raise ProcedureError(f"{path}: [procedure] bay must be a string (the service bay it works at)")
    pre = tuple(parse_condition(c, f"{path} precondition") for c in head.get("preconditions", []))
    emoves = []
    for i, e in enumerate(data.get("emoves", [])):
        steps = tuple(_check_step(s, f"{path} emove {i + 1} step {j + 1}") for j, s in enumerate(e.get("steps", [])))
        if not steps:
            raise ProcedureError(f"{path}: emove {i + 1} has no steps")
        emoves.append(EMove(str(e.get("name", f"E-move {i + 1}")), steps))
    if not emoves:
        raise ProcedureError(f"{path}: no [[emoves]]")
    return Procedure(head["name"], head["title"], head["purpose"], pre, tuple(emoves), Path(path), bay)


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
