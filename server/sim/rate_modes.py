"""The rate-commanded modes: Cartesian hand-controller control of an FTS arm and of the RMS, RMS single
joint, direct and backup drive, and the RMS automatic fly-to (seed ES-03, TR-05, TR-06; ARCHITECTURE.md
section 5).

- One pair of hand controllers, a translational (THC, ``v``) and a rotational (RHC, ``w``), deflections in
  [-1, 1] per axis,
  flies one arm at a time: the *hand-controller arm*, which a mode change into a hand-controller mode
  selects (or :meth:`RateModes.configure` does). Its rates are in a selectable frame: for an FTS arm the
  FTS body, its tool, or a viewing camera; for the RMS the mode sets it (Orbiter axes in
  ``orbiter_*``, end-effector axes in ``end_effector``, payload axes about the payload in ``payload``).
- An arm in a Cartesian mode that the hand controllers are not flying holds its tool pose (in the FTS
  body frame), still resolved every period.
- ``single_joint`` drives one RMS joint at a commanded rate through the software's rate and acceleration
  limits; ``direct_drive`` and ``backup_drive`` drive it at a fixed fraction of its rate limit with no
  shaping, as hardwired contingency paths do (ES-03, L7440).
- ``auto_sequence`` flies the end effector to an operator-designated pose ("fly-to", ES-03) on a
  trapezoidal profile within the unloaded rates, and reports arrival inside the 2 in / 1 deg tip accuracy
  (TR-07, L7557).
- Any input stream older than ``stale_after_s`` (having been live since the mode was entered) holds the
  arm and raises ``input_stale/<device>`` (issue 4 item 5).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from server.sim.cartesian import (
    SETTLED_RATE,
    ArmResolver,
    CartesianConfig,
    clamp3,
    deadband3,
    so3_exp,
    so3_log,
    trapezoid_speed,
)
from server.sim.exceptions import ModeUnavailableError, OutOfRangeError, UnknownNameError
from server.sim.force import ForceControl
from server.sim.modes import (  # noqa: F401  (HC_MODES, JOINT_DRIVE_MODES re-exported for the sim's users)
    ARM_JOINTS,
    BYPASS_MODES,
    FRAMES,
    HC_MODES,
    JOINT_DRIVE_MODES,
    ORUS,
    RMS_JOINTS,
    SCALES,
)
from server.sim.rms_shaping import RmsShaping
from server.sim.safety import Caution
from server.sim.servo import Servos
from server.sim.shaping import CommandShaping
from server.sim.world import World

RESOLVED_MODES = {"fts_left": ("cartesian", "auto"), "fts_right": ("cartesian", "auto"),
                  "rms": HC_MODES["rms"] + ("auto_sequence",)}
GOAL_MODES = {"fts_left": "auto", "fts_right": "auto", "rms": "auto_sequence"}
"""The mode in which each arm flies to pose goals (FTS ``move_tool``, RMS ``fly_to``)."""
"""Modes that run rate resolution every primitive period."""
FLY_TO_TOLERANCE = (0.0508, math.radians(1.0))
"""The RMS tip positioning accuracy, 2 in and 1 deg (seed TR-07, L7557): fly-to has arrived inside it."""
STALL_S = 10.0
"""A goal that has not come 1 mm (or 1 mrad) closer for this long is ``stalled``: out of reach, at a joint
limit or a singularity; the arm holds where it got to, and a procedure can react (assumption). Two periods of
the slowest first mode of the flexible RMS with the FTS on it (0.2 Hz, spar_srms README "Boom flexibility"):
an FTS tool riding that sway comes no closer for a period at a time, and 3 s called that a stall."""
BLOCKED_AFTER_S = 1.0
"""A goal whose motion the clearance rules have stopped for this long is ``blocked`` (the arm holds)."""
TOOL_TOLERANCE = (0.001, math.radians(0.5))
"""An FTS tool move has arrived inside 1 mm and 0.5 deg (assumption: ORU seating needs 2 mm and 2 deg)."""
FTS_REACH_M = 2.0
"""A tool goal farther than this from the arm's shoulder is refused (the arm is about 1.7 m long)."""
RMS_REACH_M = 10.668
"""The RMS's effective reach envelope, about 35 ft from the arm base (seed TR-02, L7513; DIGEST 3.2), not its 50 ft
(15.2 m) overall length: a fly-to target farther than this from the shoulder is refused. The default of
``[envelope] reach_m`` in robots/spar_srms/control.toml, which the RMS's ``RateModes`` reads."""
UNLOADED_PAYLOAD_MAX_KG = 50.0
"""The default of ``[envelope] unloaded_payload_max_kg`` (robots/spar_srms/control.toml; assumption): more than this
on the end effector in an unloaded-rate mode raises the RMS LOAD caution (:meth:`RateModes.load_caution`)."""
UNLOADED_RATE_MODES = ("orbiter_unloaded", "end_effector")
"""The hand-controller modes whose rate limits assume an unloaded arm (seed ES-03, L7431-L7434: Orbiter Unloaded,
and End Effector "as Unloaded"); Orbiter Loaded and Payload use the payload-specific constants."""

