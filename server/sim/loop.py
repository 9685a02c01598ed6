"""The tickable sim loop: time is passed in; no threads, sleeps or sockets (ARCHITECTURE.md s.2)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from server.sim.avoidance import ClearanceGovernor, PendingReport
from server.sim.cameras import CameraRig, RenderSnapshot
from server.sim.cartesian import CartesianConfig
from server.sim.clearance import REPORTED_PAIRS, ClearanceMonitor
from server.sim.exceptions import EstopActiveError, ModeUnavailableError, OutOfRangeError, UnknownNameError
from server.sim.flex import TipVibration
from server.sim.force import ForceControl
from server.sim.grasp import Grasping
from server.sim.lights import LightBank
from server.sim.modes import (
    ARM_GROUPS,
    ARM_JOINTS,
    ARMS,
    AVAILABLE,
    BYPASS_MODES,
    LOADED_MODES,
    MODES,
    ORUS,
    POSE_SITES,
)
from server.sim.rate_modes import RESOLVED_MODES, FlyTo, HcSettings, RateModes
from server.sim.rms_readout import DcReadout
from server.sim.safety import Caution, ContactMonitor, joint_limit_cautions, rate_limit_cautions
from server.sim.servo import Servos
from server.sim.shaping import ShapingSettings
from server.sim.teleop import ArmTeleop, TeleopConfig
from server.sim.world import World

STOP_WITHIN_S = {"fts_left": 0.5, "fts_right": 0.5, "rms": 1.5}
"""Sim seconds from an arm's input going stale (``stale_after_s`` after its last sample) or its operator being
lost (:meth:`SimLoop.hold_all`) to every joint of the arm below ``BRAKE_LATCH_RATE`` (1e-3 rad/s), from full
rate. The seed gives no stopping time; these follow from the servos' torque limits and the arms' inertia
(robots' README, assumptions), braking as :meth:`SimLoop._stop_step` does. Measured (tests/test_server/
test_stopping.py): the RMS's joints near its unloaded rate limit (carrying the FTS) in 0.3 to 0.45 s, on its
brakes from there, its tip 85 to 125 mm on, near the 100 mm stopping distance at maximum speed the seed gives for
HERA, a 10 m payload-bay arm (CA-10, L6321); its flexible booms then ring on the brakes, 7 to 15 cm at the tip
6 s later (the RMS OSCILLATION caution; the rigid arm of before stopped in 0.9 to 1.25 s without ringing). An
FTS arm at up to its 30 deg/s limit in 0.1 to 0.15 s, 3 to 4 mm at the tool."""


@dataclass(frozen=True)
class SimState:
    """A snapshot of the robot side, in the sim's own types (the bridge maps it to the contract)."""

    sim_time: float
    joint_names: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray
    modes: dict[str, str]
    estop: bool
    cautions: tuple[Caution, ...]
    ptz: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Actual (pan, tilt, fovy) in degrees of each pan/tilt/zoom camera."""
    light_levels: dict[str, float] = field(default_factory=dict)
    """Level 0..1 of each operator-switched light."""
    hc: dict[str, str | None] = field(default_factory=dict)
    """What the hand controllers fly: arm, frame, camera, scale."""
    poses: dict[str, tuple[float, ...]] = field(default_factory=dict)
    """World-frame pose (x, y, z, qw, qx, qy, qz) of each control point (tools, FTS body, RMS end effector)."""
    fly_to: dict[str, object] | None = None
    """The RMS fly-to target and its status, while one is designated."""
    goals: dict[str, dict[str, object]] = field(default_factory=dict)
    """FTS tool goals (``move_tool`` in ``auto``) and their status, per arm that has one."""
    grasped: dict[str, str | None] = field(default_factory=dict)
    """What each FTS hand holds."""
    latched: dict[str, str | None] = field(default_factory=dict)
    """Where each ORU is latched (a latch site) or None while it floats or is held."""
    shaping: dict[str, object] = field(default_factory=dict)
    """The RMS's command shaping: shaper, auto, freq_hz, zeta, option, duration_s, impulses, and the first-mode
    estimate mode_hz (:meth:`SimLoop.shaping_state`)."""
    rms_tip: dict[str, object] = field(default_factory=dict)
    """The RMS tip's deflection from the rigid kinematics and its vibration amplitude (server/sim/flex.py)."""
    clearance: dict[str, object] = field(default_factory=dict)
    """The closest approaches and what the clearance rules make of them (server/sim/avoidance.py)."""
    wrench: dict[str, dict[str, object]] = field(default_factory=dict)
    """Per force/torque sensor: force, torque (tool frame, filtered, tared), level, limiting (server/sim/force.py)."""
    compliance: dict[str, dict[str, object]] = field(default_factory=dict)
    """Per FTS arm: the COMPLY switch, whether compliance acts, its gains and the offset it holds the tool at."""
    rms_readout: dict[str, object] = field(default_factory=dict)
    """The RMS's D&C readouts: its point of resolution's position, attitude and rates, the reach against the
    envelope, the grappled mass (server/sim/rms_readout.py)."""


