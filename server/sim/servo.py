"""Joint servos and the primitive level that feeds them.

MuJoCo actuators are the servo level (2 ms, seed JL-11). Once per primitive period of its group (80 ms for
the RMS, seed SS-06; 25 ms for the FTS, seed JL-11) the primitive level moves each joint's setpoint toward
its commanded target along a trapezoidal profile: at most the joint's rate limit, accelerating and
decelerating within ``rate_limit / ramp_time_s``, so a heavy arm stops where it is told to instead of
overshooting on its torque limit.

Two kinds of servo (``JointControl.servo``):

- ``position`` (the FTS): a position actuator, ctrl = the setpoint; it lags a ramp by ``kv / kp`` x rate.
- ``rate`` (the RMS, seed JL-10, TR-06): the joint's own rate loop with tachometer feedback is a velocity
  actuator (torque = kv (commanded - measured rate)); the computer's command, written once per servo cycle and
  held (SS-06: 80 ms), is the setpoint's rate plus a position-hold term on the encoder,
  ``u = rate + (kp / kv) (setpoint at the cycle's start - q)``. So a moving joint follows its setpoint without
  the lag, and a held one is a rate command that keeps it still (seed L285: the RMS has no true position
  control; the booms still flex under it) with the stiffness kp against a steady torque.

Brakes (the RMS's, ``brake_torque`` in control.toml): a set brake is a MuJoCo joint friction of the brake's slip
torque on the joint's DOF, with its rate servo commanded to zero (the brake carries the load, not the motor).
It holds the joint while the flexible booms ring on their own; the servo hold loop alone is back-driven by them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from server.sim.world import World, run_or_index

RATE_LIMIT_FRACTION = 0.999
"""A setpoint moving at this fraction of its joint's rate limit is being held back by it."""
BRAKE_LATCH_RATE = 1e-3
"""Below this rate (rad/s) a braking joint's setpoint latches; above it the servo acts as a pure damper."""


def rate_servo_command(rate: np.ndarray | float, setpoint: np.ndarray | float, q: np.ndarray | float,
                       hold_gain: np.ndarray | float, period_s: np.ndarray | float) -> np.ndarray | float:
    """A rate servo's command for one servo cycle (module docstring): the setpoint's ``rate`` over the cycle
    plus ``hold_gain`` (kp/kv, 1/s) times how far the joint ``q`` is from where the setpoint starts the cycle
    (``setpoint`` is where it ends it)."""
    return rate + hold_gain * (setpoint - rate * period_s - q)


