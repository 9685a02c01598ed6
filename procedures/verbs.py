"""Procedure step verbs, each declared once: the arguments the loader accepts, the mode its arm must hold
while it runs, the commands it sends when it begins and how telemetry says it is done
(docs/procedures.md, "Step verbs").

A new verb is one :class:`StepVerb` subclass here, registered with :func:`step_verb`; the loader
(procedures/model.py) and the runner (procedures/runner.py) look it up in :data:`VERBS` and know nothing
of any verb by name.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal, Protocol

import numpy as np

from procedures.conditions import ProcedureError, Sites, condition_holds, parse_condition
from server.protocol import messages as msg
from server.protocol.poses import matrix_to_quat, pose_rp, quat_to_matrix

HANDLE_HEIGHT_M = 0.262
"""An ORU's handle centre above its frame (the bottom face): robots/orbiter_payload_bay/payload_bay.xml."""
APPROACH_HEIGHT_M = 0.12
VECTOR_ARGS = ("position", "offset", "rpy_deg")
"""Arguments that must be three finite numbers, whichever verb takes them."""
QUAT_ARGS = ("quat",)
"""Arguments that must be a quaternion (w, x, y, z): four finite numbers of non-zero norm, whichever verb takes
them (``move_tool`` and ``fly_to``; the step normalises it)."""


class StepContext(Protocol):
    """What a verb may use of the run it is part of (the runner provides it)."""

    @property
    def sites(self) -> Sites: ...

    def cmd(self, verb: str, **body: Any) -> None:
        """Sends one bus command; the run fails if it is refused."""

    def elapsed(self) -> float:
        """Seconds since the step began."""

    def is_current(self, position: tuple[float, ...]) -> bool:
        """Whether a goal reported in telemetry is the one this step commanded (not the previous one's)."""

    def fail(self, why: str) -> None:
        """Ends the run as failed (every arm to hold)."""

    def log(self, text: str) -> None: ...


class Blocked(str):
    """A step's verdict when a clearance rule stopped its motion short of the goal (the goal's status
    ``blocked``, issue 16): the runner holds the step and asks the operator (seed CA-02: the on-line checker asks for
    operator support whenever it detects a collision) instead of failing the run."""


Verdict = bool | str | None
"""True when a step is complete, a reason string when it failed, None while it runs."""


class Step(Protocol):
    verb: str
    args: dict[str, Any]
    title: str