class SimLoop:
    """Physics at the model's 2 ms step, primitive updates per joint group at their own periods.

    Args:
        world: The world to run; a fresh :class:`World` by default.
    """

    def __init__(self, world: World | None = None) -> None:
        self.world = world or World()
        self.servos = Servos(self.world)
        self.contacts = ContactMonitor(self.world)
        self.cameras = CameraRig(self.world, self.servos)
        self.lights = LightBank(self.world)
        self.modes = dict.fromkeys(ARMS, "hold")
        self.estop = False
        self.stopping: set[str] = set()
        """Arms coming to a controlled stop: their input went stale or their operator was lost."""
        self._was_stale = dict.fromkeys(ARMS, False)
        self._steps = 0
        self._remainder = 0.0
        step = self.world.dt
        # Periods in physics steps; 25 ms is 12.5 steps, so the FTS primitive alternates 12 and 13 steps
        # and keeps a 25 ms mean.
        self._period_s: dict[str, float] = {}
        for rc in self.world.controls.values():
            for jc in rc.joints:
                group = self.world.joint(jc.name).group
                self._period_s[group] = rc.primitive_period_s
        self._period_steps = {g: p / step for g, p in self._period_s.items()}
        self._next_due = dict.fromkeys(self._period_s, 0.0)
        teleop_config = TeleopConfig.from_dict(self.world.controls["nasa_fts"].extra["teleop"])
        self.teleop = {arm: ArmTeleop(arm, teleop_config) for arm in ("fts_left", "fts_right")}
        index = self.world.joint_index
        self._arm_joints = {arm: np.array([index[f"{arm}_{j}"] for j in ARM_JOINTS]) for arm in self.teleop}
        self._gripper = {arm: index[f"{arm}_gripper"] for arm in self.teleop}
        rms = self.world.controls["spar_srms"].extra["cartesian"]
        self.rate_modes = RateModes(
            self.world, self.servos,
            fts=CartesianConfig.from_dict(self.world.controls["nasa_fts"].extra["cartesian"]),
            rms=CartesianConfig.from_dict(rms),
            payload_momentum=float(rms["payload_momentum"]), payload_body=str(rms["payload_body"]),
            direct_drive_fraction=float(rms["direct_drive_fraction"]),
            backup_drive_fraction=float(rms["backup_drive_fraction"]),
        )
        self.grasping = Grasping(self.world)
        self.rate_modes.tip_vibration_m = lambda: self.tip.amplitude
        self.tip = TipVibration(self.world, period_s=self._period_s["rms"])
        # Clearance (issue 16): measured before the arms' primitives each period, applied to their commanded rates.
        self.clearance = ClearanceMonitor(self.world)
        self.avoidance = ClearanceGovernor.from_world(self.world, self.clearance, self.servos)
        # Force and torque (issue 17): the sensors sampled after physics, the load limiter judged before the arms'
        # primitives and taking the push off their rates after the clearance rules, the tools' compliance.
        self.force = ForceControl(self.world)
        limiter = self.force.limiter
        self.servos.governor = lambda group, idx, rate: limiter.govern(
            group, idx, self.avoidance.govern(group, idx, rate, self.sim_time))
        self.rate_modes.force = self.force
        self.rate_modes.clearance_stopped = self.avoidance.stopped_since.get
        # The stow pose is the home keyframe's (control.toml [stow]); the world starts there.
        self._stow_q = self.world.q()
        self._joint_names = tuple(j.name for j in self.world.joints)
        # Telemetry poses in one vectorised step: a site's world quaternion is its body's times the site's
        # fixed local one (q_world = q_body * q_local = R(q_local) @ q_body), an ORU's is its body's.
        m = self.world.model
        site_ids = np.array([m.site(s).id for s in POSE_SITES], dtype=np.intp)
        oru_ids = np.array([m.body(b).id for b in ORUS], dtype=np.intp)
        self._pose_names = (*POSE_SITES, *ORUS)
        self._pose_site_ids = site_ids
        self._pose_oru_ids = oru_ids
        self._pose_bodies = np.concatenate([m.site_bodyid[site_ids], oru_ids]).astype(np.intp)
        self._pose_right = np.stack([_right_multiplication(q) for q in m.site_quat[site_ids]]
                                    + [np.eye(4)] * len(oru_ids))
        # The RMS's D&C readouts (issue 20; seed ES-03, TR-07), finished on the publisher thread (Capture.state).
        self.dc_readout = DcReadout(self.world, self.rate_modes.reach_envelope_m)
        # The backup switches' effects in the sim (seed WH-28; issue 20): set_rms_brakes, set_safing, set_fts_power.
        self.rms_brakes = False
        self.safing = False
        self.fts_power = True
        self._switch_braked: set[str] = set()
        """Joint groups a backup switch holds on their brakes: RMS BRAKES the RMS's, FTS power off the FTS's."""
        self._fts_groups = tuple(g for g in self.servos.group_index if g.startswith("fts_"))

    @property
    def sim_time(self) -> float:
        return float(self.world.data.time)

    @property
    def primitive_periods(self) -> dict[str, float]:
        return dict(self._period_s)

    def tick(self, dt: float) -> None:
        """Advances the simulation by ``dt`` seconds (rounded to whole physics steps, carried over).

        Raises:
            OutOfRangeError: If ``dt`` is negative or not finite.
        """
        if not math.isfinite(dt) or dt < 0:
            raise OutOfRangeError(f"tick dt must be finite and >= 0, got {dt!r}")
        step = self.world.dt
        budget = self._remainder + dt
        n = int(budget / step + 1e-9)
        self._remainder = budget - n * step
        # Camera pan/tilt/zoom slews over the sim time this tick covers, before the physics steps, so
        # mj_camlight inside them already sees the new pointing.
        self.cameras.step(n * step)
        next_due = self._next_due
        while n > 0:
            now_steps = self._steps + 1e-9
            due_groups = [g for g, due in next_due.items() if due <= now_steps]
            if due_groups:
                self._note_stale_inputs(due_groups)
                self.avoidance.measure(due_groups, self.estop, self.grasping.held, self.sim_time)
                self.force.limiter.update(due_groups)
                braking = self.estop or self.stopping or self._switch_braked
                q, qd = (self.world.q(), self.world.qd()) if braking else (None, None)
                # Groups on the position profile, by period, with the joints a rate mode drives instead.
                positional: dict[float, tuple[list[str], list[np.ndarray]]] = {}
                profiled: list[str] = []  # arms on a position profile this period: the clearance rules judge it
                for group in due_groups:
                    if self.estop:
                        self.servos.brake(group, q, qd)
                    elif group in self._switch_braked:
                        self.servos.brake(group, q, qd)  # RMS BRAKES, FTS power off: held against any command
                    elif group in self.stopping:
                        self._stop_step(group, q, qd)
                    else:
                        mode = self.modes.get(group)
                        driven = None
                        if mode == "teleop":
                            self._teleop_targets(group)
                        elif mode is not None:
                            driven = self.rate_modes.step(group, mode, self._period_s[group], self.sim_time)
                        groups, skips = positional.setdefault(self._period_s[group], ([], []))
                        groups.append(group)
                        if driven is not None:
                            skips.append(driven)  # an FTS gripper still follows its position target
                        elif group in self._was_stale:
                            profiled.append(group)
                    next_due[group] += self._period_steps[group]
                if "rms" in due_groups:
                    moving = (not self.rate_modes.shaping.settled
                              or bool(np.any(self.servos.setpoint_rate[self.rate_modes.rms_index])))
                    self.tip.update(self.world.data, moving, self.sim_time)
                for period, (groups, skips) in positional.items():
                    # One call for all of them (the FTS's arms and head share 25 ms): most of a call's cost is
                    # per call, not per joint.
                    skip = (skips[0] if len(skips) == 1 else np.concatenate(skips)) if skips else None
                    self.servos.primitive(groups[0] if len(groups) == 1 else tuple(groups), period, skip=skip)
                if profiled and self.servos.setpoint_rate.any():
                    for group in profiled:
                        self.servos.govern_profile(group, self._period_s[group])
                self.avoidance.end_period(due_groups)
                self._back_off(due_groups)
                if "rms" in due_groups and "rms" not in self.stopping and not self.estop \
                        and "rms" not in self._switch_braked:
                    self._release_brakes_to_move("rms")
            until_due = math.ceil(min(next_due.values()) - now_steps)
            k = max(1, min(n, until_due))
            self._advance(k)
            self.force.sensing.sample(self.world.data)
            self._steps += k
            n -= k

    def _back_off(self, groups: Sequence[str]) -> None:
        """The load limiter's back-off for arms whose mode resolves no twist (the resolved modes back off in their
        twist, server/sim/rate_modes.py): teleop, hold, stow, joint drive. Not while stopping or braked, not in the
        bypass modes (they only annunciate), not for the RMS in hold (its brakes hold it)."""
        if self.estop:
            return
        limiter = self.force.limiter
        for group in groups:
            mode = self.modes.get(group)
            if mode is None or group in self.stopping or not limiter.limiting(group) or mode in BYPASS_MODES \
                    or mode in RESOLVED_MODES.get(group, ()) or (group == "rms" and mode == "hold"):
                continue
            idx = self.servos.group_index[group]
            rates = limiter.back_off_rates(group, idx)
            if rates is not None:
                self.servos.shift(idx, rates * self._period_s[group], move_target=mode != "teleop")

    def set_clearance_inhibit(self, on: bool) -> None:
        """The CLEARANCE INHIBIT backup switch (WH-28): on, the clearance rules annunciate but do not slow."""
        self.avoidance.inhibited = bool(on)

    # --- the backup switches (seed WH-28: a discrete merged into the command block; issue 20) ------------------
    # The seed names the switches' functions (taken "from the RMS displays and controls", WH-28) but not what each
    # does; what they do here, and what is assumed, is in docs/panel.md "Backup switches".

    def set_rms_brakes(self, on: bool) -> None:
        """RMS BRAKES: on, the RMS goes to hold and its joint brakes set at once (slipping at their torque while it
        stops, as at an E-STOP) and hold it against any command: every RMS mode but hold, and its joint targets,
        are refused until the switch is off. Off, the RMS holds where it stopped, on its brakes until commanded to
        move (as after a reset)."""
        on = bool(on)
        if on == self.rms_brakes:
            return
        self.rms_brakes = on
        self._switch_hold(("rms",), on)

    def set_safing(self, on: bool) -> None:
        """SAFING: on, every arm comes to a controlled stop and holds (:meth:`hold_all`), and the computer path is
        inhibited: every mode but hold is refused, and joint targets and grasps, except the RMS's direct and backup
        drive, which bypass the computer (ES-03, L7440: hardwired; they still need their enable switches). Off, the
        arms stay in hold where they are."""
        on = bool(on)
        if on and not self.safing:
            self.hold_all()
        self.safing = on

    def set_fts_power(self, on: bool) -> None:
        """FTS POWER (the FTS PWR SAFE switch on is power off): off, the FTS's arms, grippers and head lose servo
        power and their power-off brakes hold them (assumption: fail-safe brakes, the seed's RMS philosophy,
        TR-09); the servos' braking path stands for the brakes, so a moving joint is damped to rest and stays
        there. Every FTS mode but hold, its joint targets and grasps are refused; a held ORU stays held. On, the
        arms hold where they stopped."""
        on = bool(on)
        if on == self.fts_power:
            return
        self.fts_power = on
        self._switch_hold(self._fts_groups, not on)

    def _switch_hold(self, groups: Sequence[str], braked: bool) -> None:
        if braked:
            for arm in (g for g in groups if g in ARM_GROUPS):
                self.modes[arm] = "hold"
                self.rate_modes.enter(arm, "hold", self.sim_time)
                for group in ARM_GROUPS[arm]:
                    self.servos.set_loaded(group, False)
            for group in groups:
                idx = self.servos.group_index[group]
                self.servos.unlatch(idx)
                self.servos.set_brakes(idx, True)  # the RMS's at once; the FTS's have none modelled (see above)
                self._switch_braked.add(group)
                self.stopping.discard(group)
            return
        q = self.world.q()
        for group in groups:
            self._switch_braked.discard(group)
            idx = self.servos.group_index[group]
            # Hold where the brakes stopped it; an RMS brake stays set until the arm is commanded to move.
            self.servos.target[idx] = q[idx]
            self.servos.setpoint[idx] = q[idx]
            self.servos.setpoint_rate[idx] = 0.0
            self.servos.latched[idx] = False
            self.servos.write_ctrl(idx)

    def backup_refusal(self, arm: str, mode: str | None) -> str | None:
        """Why a backup switch refuses ``arm`` (or a joint group) ``mode`` (None: a joint target or grasp), or None.
        Hold is never refused."""
        if mode == "hold":
            return None
        if arm == "rms" and self.rms_brakes:
            return "RMS BRAKES backup switch is on: the RMS joints are braked against any command; switch it off first"
        if arm.startswith("fts_") and not self.fts_power:
            return "FTS PWR SAFE backup switch is on: the FTS is unpowered, its joints braked; switch it off first"
        if self.safing and not (arm == "rms" and mode in BYPASS_MODES):
            return ("RMS SAFING backup switch is on: the computer path is inhibited (hold, or the RMS's direct and "
                    "backup drive, only)")
        return None

    def backup_cautions(self) -> list[Caution]:
        """The annunciators of the backup switches that are on (dead legends otherwise, WH-29)."""
        out = []
        if self.rms_brakes:
            out.append(Caution("rms_brakes", "caution", "RMS BRAKES ON: JOINTS HELD"))
        if self.safing:
            out.append(Caution("rms_safing", "caution", "SAFING: ARMS HELD, COMPUTER PATH INHIBITED"))
        if not self.fts_power:
            out.append(Caution("fts_power_off", "caution", "FTS POWER OFF: ARMS BRAKED"))
        return out

    def _inputs_stale(self, arm: str) -> bool:
        """Whether the input stream that flies ``arm`` in its mode was live and has gone quiet."""
        mode = self.modes[arm]
        if mode == "teleop":
            sample = self.teleop[arm].sample
            return sample is not None and self.sim_time - sample.received > self.teleop[arm].config.stale_after
        return bool(self.rate_modes.stale_inputs(arm, mode, self.sim_time))

    def _note_stale_inputs(self, groups: Sequence[str]) -> None:
        """An arm whose input stream has just gone stale comes to a controlled stop (:meth:`_stop_step`)."""
        for arm in groups:
            if arm not in self._was_stale:
                continue  # a group that is no arm of its own (the FTS head)
            stale = self._inputs_stale(arm)
            if stale and not self._was_stale[arm]:
                self.stopping.add(arm)
                self.servos.unlatch(self.servos.group_index[arm])
            self._was_stale[arm] = stale

    def _stop_step(self, arm: str, q: np.ndarray, qd: np.ndarray) -> None:
        """One primitive period of a controlled stop: the servos brake as for an emergency stop (a moving
        joint's setpoint follows it, so the servo is a pure damper up to its torque limit; a stopped one
        latches), which brings the joints themselves to rest instead of only their setpoints. Holding the
        setpoints where the rate command ends instead left the joints creeping up to them for seconds: the
        RMS servos lag their setpoints by ``kv / kp`` = 1 s times the rate (issue 13). A joint with a brake (the
        RMS's) sets it as it comes to rest (``Servos.brake``), so the ringing booms cannot back-drive it. When every
        joint of the arm has come to rest (latched: a ringing arm's joints need not stay below the latch rate) the
        stop ends: the arm holds there in its mode, on its brakes until it is commanded to move
        (:meth:`_release_brakes_to_move`), resolved-rate modes resume from the stopped pose and teleop
        re-indexes on the next master sample, so nothing jumps back."""
        idx = self.servos.group_index[arm]
        self.servos.brake(arm, q, qd)
        if not self.servos.latched[idx].all():
            return
        self.stopping.discard(arm)
        if arm == "rms":
            self.rate_modes.rms_shaping.restart()  # the stop ended the command: no tail of it is left to play out
        mode = self.modes[arm]
        if mode == "teleop":
            self.teleop[arm].frozen = True
        elif mode in RESOLVED_MODES[arm]:
            self.rate_modes.resolvers[arm].enter(self.rate_modes.point_site(arm, mode), self.world.data.qpos,
                                                 self.servos.setpoint)

    def _release_brakes_to_move(self, group: str) -> None:
        """Releases ``group``'s brakes once its setpoints are commanded to move (this period's primitive or rate
        mode), before the physics steps; at rest they stay set. The brakes are released together, as one switch."""
        idx = self.servos.group_index[group]
        if self.servos.brakes_set(idx) and (np.any(self.servos.setpoint_rate[idx])
                                            or not self.rate_modes.shaping.settled):
            self.servos.set_brakes(idx, False)

    def _advance(self, steps: int) -> None:
        """The servo level and the plant: ``steps`` physics steps. A predictor replaces it with a cheaper
        model of the same servos (workstation_ui/predictor.py)."""
        mujoco.mj_step(self.world.model, self.world.data, nstep=steps)

    # --- commands: each validates fully before changing anything -------------------------------------

    def set_joint_target(self, joint: str, q: float) -> None:
        """Commands ``joint`` to ``q``; the servo slews there at the joint's rate limit.

        Raises:
            EstopActiveError: While the emergency stop is latched.
            UnknownNameError: For a joint the world does not have.
            OutOfRangeError: For a non-finite ``q`` or one outside the joint's limits.
        """
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        j = self.world.joint(joint)
        if not math.isfinite(q):
            raise OutOfRangeError(f"target for {joint} must be finite, got {q!r}")
        if not j.lower <= q <= j.upper:
            raise OutOfRangeError(
                f"target {q:.4f} for {joint} is outside its limits [{j.lower:.4f}, {j.upper:.4f}]"
            )
        refusal = self.backup_refusal(j.group, None)
        if refusal is not None:
            raise ModeUnavailableError(refusal)
        self.servos.set_target(self.world.joint_index[joint], q)

    def set_camera_ptz(self, camera: str, pan: float | None = None, tilt: float | None = None,
                       fovy: float | None = None) -> tuple[float, float, float]:
        """Commands absolute pan/tilt (degrees from the modelled pointing) and fovy (degrees) for any subset;
        the camera slews there at its rates. Allowed during an emergency stop: cameras move no arm, and the
        operator needs them most then (seed WH-26: freeze the arm to do camera work).

        The FTS head camera's pan and tilt drive its neck joints (issue 20), so they are refused during an
        emergency stop like any joint target; its zoom is not.

        Raises:
            EstopActiveError: For a neck camera's pan or tilt while the emergency stop is latched.
            UnknownNameError: For a camera without pan/tilt/zoom.
            OutOfRangeError: For a value outside the camera's limits, not finite, or no value at all.
        """
        if self.estop and self.cameras.drives_joints(camera, pan, tilt):
            raise EstopActiveError(f"emergency stop is active: {camera}'s pan/tilt drive its neck joints; send "
                                   f"reset first (zoom alone is allowed)")
        return self.cameras.set_target(camera, pan, tilt, fovy)

    def set_light(self, light: str, level: float) -> float:
        """Sets an operator light's level: 0 off, 1 full, in between dimmed. Allowed during an emergency stop.

        Raises:
            UnknownNameError: For a light that is not operator-switched.
            OutOfRangeError: For a level outside [0, 1], or one light more than the renderer can show
                (:class:`~server.sim.lights.LightBudgetError`).
        """
        return self.lights.set_level(light, level)

    def render_snapshot(self) -> RenderSnapshot:
        """What the render thread needs to draw the scene as it is now; call it on the loop thread."""
        return RenderSnapshot.of(self.world.model, self.world.data)

    def teleop_input(self, arm: str, q: np.ndarray, freeze: bool, grip: str | None) -> None:
        """Hands in one mini-master sample for ``arm`` (radians, 7 joints, kinematic order).

        Raises:
            UnknownNameError: For an arm without a mini-master.
            OutOfRangeError: For a sample that is not 7 finite angles, or a grip other than open/close.
        """
        if arm not in self.teleop:
            raise UnknownNameError(f"no mini-master for {arm!r}; arms with one: {', '.join(self.teleop)}")
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise OutOfRangeError(f"mini-master sample for {arm} must be 7 finite angles, got {q.tolist()!r}")
        if grip not in (None, "open", "close"):
            raise OutOfRangeError(f"grip must be open, close or null, got {grip!r}")
        self.teleop[arm].offer(q, freeze, grip, self.sim_time)

    def rebase_master(self, arm: str) -> None:
        """Another master drives ``arm`` now: its first unfrozen sample re-indexes, as after freeze (seed
        WH-26), so the arm stays where it is instead of jumping to where the new master happens to be. The old
        master's last sample is dropped, so nothing is re-indexed against it.

        Raises:
            UnknownNameError: For an arm without a mini-master.
        """
        if arm not in self.teleop:
            raise UnknownNameError(f"no mini-master for {arm!r}; arms with one: {', '.join(self.teleop)}")
        self.teleop[arm].sample = None
        self.teleop[arm].frozen = True

    def input_stale_after_s(self) -> dict[str, float]:
        """How long a stream may be quiet before the arm it flies holds: per mini-master arm, and per rate
        device (``thc`` and ``rhc`` the longer of the FTS and RMS times, since they fly either)."""
        rm = self.rate_modes
        out = {arm: t.config.stale_after for arm, t in self.teleop.items()}
        out.update(thc=max(rm.fts.stale_after_s, rm.rms.stale_after_s),
                   rhc=max(rm.fts.stale_after_s, rm.rms.stale_after_s), rms_joint=rm.rms.stale_after_s)
        return out

    def _teleop_targets(self, arm: str) -> None:
        idx = self._arm_joints[arm]
        commanded = self.teleop[arm].targets(self.servos.setpoint[idx], self.sim_time)
        if commanded is None:
            self.servos.target[idx] = self.servos.setpoint[idx]  # hold where it is
            return
        self.servos.target[idx] = np.clip(commanded, self.world.lower[idx], self.world.upper[idx])
        grip = self.teleop[arm].sample.grip if self.teleop[arm].sample else None
        g = self._gripper[arm]
        if grip == "open":
            self.servos.target[g] = self.world.upper[g]
        elif grip == "close":
            self.servos.target[g] = self.world.lower[g]

    def set_mode(self, arm: str, mode: str) -> None:
        """Changes an arm's mode, bumplessly: the arm holds where its setpoints are now.

        Raises:
            UnknownNameError: For an unknown arm or a mode that arm does not have.
            EstopActiveError: While the emergency stop is latched.
            ModeUnavailableError: For a mode without a controller in this version.
        """
        if arm not in MODES:
            raise UnknownNameError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        if mode not in MODES[arm]:
            raise UnknownNameError(f"{arm} has no mode {mode!r}; its modes: {', '.join(MODES[arm])}")
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        if mode not in AVAILABLE[arm]:
            raise ModeUnavailableError(
                f"mode {mode!r} of {arm} is not available in this version; available: {', '.join(AVAILABLE[arm])}"
            )
        refusal = self.backup_refusal(arm, mode)
        if refusal is not None:
            raise ModeUnavailableError(refusal)
        for group in ARM_GROUPS[arm]:
            idx = self.servos.group_index[group]
            self.servos.target[idx] = self.servos.setpoint[idx]
            loaded = arm == "rms" and mode in LOADED_MODES
            self.servos.set_loaded(group, loaded)
        if mode == "teleop":
            self.teleop[arm].enter()
        elif mode == "stow":
            idx = self._arm_joints[arm]
            self.servos.target[idx] = self._stow_q[idx]
        self.modes[arm] = mode
        self.rate_modes.enter(arm, mode, self.sim_time)

    def restore_mode(self, arm: str, mode: str) -> None:
        """Puts ``arm`` back in ``mode`` as a telemetry sample reports it, from the current setpoints: what a
        re-synchronising model (the station's predictor) needs after seeding its plant. Unlike
        :meth:`set_mode` it refuses nothing the robot side already accepted (an emergency stop may be
        latched); rate limits, the stow target and the mode's rate controller are set as entering it sets
        them, and teleop re-indexes on the next unfrozen master sample (the robot's index is not in
        telemetry), so the arm does not jump.

        Raises:
            UnknownNameError: For an unknown arm or a mode that arm does not have.
        """
        if arm not in MODES:
            raise UnknownNameError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        if mode not in MODES[arm]:
            raise UnknownNameError(f"{arm} has no mode {mode!r}; its modes: {', '.join(MODES[arm])}")
        for group in ARM_GROUPS[arm]:
            self.servos.set_loaded(group, arm == "rms" and mode in LOADED_MODES)
        self.modes[arm] = mode
        if mode == "teleop":
            self.teleop[arm].enter()
            self.teleop[arm].frozen = True  # the first unfrozen sample re-indexes: no jump
        self.rate_modes.enter(arm, mode, self.sim_time)
        if mode == "stow":
            idx = self._arm_joints[arm]
            self.servos.target[idx] = self._stow_q[idx]

    def set_shaping(self, shaper: str | None = None, freq_hz: float | None = None, auto: bool | None = None,
                    zeta: float | None = None, option: str | None = None) -> dict[str, object]:
        """Chooses the RMS's command shaping (seed SS-01..SS-10): the shaper, its frequency (or ``auto``), the
        design damping and where a Cartesian command is shaped (``joint`` or ``cartesian``, SS-10). Any subset;
        returns the whole setting. Only while the RMS is at rest: a new sequence mid-move would break the
        convolution that cancels the vibration (and jump the commanded rates).

        Raises:
            OutOfRangeError: For a bad choice, or while the RMS is moving or shaping a command.
        """
        current = self.rate_modes.shaping.settings
        if freq_hz is not None and auto:
            raise OutOfRangeError("give freq_hz or auto: true, not both")
        settings = ShapingSettings(
            shaper if shaper is not None else current.shaper,
            None if auto else (freq_hz if freq_hz is not None else current.freq_hz),
            zeta if zeta is not None else current.zeta, option if option is not None else current.option)
        rms = self.rate_modes.rms_index
        if not self.rate_modes.shaping.settled or np.any(np.abs(self.servos.setpoint_rate[rms]) > 1e-9):
            raise OutOfRangeError("the RMS is moving: change shaping with the arm at rest")
        try:
            self.rate_modes.shaping.configure(settings)
        except ValueError as exc:
            raise OutOfRangeError(str(exc)) from None
        return self.shaping_state()

    def shaping_state(self) -> dict[str, object]:
        """``fts/state`` ``shaping`` and the ``shaping`` reply: the choice, its design, and the first-mode estimate
        at the arm's configuration now (a table lookup: cheap at the state rate)."""
        state = self.rate_modes.shaping.state()
        state["mode_hz"] = self.rate_modes.rms_shaping.first_mode_estimate_hz()
        return state

    def set_hand_controller(self, arm: str | None = None, frame: str | None = None, camera: str | None = None,
                            scale: str | None = None) -> HcSettings:
        """Chooses the arm the hand controllers fly, the FTS rate frame (and its camera), coarse or vernier.
        Allowed during an emergency stop: it moves nothing.

        Raises:
            UnknownNameError: For an unknown arm, frame, camera or scale.
            OutOfRangeError: For the camera frame without a camera.
        """
        return self.rate_modes.configure(arm, frame, camera, scale)

    def hand_input(self, device: str, value: np.ndarray, joint: str | None = None) -> None:
        """One sample of ``thc`` (v, m/s), ``rhc`` (w, rad/s) or ``rms_joint`` (rate, rad/s, and a joint).

        Raises:
            UnknownNameError: For an unknown device or joint.
            OutOfRangeError: For a wrong size or a non-finite value.
        """
        self.rate_modes.offer(device, value, self.sim_time, joint)

    def set_fly_to(self, position: np.ndarray, quat_wxyz: np.ndarray) -> FlyTo:
        """Flies the RMS end effector to a world-frame pose (``auto_sequence`` only).

        Raises:
            EstopActiveError: While the emergency stop is latched.
            ModeUnavailableError: Unless the RMS is in ``auto_sequence``.
            OutOfRangeError: For a malformed or unreachable target.
        """
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        return self.rate_modes.set_fly_to(self.modes["rms"], position, quat_wxyz)

    def set_tool_goal(self, arm: str, position: np.ndarray, quat_wxyz: np.ndarray,
                      until_contact: float | None = None, max_speed: float | None = None,
                      comply: tuple[Sequence[float] | None, Sequence[float] | None] | None = None) -> FlyTo:
        """Flies an FTS tool to a world-frame pose (``auto`` only); see :meth:`RateModes.set_tool_goal`.

        Raises:
            EstopActiveError: While the emergency stop is latched.
            UnknownNameError, ModeUnavailableError, OutOfRangeError: As RateModes.set_tool_goal.
        """
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        if arm not in self.modes:
            raise UnknownNameError(f"unknown arm {arm!r}; arms: {', '.join(ARMS)}")
        return self.rate_modes.set_tool_goal(arm, self.modes[arm], position, quat_wxyz, until_contact, max_speed,
                                             comply)

    def tare(self, sensor: str | None = None) -> dict[str, tuple[float, ...]]:
        """Zeroes a force/torque sensor (or all): its reading now becomes its bias (server/sim/force.py).

        Raises:
            UnknownNameError: For an unknown sensor.
        """
        return self.force.sensing.tare(sensor)

    def set_compliance(self, arm: str, on: bool, stiffness: Sequence[float] | None = None,
                       damping: Sequence[float] | None = None) -> dict[str, object]:
        """The COMPLY switch of an FTS arm and its gains (tool frame); returns the arm's compliance state.

        Raises:
            UnknownNameError: For an arm without a compliant tool.
            OutOfRangeError: For gains that are not six finite positive numbers each.
        """
        self.force.compliance.set(arm, on, stiffness, damping)
        return self.force.compliance.state(arm)

    def frame_to_world(self, frame: str, position: Sequence[float], quat_wxyz: Sequence[float]) -> tuple[list, list]:
        """A pose given in ``frame`` (``world`` or any site of the scene) as world position and quaternion.

        Raises:
            UnknownNameError: For a frame that is neither.
        """
        if frame == "world":
            return list(position), list(quat_wxyz)
        m, d = self.world.model, self.world.data
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, frame)
        if sid < 0:
            sites = ", ".join(m.site(i).name for i in range(m.nsite))
            raise UnknownNameError(f"unknown frame {frame!r}; frames: world, {sites}")
        p_world = d.site_xpos[sid] + d.site_xmat[sid].reshape(3, 3) @ np.asarray(position, float)
        q_site, q_world = np.empty(4), np.empty(4)
        mujoco.mju_mat2Quat(q_site, d.site_xmat[sid])
        mujoco.mju_mulQuat(q_world, q_site, np.asarray(quat_wxyz, float))
        return p_world.tolist(), q_world.tolist()

    def grasp(self, arm: str, obj: str) -> None:
        """Closes ``arm``'s gripper on ``obj``'s handle and holds it (server/sim/grasp.py).

        Raises:
            EstopActiveError: While the emergency stop is latched.
            UnknownNameError, OutOfRangeError: As Grasping.grasp.
        """
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        refusal = self.backup_refusal(arm, None)
        if refusal is not None:
            raise ModeUnavailableError(refusal)
        self.grasping.grasp(arm, obj)
        g = self._gripper[arm]
        self.servos.target[g] = self.world.lower[g]

    def release(self, arm: str) -> str | None:
        """Opens ``arm``'s gripper and lets go of what it held; returns that object.

        Raises:
            EstopActiveError: While the emergency stop is latched (an E-stop never drops a payload).
            UnknownNameError: For an arm without a hand.
        """
        if self.estop:
            raise EstopActiveError("emergency stop is active: send reset first")
        refusal = self.backup_refusal(arm, None)
        if refusal is not None:
            raise ModeUnavailableError(refusal)
        obj = self.grasping.release(arm)
        g = self._gripper[arm]
        self.servos.target[g] = self.world.upper[g]
        return obj

    def emergency_stop(self) -> None:
        """Brakes every joint and latches until :meth:`reset`; every arm goes to hold.

        Braking damps each joint at its torque limit until it stops, then holds it there; a heavy arm
        therefore stops a little past where it was, as real brakes do, and never springs back.
        """
        self.estop = True
        self._all_hold()
        q, qd = self.world.q(), self.world.qd()
        everything = np.arange(len(q))
        self.servos.unlatch(everything)
        # The seed's E-STOP sets the RMS brakes at once: they slip at their torque, stopping the arm with the
        # servos' damping, and then hold it while the booms ring.
        self.servos.set_brakes(everything, True)
        for group in self.servos.group_index:
            self.servos.brake(group, q, qd)

    def reset(self) -> None:
        """Clears the emergency stop; every arm stays in hold at its current pose."""
        self.estop = False
        self._all_hold()
        self.servos.hold(self.world.q())

    def hold_all(self) -> None:
        """Every arm to hold where its setpoints are (bumpless), e.g. when the operator's station is lost;
        an arm still moving comes to a controlled stop first (:meth:`_stop_step`)."""
        self.hold_arms(ARMS)

    def hold_arms(self, arms: Iterable[str]) -> None:
        """:meth:`hold_all` for ``arms`` only (the arms of a lost station's authority functions); the others fly on.

        Raises:
            KeyError: For an unknown arm.
        """
        arms = tuple(arms)
        for arm in arms:
            for group in ARM_GROUPS[arm]:
                idx = self.servos.group_index[group]
                self.servos.target[idx] = self.servos.setpoint[idx]
                self.servos.unlatch(idx)
        if set(arms) >= set(ARMS):
            self._all_hold()
        else:
            for arm in arms:
                self.modes[arm] = "hold"
                self.rate_modes.enter(arm, "hold", self.sim_time)
                for group in ARM_GROUPS[arm]:
                    self.servos.set_loaded(group, False)
        self.stopping.update(arms)

    def _all_hold(self) -> None:
        self.modes = dict.fromkeys(ARMS, "hold")
        for arm in ARMS:
            self.rate_modes.enter(arm, "hold", self.sim_time)
        for groups in ARM_GROUPS.values():
            for group in groups:
                self.servos.set_loaded(group, False)

    def align_primitives(self, robot_sim_time: float) -> None:
        """Schedules each joint group's next primitive update when the robot's comes, the robot's loop being
        at ``robot_sim_time`` (its updates fall on whole periods of its sim time, counted from 0).

        An RMS setpoint moves in 80 ms stairs: with the stairs out of phase the model runs up to a period
        ahead of or behind the robot, 0.2 deg at a wrist joint's rate, four times the RMS's re-sync
        tolerance. A predictor's re-sync needs it (workstation_ui/predictor.py).
        """
        robot_steps = round(robot_sim_time / self.world.dt)
        for group, period in self._period_steps.items():
            # An update due at k * period runs at the start of the first whole step at or after it; a tick
            # ends before starting its last step, so the pending one is the first past robot_steps - 1.
            next_due = (math.floor((robot_steps - 1) / period + 1e-9) + 1) * period
            self._next_due[group] = self._steps + (next_due - robot_steps)
        self._remainder = 0.0

    def snapshot(self) -> SimState:
        """The robot side's state now, copied out (a snapshot stays valid after the next tick)."""
        return self.capture().state()

    def capture(self) -> Capture:
        """The loop-thread half of :meth:`snapshot`: copies of what telemetry carries and the cautions that read
        live sim objects, a few numpy copies in all. :meth:`Capture.state` finishes the snapshot on any thread
        (the robot side's publisher thread does, off the loop thread)."""
        cautions = self.contacts.cautions()
        for arm, teleop in self.teleop.items():
            if self.modes[arm] == "teleop":
                cautions += teleop.cautions()
        cautions += self.rate_modes.cautions(self.modes, self.sim_time)
        cautions += self.tip.cautions()
        cautions += self.force.limiter.cautions()
        if self.rms_brakes or self.safing or not self.fts_power:
            cautions += self.backup_cautions()
        d = self.world.data
        r_hc, p_hc = self.rate_modes.hc_frame_pose_world(self.modes)  # fresh arrays
        return Capture(
            loop=self, sim_time=self.sim_time, qpos=d.qpos.copy(), qvel=d.qvel.copy(),
            rate_clipped=self.servos.rate_clipped.copy(), modes=dict(self.modes), estop=self.estop,
            # Whole arrays: one contiguous copy each is cheaper here than a gather; Capture.state picks the rows.
            live_cautions=cautions, site_xpos=d.site_xpos.copy(), body_xpos=d.xpos.copy(),
            body_quat=d.xquat.copy(), hc_rotation=r_hc, hc_position=p_hc,
            ptz=self.cameras.actual_deg(), light_levels=self.lights.levels(), hc=self.rate_modes.hc_state(),
            fly_to=self.rate_modes.fly_to_state(), goals=self.rate_modes.goals_state(),
            grasped=dict(self.grasping.held), latched=dict(self.grasping.latched),
            shaping=self.shaping_state(), rms_tip=self.tip.state(),
            clearance=self.avoidance.report_later(self.sim_time, REPORTED_PAIRS),
            wrench=self.force.state(), compliance=self.force.compliance_state(),
            cvel=d.cvel.copy(), subtree_com=d.subtree_com.copy(),
        )