class Servos:
    """Commanded targets, setpoints and setpoint rates of every actuated joint of a :class:`World`."""

    def __init__(self, world: World) -> None:
        self._world = world
        self.target = world.q()
        self.setpoint = self.target.copy()
        self.setpoint_rate = np.zeros_like(self.target)
        self.rate_clipped = np.zeros(len(self.target), dtype=bool)
        """Joints whose commanded motion the rate limit is holding back (the RATE LIMIT caution)."""
        self.rate_limit_unloaded = np.array([j.control.rate_limit for j in world.joints])
        # Loaded limits (RMS, seed ES-03) fall back to the unloaded ones where a joint has none.
        self.rate_limit_loaded = np.array([j.control.rate_limit_loaded or j.control.rate_limit
                                           for j in world.joints])
        self.rate_limit = self.rate_limit_unloaded.copy()
        ramp = {name: rc.ramp_time_s for rc in world.controls.values() for name in (j.name for j in rc.joints)}
        ramp_s = np.array([ramp[j.name] for j in world.joints])
        self._ramp_s = ramp_s
        self.accel_limit = self._accel(self.rate_limit, ramp_s)
        groups = sorted({j.group for j in world.joints})
        self.group_index = {g: np.array([i for i, j in enumerate(world.joints) if j.group == g]) for g in groups}
        self._ctrl_ids = run_or_index(world.actuator_ids)  # actuators in joint order: views
        self._rate_servo = world.rate_servo
        period = {name: rc.primitive_period_s for rc in world.controls.values() for name in (j.name for j in rc.joints)}
        self.period_s = np.array([period[j.name] for j in world.joints])
        """Each joint's primitive (servo) period, s: its group's ``primitive_period_s``."""
        kp = np.array([j.control.kp for j in world.joints])
        kv = np.array([j.control.kv for j in world.joints])
        self._hold_gain = np.where(self._rate_servo, kp / np.maximum(kv, 1e-12), 0.0)  # 1/s
        self._limits: dict[tuple[object, ...], tuple[np.ndarray, ...]] = {}
        self._runs: dict[bytes, np.ndarray | slice] = {}  # drive()'s joint sets, as slices where they can be
        self._rate_runs: dict[bytes, np.ndarray | slice | bool] = {}  # keep_still()'s: False if no rate servo
        self.brake_torque = np.array([j.control.brake_torque or 0.0 for j in world.joints])
        self._has_brake = self.brake_torque > 0
        self.braked = np.zeros(len(self.target), dtype=bool)
        """Joints whose brake is set (:meth:`set_brakes`)."""
        self.latched = np.zeros(len(self.target), dtype=bool)
        """Joints that :meth:`brake` has brought to rest since :meth:`unlatch`: they stay where they stopped."""
        self._brake_qd = np.zeros(len(self.target))  # each joint's rate at the last brake(): a zero crossing is rest
        # The brakes live in the model, which a world's next Servos inherits (tests reuse a world): all released.
        world.model.dof_frictionloss[world.dof_adr[self.brake_torque > 0]] = 0.0
        self.governor: Callable[[str, np.ndarray, np.ndarray], np.ndarray] | None = None
        """The clearance rules (server/sim/avoidance.py), set by the loop: ``governor(group, joints, rates)`` gives
        the rates with their motion toward near obstacles slowed. :meth:`drive` applies it where told to,
        :meth:`govern_profile` to a position profile."""
        self._write_ctrl(np.arange(len(world.joints)))

    def set_brakes(self, idx: np.ndarray, on: bool) -> None:
        """Sets (``on``) or releases the brakes of the joints ``idx`` that have one; the others are unchanged."""
        idx = np.asarray(idx)
        idx = idx[self.brake_torque[idx] > 0]
        if not len(idx) or bool(np.all(self.braked[idx] == on)):
            return
        self.braked[idx] = on
        self._world.model.dof_frictionloss[self._world.dof_adr[idx]] = self.brake_torque[idx] if on else 0.0
        self._write_ctrl(idx)

    def brakes_set(self, idx: np.ndarray) -> bool:
        """Whether any joint of ``idx`` has its brake set."""
        return bool(self.braked[idx].any())

    def unlatch(self, idx: np.ndarray) -> None:
        """The joints ``idx`` begin a new stop: :meth:`brake` treats those commanded to move as moving until they
        come to rest. One commanded still is at rest already: if it moves, the arm's motion back-drives it (on the
        flexible RMS, the ringing booms), and a setpoint following it would let it flop for seconds."""
        self.latched[idx] = (self.setpoint_rate[idx] == 0.0) & self._has_brake[idx]
        self._brake_qd[idx] = 0.0

    def set_loaded(self, group: str, loaded: bool) -> None:
        """Switches ``group`` between its unloaded and payload-specific (loaded) rate limits."""
        idx = self.group_index[group]
        self.rate_limit[idx] = (self.rate_limit_loaded if loaded else self.rate_limit_unloaded)[idx]
        self.accel_limit[idx] = self._accel(self.rate_limit[idx], self._ramp_s[idx])
        self._limits = {k: v for k, v in self._limits.items()
                        if k[0] != group and not (isinstance(k[0], tuple) and group in k[0])}

    @staticmethod
    def _accel(rate_limit: np.ndarray, ramp_s: np.ndarray) -> np.ndarray:
        return np.where(ramp_s > 0, rate_limit / np.maximum(ramp_s, 1e-9), np.inf)

    def set_target(self, index: int, q: float) -> None:
        self.target[index] = q

    def hold(self, q_now: np.ndarray) -> None:
        """Holds every joint where it is now: target and setpoint both become ``q_now``."""
        self.target[:] = q_now
        self.setpoint[:] = q_now
        self.setpoint_rate[:] = 0.0
        self.rate_clipped[:] = False
        self.latched[:] = False
        self._write_ctrl(np.arange(len(self.target)))

    def primitive(self, group: str | tuple[str, ...], period_s: float, skip: np.ndarray | None = None) -> None:
        """One primitive-level update of ``group``'s setpoints toward their targets.

        Args:
            group: A joint group, or several with the same period updated in one call (the loop passes the
                FTS's arms and head together: one call costs about as much as one group's).
            skip: Joints of the group that a rate-driven mode moves this period (:meth:`drive`); the
                rest (an FTS gripper in Cartesian mode) still follow their position targets.
        """
        idx, rate_limit, two_accel, dv = self._group_limits(group, period_s, skip)
        err = self.target[idx] - self.setpoint[idx]
        along_rate = self.setpoint_rate[idx]
        if not (err.any() or along_rate.any()):
            # Settled (the common case: most groups hold most of the time): the profile below gives rate 0
            # and an unchanged setpoint, so only its two side effects remain.
            self.rate_clipped[idx] = False
            self._write_ctrl(idx)
            return
        direction = np.sign(err)
        distance = np.abs(err)
        # Fastest speed from which the setpoint can still stop on the target, within the rate limit and
        # never passing the target in one period.
        speed = np.minimum(np.minimum(rate_limit, np.sqrt(two_accel * distance)), distance / period_s)
        # Acceleration limit relative to the previous rate along the same direction.
        along = along_rate * direction
        speed = np.clip(speed, np.maximum(along - dv, 0.0), along + dv)
        speed = np.minimum(speed, distance / period_s)
        rate = direction * speed
        self.setpoint[idx] += rate * period_s
        self.setpoint_rate[idx] = rate
        # On a position profile, cruising at the limit means the target wants it faster.
        self.rate_clipped[idx] = speed >= RATE_LIMIT_FRACTION * rate_limit
        self._write_ctrl(idx)

    def drive(self, idx: np.ndarray, rate: np.ndarray, period_s: float, accel_limited: bool = True,
              saturated: np.ndarray | None = None, governed: str | None = None) -> np.ndarray:
        """Rate mode for the joints ``idx``: their setpoints move at ``rate`` (rad/s) for one period.

        The rate is clipped to each joint's rate limit and, if ``accel_limited``, to what the joint's
        acceleration limit allows from its previous rate; a setpoint stops at its joint limit. The
        target follows the setpoint, so leaving rate mode holds where the joint is.

        Args:
            saturated: Joints a caller already scaled down onto their limits (Cartesian control scales
                the whole arm's rates, so none exceeds its limit here, yet the motion is held back).
            governed: The joint group whose clearance rules slow these rates (:attr:`governor`), after the rate and
                acceleration limits (a slow-down may brake harder than the ramp: it is a stop); None for a drive
                that bypasses the computer (direct and backup drive).

        Returns:
            The rates applied.
        """
        # Once a period per resolved arm: slices where the joints are one run (views, no gathers), and
        # minimum/maximum rather than np.clip, whose wrapper costs more than the arithmetic at 7 joints.
        key = idx.tobytes()
        at = self._runs.get(key)
        if at is None:
            at = self._runs[key] = run_or_index(np.asarray(idx))
        limit = self.rate_limit[at]
        clipped = np.abs(rate) > limit * (1.0 + 1e-6)
        if saturated is not None:
            clipped |= saturated
        self.rate_clipped[at] = clipped
        rate = np.minimum(np.maximum(rate, -limit), limit)
        if accel_limited:
            dv = self.accel_limit[at] * period_s
            prev = self.setpoint_rate[at]
            rate = np.minimum(np.maximum(rate, prev - dv), prev + dv)
        if governed is not None:
            rate = self._governed(governed, idx, rate, limit)
        old = self.setpoint[at]
        new = np.minimum(np.maximum(old + rate * period_s, self._world.lower[at]), self._world.upper[at])
        rate = (new - old) / period_s
        self.setpoint[at] = new
        self.target[at] = new
        self.setpoint_rate[at] = rate
        self._write_ctrl(at)
        return rate

    def govern_profile(self, group: str, period_s: float) -> None:
        """The clearance rules on ``group``'s position profile after this period's :meth:`primitive` (teleop, stow,
        joint targets): a rate they slow moves its setpoint less; the target stays, so the profile carries on
        once the way is clear."""
        idx = self.group_index[group]
        rate = self.setpoint_rate[idx]
        if not rate.any():
            return
        new = self._governed(group, idx, rate, self.rate_limit[idx])
        if new is rate:
            return
        self.setpoint[idx] += (new - rate) * period_s
        self.setpoint_rate[idx] = new
        self._write_ctrl(idx)

    def shift(self, idx: np.ndarray, delta: np.ndarray, move_target: bool = True) -> None:
        """Moves the setpoints of ``idx`` by ``delta`` (rad) within the joint limits, outside any profile (the load
        limiter's back-off); ``move_target``: the target moves with them, so a position profile holds where they
        went instead of walking them back."""
        new = np.minimum(np.maximum(self.setpoint[idx] + delta, self._world.lower[idx]), self._world.upper[idx])
        if move_target:
            self.target[idx] += new - self.setpoint[idx]
        self.setpoint[idx] = new
        self._write_ctrl(idx)

    def _governed(self, group: str, idx: np.ndarray, rate: np.ndarray, limit: np.ndarray) -> np.ndarray:
        """``rate`` through :attr:`governor` (the same array if it changed nothing). Taking the approach off the
        rates can push another joint past its ``limit``: then the whole command is scaled back, which scales every
        approach speed down too, so the rules still hold."""
        if self.governor is None:
            return rate
        new = self.governor(group, idx, rate)
        if new is rate:
            return rate
        over = float(np.max(np.abs(new) / limit))
        return new / over if over > 1.0 else new

    def keep_still(self, idx: np.ndarray) -> None:
        """The joints ``idx``, which their mode holds this period without driving them: a rate servo's hold loop
        still closes on the encoder each servo cycle, at rate zero (its command is not left running at the last
        drive's rate); a position servo holds its setpoint by itself, so this is free for the FTS's arms."""
        key = idx.tobytes()
        at = self._rate_runs.get(key)
        if at is None:
            at = self._rate_runs[key] = run_or_index(np.asarray(idx)) if self._rate_servo[idx].any() else False
        if at is False:
            return
        self.setpoint_rate[at] = 0.0
        self.rate_clipped[at] = False
        self._write_ctrl(at)

    def _group_limits(self, group: str | tuple[str, ...], period_s: float,
                      skip: np.ndarray | None = None) -> tuple[np.ndarray | slice, np.ndarray, np.ndarray, np.ndarray]:
        """The joints of ``group`` but ``skip`` and their rate and acceleration limits for ``period_s``, computed
        once per set (the same few every period: an arm's resolved joints). The joints come as a slice where
        they are one run (World orders them by group): it reads and writes views instead of gathering and
        scattering, which is most of a call's cost at 8 joints."""
        key = (group, period_s) if skip is None or not len(skip) else (group, period_s, skip.tobytes())
        limits = self._limits.get(key)
        if limits is None:
            idx = (self.group_index[group] if isinstance(group, str)
                   else np.concatenate([self.group_index[g] for g in group]))
            if len(key) == 3:
                idx = idx[~np.isin(idx, skip)]
            accel = self.accel_limit[idx]
            # An unlimited acceleration is a very large finite one, so the arithmetic stays finite.
            accel = np.where(np.isfinite(accel), accel, 1e12)
            limits = (run_or_index(idx), self.rate_limit[idx], 2.0 * accel, accel * period_s)
            self._limits[key] = limits
        return limits

    def brake(self, group: str, q_now: np.ndarray, qd_now: np.ndarray) -> None:
        """Braking (an emergency or a controlled stop): moving joints get a setpoint that follows them (maximum
        damping, no spring-back); a joint that comes to rest latches where it is, and its brake, if it has one,
        sets. A latched joint stays latched until :meth:`unlatch` or :meth:`hold`: on the flexible RMS the ringing
        booms shake a stopped joint above the latch rate, and a setpoint following that would let it walk."""
        idx = self.group_index[group]
        qd = qd_now[idx]
        # A rate that changed sign since the last call passed through rest between the two: sampled once a period,
        # a joint swung by the booms' ringing can cross zero faster than it stays below the latch rate.
        latched = (self.latched[idx] | (np.abs(qd) <= BRAKE_LATCH_RATE)
                   | ((qd * self._brake_qd[idx] < 0.0) & self._has_brake[idx]))
        self._brake_qd[idx] = qd
        self.latched[idx] = latched
        moving = idx[~latched]
        self.setpoint[moving] = q_now[moving]
        self.set_brakes(idx[latched], True)
        self.target[idx] = self.setpoint[idx]
        self.setpoint_rate[idx] = 0.0
        self.rate_clipped[idx] = False
        self._write_ctrl(idx)

    def write_ctrl(self, idx: np.ndarray | slice | None = None) -> None:
        """Writes the servos' commands of the joints ``idx`` (all by default) from their setpoints and rates; a
        rate servo's hold term reads where its joint is now (the encoder, once per servo cycle)."""
        self._write_ctrl(np.arange(len(self.target)) if idx is None else idx)

    def _write_ctrl(self, idx: np.ndarray | slice) -> None:
        rate_servo = self._rate_servo[idx]
        if rate_servo.any():
            w = self._world
            ids = w.actuator_ids[idx]
            setpoint = self.setpoint[idx]
            # MuJoCo clamps the command to the actuator's ctrlrange (JointControl.command_limit).
            u = rate_servo_command(self.setpoint_rate[idx], setpoint, w.data.qpos[w.qpos_adr[idx]],
                                   self._hold_gain[idx], self.period_s[idx])
            braked = self.braked[idx]
            if braked.any():
                u = np.where(braked, 0.0, u)
            w.data.ctrl[ids] = np.where(rate_servo, u, setpoint) if not rate_servo.all() else u
            return
        # Position servos: no velocity feed-forward. They are overdamped, so a ramp lags by (kv/kp) * rate but a
        # stop never overshoots.
        ids = self._ctrl_ids
        if isinstance(ids, slice) and isinstance(idx, slice):
            self._world.data.ctrl[ids][idx] = self.setpoint[idx]
        else:
            self._world.data.ctrl[self._world.actuator_ids[idx]] = self.setpoint[idx]