def matrix_from_rpy(rpy_deg: list[float]) -> np.ndarray:
    r, p, y = (math.radians(v) for v in rpy_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def pose(state: msg.State, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of a pose in ``state.poses``."""
    return pose_rp(state.poses[name])


def tool_down(yaw_deg: float = 0.0) -> np.ndarray:
    """A tool orientation pointing straight down (approach axis -z) with its fingers opening across a
    handle bar that runs along x rotated by ``yaw_deg`` about z."""
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    x = np.array([-c, -s, 0.0])
    y = np.array([-s, c, 0.0])
    return np.column_stack([x, y, [0.0, 0.0, -1.0]])


class StepVerb:
    """One step verb. Subclasses set the class attributes and override :meth:`begin` and :meth:`done`.

    Attributes:
        name: The ``verb`` of a step in a procedure file.
        required: Arguments a step must give.
        optional: Arguments it may give.
        mode: The mode the arms it drives must stay in while it runs; an operator who takes one out of it
            suspends the step (manual superposition) until it is handed back. None: no mode is needed.
        drives: Which arm the step drives (an operator taking it over suspends the step): ``"arm"`` the
            step's ``arm`` argument, ``"rms"`` the RMS, None none.
        waits_for_operator: The step is a confirmation point whether or not it is marked ``confirm``.
    """

    name: ClassVar[str]
    required: ClassVar[tuple[str, ...]] = ()
    optional: ClassVar[tuple[str, ...]] = ()
    mode: ClassVar[str | None] = None
    drives: ClassVar[Literal["arm", "rms"] | None] = None
    waits_for_operator: ClassVar[bool] = False

    def validate(self, args: dict[str, Any], where: str) -> None:
        """Checks a step's arguments at load.

        Raises:
            ProcedureError: Naming ``where``, the verb and the problem.
        """
        missing = [k for k in self.required if k not in args]
        unknown = [k for k in args if k not in self.required + self.optional]
        if missing or unknown:
            raise ProcedureError(f"{where} ({self.name}): missing {missing} / unknown {unknown} argument(s)")
        for key in VECTOR_ARGS:
            if key in args:
                v = args[key]
                if not (isinstance(v, list) and len(v) == 3
                        and all(isinstance(x, int | float) and math.isfinite(x) for x in v)):
                    raise ProcedureError(f"{where} ({self.name}): {key} must be 3 finite numbers, got {v!r}")
        for key in QUAT_ARGS:
            if key in args:
                v = args[key]
                if not (isinstance(v, list) and len(v) == 4
                        and all(isinstance(x, int | float) and math.isfinite(x) for x in v)
                        and math.hypot(*v) > 1e-9):
                    raise ProcedureError(f"{where} ({self.name}): {key} must be 4 finite numbers (w, x, y, z) of "
                                         f"non-zero norm, got {v!r}")
        self.check_values(args, where)

    def check_values(self, args: dict[str, Any], where: str) -> None:
        """Verb-specific checks beyond the argument names (none by default)."""

    def arms(self, args: dict[str, Any]) -> tuple[str, ...]:
        if self.drives == "rms":
            return ("rms",)
        arm = args.get("arm")
        return (arm,) if self.drives == "arm" and isinstance(arm, str) else ()

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        """Sends what the step needs, once (and again from where the arm is after a hand-back)."""

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        raise NotImplementedError


VERBS: dict[str, StepVerb] = {}
"""Every step verb by name, in the order docs/procedures.md lists them."""


def step_verb(cls: type[StepVerb]) -> type[StepVerb]:
    """Registers a verb class in :data:`VERBS` (one instance; verbs hold no state)."""
    if cls.name in VERBS:
        raise ValueError(f"step verb {cls.name!r} is declared twice")
    VERBS[cls.name] = cls()
    return cls


# --- modes -------------------------------------------------------------------------------------------------

@step_verb
class Mode(StepVerb):
    name = "mode"
    required = ("arm", "mode")

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        ctx.cmd("mode", arm=step.args["arm"], mode=step.args["mode"])

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True if state.mode.get(step.args["arm"]) == step.args["mode"] else None


def clearance_reason(state: msg.State) -> str:
    """The pair that stops an arm, from ``fts/state.clearance``: the closest one at warning level."""
    c = state.clearance
    if c is None:
        return "no clearance data"
    pair = next((p for p in c.pairs if p.level == "warning"), c.pairs[0] if c.pairs else None)
    if pair is None:
        return "nothing near"
    rule = f" (rule {pair.rule}, stop at {pair.stop_m:.2f} m)" if pair.rule and pair.stop_m is not None else ""
    return f"{pair.a} {pair.distance_m:.3f} m from {pair.object}{rule}"


# --- tool moves (FTS arm in auto, judged on the commanded goal) --------------------------------------------

class ToolMove(StepVerb):
    mode = "auto"
    drives = "arm"

    def ends_on_contact(self, args: dict[str, Any]) -> bool:
        """Whether a goal that ends in ``contact`` completes the step (else contact fails it)."""
        return "until_contact" in args

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        goal = state.goals.get(step.args["arm"])
        if goal is None or not ctx.is_current(goal.position):
            return None
        if goal.status == "stalled":
            return "the tool cannot get there (stalled: out of reach, a joint limit or a singularity)"
        if goal.status == "blocked":
            return Blocked(f"a clearance rule stopped the {step.args['arm']} tool: {clearance_reason(state)}")
        if goal.status == "contact":
            return True if self.ends_on_contact(step.args) else "unexpected contact"
        return True if goal.status == "arrived" else None


@step_verb
class MoveTool(ToolMove):
    name = "move_tool"
    required = ("arm", "position")
    optional = ("frame", "rpy_deg", "quat", "until_contact", "speed")

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        r = matrix_from_rpy(a["rpy_deg"]) if "rpy_deg" in a else (
            quat_to_matrix(a["quat"]) if "quat" in a else pose(state, f"{a['arm']}_tool")[0])
        body: dict[str, Any] = {"arm": a["arm"], "position": list(a["position"]), "quat": matrix_to_quat(r),
                                "frame": a.get("frame", "world")}
        if "until_contact" in a:
            body["until_contact"] = float(a["until_contact"])
        if "speed" in a:
            body["max_speed"] = float(a["speed"])
        ctx.cmd("move_tool", **body)


@step_verb
class Approach(ToolMove):
    name = "approach"
    required = ("arm", "object")
    optional = ("height", "yaw_deg")

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        r_obj_world, p_obj_world = pose(state, a["object"])
        yaw = math.degrees(math.atan2(r_obj_world[1, 0], r_obj_world[0, 0])) + float(a.get("yaw_deg", 0.0))
        height = float(a.get("height", APPROACH_HEIGHT_M))
        p_goal_world = p_obj_world + r_obj_world @ np.array([0.0, 0.0, HANDLE_HEIGHT_M]) + np.array([0.0, 0.0, height])
        ctx.cmd("move_tool", arm=a["arm"], position=p_goal_world.tolist(), quat=matrix_to_quat(tool_down(yaw)))


@step_verb
class Grasp(StepVerb):
    name = "grasp"
    required = ("arm", "object")
    drives = "arm"

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        ctx.cmd("grasp", arm=step.args["arm"], object=step.args["object"])

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True if state.grasped.get(step.args["arm"]) == step.args["object"] else None


RELEASE_OPEN_S = 1.5
"""A released hand counts as empty once its fingers have had this long to open (assumption)."""


@step_verb
class Release(StepVerb):
    name = "release"
    required = ("arm",)
    drives = "arm"

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        ctx.cmd("release", arm=step.args["arm"])

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True if state.grasped.get(step.args["arm"]) is None and ctx.elapsed() > RELEASE_OPEN_S else None


@step_verb
class Lift(ToolMove):
    name = "lift"
    required = ("arm",)
    optional = ("height",)

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        r_tool_world, p_tool_world = pose(state, f"{a['arm']}_tool")
        p_goal_world = p_tool_world + np.array([0.0, 0.0, float(a.get("height", 0.2))])
        ctx.cmd("move_tool", arm=a["arm"], position=p_goal_world.tolist(), quat=matrix_to_quat(r_tool_world))


@step_verb
class Place(ToolMove):
    """Moves the held object so its frame lands ``height`` above a site. The grip is never perfect, so the
    tool goal is computed from where the object sits in the hand now."""

    name = "place"
    required = ("arm", "target")
    optional = ("height", "speed")

    def object_goal(self, args: dict[str, Any], p_site_world: np.ndarray) -> np.ndarray:
        return p_site_world + np.array([0.0, 0.0, float(args.get("height", 0.05))])

    def motion(self, args: dict[str, Any]) -> dict[str, Any]:
        return {"max_speed": float(args["speed"])} if "speed" in args else {}

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        arm = a["arm"]
        obj = state.grasped.get(arm)
        if obj is None:
            ctx.fail(f"{step.title}: {arm} holds nothing")
            return
        r_tool_world, p_tool_world = pose(state, f"{arm}_tool")
        r_obj_world, p_obj_world = pose(state, obj)
        # The object's pose in the tool frame.
        r_obj_tool, p_obj_tool = r_tool_world.T @ r_obj_world, r_tool_world.T @ (p_obj_world - p_tool_world)
        r_site_world, p_site_world = ctx.sites[a["target"]]
        p_goal_world = self.object_goal(a, p_site_world)
        # Keep the object's yaw square with the site: its goal orientation is the site's.
        r_tool_goal_world = r_site_world @ r_obj_tool.T
        p_tool_goal_world = p_goal_world - r_tool_goal_world @ p_obj_tool
        ctx.cmd("move_tool", arm=arm, position=p_tool_goal_world.tolist(), quat=matrix_to_quat(r_tool_goal_world),
                **self.motion(a))


@step_verb
class Seat(Place):
    """Moves the held object ``depth`` below a site: a guarded move that stops once the wrist sensor reads
    ``until_contact`` newtons more than as it began (server/sim/force.py)."""

    name = "seat"
    required = ("arm", "target")
    optional = ("until_contact", "depth", "speed")

    def object_goal(self, args: dict[str, Any], p_site_world: np.ndarray) -> np.ndarray:
        # 2 cm past the site: the contact force builds through the FTS's servos in series with the flexible RMS
        # under it (~2.3 N/mm together), so 1 cm left the spare pressed at 22 N, short of its 30 N.
        return p_site_world - np.array([0.0, 0.0, float(args.get("depth", 0.02))])

    def motion(self, args: dict[str, Any]) -> dict[str, Any]:
        return {"until_contact": float(args.get("until_contact", 30.0)), "max_speed": float(args.get("speed", 0.02))}

    def ends_on_contact(self, args: dict[str, Any]) -> bool:
        return True


INSERT_STIFFNESS = (1000.0, 1000.0, 20000.0, 20.0, 20.0, 50.0)
"""An insertion's compliance (tool frame: x, y across the approach axis, z along it, then about them; N/m, N m/rad):
softer across and in tilt than the arm, so a part that meets a wall or a chamfer slides and turns into its seat
(seed MC-03: guarded and compliant moves; KC-01's active stiffness), yet not so soft that the friction of the seat
moves it off (1 N across is 1 mm, inside the latch's 5 mm capture); stiff along the axis, so the push reaches the
guard's force (a 30 N push is 1.5 mm). Assumption."""
INSERT_DAMPING = (1000.0, 1000.0, 4000.0, 10.0, 10.0, 25.0)
"""N s/m, N m s/rad: a second to settle across, a fifth of one along, half one in tilt (assumption)."""


@step_verb
class Insert(Seat):
    """Seat with the tool compliant: a guarded move on the wrist sensor (``force``, N, tared as it starts) with
    the tool soft across the approach axis and in tilt for this move only (``stiffness``, ``damping``: six numbers
    each, tool frame; default :data:`INSERT_STIFFNESS`, :data:`INSERT_DAMPING`)."""

    name = "insert"
    required = ("arm", "target")
    optional = ("force", "depth", "speed", "stiffness", "damping")

    def check_values(self, args: dict[str, Any], where: str) -> None:
        for key in ("stiffness", "damping"):
            v = args.get(key)
            if v is not None and not (isinstance(v, list) and len(v) == 6 and all(
                    isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0
                    for x in v)):
                raise ProcedureError(f"{where} ({self.name}): {key} must be 6 finite numbers > 0 (tool frame x, y, "
                                     f"z, then about x, y, z), got {v!r}")
        for key in ("force", "depth", "speed"):
            v = args.get(key)
            if v is not None and not (isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                                      and v > 0):
                raise ProcedureError(f"{where} ({self.name}): {key} must be a number > 0, got {v!r}")

    def motion(self, args: dict[str, Any]) -> dict[str, Any]:
        return {"until_contact": float(args.get("force", 30.0)), "max_speed": float(args.get("speed", 0.01)),
                "comply": {"stiffness": [float(x) for x in args.get("stiffness", INSERT_STIFFNESS)],
                           "damping": [float(x) for x in args.get("damping", INSERT_DAMPING)]}}


# --- the RMS (auto_sequence fly-to) --------------------------------------------------------------------------

class RmsMove(StepVerb):
    mode = "auto_sequence"
    drives = "rms"

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        f = state.fly_to
        if f is None or not ctx.is_current(f.position):
            return None
        if f.status == "stalled":
            return "the RMS cannot get there (stalled)"
        if f.status == "blocked":
            return Blocked(f"a clearance rule stopped the RMS: {clearance_reason(state)}")
        return True if f.status == "arrived" else None


@step_verb
class FlyTo(RmsMove):
    name = "fly_to"
    required = ("position",)
    # World frame only, as the bus verb is (a ``frame`` argument used to be accepted here and ignored).
    optional = ("rpy_deg", "quat")

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        r = matrix_from_rpy(a["rpy_deg"]) if "rpy_deg" in a else (
            quat_to_matrix(a["quat"]) if "quat" in a else pose(state, "rms_end_effector")[0])
        ctx.cmd("fly_to", position=list(a["position"]), quat=matrix_to_quat(r))


@step_verb
class RmsOffset(RmsMove):
    name = "rms_offset"
    required = ("offset",)

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        r_ee_world, p_ee_world = pose(state, "rms_end_effector")
        ctx.cmd("fly_to", position=(p_ee_world + np.asarray(step.args["offset"], float)).tolist(),
                quat=matrix_to_quat(r_ee_world))


# --- cameras and lights --------------------------------------------------------------------------------------

POINTED_DEG = 0.5
"""A camera axis within this of its commanded value counts as pointed."""


@step_verb
class PointCamera(StepVerb):
    name = "point_camera"
    required = ("camera",)
    optional = ("pan", "tilt", "fovy")

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        a = step.args
        ctx.cmd("camera_ptz", camera=a["camera"], **{k: float(a[k]) for k in ("pan", "tilt", "fovy") if k in a})

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        a = step.args
        cam = state.cameras.get(a["camera"])
        if cam is None:
            return None
        ok = all(abs(getattr(cam, k) - float(a[k])) < POINTED_DEG for k in ("pan", "tilt", "fovy") if k in a)
        return True if ok else None


@step_verb
class Lights(StepVerb):
    name = "lights"
    required = ("levels",)

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        for light, level in dict(step.args["levels"]).items():
            ctx.cmd("light", light=light, level=float(level))

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True  # the runner waits for the replies before it asks


# --- the operator, conditions and time ----------------------------------------------------------------------

@step_verb
class Confirm(StepVerb):
    name = "confirm"
    required = ("prompt",)
    waits_for_operator = True

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True  # begun only once the operator confirmed


@step_verb
class Check(StepVerb):
    name = "check"
    required = ("condition",)

    def check_values(self, args: dict[str, Any], where: str) -> None:
        parse_condition(str(args["condition"]), where)

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        why = condition_holds(parse_condition(str(step.args["condition"]), "check"), state, ctx.sites)
        return True if why is None else why


@step_verb
class Verify(StepVerb):
    name = "verify"
    required = ("object", "target")
    optional = ("tolerance_mm", "tolerance_deg")

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        a = step.args
        r_obj_world, p_obj_world = pose(state, a["object"])
        r_site_world, p_site_world = ctx.sites[a["target"]]
        dist_mm = float(np.linalg.norm(p_obj_world - p_site_world)) * 1000
        cos = max(-1.0, min(1.0, (float(np.trace(r_site_world.T @ r_obj_world)) - 1.0) / 2.0))
        angle = math.degrees(math.acos(cos))
        tol_mm, tol_deg = float(a.get("tolerance_mm", 2.0)), float(a.get("tolerance_deg", 2.0))
        ctx.log(f"verify {a['object']} at {a['target']}: {dist_mm:.2f} mm, {angle:.2f} deg")
        if dist_mm <= tol_mm and angle <= tol_deg:
            return True
        return (f"{a['object']} is {dist_mm:.1f} mm and {angle:.1f} deg from {a['target']} "
                f"(tolerance {tol_mm} mm, {tol_deg} deg)")


@step_verb
class Wait(StepVerb):
    name = "wait"
    required = ("seconds",)

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True if ctx.elapsed() >= float(step.args["seconds"]) else None


STOW_SETTLE_S = 4.0
"""A stow step is done this long after the mode is set (the arms reach stow well within it)."""


@step_verb
class Stow(StepVerb):
    name = "stow"
    required = ("arm",)

    def begin(self, ctx: StepContext, step: Step, state: msg.State) -> None:
        ctx.cmd("mode", arm=step.args["arm"], mode="stow")

    def done(self, ctx: StepContext, step: Step, state: msg.State) -> Verdict:
        return True if ctx.elapsed() > STOW_SETTLE_S else None