class Capture(NamedTuple):
    """What :meth:`SimLoop.snapshot` needs, copied on the loop thread (:meth:`SimLoop.capture`); nothing in it
    changes with the sim, and ``loop`` is read only for constants (joint limits, names, pose frames). A named
    tuple: it is built at the telemetry rate on the loop thread, and a tuple is the cheapest record to build."""

    loop: SimLoop
    sim_time: float
    qpos: np.ndarray  # the whole of MjData.qpos: one contiguous copy here, the joints picked in state()
    qvel: np.ndarray
    rate_clipped: np.ndarray
    modes: dict[str, str]
    estop: bool
    live_cautions: list[Caution]  # those that read live sim objects: contacts, teleop, rate modes
    site_xpos: np.ndarray  # every site's (nsite x 3)
    body_xpos: np.ndarray  # every body's (nbody x 3)
    body_quat: np.ndarray  # every body's (nbody x 4)
    hc_rotation: np.ndarray
    hc_position: np.ndarray
    ptz: dict[str, tuple[float, float, float]]
    light_levels: dict[str, float]
    hc: dict[str, str | None]
    fly_to: dict[str, object] | None
    goals: dict[str, dict[str, object]]
    grasped: dict[str, str | None]
    latched: dict[str, str | None]
    shaping: dict[str, object]
    rms_tip: dict[str, object]
    clearance: PendingReport  # finished in state(): its cautions follow the live ones
    wrench: dict[str, dict[str, object]]
    compliance: dict[str, dict[str, object]]
    cvel: np.ndarray | None = None  # every body's (nbody x 6): the D&C readout's rates
    subtree_com: np.ndarray | None = None  # every body's (nbody x 3)

    def state(self) -> SimState:
        """The snapshot: the pure computations (joint-limit and rate-limit cautions, the poses in one
        vectorised step), safe on any thread."""
        loop = self.loop
        q, qd = self.qpos[loop.world.qpos_adr], self.qvel[loop.world.dof_adr]
        cautions = joint_limit_cautions(loop.world, q)
        cautions += rate_limit_cautions(loop.world, self.rate_clipped)
        cautions += self.live_cautions
        clearance_cautions, clearance = self.clearance.finish()
        cautions += clearance_cautions
        if self.estop:
            cautions.insert(0, Caution("estop", "warning", "EMERGENCY STOP"))
        poses_array = np.empty((len(loop._pose_names), 7))
        ns = len(loop._pose_site_ids)
        poses_array[:ns, :3] = self.site_xpos[loop._pose_site_ids]
        poses_array[ns:, :3] = self.body_xpos[loop._pose_oru_ids]
        poses_array[:, 3:] = np.matmul(loop._pose_right, self.body_quat[loop._pose_bodies][:, :, None])[:, :, 0]
        poses: dict[str, tuple[float, ...]] = dict(zip(loop._pose_names, map(tuple, poses_array.tolist()),
                                                       strict=True))
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, self.hc_rotation.reshape(9))
        poses["hc_frame"] = (*self.hc_position.tolist(), *quat.tolist())
        rms_readout: dict[str, object] = {}
        if self.cvel is not None and self.subtree_com is not None:
            rms_mode = self.modes.get("rms")
            payload_kg = loop.rate_modes.grappled_mass(self.grasped)
            rms_readout = loop.dc_readout.finish(rms_mode, poses, self.cvel, self.subtree_com, self.body_xpos,
                                                 payload_kg)
            load = loop.rate_modes.load_caution(rms_mode, self.grasped)
            if load is not None:
                cautions.append(load)
        return SimState(
            sim_time=self.sim_time, joint_names=loop._joint_names, q=q, qd=qd, modes=self.modes,
            estop=self.estop, cautions=tuple(cautions), ptz=self.ptz, light_levels=self.light_levels, hc=self.hc,
            poses=poses, fly_to=self.fly_to, goals=self.goals, grasped=self.grasped, latched=self.latched,
            shaping=self.shaping, rms_tip=self.rms_tip, clearance=clearance, wrench=self.wrench,
            compliance=self.compliance, rms_readout=rms_readout,
        )


def _right_multiplication(s: np.ndarray) -> np.ndarray:
    """The 4x4 matrix R with ``q * s == R @ q`` for quaternions (w, x, y, z) (Hamilton product)."""
    w, x, y, z = s
    return np.array([[w, -x, -y, -z],
                     [x, w, z, -y],
                     [y, -z, w, x],
                     [z, y, -x, w]])