# A MuJoCo camera looks along -z with y up; the hand controllers' camera frame is x into the picture,
# y to the picture's left, z up, like the body frame, so "push forward" moves away from the viewer.
_CAMERA_TO_HC = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
_ORBITER_AXES = np.eye(3)
_ORBITER_AXES.setflags(write=False)  # shared by every caller: read-only, so none can change the others'


@dataclass
class HcSettings:
    """What the hand controllers fly and how; reported in ``fts/state`` as ``hc``."""

    arm: str = "rms"
    frame: str = "tool"
    camera: str | None = None
    scale: str = "coarse"


@dataclass
class InputStream:
    """The latest sample of one input device and when (sim time) it arrived."""

    value: np.ndarray | None = None
    joint: str | None = None
    received: float = -math.inf

    def live(self, now: float, stale_after: float) -> bool:
        return self.value is not None and now - self.received <= stale_after


@dataclass
class FlyTo:
    """A pose goal of an arm's point of resolution (world frame): the RMS fly-to, an FTS tool move."""

    rotation_world: np.ndarray
    position_world: np.ndarray
    status: str = "flying"  # flying | settling | arrived | contact | stalled
    until_contact: float | None = None  # N: a guarded move, stopped (status "contact") on this much sensed force
    max_speed: float | None = None  # m/s: slower than the arm's maximum (a careful insertion)
    force_ref: np.ndarray | None = None  # the wrist sensor's wrench as the guarded move began (tool frame)
    best: float = math.inf  # closest the point has come (m + rad), for stall detection
    best_at: float = -math.inf  # sim time of that


@dataclass
class ArmStatus:
    """Per-arm outcome of the last resolved period, for caution and warning."""

    sigma_min: float = math.inf
    ik_failed: bool = False
    saturated: bool = False


