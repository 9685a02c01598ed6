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

import math
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from procedures.model import Condition, Procedure, Step, parse_condition
from server.protocol import messages as msg
from server.protocol.poses import matrix_to_quat, pose_rp, quat_to_matrix

Send = Callable[[str, dict[str, Any]], "Future[msg.Reply]"]

HANDLE_HEIGHT_M = 0.262
"""An ORU's handle centre above its frame (the bottom face): robots/orbiter_payload_bay/payload_bay.xml."""
APPROACH_HEIGHT_M = 0.12
ARMS = ("fts_left", "fts_right", "rms")
STEP_MODE = {"move_tool": "auto", "approach": "auto", "lift": "auto", "place": "auto", "seat": "auto",
             "fly_to": "auto_sequence", "rms_offset": "auto_sequence"}
"""The mode an arm must be in while a step of this verb drives it."""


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


def condition_holds(cond: Condition, state: msg.State, sites: dict[str, tuple[np.ndarray, np.ndarray]]) -> str | None:
    """``None`` if ``cond`` holds in ``state``, else why not."""
    a = cond.args
    if cond.kind == "estop_clear":
        return None if not state.estop else "the emergency stop is latched"
    if cond.kind == "link_ok":
        return None
    if cond.kind == "arm_mode":
        return None if state.mode.get(a[0]) == a[1] else f"{a[0]} is in {state.mode.get(a[0])}, not {a[1]}"
    if cond.kind == "hand_empty":
        held = state.grasped.get(a[0])
        return None if held is None else f"{a[0]} holds {held}"
    if cond.kind == "holding":
        return None if state.grasped.get(a[0]) == a[1] else f"{a[0]} does not hold {a[1]}"
    if cond.kind == "object_at":
        if a[1] not in sites or a[0] not in state.poses:
            return f"unknown object or site in {cond.text!r}"
        _, p = pose(state, a[0])
        dist = float(np.linalg.norm(p - sites[a[1]][1]))
        return None if dist < 0.01 else f"{a[0]} is {dist * 100:.1f} cm from {a[1]}"
    return f"unknown condition {cond.text!r}"


