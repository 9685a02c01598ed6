"""The graphical review of a procedure before it is executed (seed WH: "graphics generated review of task
sequences"): REVIEW on the PROC page plays the whole selected procedure on a robot side built inside the
station's process, faster than real time, and the operator watches it as the review phantom.

- The local robot side is the robot side's own code, not a model of it:
  :class:`server.bridge.local.LocalRobot` (a :class:`server.sim.SimLoop` under a :class:`server.bridge.SimNode`
  on a :class:`MemoryBus`, the one the procedure tests use), stepped by hand on this module's thread, driven
  by :class:`procedures.runner.Runner` through the bus contract: the runner the procedure service will run,
  on the same physics (contacts, grasp welds, latches).
  A step that would stall, a refused command or a failed ``verify`` fails the review the way it would fail
  the run.
- It starts from the robot as the latest telemetry shows it (:func:`seed_loop`): joint positions, the ORUs'
  poses (they matter: a grasp needs the handle between the fingers, a precondition may ask where an ORU is),
  what each hand holds and which latch holds each ORU, modes the review can run, lights, camera pointing and
  the emergency stop.
- Confirmation points are confirmed by the review itself (and counted): the run will wait at each.
- The procedure is the station's own copy (``procedures/library``), checked step by step against the robot
  side's listing; a station whose copy differs says so instead of reviewing something else.
- The fly-to's PREVIEW (issue 16 item 5) plays a procedure built in code on the same machinery
  (:func:`fly_to_procedure`, :meth:`ProcedureReview.preview_fly_to`): the runner's own ``fly_to`` step, with
  clearance checked along the whole motion as for any review.
- Cost: one review at a time, on one thread; paced at ``speed`` x real time and never faster, so it takes a
  bounded share of a core (measured at 6x: busy 15.6 s of the ORU changeout's 24.8 s, about 60 % of one;
  unpaced, it reviews 10-15x real time here);
  a newer review or :meth:`ProcedureReview.cancel` stops the one playing at its next batch (0.2 s of review
  time, tens of milliseconds).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from procedures.model import EMove, Procedure, Step, load_library
from procedures.runner import Runner
from procedures.service import bus_sender
from procedures.verbs import VERBS, clearance_reason
from server.bridge.local import LocalRobot
from server.protocol import messages as msg
from server.protocol.vocabulary import FLY_TO_MODE
from server.sim import SimLoop
from server.sim.exceptions import SimError
from server.sim.grasp import OBJECTS
from server.sim.world import World
from workstation_ui.model.procedures import ProcedureInfo, ReviewStatus

_log = logging.getLogger(__name__)

REVIEW_SPEED = 6.0
"""Review time per wall second: fast enough that the ORU changeout (about 125 s) reviews in about 20 s, slow
enough to follow on the phantom (assumption)."""
REVIEW_DT = 0.05
"""The review steps its robot side and ticks the runner every 50 ms of review time: the procedure service's
own 20 Hz. Inside a step the sim runs its primitives at their own periods, so only when commands land is
coarser than on the robot side's 100 Hz loop. Telemetry encode and decode, not physics, was most of the
cost at 20 ms (measured: 12.8 s of one core for the 148 s ORU changeout at 50 ms, 17.5 s at 20 ms)."""
REVIEW_STATE_HZ = 1.25 / REVIEW_DT
"""Above one state per step, so every step publishes one: the runner judges a step done from the first state
after its command's reply, and a state from before the command (still showing the previous goal
``arrived`` or ``contact``) would end or fail the step wrongly (measured: at 25 Hz with 20 ms steps the ORU
changeout failed at "Right tool clear: unexpected contact")."""
BREAK_MARGIN = 0.1
"""A review refuses a motion that comes more than this fraction inside a rule's stop distance. The rules close on a
stop distance asymptotically, and an arm they slide along structure comes a few millimetres under it (the step's
linearisation, the booms' ringing): that is the rule working, not broken (issue 16)."""
MAX_REVIEW_S = 900.0
"""A review still unfinished after this much review time has failed (a step that never completes)."""
BATCH_S = 0.2
"""At most this much review time is stepped between looks at the clock, a cancel and the phantom's pose."""
SEEDED_MODES = ("hold", "auto", "auto_sequence", "stow")
"""Modes a review starts an arm in as telemetry reports it; an arm in a manual mode (teleop, Cartesian, the RMS
hand-controller and joint-drive modes) has no operator in the review and is reviewed from hold."""

FLY_TO_PREVIEW = "fly_to_preview"
"""The name the fly-to preview's procedure and its status carry."""

Pose = tuple[float, float, float, float, float, float, float]


def seed_loop(loop: SimLoop, state: msg.State) -> list[str]:
    """Puts a fresh ``loop`` (its world just reset) where ``state`` says the robot is; returns what could not
    be seeded (empty when everything was).
    """
    w = loop.world
    m, d = w.model, w.data
    notes: list[str] = []
    for j in w.joints:
        sample = state.joints.get(j.name)
        if sample is not None:
            d.qpos[j.qpos_adr] = sample.q
    for obj in OBJECTS:
        pose = state.poses.get(obj)
        if pose is not None:
            adr = int(m.jnt_qposadr[m.joint(f"{obj}_free").id])
            d.qpos[adr:adr + 7] = pose
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    loop.servos.hold(w.q())
    # The reset world latched both ORUs where the keyframe has them; latch each only where the robot side
    # says it is latched now.
    for obj in loop.grasping.relatch(dict(state.latched)):
        notes.append(f"{obj} is reported latched at {state.latched[obj]} but is not within its capture range here")
    for arm, obj in state.grasped.items():
        if obj is not None:
            try:
                loop.grasp(arm, obj)
            except SimError as exc:
                notes.append(f"{arm} holds {obj} but cannot grasp it here: {exc}")
    for arm, mode in state.mode.items():
        if mode != "hold" and mode in SEEDED_MODES:
            try:
                loop.set_mode(arm, mode)
            except SimError as exc:
                notes.append(f"{arm} reviewed from hold: {exc}")
    for light, level in state.lights.items():
        if level > 0.0:
            try:
                loop.set_light(light, level)
            except SimError as exc:
                notes.append(f"light {light}: {exc}")
    for camera, ptz in state.cameras.items():
        try:
            loop.cameras.set_target(camera, ptz.pan, ptz.tilt, ptz.fovy)
        except SimError as exc:
            notes.append(f"camera {camera}: {exc}")
    loop.cameras.step(1e6)  # straight to the reported pointing: every axis lands on its target
    if state.estop:
        loop.emergency_stop()
    return notes


def fly_to_procedure(position: Sequence[float], wxyz: Sequence[float], rms_mode: str | None) -> Procedure:
    """The fly-to as a procedure of one E-move: the RMS into auto sequence unless ``rms_mode`` already is, then
    the runner's own ``fly_to`` step, so a preview plays the fly-to exactly as a procedure's review does (the
    goal the robot side sets, its arrival or stall, a clearance rule's block).

    Raises:
        ValueError: For a position that is not 3 finite numbers or a quaternion that is not 4 finite numbers
            of non-zero norm (the step's own checks, as at a procedure file's load).
    """
    args: dict[str, Any] = {"position": [float(v) for v in position], "quat": [float(v) for v in wxyz]}
    VERBS["fly_to"].validate(args, "fly-to preview")
    steps = [] if rms_mode == FLY_TO_MODE else [
        Step("mode", {"arm": "rms", "mode": FLY_TO_MODE}, "RMS auto sequence")]
    steps.append(Step("fly_to", args, "Fly to the placed target"))
    return Procedure(FLY_TO_PREVIEW, "RMS fly-to preview", "Fly the RMS to the target placed in the 3-D view "
                     "on the station's model before flying it (FLY TO's PREVIEW)", (),
                     (EMove("Fly to the placed target", tuple(steps)),))


def listing_mismatch(proc: Procedure, listed: ProcedureInfo) -> str | None:
    """None if the station's copy of a procedure has the steps the robot side lists, else the first
    difference."""
    local = [(proc.emoves[i].name, s.title, s.verb, s.waits_for_operator) for i, s in proc.steps]
    remote = [(s.emove, s.title, s.verb, s.confirm) for s in listed.steps]
    if len(local) != len(remote):
        return f"{len(local)} steps here, {len(remote)} on the robot side"
    for i, (a, b) in enumerate(zip(local, remote, strict=True)):
        if a != b:
            return f"step {i + 1} is {a[1]!r} ({a[2]}) here, {b[1]!r} ({b[2]}) on the robot side"
    return None


@dataclass(frozen=True)
class _Job:
    review_id: int
    name: str
    listed: ProcedureInfo | None
    """The robot side's listing the station's copy must match; None for a procedure built in code."""
    state: msg.State
    procedure: Procedure | None = None
    """The procedure to play when it is not one of the library's (the fly-to preview's)."""


class _Cancelled(Exception):
    pass


class ProcedureReview:
    """Plays procedures on a local robot side on its own thread, one at a time (the model's ``Reviewer``).

    Thread-safe: the station's refresh thread calls :meth:`start`, :meth:`cancel`, :meth:`status` and
    :meth:`pose`; the review thread, started by the first :meth:`start`, is the only one that touches the
    local robot side (its MuJoCo data, like the robot side's own loop thread).

    Args:
        station: Stamped on the review's commands, as the run's will be.
        library: The station's copies of the procedures (``procedures/library`` by default, read on first use).
        speed: Review time per wall second.
        max_review_s: Review time after which an unfinished review fails.
        clock: Monotonic wall clock, for the pacing.
        name: Its thread's name, before the station id (the fly-to preview has one of its own).
    """

    def __init__(self, station: str = "afd", library: Mapping[str, Procedure] | None = None,
                 speed: float = REVIEW_SPEED, max_review_s: float = MAX_REVIEW_S,
                 clock: Callable[[], float] = time.monotonic, name: str = "review") -> None:
        if not speed > 0.0:
            raise ValueError(f"review speed must be positive, got {speed!r}")
        self.station = station
        self.name = name
        self.speed = speed
        self.max_review_s = max_review_s
        self._library = dict(library) if library is not None else None
        self._clock = clock
        self._cond = threading.Condition()
        self._job: _Job | None = None
        self._wanted = 0  # the review that should be playing; 0 after a cancel
        self._status: ReviewStatus | None = None
        self._pose: tuple[int, dict[str, float], dict[str, Pose]] | None = None
        self._thread: threading.Thread | None = None
        self._closed = False
        self._world: World | None = None
        self._sites: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
        self.wall_busy_s = 0.0
        """Wall seconds the review thread spent stepping (its cost), over every review."""

    # --- the model's side (any thread) ----------------------------------------------------------------

    def start(self, review_id: int, name: str, listed: ProcedureInfo, state: msg.State) -> None:
        """Plays the station's copy of library procedure ``name``, once it matches the robot side's ``listed``."""
        self._begin(_Job(review_id, name, listed, state), len(listed.steps))

    def play(self, review_id: int, procedure: Procedure, state: msg.State) -> None:
        """Plays a procedure built in code, as REVIEW plays a library one (it has no listing to match)."""
        self._begin(_Job(review_id, procedure.name, None, state, procedure), len(procedure.steps))

    def preview_fly_to(self, review_id: int, position: Sequence[float], wxyz: Sequence[float],
                       state: msg.State) -> None:
        """Plays the RMS's fly-to to a world target (the fly-to PREVIEW, issue 16 item 5) from the robot as
        ``state`` shows it.

        Raises:
            ValueError: For a target that is not 3 finite numbers and a unit-able quaternion (naming which).
        """
        self.play(review_id, fly_to_procedure(position, wxyz, state.mode.get("rms")), state)

    def _begin(self, job: _Job, steps: int) -> None:
        with self._cond:
            if self._closed:
                return
            self._job = job
            self._wanted = job.review_id
            self._status = ReviewStatus(job.review_id, job.name, "starting", steps=steps, speed=self.speed,
                                        message="building the station's model of the robot")
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=f"{self.name}-{self.station}", daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def cancel(self) -> None:
        with self._cond:
            self._wanted = 0
            self._job = None
            self._cond.notify_all()

    def status(self) -> ReviewStatus | None:
        """The latest status of the latest review."""
        with self._cond:
            return self._status

    def pose(self) -> tuple[int, dict[str, float], dict[str, Pose]] | None:
        """(serial, joint positions, ORU poses) of the review's robot now, the serial bumping on each change;
        None before the first review has stepped."""
        with self._cond:
            return self._pose

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._wanted = 0
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    # --- the review thread ----------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._job is not None or self._closed)
                if self._closed:
                    return
                job, self._job = self._job, None
            assert job is not None
            try:
                self._play(job)
            except _Cancelled:
                self._set(job, state="cancelled", message="review cancelled")
            except Exception as exc:  # a bug of ours fails this review, not the station
                _log.exception("review of %s failed", job.name)
                self._set(job, state="failed", message=f"review failed: internal error: {type(exc).__name__}: {exc}")

    def _set(self, job: _Job, **changes: Any) -> None:
        with self._cond:
            if self._status is not None and self._status.review_id == job.review_id:
                self._status = dataclasses.replace(self._status, **changes)

    def _live(self, job: _Job) -> None:
        if self._wanted != job.review_id or self._closed:
            raise _Cancelled

    def _procedure(self, job: _Job) -> Procedure | str:
        if job.procedure is not None:
            return job.procedure
        assert job.listed is not None  # a library procedure's job always carries the listing
        if self._library is None:
            self._library = load_library()
        proc = self._library.get(job.name)
        if proc is None:
            return f"this station has no copy of {job.name} to review (procedures/library)"
        differs = listing_mismatch(proc, job.listed)
        if differs is not None:
            return f"this station's copy of {job.name} differs from the robot side's ({differs}): not reviewed"
        return proc

    def _play(self, job: _Job) -> None:
        proc = self._procedure(job)
        if isinstance(proc, str):
            self._set(job, state="failed", message=f"review failed: {proc}")
            return
        if self._world is None:
            self._world = World()
        world = self._world
        world.reset()
        loop = SimLoop(world)
        notes = seed_loop(loop, job.state)
        self._publish_pose(loop)  # the phantom starts where the robot is, not where the last review ended
        # Review time: the local robot side's clock and the runner's; it stood at 0 through the first step.
        robot = LocalRobot(loop=loop, station=self.station, state_rate_hz=REVIEW_STATE_HZ, first_step_s=REVIEW_DT)
        try:
            robot.t += REVIEW_DT
            if self._sites is None:
                self._sites = robot.sites
            runner = Runner(proc, bus_sender(robot.bus, robot.keys, self.station), self._sites,
                            clock=lambda: robot.t)
            try:
                runner.start(robot.state)
            except RuntimeError as exc:
                self._set(job, state="failed", message=f"review failed: {exc}")
                self._publish_pose(loop)
                return
            self._step_through(job, robot, runner, notes)
        finally:
            robot.close()

    def _step_through(self, job: _Job, robot: LocalRobot, runner: Runner, notes: list[str]) -> None:
        loop = robot.loop
        start_t = robot.t
        durations: list[float] = []
        step_started = start_t
        confirms = 0
        closest: tuple[float, str, tuple[str, str], float] | None = None  # under a rule: where, the pair, its stop
        broken: tuple[str, str] | None = None  # the first rule the motion broke, and at which step
        wall0 = self._clock()
        self._set(job, state="running", message="; ".join(notes), steps=runner.status.steps)
        while not runner.finished:
            self._live(job)
            review_s = robot.t - start_t
            lead = review_s - (self._clock() - wall0) * self.speed
            if lead > 0.0:
                time.sleep(min(lead / self.speed, 0.05))  # ahead of speed x real time: never faster
                continue
            if lead < -BATCH_S:
                wall0 = self._clock() - (review_s + BATCH_S) / self.speed  # behind: no burst to catch up
            t_busy = self._clock()
            for _ in range(max(1, round(BATCH_S / REVIEW_DT))):
                runner.tick(robot.step(REVIEW_DT))
                # Clearance along the whole motion (issue 16 item 5): the closest approach any rule covers, and the
                # first stop distance the motion came inside.
                for x in loop.clearance.approaches:
                    level, rule = loop.avoidance.verdict(x, loop.sim_time)
                    if rule is None:
                        continue
                    step = f"at step {min(runner.status.step + 1, runner.status.steps)} ({runner.status.step_title})"
                    if closest is None or x.distance_m < closest[0]:
                        closest = (x.distance_m, f"{x.part_a} - {x.object} {step}", (x.part_a, x.object), rule.stop_m)
                    inside = x.distance_m < (1.0 - BREAK_MARGIN) * rule.stop_m
                    if broken is None and rule.creep_m_s is None and inside:
                        # Inside a stop distance: a break. A rule that only stopped the arm short of one for a
                        # moment (the motion then slid on and arrived) is not; one that stopped the step for good
                        # blocks it, below.
                        broken = (f"{x.part_a} came {x.distance_m:.3f} m from {x.object}, inside rule {rule.name}'s "
                                  f"{rule.stop_m:.2f} m stop distance", step)
                    break  # closest first: the first covered pair is the closest
                if runner.blocked:
                    broken = broken or (f"blocked by a clearance rule: {clearance_reason(robot.state)}",
                                        f"at step {runner.status.step + 1} ({runner.status.step_title})")
                    runner.abort(f"clearance: {broken[0]}, {broken[1]}")
                    break
                if runner.status.state == "confirm":
                    runner.confirm()  # the review passes each marked point itself; the run will wait there
                    confirms += 1
                while len(durations) < min(runner.status.step, runner.status.steps):
                    durations.append(robot.t - step_started)
                    step_started = robot.t
                if runner.finished or robot.t - start_t > self.max_review_s:
                    break
            self.wall_busy_s += self._clock() - t_busy
            self._publish_pose(loop)
            st = runner.status
            self._set(job, step=st.step, emove=st.emove, step_title=st.step_title, sim_s=robot.t - start_t,
                      wall_s=self._clock() - wall0, step_elapsed_s=robot.t - step_started, durations=tuple(durations),
                      confirms=confirms)
            if not runner.finished and robot.t - start_t > self.max_review_s:
                runner.abort(f"not finished after {self.max_review_s:g} s of review time")
                break
        st = runner.status
        total = robot.t - start_t
        if closest is not None:
            self._set(job, min_clearance_m=closest[0], min_clearance_at=closest[1], min_clearance_pair=closest[2],
                      min_clearance_stop_m=closest[3])
        if broken is not None:
            # A review that breaks a clearance rule refuses RUN with the reason (issue 16 item 5).
            self._set(job, state="failed", message=f"review refused: {broken[0]}, {broken[1]}", refused=broken[0],
                      sim_s=total, durations=tuple(durations))
            return
        if st.state == "done":
            message = f"review complete: {st.steps} steps, {total:.1f} s"
            if closest is not None:
                message += f"; closest {closest[0]:.2f} m, {closest[1]}"
            if confirms:
                message += f" ({confirms} confirmation point{'s' if confirms != 1 else ''} the run will wait at)"
            if notes:
                message += f"; seeded with: {'; '.join(notes)}"
            self._set(job, state="done", step=st.steps, message=message, sim_s=total, durations=tuple(durations))
        else:
            where = f"at step {min(st.step + 1, st.steps)} of {st.steps}"
            self._set(job, state="failed", message=f"review failed {where}: {st.message}", sim_s=total,
                      durations=tuple(durations))

    def _publish_pose(self, loop: SimLoop) -> None:
        w = loop.world
        q = {j.name: float(v) for j, v in zip(w.joints, w.q(), strict=True)}
        objects: dict[str, Pose] = {}
        for obj in OBJECTS:
            b = w.model.body(obj).id
            objects[obj] = (*w.data.xpos[b].tolist(), *w.data.xquat[b].tolist())
        with self._cond:
            serial = self._pose[0] + 1 if self._pose is not None else 0
            self._pose = (serial, q, objects)