@dataclass
class RateModes:
    """State and per-period control of every rate-commanded mode; the loop owns one.

    Args:
        world: The world.
        servos: The servos the modes drive.
        fts: ``[cartesian]`` of the FTS.
        rms: ``[cartesian]`` of the RMS, plus its loaded-rate and contingency numbers.
        sites: Site names: ``fts_left_tool``, ``fts_right_tool``, ``fts_body``, ``rms_end_effector``.
    """

    world: World
    servos: Servos
    fts: CartesianConfig
    rms: CartesianConfig
    payload_momentum: float
    payload_body: str
    direct_drive_fraction: float
    backup_drive_fraction: float
    hc: HcSettings = field(default_factory=HcSettings)
    fly_to: FlyTo | None = None
    goals: dict[str, FlyTo | None] = field(default_factory=lambda: {"fts_left": None, "fts_right": None})
    force: ForceControl | None = None
    """The force/torque sensors, load limiter and compliance (server/sim/force.py); set by the loop: a guarded
    move stops on its wrist sensor, a load-limited arm's twist loses its push, a compliant tool yields."""
    clearance_stopped: Callable[[str], float | None] | None = None
    """Since when (sim time) the clearance rules have stopped an arm's motion toward something, or None
    (server/sim/avoidance.py ClearanceGovernor.stopped_since); set by the loop. A goal they stop is ``blocked``."""
    tip_vibration_m: Callable[[], float] | None = None
    """The RMS tip's vibration amplitude now (m; server/sim/flex.py TipVibration): a fly-to has arrived only
    once the tip is inside the tolerance however it rings (TR-07); set by the loop."""

    def __post_init__(self) -> None:
        w = self.world
        fts = (self.fts.singular_sigma, self.fts.singular_damping)
        self.resolvers = {
            "fts_left": ArmResolver(w, "fts_left", tuple(f"fts_left_{j}" for j in ARM_JOINTS), "fts_body", *fts),
            "fts_right": ArmResolver(w, "fts_right", tuple(f"fts_right_{j}" for j in ARM_JOINTS), "fts_body", *fts),
            "rms": ArmResolver(w, "rms", RMS_JOINTS, None, self.rms.singular_sigma, self.rms.singular_damping),
        }
        self.inputs = {"thc": InputStream(), "rhc": InputStream(), "rms_joint": InputStream()}
        self.status = {arm: ArmStatus() for arm in self.resolvers}
        self._entered = dict.fromkeys(self.resolvers, -math.inf)
        self.rms_index = np.array([w.joint_index[j] for j in RMS_JOINTS])
        # Site ids by name: ``model.site(name)`` builds a wrapper object per call, and the hand-controller axes
        # are read at the telemetry rate.
        self._site_id = {w.model.site(i).name: i for i in range(w.model.nsite)}
        bid = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_BODY, self.payload_body)
        if bid < 0:
            raise UnknownNameError(f"[cartesian] payload_body {self.payload_body!r} is not in the scene")
        self.payload_mass = float(w.model.body_subtreemass[bid])
        envelope = w.controls["spar_srms"].extra.get("envelope", {}) if "spar_srms" in w.controls else {}
        self.reach_envelope_m = float(envelope.get("reach_m", RMS_REACH_M))
        """The RMS's reach envelope (m from its shoulder, TR-02): fly-to refuses a target beyond it."""
        self.unloaded_payload_max_kg = float(envelope.get("unloaded_payload_max_kg", UNLOADED_PAYLOAD_MAX_KG))
        if not (self.reach_envelope_m > 0 and self.unloaded_payload_max_kg >= 0):
            raise ValueError("[envelope]: reach_m must be > 0 and unloaded_payload_max_kg >= 0")
        self._held_mass = {name: float(w.model.body_subtreemass[w.model.body(name).id])
                           for name in ORUS if mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0}
        factor = min(1.0, self.payload_momentum / (self.payload_mass * self.rms.max_linear))
        self.loaded_rates = (self.rms.max_linear * factor, self.rms.max_angular * factor)
        # Command shaping of the RMS (seed SS-01..SS-10): one sequence on all six joints, at its servo period;
        # its state in one place (server/sim/rms_shaping.py). ``shaping`` is the operator's choice and design.
        self.rms_shaping = RmsShaping(w, self.servos.setpoint, self.rms_index)
        self.shaping: CommandShaping = self.rms_shaping.command

    # --- configuration and inputs (validated before anything changes) -----------------------------------

    def configure(self, arm: str | None = None, frame: str | None = None, camera: str | None = None,
                  scale: str | None = None) -> HcSettings:
        """Sets any of: which arm the hand controllers fly, the FTS reference frame (and its camera), and
        coarse or vernier scale.

        Raises:
            UnknownNameError: For an unknown arm, frame, scale or camera.
            OutOfRangeError: For ``frame="camera"`` without a camera.
        """
        if arm is not None and arm not in self.resolvers:
            raise UnknownNameError(f"unknown arm {arm!r}; arms: {', '.join(self.resolvers)}")
        if frame is not None and frame not in FRAMES:
            raise UnknownNameError(f"unknown frame {frame!r}; frames: {', '.join(FRAMES)}")
        if scale is not None and scale not in SCALES:
            raise UnknownNameError(f"unknown scale {scale!r}; scales: {', '.join(SCALES)}")
        if camera is not None and camera not in self.world.cameras:
            raise UnknownNameError(f"unknown camera {camera!r}; cameras: {', '.join(self.world.cameras)}")
        if (frame or self.hc.frame) == "camera" and (camera or self.hc.camera) is None:
            raise OutOfRangeError("frame 'camera' needs a camera: name the viewing camera")
        if arm is not None and arm != self.hc.arm:
            self.resolvers[arm].twist_world[:] = 0.0
        self.hc = HcSettings(arm or self.hc.arm, frame or self.hc.frame, camera or self.hc.camera,
                             scale or self.hc.scale)
        return self.hc

    def offer(self, device: str, value: np.ndarray, now: float, joint: str | None = None) -> None:
        """One hand-controller (``thc``/``rhc``, 3 values) or ``rms_joint`` (1 value and a joint) sample.

        Raises:
            UnknownNameError: For an unknown device, or a joint that is not an RMS joint.
            OutOfRangeError: For a wrong size or a non-finite value.
        """
        if device not in self.inputs:
            raise UnknownNameError(f"unknown input device {device!r}; devices: {', '.join(self.inputs)}")
        value = np.asarray(value, dtype=float).reshape(-1)
        size = 1 if device == "rms_joint" else 3
        # Checked on Python floats: at 1 to 3 values that is several times cheaper than numpy's reductions,
        # and inputs arrive at 50 Hz per device.
        values = value.tolist()
        if len(values) != size or not all(map(math.isfinite, values)):
            raise OutOfRangeError(f"{device} sample must be {size} finite number(s), got {values!r}")
        if device != "rms_joint" and max(map(abs, values)) > 1.0:
            raise OutOfRangeError(f"{device} deflections must be in [-1, 1], got {values!r}")
        if device == "rms_joint" and joint not in RMS_JOINTS:
            raise UnknownNameError(f"rms_joint drives RMS joints only; got {joint!r}; joints: {', '.join(RMS_JOINTS)}")
        self.inputs[device] = InputStream(value, joint, now)

    def set_fly_to(self, mode: str, position: np.ndarray, quat_wxyz: np.ndarray) -> FlyTo:
        """Designates the end-effector pose (world frame) the RMS flies to in ``auto_sequence``.

        Raises:
            ModeUnavailableError: Unless the RMS is in ``auto_sequence``.
            OutOfRangeError: For non-finite numbers, a quaternion far from unit length, or a target
                beyond the arm's reach.
        """
        self.fly_to = self._goal("rms", mode, position, quat_wxyz, None, "fly_to")
        return self.fly_to

    def set_tool_goal(self, arm: str, mode: str, position: np.ndarray, quat_wxyz: np.ndarray,
                      until_contact: float | None = None, max_speed: float | None = None,
                      comply: tuple[Sequence[float] | None, Sequence[float] | None] | None = None) -> FlyTo:
        """Flies an FTS arm's tool to a world-frame pose in ``auto`` (an E-move of a procedure). With
        ``until_contact`` it is a guarded move: it stops once the wrist sensor reads that many newtons more than
        as it began. With ``comply`` (stiffness, damping; None for the arm's own) the tool is compliant for this
        move only (an insertion, seed MC-03).

        Raises:
            UnknownNameError: For an arm without a tool.
            ModeUnavailableError: Unless the arm is in ``auto``.
            OutOfRangeError: For a malformed or unreachable goal or a non-positive contact threshold.
        """
        if arm not in ("fts_left", "fts_right"):
            raise UnknownNameError(f"move_tool is for the FTS arms (fts_left, fts_right), not {arm!r}")
        if until_contact is not None and not (math.isfinite(until_contact) and until_contact > 0):
            raise OutOfRangeError(f"until_contact must be a positive force in N, got {until_contact!r}")
        if max_speed is not None and not (math.isfinite(max_speed) and max_speed > 0):
            raise OutOfRangeError(f"max_speed must be a positive speed in m/s, got {max_speed!r}")
        gains = None
        if comply is not None and self.force is not None:
            gains = self.force.compliance.goal_gains(arm, *comply)
        goal = self._goal(arm, mode, position, quat_wxyz, until_contact, "move_tool")
        goal.max_speed = max_speed
        if self.force is not None:
            if until_contact is not None:
                goal.force_ref = self.force.wrench_now(arm)
            previous = self.goals.get(arm)
            if previous is not None and previous.status in ("flying", "settling"):
                self._end_goal(arm, mode, previous, previous.status)
            self.force.compliance.begin_move(arm, gains)
        self.goals[arm] = goal
        return goal

    def _end_goal(self, arm: str, mode: str, goal: FlyTo, status: str) -> None:
        """A goal stops short (contact, stalled, blocked): the arm holds where it is. A compliance offset is taken
        into the commanded pose (the resolver starts again from the pose the tool is at), so the tool does not
        spring back when a move's own compliance ends."""
        goal.status = status
        self.resolvers[arm].enter(self.point_site(arm, mode), self.world.data.qpos, self.servos.setpoint)
        if self.force is not None:
            self.force.compliance.end_move(arm)
        if arm == "rms":
            self.rms_shaping.restart()

    def _goal(self, arm: str, mode: str, position: np.ndarray, quat_wxyz: np.ndarray, until_contact: float | None,
              verb: str) -> FlyTo:
        if mode != GOAL_MODES[arm]:
            raise ModeUnavailableError(f"{verb} needs {arm} in {GOAL_MODES[arm]}; it is in {mode}")
        p, q = np.asarray(position, float), np.asarray(quat_wxyz, float)
        if p.shape != (3,) or q.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise OutOfRangeError(f"{verb} needs a finite position [3] and quaternion [4] (w, x, y, z)")
        n = float(np.linalg.norm(q))
        if not 0.9 < n < 1.1:
            raise OutOfRangeError(f"{verb} quaternion must be unit length, got norm {n:.3f}")
        shoulder_body = "rms_shoulder_yaw_link" if arm == "rms" else f"{arm}_shoulder_yaw_link"
        limit = self.reach_envelope_m if arm == "rms" else FTS_REACH_M
        reach = float(np.linalg.norm(p - self.world.data.xpos[self.world.model.body(shoulder_body).id]))
        if reach > limit:
            if arm == "rms":
                raise OutOfRangeError(
                    f"{verb} target is {reach:.2f} m from the RMS shoulder, beyond its {limit:.2f} m reach envelope "
                    f"({limit / 0.3048:.0f} ft from the arm base, TR-02)")
            raise OutOfRangeError(f"{verb} target is {reach:.2f} m from the {arm} shoulder, beyond its {limit} m")
        r = np.empty(9)
        mujoco.mju_quat2Mat(r, q / n)
        return FlyTo(r.reshape(3, 3), p.copy(), until_contact=until_contact)

    def grappled_mass(self, grasped: dict[str, str | None]) -> float:
        """What the RMS carries on its end effector (kg): the payload subtree (the FTS) and what its hands hold."""
        return self.payload_mass + sum(self._held_mass.get(obj or "", 0.0) for obj in grasped.values())

    def load_caution(self, mode: str | None, grasped: dict[str, str | None]) -> Caution | None:
        """RMS LOAD (seed ES-03, L7434: unloaded modes assume an unloaded arm): the RMS in an unloaded-rate mode
        with more than ``unloaded_payload_max_kg`` on its end effector flies the payload at the unloaded rates.
        Pure on its arguments (a mode and a grasp map copied on the loop thread), so the state publisher runs it."""
        if mode not in UNLOADED_RATE_MODES:
            return None
        mass = self.grappled_mass(grasped)
        if mass <= self.unloaded_payload_max_kg:
            return None
        return Caution(f"rms_load/{mode}", "caution",
                       f"RMS {mode.upper().replace('_', ' ')} RATES WITH {mass:.0f} KG PAYLOAD: SELECT LOADED")

    def goal(self, arm: str) -> FlyTo | None:
        return self.fly_to if arm == "rms" else self.goals.get(arm)

    # --- mode changes ------------------------------------------------------------------------------------

    def point_site(self, arm: str, mode: str) -> str:
        if arm == "rms":
            return "fts_body" if mode == "payload" else "rms_end_effector"
        return f"{arm}_tool"

    def enter(self, arm: str, mode: str, now: float) -> None:
        """Called by the loop after a mode change of ``arm`` to ``mode``."""
        self.status[arm] = ArmStatus()
        self._entered[arm] = now
        if arm == "rms":
            self.fly_to = None
        else:
            self.goals[arm] = None
        if self.force is not None:
            self.force.compliance.restart(arm)  # a mode change starts from where the arm is
        if mode in RESOLVED_MODES[arm]:
            self.resolvers[arm].enter(self.point_site(arm, mode), self.world.data.qpos, self.servos.setpoint)
            if mode in HC_MODES[arm]:
                self.hc = HcSettings(arm, self.hc.frame, self.hc.camera, self.hc.scale)
        if mode in JOINT_DRIVE_MODES:
            self.servos.setpoint_rate[self.rms_index] = 0.0
        if arm == "rms":
            self.rms_shaping.restart()

    # --- per period ----------------------------------------------------------------------------------------

    def step(self, arm: str, mode: str, period: float, now: float) -> np.ndarray | None:
        """Runs ``arm``'s rate mode for one primitive period; returns the joints it drove (or ``None``
        when ``mode`` is not a rate mode, so the loop runs the position primitive as before)."""
        if mode in RESOLVED_MODES[arm]:
            self._resolve(arm, mode, period, now)
            return self.resolvers[arm].index
        if arm == "rms" and mode in JOINT_DRIVE_MODES:
            self._joint_drive(mode, period, now)
            return self.rms_index
        return None

    def _rates(self, arm: str, mode: str) -> tuple[tuple[float, float], float]:
        """(max linear, max angular) at coarse scale, and the ramp time that sets the acceleration."""
        robot = "spar_srms" if arm == "rms" else "nasa_fts"
        ramp = max(self.world.controls[robot].ramp_time_s, 1e-3)
        if arm == "rms":
            rates = self.loaded_rates if mode in ("orbiter_loaded", "payload") else (self.rms.max_linear,
                                                                                     self.rms.max_angular)
        else:
            rates = (self.fts.max_linear, self.fts.max_angular)
        return rates, ramp

    def frame_rotation(self, arm: str, mode: str) -> np.ndarray:
        """World-from-frame rotation of the axes the hand-controller rates are in (at the setpoints)."""
        resolver = self.resolvers[arm]
        return self._axes(arm, mode, resolver.configuration.data, resolver.point_site or self.point_site(arm, mode))

    def _axes(self, arm: str, mode: str, data: mujoco.MjData, point_site: str) -> np.ndarray:
        """The hand-controller axes in ``data``: the RMS's by its mode (Orbiter axes unless end-effector or
        payload), an FTS arm's by the selected frame (body, camera, or the tool itself)."""
        m = self.world.model
        site_id = self._site_id

        def site_axes(name: str) -> np.ndarray:
            return data.site_xmat[site_id[name]].reshape(3, 3).copy()

        if arm == "rms":
            if mode in ("end_effector", "payload"):
                return site_axes("fts_body" if mode == "payload" else "rms_end_effector")
            return _ORBITER_AXES
        if self.hc.frame == "body":
            return site_axes("fts_body")
        if self.hc.frame == "camera" and self.hc.camera is not None:
            # Cameras are posed by the physics only (the resolver's kinematics skip mj_camlight).
            return self.world.data.cam_xmat[m.camera(self.hc.camera).id].reshape(3, 3) @ _CAMERA_TO_HC
        return site_axes(point_site)

    def _hc_twist(self, arm: str, mode: str, now: float, config: CartesianConfig,
                  rates: tuple[float, float]) -> np.ndarray:
        """The hand controllers' command for ``arm`` in world axes (zero if they fly another arm)."""
        if self.hc.arm != arm or mode not in HC_MODES[arm]:
            return np.zeros(6)
        if self.stale("thc", arm, now) or self.stale("rhc", arm, now):
            return np.zeros(6)  # a dead stream holds the arm: stop, whatever the other device says
        # On Python floats (two 3-vectors, every primitive period of the flown arm), then one matrix product:
        # several times cheaper than numpy's per-call overhead on each small step.
        scale = config.vernier if self.hc.scale == "vernier" else 1.0
        cols: list[list[float]] = []
        for device, rate in (("thc", rates[0]), ("rhc", rates[1])):
            stream = self.inputs[device]
            if not stream.live(now, config.stale_after_s):
                cols.append([0.0, 0.0, 0.0])  # never sent since mode entry: at rest
                continue
            assert stream.value is not None
            deflection = clamp3(*deadband3(*stream.value.tolist(), config.deadband), 1.0)
            cols.append([c * rate * scale for c in deflection])
        r = self.frame_rotation(arm, mode)
        return (r @ np.array(cols).T).T.reshape(6)

    def _fly_twist(self, arm: str, target: FlyTo | None, period: float, rates: tuple[float, float],
                   accel: tuple[float, float]) -> np.ndarray:
        resolver = self.resolvers[arm]
        if target is None or target.status in ("arrived", "contact", "stalled", "blocked"):
            # Done: the arm holds in its base frame (an FTS tool rides along if the RMS then moves).
            return np.zeros(6)
        r_cmd, p_cmd = resolver.commanded_pose_world()
        offset = self.force.compliance.offset_world(arm) if self.force is not None else None
        if offset is not None:
            # The goal steers the nominal pose; compliance holds the commanded one off it by its offset.
            p_cmd = p_cmd - offset[0]
            r_cmd = so3_exp(-offset[1]) @ r_cmd
        dp = target.position_world - p_cmd
        dr = so3_log(target.rotation_world @ r_cmd.T)
        dist, angle = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
        if dist < 1e-4 and angle < 1e-4:
            resolver.set_commanded_world(target.rotation_world, target.position_world)
            if target.status == "flying":
                target.status = "settling"
            return np.zeros(6)
        # Both motions on one clock, so the point moves along a straight line and turns evenly.
        t_lin = dist / rates[0]
        t_ang = angle / rates[1]
        lead = max(t_lin, t_ang, 1e-9)
        v_max, w_max = dist / lead, angle / lead
        v = trapezoid_speed(dist, v_max, accel[0] * v_max / rates[0], period)
        w = trapezoid_speed(angle, w_max, accel[1] * w_max / rates[1], period)
        return np.concatenate([dp / max(dist, 1e-12) * v, dr / max(angle, 1e-12) * w])

    def resume_joint_drive(self, rates: np.ndarray) -> None:
        """A model restarting the RMS mid-move in a joint-drive mode (the station's predictor, after
        :meth:`enter`): its joints carry on at ``rates`` (rad/s, RMS joint order) as if commanded so for the
        whole shaping sequence, instead of ramping up again from rest."""
        rates = np.asarray(rates, dtype=float)
        self.servos.setpoint_rate[self.rms_index] = rates
        self.rms_shaping.resume(rates)

    def _shaped(self, arm: str) -> bool:
        return arm == "rms" and self.shaping.active

    def _resolve(self, arm: str, mode: str, period: float, now: float) -> None:
        shaped = self._shaped(arm)
        force = self.force
        forced = force is not None and (force.limiter.limiting(arm) or force.compliance.engaged(arm))
        if self.resolvers[arm].settled and mode != GOAL_MODES[arm] and self.hc.arm != arm \
                and (not shaped or self.shaping.settled) and not forced:
            self.servos.keep_still(self.resolvers[arm].index)
            return  # held, settled and flown by nobody: nothing below can move it (see the settled check)
        config = self.rms if arm == "rms" else self.fts
        rates, ramp = self._rates(arm, mode)
        accel = (rates[0] / ramp, rates[1] / ramp)
        goal = self.goal(arm) if mode == GOAL_MODES[arm] else None
        if goal is not None and goal.max_speed is not None and goal.max_speed < rates[0]:
            scale = goal.max_speed / rates[0]
            rates = (goal.max_speed, rates[1] * scale)
            accel = (accel[0] * scale, accel[1] * scale)
        if mode == GOAL_MODES[arm]:
            if goal is not None and goal.status in ("flying", "settling") and force is not None \
                    and goal.until_contact is not None \
                    and force.guard_force(arm, goal.force_ref) >= goal.until_contact:
                # A guarded move: stop where the force built up and hold there.
                self._end_goal(arm, mode, goal, "contact")
            twist = self._fly_twist(arm, goal, period, rates, accel)
            accel = (accel[0] * 1.01, accel[1] * 1.01)  # the profile already respects it; no double shaping
        else:
            twist = self._hc_twist(arm, mode, now, config, rates)
        if forced:
            assert force is not None
            comply = force.compliance.step(arm, period)
            if comply is not None:
                twist = twist + comply
            twist = force.limiter.twist(arm, twist)
            if goal is not None and goal.status in ("flying", "settling") and force.limiter.pushed(arm):
                # The load limit stops a goal that pushes on past it (it backs off and holds); a goal away from
                # the push flies on, and the limit lets go once the load has fallen.
                self._end_goal(arm, mode, goal, "contact")
        resolver = self.resolvers[arm]
        moving_goal = goal is not None and goal.status in ("flying", "settling")
        joint_shaped = shaped and self.shaping.settings.option == "joint"
        if shaped and not joint_shaped:
            twist = self.rms_shaping.twist(twist)  # SS-10 (b): the Cartesian command, before resolution
        if resolver.settled and not moving_goal and not twist.any() and (not shaped or self.shaping.settled):
            # An arm holding still (the one the hand controllers do not fly, or a flown one at rest): the solve
            # would return the same zero rates from the same setpoints, and the drive would change nothing.
            self.servos.keep_still(resolver.index)
            return
        lead = (max(2.0 * rates[0] * period, 0.002), max(2.0 * rates[1] * period, math.radians(0.2)))
        idx = resolver.index
        rate_limit = self.servos.rate_limit[idx]
        setpoints = self.servos.setpoint
        if joint_shaped:
            setpoints = self.rms_shaping.plan_from(setpoints)
        result = resolver.step(self.world.data.qpos, setpoints, twist, period, rates, accel, rate_limit, lead)
        resolver.settled = (result.ok and not twist.any() and not resolver.twist_world.any()
                            and float(np.max(np.abs(result.qdot))) <= SETTLED_RATE)
        self.status[arm] = ArmStatus(result.sigma_min, not result.ok, result.scaled > 1.0)
        saturated = np.abs(result.qdot) >= 0.999 * rate_limit if result.scaled > 1.0 else None
        qdot = result.qdot
        if joint_shaped:
            qdot = self.rms_shaping.joint_rates(qdot, period)  # SS-10 (a): plan unshaped, drive shaped
        self.servos.drive(idx, qdot, period, accel_limited=False, saturated=saturated, governed=arm)
        stopped_since = self.clearance_stopped(arm) if self.clearance_stopped is not None else None
        if goal is not None and goal.status in ("flying", "settling") and stopped_since is not None \
                and now - stopped_since >= BLOCKED_AFTER_S:
            # A clearance rule holds the goal's motion at its stop distance: the arm holds there and a procedure
            # asks the operator (CA-02), instead of pressing on until the stall timer gives up.
            self._end_goal(arm, mode, goal, "blocked")
            return
        if goal is not None and goal.status in ("flying", "settling"):
            tol = FLY_TO_TOLERANCE if arm == "rms" else TOOL_TOLERANCE
            r_now, p_now = self._site_pose_physics(resolver.point_site or self.point_site(arm, mode))
            dist = float(np.linalg.norm(goal.position_world - p_now))
            angle = float(np.linalg.norm(so3_log(goal.rotation_world @ r_now.T)))
            ringing = self.tip_vibration_m() if arm == "rms" and self.tip_vibration_m is not None else 0.0
            inside = goal.status == "settling" and dist + ringing < tol[0] and angle < tol[1]
            if inside and np.max(np.abs(self.world.qd()[idx])) < 1e-3:
                goal.status = "arrived"
                if self.force is not None:
                    self.force.compliance.end_move(arm)
            elif inside:
                # Inside the tolerance, not yet at rest: an FTS tool riding the flexible RMS's sway passes through
                # the tolerance each swing while the sway decays, and that is settling, not a stall.
                goal.best_at = now
            elif dist + angle < goal.best - 1e-3:
                goal.best, goal.best_at = dist + angle, now
            elif now - goal.best_at > STALL_S and goal.best_at > -math.inf:
                self._end_goal(arm, mode, goal, "stalled")

    def _site_pose_physics(self, site: str) -> tuple[np.ndarray, np.ndarray]:
        sid = self.world.model.site(site).id
        return self.world.data.site_xmat[sid].reshape(3, 3).copy(), self.world.data.site_xpos[sid].copy()

    def _joint_drive(self, mode: str, period: float, now: float) -> None:
        stream = self.inputs["rms_joint"]
        rates = np.zeros(len(self.rms_index))
        if stream.live(now, self.rms.stale_after_s):
            assert stream.value is not None and stream.joint is not None
            i = RMS_JOINTS.index(stream.joint)
            rate = float(stream.value[0])
            if mode in BYPASS_MODES:
                fraction = self.direct_drive_fraction if mode == "direct_drive" else self.backup_drive_fraction
                limit = self.servos.rate_limit_unloaded[self.rms_index[i]]
                rate = math.copysign(fraction * limit, rate) if abs(rate) > 1e-9 else 0.0
            rates[i] = rate
        if mode == "single_joint" and self.shaping.active:
            # Ramped, then shaped (RmsShaping.joint_drive); direct and backup drive bypass the computer: never
            # shaped (ES-03).
            dv = self.servos.accel_limit[self.rms_index] * period
            self.servos.drive(self.rms_index, self.rms_shaping.joint_drive(rates, dv), period, accel_limited=False,
                              governed="rms")
            return
        # Direct and backup drive bypass the computer (ES-03): the clearance rules only annunciate them.
        self.servos.drive(self.rms_index, rates, period, accel_limited=mode == "single_joint",
                          governed="rms" if mode == "single_joint" else None)

    # --- reporting ----------------------------------------------------------------------------------------

    def stale(self, device: str, arm: str, now: float) -> bool:
        """Whether ``device`` was live for ``arm`` since its mode was entered and has since gone quiet."""
        stream = self.inputs[device]
        config = self.rms if arm == "rms" else self.fts
        return (stream.value is not None and stream.received >= self._entered[arm]
                and not stream.live(now, config.stale_after_s))

    def stale_inputs(self, arm: str, mode: str | None, now: float) -> list[str]:
        """The input devices that fly ``arm`` in ``mode`` and were live and have gone quiet (:meth:`stale`):
        the hand controllers for the arm they fly in a hand-controller mode, ``rms_joint`` for the RMS's joint
        drive."""
        if arm == "rms" and mode in JOINT_DRIVE_MODES:
            return ["rms_joint"] if self.stale("rms_joint", arm, now) else []
        if self.hc.arm == arm and mode in HC_MODES.get(arm, ()):
            return [d for d in ("thc", "rhc") if self.stale(d, arm, now)]
        return []

    def cautions(self, modes: dict[str, str], now: float) -> list[Caution]:
        out = []
        stale = [d for arm in dict.fromkeys((self.hc.arm, "rms")) for d in self.stale_inputs(arm, modes.get(arm), now)]
        for device in stale:
            out.append(Caution(f"input_stale/{device}", "caution", f"{device.upper().replace('_', ' ')} STALE"))
        for arm, mode in modes.items():
            if mode not in RESOLVED_MODES.get(arm, ()):
                continue
            status = self.status[arm]
            config = self.rms if arm == "rms" else self.fts
            label = arm.upper().replace("_", " ")
            if status.ik_failed:
                out.append(Caution(f"ik_failure/{arm}", "warning", f"{label} IK FAILED: HOLDING"))
            elif status.sigma_min < config.singular_sigma:
                out.append(Caution(f"singularity/{arm}", "caution", f"{label} NEAR SINGULARITY"))
        if modes.get("rms") in BYPASS_MODES:
            out.append(Caution(f"drive_bypass/{modes['rms']}", "caution",
                               f"RMS {modes['rms'].upper().replace('_', ' ')}: NO RATE RESOLUTION"))
        return out

    def hc_frame_pose_world(self, modes: dict[str, str]) -> tuple[np.ndarray, np.ndarray]:
        """Where the hand controllers act, as the physics has it now: the point of resolution of the arm
        they fly, with the axes their rates are in (what an on-screen controller should be drawn as)."""
        arm = self.hc.arm
        mode = modes.get(arm, "hold")
        resolving = mode in RESOLVED_MODES[arm]
        site = self.resolvers[arm].point_site if resolving and self.resolvers[arm].point_site else \
            self.point_site(arm, HC_MODES[arm][0])
        d = self.world.data
        p = d.site_xpos[self._site_id[site]].copy()
        return self._axes(arm, mode if resolving else "hold", d, site), p

    def hc_state(self) -> dict[str, str | None]:
        return {"arm": self.hc.arm, "frame": self.hc.frame, "camera": self.hc.camera, "scale": self.hc.scale}

    def fly_to_state(self) -> dict[str, object] | None:
        return _goal_state(self.fly_to)

    def goals_state(self) -> dict[str, dict[str, object]]:
        """The FTS arms' tool goals, for the arms that have one."""
        return {arm: state for arm, g in self.goals.items() if (state := _goal_state(g)) is not None}


def _goal_state(goal: FlyTo | None) -> dict[str, object] | None:
    if goal is None:
        return None
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, goal.rotation_world.reshape(9))
    return {"position": goal.position_world.tolist(), "quat": quat.tolist(), "status": goal.status}