class Runner:
    """One run of one procedure.

    Args:
        procedure: What to run.
        send: Sends a command (verb, body) and returns a Future of its reply; the runner adds nothing to
            the body, so the caller stamps ``station``.
        sites: World poses (R, p) of the scene's sites the procedure names (fixed structure: receptacle,
            stow slot), from the robot model's data (procedures/sites.py).
        clock: Seconds, for ``wait`` steps.
    """

    def __init__(self, procedure: Procedure, send: Send, sites: dict[str, tuple[np.ndarray, np.ndarray]],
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
        self._paused = False
        self._handback: dict[str, str] = {}
        self._expect: dict[str, Any] = {}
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
        self._log(f"started {self.procedure.name}")

    def pause(self) -> None:
        if self.status.state in ("running", "confirm", "manual"):
            self._paused = True
            self.status.state = "paused"

    def resume(self) -> None:
        if self.status.state == "paused":
            self._paused = False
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
        self._log(why)

    @property
    def finished(self) -> bool:
        return self.status.state in ("done", "failed", "aborted", "idle")

    # --- the state machine -------------------------------------------------------------------------------

    def tick(self, state: msg.State) -> None:
        """Advances the run on the latest telemetry; never blocks."""
        st = self.status
        if st.state in ("idle", "done", "failed", "aborted", "paused"):
            return
        if state.estop:
            self._fail("emergency stop")
            return
        for fut in list(self._pending):
            if fut.done():
                self._pending.remove(fut)
                reply = fut.result() if fut.exception() is None else msg.Reply(ok=False, error=str(fut.exception()))
                if not reply.ok:
                    self._fail(f"{st.step_title}: {reply.error}")
                    return
        if st.step >= len(self._steps):
            st.state = "done"
            st.message = "complete"
            self._log("complete")
            return
        emove_index, step = self._steps[st.step]
        st.emove = self.procedure.emoves[emove_index].name
        st.step_title = step.title
        if not self._started:
            if (step.confirm or step.verb == "confirm") and not self._confirmed:
                st.state = "confirm"
                st.message = str(step.args.get("prompt", f"confirm: {step.title}"))
                return
            self._confirmed = False
            st.state = "running"
            st.message = ""
            self._begin(step, state)
            return
        # Manual superposition: the operator took an arm out of the step's mode.
        needed = STEP_MODE.get(step.verb)
        if needed is not None:
            taken = [a for a in step.arms if state.mode.get(a) != needed]
            if taken:
                if st.state != "manual":
                    st.state = "manual"
                    st.message = f"{', '.join(taken)} under manual control; hand back by selecting {needed}"
                    self._handback = {a: needed for a in taken}
                return
            if st.state == "manual":
                st.state = "running"
                st.message = "handed back: resuming from the arm's actual state"
                self._log(st.message)
                self._begin(step, state)  # from where the arm is now
                return
        if self._pending:
            return
        verdict = self._done(step, state)
        if verdict is True:
            self._log(f"done: {step.title}")
            st.step += 1
            self._started = False
        elif isinstance(verdict, str):
            self._fail(f"{step.title}: {verdict}")

    # --- steps ---------------------------------------------------------------------------------------------

    def _cmd(self, verb: str, **body: Any) -> None:
        future = self._send(verb, body)
        if verb in ("move_tool", "fly_to"):
            # The goal this step waits for is the one the reply names: until telemetry shows that goal, a
            # status in it is the previous goal's (a state published before the command took effect).
            self._goal_position = None
            future.add_done_callback(self._note_goal)
        self._pending.append(future)

    def _note_goal(self, future: Future[msg.Reply]) -> None:
        reply = future.result() if future.exception() is None else None
        if reply is not None and reply.ok and "position" in reply.data:
            self._goal_position = np.asarray(reply.data["position"], float)

    def _begin(self, step: Step, state: msg.State) -> None:
        self._started = True
        self._step_started_at = self._clock()
        self._expect = {}
        a, verb = step.args, step.verb
        if verb == "mode":
            self._cmd("mode", arm=a["arm"], mode=a["mode"])
        elif verb == "stow":
            self._cmd("mode", arm=a["arm"], mode="stow")
        elif verb == "move_tool":
            r = matrix_from_rpy(a["rpy_deg"]) if "rpy_deg" in a else (
                quat_to_matrix(a["quat"]) if "quat" in a else pose(state, f"{a['arm']}_tool")[0])
            body: dict[str, Any] = {"arm": a["arm"], "position": list(a["position"]), "quat": matrix_to_quat(r),
                                    "frame": a.get("frame", "world")}
            if "until_contact" in a:
                body["until_contact"] = float(a["until_contact"])
            if "speed" in a:
                body["max_speed"] = float(a["speed"])
            self._cmd("move_tool", **body)
        elif verb == "approach":
            r_obj, p_obj = pose(state, a["object"])
            yaw = math.degrees(math.atan2(r_obj[1, 0], r_obj[0, 0])) + float(a.get("yaw_deg", 0.0))
            height = float(a.get("height", APPROACH_HEIGHT_M))
            target = p_obj + r_obj @ np.array([0.0, 0.0, HANDLE_HEIGHT_M]) + np.array([0.0, 0.0, height])
            self._cmd("move_tool", arm=a["arm"], position=target.tolist(), quat=matrix_to_quat(tool_down(yaw)))
        elif verb == "grasp":
            self._cmd("grasp", arm=a["arm"], object=a["object"])
        elif verb == "release":
            self._cmd("release", arm=a["arm"])
        elif verb == "lift":
            r, p = pose(state, f"{a['arm']}_tool")
            target = p + np.array([0.0, 0.0, float(a.get("height", 0.2))])
            self._cmd("move_tool", arm=a["arm"], position=target.tolist(), quat=matrix_to_quat(r))
        elif verb in ("place", "seat"):
            self._place(step, state)
        elif verb == "fly_to":
            r = matrix_from_rpy(a["rpy_deg"]) if "rpy_deg" in a else (
                quat_to_matrix(a["quat"]) if "quat" in a else pose(state, "rms_end_effector")[0])
            self._cmd("fly_to", position=list(a["position"]), quat=matrix_to_quat(r))
        elif verb == "rms_offset":
            r, p = pose(state, "rms_end_effector")
            self._cmd("fly_to", position=(p + np.asarray(a["offset"], float)).tolist(), quat=matrix_to_quat(r))
        elif verb == "point_camera":
            body = {"camera": a["camera"], **{k: float(a[k]) for k in ("pan", "tilt", "fovy") if k in a}}
            self._cmd("camera_ptz", **body)
        elif verb == "lights":
            for light, level in dict(a["levels"]).items():
                self._cmd("light", light=light, level=float(level))

    def _place(self, step: Step, state: msg.State) -> None:
        """Moves the held object so its frame lands on a site (``place``: ``height`` above it; ``seat``:
        ``depth`` below it, stopping on contact). The grip is never perfect, so the tool goal is computed
        from where the object sits in the hand now."""
        a = step.args
        arm = a["arm"]
        obj = state.grasped.get(arm)
        if obj is None:
            self._fail(f"{step.title}: {arm} holds nothing")
            return
        r_tool, p_tool = pose(state, f"{arm}_tool")
        r_obj, p_obj = pose(state, obj)
        # The object's pose in the tool frame.
        r_rel, p_rel = r_tool.T @ r_obj, r_tool.T @ (p_obj - p_tool)
        r_site, p_site = self.sites[a["target"]]
        if step.verb == "place":
            p_goal = p_site + np.array([0.0, 0.0, float(a.get("height", 0.05))])
        else:
            p_goal = p_site - np.array([0.0, 0.0, float(a.get("depth", 0.01))])
        # Keep the object's yaw square with the site: its goal orientation is the site's.
        r_tool_goal = r_site @ r_rel.T
        p_tool_goal = p_goal - r_tool_goal @ p_rel
        body: dict[str, Any] = {"arm": arm, "position": p_tool_goal.tolist(), "quat": matrix_to_quat(r_tool_goal)}
        if step.verb == "seat":
            body["until_contact"] = float(a.get("until_contact", 30.0))
            body["max_speed"] = float(a.get("speed", 0.02))
        elif "speed" in a:
            body["max_speed"] = float(a["speed"])
        self._cmd("move_tool", **body)

    def _done(self, step: Step, state: msg.State) -> bool | str | None:
        """True when the step is complete, a reason string when it failed, None while it runs."""
        a, verb = step.args, step.verb
        if verb == "mode":
            return True if state.mode.get(a["arm"]) == a["mode"] else None
        if verb == "stow":
            return True if self._clock() - self._step_started_at > 4.0 else None
        if verb in ("move_tool", "approach", "lift", "place", "seat"):
            goal = state.goals.get(a["arm"])
            if goal is None or not self._is_current(goal.position):
                return None
            if goal.status == "stalled":
                return "the tool cannot get there (stalled: out of reach, a joint limit or a singularity)"
            if goal.status == "contact":
                return True if verb == "seat" or "until_contact" in a else "unexpected contact"
            return True if goal.status == "arrived" else None
        if verb == "grasp":
            return True if state.grasped.get(a["arm"]) == a["object"] else None
        if verb == "release":
            return True if state.grasped.get(a["arm"]) is None and self._clock() - self._step_started_at > 1.5 else None
        if verb in ("fly_to", "rms_offset"):
            f = state.fly_to
            if f is None or not self._is_current(f.position):
                return None
            if f.status == "stalled":
                return "the RMS cannot get there (stalled)"
            return True if f.status == "arrived" else None
        if verb == "point_camera":
            cam = state.cameras.get(a["camera"])
            if cam is None:
                return None
            ok = all(abs(getattr(cam, k) - float(a[k])) < 0.5 for k in ("pan", "tilt", "fovy") if k in a)
            return True if ok else None
        if verb in ("lights", "confirm"):
            return True
        if verb == "wait":
            return True if self._clock() - self._step_started_at >= float(a["seconds"]) else None
        if verb == "check":
            why = condition_holds(parse_condition(str(a["condition"]), "check"), state, self.sites)
            return True if why is None else why
        if verb == "verify":
            return self._verify(step, state)
        return f"unknown verb {verb}"

    def _is_current(self, position: tuple[float, ...]) -> bool:
        goal = self._goal_position
        return goal is not None and float(np.max(np.abs(np.asarray(position) - goal))) < 1e-6

    def _verify(self, step: Step, state: msg.State) -> bool | str:
        a = step.args
        r_obj, p_obj = pose(state, a["object"])
        r_site, p_site = self.sites[a["target"]]
        dist_mm = float(np.linalg.norm(p_obj - p_site)) * 1000
        cos = max(-1.0, min(1.0, (float(np.trace(r_site.T @ r_obj)) - 1.0) / 2.0))
        angle = math.degrees(math.acos(cos))
        tol_mm, tol_deg = float(a.get("tolerance_mm", 2.0)), float(a.get("tolerance_deg", 2.0))
        self._expect = {"distance_mm": dist_mm, "angle_deg": angle}
        self._log(f"verify {a['object']} at {a['target']}: {dist_mm:.2f} mm, {angle:.2f} deg")
        if dist_mm <= tol_mm and angle <= tol_deg:
            return True
        return (f"{a['object']} is {dist_mm:.1f} mm and {angle:.1f} deg from {a['target']} "
                f"(tolerance {tol_mm} mm, {tol_deg} deg)")

    # --- helpers -------------------------------------------------------------------------------------------

    def _hold_all(self) -> None:
        for arm in ARMS:
            self._send("mode", {"arm": arm, "mode": "hold"})

    def _fail(self, why: str) -> None:
        self._hold_all()
        self.status.state = "failed"
        self.status.message = why
        self._log(f"failed: {why}")

    def _log(self, text: str) -> None:
        self.status.log.append(text)
        del self.status.log[:-50]

    @property
    def last_verify(self) -> dict[str, Any]:
        return dict(self._expect)
