"""The station's predictor: a local copy of the robot model run ahead on the operator's own commands, so the
operator sees now where the robot will be once those commands arrive (seed DIGEST 2.2, McLaughlin and
Staunton: predictive displays; Sheridan's and Bejczy's phantom robot; ARCHITECTURE.md section 7).

- The model is the robot side's own sim core (:class:`server.sim.SimLoop`: modes, teleop, mink rate
  resolution, rate limits, and the plant: the PD position servos on the real arm inertia, the RMS giving
  under an FTS arm's reaction) with contact detection off (:class:`FreeSpaceLoop`): the station cannot
  know contacts. It runs at *robot time* ``now + delay_up``: a
  command sent now is applied now, which is when the robot will apply it, so the phantom leads the delayed
  telemetry by one round trip during motion and the two coincide at rest once the last command's effect
  has come back.
- Every delayed telemetry sample (time-tagged with the robot's publication ``wall_time``) is compared
  with what the predictor said for that instant. If they disagree by more than a tolerance (an
  unmodelled disturbance, a command from another station, a refusal), or every ``resync_interval_s``,
  the predictor re-synchronises: it restarts from the sample and replays every command and input the
  station sent since, each at its arrival time (sent + delay_up), and re-applies the station's joint
  targets the sample was still moving toward (targets are not in telemetry). Neither are the servo
  setpoints nor the rate modes' shaped twist: the seed puts each setpoint where the PD law says it must be
  for the sampled motion (position, rate, and the acceleration from the previous sample) and gives each
  resolved-rate arm the twist its joints are moving at, puts the primitive updates in phase with the
  robot's and drops the run-ahead's input samples, so a re-sync mid-motion neither jerks, stalls nor
  flies on inputs that had not arrived by the sample. So it recovers within one downlink delay of the
  disturbance's first sample.
- Commands and inputs go through the robot side's own dispatch (:func:`server.bridge.verbs.execute`,
  ``INPUT_APPLY``): the same decoding, validation and contingency-enable check. Verbs whose spec is not
  ``predicted`` (lights, the link, authority, video) change nothing it models and are skipped; what
  the robot side would refuse is refused here too, counted in :attr:`Predictor.refused` and logged, and
  telemetry shows what really happened.

Clocks: station and robot stamp with ``time.time()``; on one machine they are one clock, across machines
they need NTP (docs/deploy.md).
"""

from __future__ import annotations

import bisect
import logging
import math
import threading
import time
import weakref
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import mujoco
import numpy as np

from server.bridge.verbs import INPUT_APPLY, VerbContext, decode_input, execute, prepare
from server.protocol import messages as msg
from server.protocol import verbs
from server.protocol.errors import ProtocolError
from server.sim.exceptions import SimError
from server.sim.loop import SimLoop
from server.sim.modes import JOINT_DRIVE_MODES
from server.sim.rate_modes import RESOLVED_MODES, FlyTo, HcSettings, InputStream
from server.sim.rms_shaping import ShapingMemory
from server.sim.shaping import ShapingSettings
from server.sim.world import World

_log = logging.getLogger(__name__)

TICK_S = 0.01
"""The predictor advances in the robot side's tick (100 Hz): inputs take effect per tick, latest wins."""
HISTORY_S = 25.0
"""How much predicted history to keep for comparison: more than the longest round trip (2 x 10 s) + jitter."""

MOVING_RAD_S = 1e-3
"""A joint slower than this (rad/s, or m/s for a slide) in a telemetry sample is at rest."""
ARRIVAL_EPS_S = 1e-9
"""An event arriving this close after a tick's end counts as arrived by it: the tick ends are sums of
floats, and the robot side's delay line counts the same way (``workstation_ui/delay_study.py``)."""
MAX_SAMPLE_GAP_S = 0.1
"""Two telemetry samples further apart than this give no acceleration for a re-sync's seed."""
_TARGET_RESETS = frozenset({"mode", "estop", "reset"})
"""Commands after which the robot side holds every servo where it is, dropping earlier joint targets (a mode
change is bumpless per arm; treating it as every arm's only means re-applying fewer targets)."""


class FreeSpaceLoop(SimLoop):
    """A :class:`SimLoop` whose plant is the robot's own rigid-body dynamics and servos without contacts.

    The servos (the FTS's PD position servos, the RMS's rate loops, with their torque limits) act on the real arm
    inertia, and an FTS arm's reaction moves the compliant RMS under it: a first-order lag (``kv / kp``) of each
    joint misses the inertial lag of an accelerating arm and the RMS's give, about 15 mm at the tool one 2 s delay
    ahead (issue 12 item 5). So the plant is ``mj_step`` itself, on this loop's own model with contact detection
    off: contacts are what the station cannot know; joint limits, welds (a held ORU) and the coupled
    joint-space inertia stay. About 40 us a physics step for this scene (the kinematics alone were 10).
    """

    def __init__(self, world: World | None = None) -> None:
        # The rigid arm by default: the booms' deflection is not in telemetry (nor could it be known through a
        # delay), so a flexible model restarts every re-sync with straight booms and its joints wobble out of
        # step with the robot's (0.3 deg at the RMS shoulder, a re-sync storm); the rigid model predicts the
        # arm its joints command, within the RMS's re-sync tolerance of the joints the booms shake.
        super().__init__(world if world is not None else World(flex=False))
        w = self.world
        # This loop's model is the predictor's own copy (a station has its own), so changing its flags
        # changes nothing the robot side runs.
        w.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        self.kp = np.array([j.control.kp for j in w.joints])
        self.kv = np.array([j.control.kv for j in w.joints])
        self.torque_limit = np.array([j.control.torque_limit for j in w.joints])
        self.tau = self.kv / self.kp
        self.rate_servo = w.rate_servo
        self._qacc = np.zeros(w.model.nv)
        self._force = np.zeros(w.model.nv)
        self._jacp = np.zeros((3, w.model.nv))
        self._jacr = np.zeros((3, w.model.nv))
        self._rate = np.zeros(w.model.nv)
        self._seeded_rate = np.zeros(len(w.joints))

    def seed(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray | None = None,
             setpoints: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Puts the plant at measured ``q``/``qd`` and each servo's setpoint and setpoint rate at
        ``setpoints`` or, without them, where they must be to produce the measured motion (``qdd``: the
        measured acceleration, if known).

        The setpoint is not in telemetry. A PD servo's force is ``kp (setpoint - q) - kv qd`` (a rate servo's
        below), and that force is what moves the joint: ``M qdd + bias`` on the actuated DOFs. So the setpoint is
        ``q + (kv qd + M qdd + bias) / kp`` (on a steady ramp ``q + kv/kp qd``, the first-order model's seed), and
        its rate ``qd + kv/kp qdd``; without the acceleration the joint counts as on a steady ramp. A servo on its
        torque limit hides how far its setpoint has run ahead (this gives the nearest it can be), so a
        model that agreed with the sample passes its own setpoints instead.
        """
        w = self.world
        d, m = w.data, w.model
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        d.qpos[w.qpos_adr] = q
        d.qvel[:] = 0.0  # unactuated DOFs (free ORUs) are not in telemetry; at rest is the best guess
        d.qvel[w.dof_adr] = qd
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(m, d)
        if setpoints is not None:
            setpoint, rate = (np.asarray(a, float) for a in setpoints)
        else:
            qdd = np.zeros_like(qd) if qdd is None else np.asarray(qdd, float)
            self._qacc[:] = 0.0
            self._qacc[w.dof_adr] = qdd
            mujoco.mj_mulM(m, d, self._force, self._qacc)
            force = self._force[w.dof_adr] + d.qfrc_bias[w.dof_adr] - d.qfrc_passive[w.dof_adr]
            force = np.clip(force, -self.torque_limit, self.torque_limit)
            # A rate servo (the RMS) follows its setpoint without the lag: its force is kv (u - qd) with
            # u = rate + (kp / kv) (setpoint at the cycle's start - q). Tracking, the joint is on its setpoint
            # and the force is the tach loop's rate error, so the commanded rate is qd + force / kv and the
            # setpoint (where the cycle ends) a cycle of it ahead. (Putting the force into a position offset
            # instead gives the same force now but pulls the joint back later: a decelerating arm reversed.)
            rate = np.where(self.rate_servo, qd + force / self.kv, qd + self.tau * qdd)
            lead = np.where(self.rate_servo, rate * self.servos.period_s, (force + self.kv * qd) / self.kp)
            setpoint = np.clip(q + lead, w.lower, w.upper)
        servos = self.servos
        servos.setpoint[:] = setpoint
        servos.target[:] = setpoint
        servos.setpoint_rate[:] = rate
        servos.write_ctrl()  # the plant reads ctrl
        self._seeded_rate = rate.copy()

    def forget_inputs(self) -> None:
        """Drops every input device's last sample, for a re-sync to give back only those that had arrived by
        the sample.

        The model's clock is not rewound at a re-sync, so the last samples of the run-ahead (up to one
        round trip later than the sample) would look fresh, and the replay would fly the arm on them for a
        stale-input period before they had even been sent: 14 mm at the tool in a 5 cm/s push.
        """
        for device in self.rate_modes.inputs:
            self.rate_modes.inputs[device] = InputStream()
        for teleop in self.teleop.values():
            teleop.sample = None

    def seed_twists(self) -> None:
        """Gives each resolved-rate arm the twist its setpoints are moving at.

        Re-entering a mode (:meth:`SimLoop.restore_mode`) starts the shaped hand-controller twist from rest,
        while the sampled arm was cruising: the prediction would then re-accelerate for a ramp time after
        every re-sync and fall behind by half a ramp of travel. Call after :meth:`seed` and the modes.
        """
        w = self.world
        d, m = w.data, w.model
        if self.modes.get("rms") in JOINT_DRIVE_MODES:
            # The joint-drive modes start from rest on entry; the sampled arm may be moving (and, shaped, be in
            # the middle of its sequence: carried on as if at that rate throughout).
            self.rate_modes.resume_joint_drive(self._seeded_rate[self.rate_modes.rms_index])
        for arm, mode in self.modes.items():
            if mode not in RESOLVED_MODES.get(arm, ()):
                continue
            resolver = self.rate_modes.resolvers[arm]
            if resolver.point_site is None:
                continue
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, m.site(resolver.point_site).id)
            self._rate[:] = 0.0
            self._rate[resolver.dofs] = self.servos.setpoint_rate[resolver.index]
            resolver.twist_world = np.concatenate([self._jacp @ self._rate, self._jacr @ self._rate])


class _Predicted(NamedTuple):
    """What the model said for one instant: joint positions, and the servo setpoints and their rates."""

    q: np.ndarray
    setpoint: np.ndarray
    setpoint_rate: np.ndarray
    modes: dict[str, str]
    estop: bool
    shaping: ShapingMemory | None = None  # what a re-sync from this instant must shape on with


@dataclass(frozen=True, eq=False)  # identity: a replay must recognise the very event it refused before
class _Event:
    arrival: float  # robot wall time the robot side applies it
    kind: str  # "cmd", or the input device without its side ("minimaster" for minimaster/left)
    name: str  # verb or device
    body: dict[str, Any]
    sent: float = 0.0  # station wall time it was sent


class Predictor:
    """Runs the local model ahead; feed it the station's commands, inputs and the delayed telemetry.

    Thread-safe: bus and view threads call the ``on_*`` methods; one thread calls :meth:`step`.

    A command or input the model refuses (as the robot side would) is counted per verb or device in
    :attr:`refused`, and :attr:`last_refusal` says which and why.

    Args:
        world: The model (a fresh scene by default).
        clock: Wall clock (``time.time``), injectable for tests.
        resync_interval_s: Re-synchronise at least this often even when nothing disagrees.
        tolerance_rad: Joint disagreement with telemetry that forces a re-synchronisation.
    """

    def __init__(self, world: World | None = None, clock: Callable[[], float] = time.time,
                 resync_interval_s: float = 2.0, tolerance_rad: float = math.radians(0.5)) -> None:
        self.loop = FreeSpaceLoop(world)
        self._clock = clock
        self.resync_interval_s = resync_interval_s
        self.tolerance = tolerance_rad
        w = self.loop.world
        self.joint_names = tuple(j.name for j in w.joints)
        # The RMS is long: 0.5 deg at its shoulder is 13 cm at the tip, so it gets a tenth of the tolerance.
        self._tol = np.array([tolerance_rad * (0.1 if j.group == "rms" else 1.0) for j in w.joints])
        self._lock = threading.Lock()
        self._events: deque[_Event] = deque()
        self._pending_state: msg.State | None = None
        self._latest_state: msg.State | None = None
        self._previous_state: msg.State | None = None  # the sample before the latest: its rates give qdd
        self.delay_up = 0.0
        self.delay_down = 0.0
        self._link_known = False  # delay_up is the link's (from telemetry), not the 0 assumed before any
        self.t_robot: float | None = None  # robot wall time the predicted state is for
        self._history_t: deque[float] = deque()
        self._history: deque[_Predicted] = deque()
        self._next_event = 0
        self._last_resync = -math.inf
        self.resyncs = 0
        self.divergence = 0.0  # rad, telemetry vs prediction at the last comparison (weighted by _tol)
        self._latest_input: dict[str, _Event] = {}
        self.discretes: dict[str, bool] = {}
        """The backup-switch flags a command without its own is judged with: the last sample's, then each
        applied block's (as the robot side keeps the last accepted ones)."""
        self.refused: Counter[str] = Counter()
        self.last_refusal: str | None = None
        self._refused_events: weakref.WeakSet[_Event] = weakref.WeakSet()  # counted once, however often replayed

    # --- what the station tells it (any thread) -----------------------------------------------------------

    def on_command(self, verb: str, body: dict[str, Any], sent_at: float | None = None) -> None:
        sent = self._sent(sent_at)
        self._add(_Event(sent + self.delay_up, "cmd", verb, dict(body), sent))

    def on_input(self, device: str, body: dict[str, Any], sent_at: float | None = None) -> None:
        if device not in msg.INPUTS:
            self._refuse(device, f"unknown input device {device!r}; devices: {', '.join(msg.INPUTS)}")
            return
        sent = self._sent(sent_at)
        self._add(_Event(sent + self.delay_up, device.partition("/")[0], device, dict(body), sent))

    def on_state(self, state: msg.State) -> None:
        with self._lock:
            if self._latest_state is None or state.wall_time > self._latest_state.wall_time:
                self._previous_state, self._latest_state = self._latest_state, state
                self._pending_state = state

    def _sent(self, sent_at: float | None) -> float:
        return self._clock() if sent_at is None else sent_at

    def _add(self, event: _Event) -> None:
        with self._lock:
            self._events.append(event)

    # --- stepping (one thread) ----------------------------------------------------------------------------

    def step(self, now: float | None = None) -> None:
        """Advances the prediction to robot time ``now + delay_up``, re-synchronising first if the newest
        telemetry disagrees with what was predicted for its instant."""
        now = self._clock() if now is None else now
        with self._lock:
            state, self._pending_state = self._pending_state, None
            previous = self._previous_state
            events = list(self._events)
        if state is not None:
            # The clearance rules slow the model's arms as the robot's (its world has the same structure and
            # regions), CLEARANCE INHIBIT as the robot last reported it.
            self.loop.set_clearance_inhibit(state.clearance is not None and state.clearance.inhibit)
            # The backup switches as the robot last annunciated them (issue 20): the phantom brakes and refuses as the
            # robot does instead of flying on until the next re-sync.
            lit = {a.id for a in state.cw}
            self.loop.set_rms_brakes("rms_brakes" in lit)
            self.loop.set_safing("rms_safing" in lit)
            self.loop.set_fts_power("fts_power_off" not in lit)
            if state.link is not None:
                self.delay_up, self.delay_down = state.link.delay_up_s, state.link.delay_down_s
                if not self._link_known:
                    # What was sent before the first telemetry was stamped with no delay (none was known yet):
                    # the robot applies it a delay later, so the run-ahead must too (a mode sent first would
                    # otherwise take effect at once here and be undone by the first re-sync).
                    self._link_known = True
                    with self._lock:
                        self._events = deque(sorted((replace(e, arrival=e.sent + self.delay_up) for e in self._events),
                                                    key=lambda e: e.arrival))
                    events = list(self._events)
            if self.t_robot is not None and state.wall_time > self.t_robot:
                # Newer than the prediction (no uplink delay to run ahead by): catch up to it before
                # comparing, or every sample would count as a disagreement and force a re-sync.
                self._run_to(state.wall_time, events)
            disagrees = self.t_robot is None or self._disagrees(state)
            if disagrees or now - self._last_resync >= self.resync_interval_s:
                self._resync(state, previous, events, now, None if disagrees else self._predicted_at(state.wall_time))
        if self.t_robot is None:
            return
        self._run_to(now + self.delay_up, events)
        self._trim(now)

    def _disagrees(self, state: msg.State) -> bool:
        # Against what was predicted for the sample's instant, modes and E-STOP included: the model runs a round
        # trip ahead, so a mode the station has just changed differs from telemetry's until it comes back.
        predicted = self._predicted_at(state.wall_time)
        if predicted is None:
            return True
        if state.estop != predicted.estop or any(predicted.modes.get(a) != m for a, m in state.mode.items()):
            return True
        q_pred = predicted.q
        q = np.array([state.joints[n].q if n in state.joints else q_pred[i] for i, n in enumerate(self.joint_names)])
        self.divergence = float(np.max(np.abs(q - q_pred) / self._tol)) * self.tolerance
        return bool(np.any(np.abs(q - q_pred) > self._tol))

    def _predicted_at(self, t: float) -> _Predicted | None:
        times = self._history_t
        if not times or t < times[0] or t > times[-1] + TICK_S:
            return None
        i = min(bisect.bisect_left(times, t), len(times) - 1)
        return self._history[i]

    def _resync(self, state: msg.State, previous: msg.State | None, events: list[_Event], now: float,
                agreed: _Predicted | None) -> None:
        """Restarts the model from ``state``; ``agreed``: what was predicted for its instant, when the two
        agree (a re-sync on the interval), whose servo setpoints are then kept."""
        lp = self.loop
        names = self.joint_names
        q_model = lp.world.q()
        q = np.array([state.joints[n].q if n in state.joints else q_model[i] for i, n in enumerate(names)])
        qd = np.array([state.joints[n].qd if n in state.joints else 0.0 for n in names])
        if agreed is not None:
            lp.seed(q, qd, setpoints=(agreed.setpoint, agreed.setpoint_rate))
        else:
            lp.seed(q, qd, _acceleration(previous, state, names, qd))
        lp.align_primitives(state.sim_time)
        lp.forget_inputs()
        lp.estop = state.estop
        self.discretes = dict(state.discretes)
        if state.shaping is not None:
            # Another station may have chosen it: the model shapes the RMS's commands as the robot does.
            sh = state.shaping
            want = ShapingSettings(sh.shaper, None if sh.auto else sh.freq_hz, sh.zeta, sh.option)
            if want != lp.rate_modes.shaping.settings:
                try:
                    lp.rate_modes.shaping.configure(want)
                except ValueError as exc:
                    self._refuse("resync", str(exc))
        for arm, mode in state.mode.items():
            try:
                lp.restore_mode(arm, mode)
            except SimError as exc:  # a robot side with more arms or modes than this model
                self._refuse("resync", str(exc))
        if state.hc is not None:
            lp.rate_modes.hc = HcSettings(state.hc.arm, state.hc.frame, state.hc.camera, state.hc.scale)
        if state.fly_to is not None:
            r = np.empty(9)
            mujoco.mju_quat2Mat(r, np.asarray(state.fly_to.quat, float))
            lp.rate_modes.fly_to = FlyTo(r.reshape(3, 3), np.asarray(state.fly_to.position, float),
                                         state.fly_to.status)
        else:
            lp.rate_modes.fly_to = None
        lp.seed_twists()
        # The shaper's memory of the commands before the sample is not in telemetry, but the model shaped those
        # same commands: it carries on from its own memory of that instant (else as if at the sampled rate).
        at_sample = self._predicted_at(state.wall_time)
        if at_sample is not None and at_sample.shaping is not None:
            lp.rate_modes.rms_shaping.recall(at_sample.shaping)
        self.t_robot = state.wall_time
        self._history_t.clear()
        self._history.clear()
        # Streams that were live at the sample keep going: give each device its last sample again.
        arrivals = [e.arrival for e in events]
        self._next_event = bisect.bisect_right(arrivals, state.wall_time + ARRIVAL_EPS_S)
        for e in reversed(events[: self._next_event]):
            if e.kind != "cmd" and e.name not in self._latest_input:
                self._latest_input[e.name] = e
        for e in self._latest_input.values():
            self._apply(e)
        self._latest_input.clear()
        for e in _targets_in_force(events[: self._next_event], state, _necks(lp)):
            self._apply(e)
        self._last_resync = now
        self.resyncs += 1

    def _run_to(self, t_end: float, events: list[_Event]) -> None:
        assert self.t_robot is not None
        while self.t_robot < t_end - 1e-9:
            dt = min(TICK_S, t_end - self.t_robot)
            tick_end = self.t_robot + dt
            while self._next_event < len(events) and events[self._next_event].arrival <= tick_end + ARRIVAL_EPS_S:
                self._apply(events[self._next_event])
                self._next_event += 1
            self.loop.tick(dt)
            self.t_robot = tick_end
            self._history_t.append(tick_end)
            servos = self.loop.servos
            modes = self.loop.modes
            if self._history and self._history[-1].modes == modes:
                modes = self._history[-1].modes  # shared while unchanged: no copy a tick
            else:
                modes = dict(modes)
            self._history.append(_Predicted(self.loop.world.q(), servos.setpoint.copy(), servos.setpoint_rate.copy(),
                                            modes, self.loop.estop, self.loop.rate_modes.rms_shaping.memory()))

    def _apply(self, e: _Event) -> None:
        """Applies one event to the model through the robot side's dispatch; a refusal is counted."""
        try:
            if e.kind == "cmd":
                spec = verbs.VERBS.get(e.name)
                if spec is not None and not spec.predicted:
                    return  # changes nothing the model has, or another server answers it
                outcome = execute(VerbContext(self.loop, self.discretes), e.name, dict(e.body))
                if outcome.discretes is not None:
                    self.discretes = outcome.discretes
            else:
                INPUT_APPLY[e.name](self.loop, decode_input(e.name, e.body))
        except (ProtocolError, SimError) as exc:  # the robot side refuses it too; telemetry will show it
            self._refuse(e.name, str(exc), e)
        except Exception as exc:  # a bug of ours: one refused prediction, never a dead predictor thread
            _log.exception("predicting %s %s failed", e.kind, e.name)
            self._refuse(e.name, f"internal error: {type(exc).__name__}", e)

    def _refuse(self, name: str, reason: str, event: _Event | None = None) -> None:
        """Counts a refused prediction; an event a re-sync replays is counted the first time only."""
        with self._lock:
            if event is not None:
                if event in self._refused_events:
                    return
                self._refused_events.add(event)
            self.refused[name] += 1
            self.last_refusal = f"{name}: {reason}"
        _log.debug("prediction refused %s: %s", name, reason)

    def _trim(self, now: float) -> None:
        horizon = now - HISTORY_S
        while self._history_t and self._history_t[0] < horizon:
            self._history_t.popleft()
            self._history.popleft()
        with self._lock:
            # Keep the events a re-sync from any sample still in flight could need.
            cutoff = now - self.delay_down - self.delay_up - 2.0 - 1.0
            dropped = 0
            while self._events and self._events[0].arrival < cutoff and dropped < self._next_event:
                self._events.popleft()
                dropped += 1
            self._next_event -= dropped

    # --- what the views read ------------------------------------------------------------------------------

    def joint_q(self) -> dict[str, float]:
        """Predicted joint positions (the phantom), by name."""
        return dict(zip(self.joint_names, self.loop.world.q().tolist(), strict=True))

    def pose(self, site: str) -> tuple[np.ndarray, np.ndarray]:
        """Predicted world pose (R, p) of a site, e.g. a tool, for overlays."""
        d, m = self.loop.world.data, self.loop.world.model
        sid = m.site(site).id
        return d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy()

    @property
    def lead_s(self) -> float:
        """How far ahead of the delayed telemetry the phantom is: one round trip."""
        return self.delay_up + self.delay_down


def _acceleration(previous: msg.State | None, state: msg.State, names: tuple[str, ...],
                  qd: np.ndarray) -> np.ndarray | None:
    """Joint accelerations at ``state`` from its rates and the previous sample's, or None without a
    previous sample close enough before it (a gap of lost samples would average over a changing motion)."""
    if previous is None:
        return None
    dt = state.wall_time - previous.wall_time
    if not 0.0 < dt <= MAX_SAMPLE_GAP_S:
        return None
    qd_prev = np.array([previous.joints[n].qd if n in previous.joints else qd[i] for i, n in enumerate(names)])
    return (qd - qd_prev) / dt


def _necks(loop: SimLoop) -> dict[str, tuple[str, str, float]]:
    """Each neck camera's (pan joint, tilt joint, tilt sign): its ``camera_ptz`` is a pair of joint targets."""
    return {name: (str(pc.pan_joint), str(pc.tilt_joint), pc.tilt_sign) for name, pc in loop.cameras.controls.items()
            if pc.joints}


def _neck_targets(cmd: msg.CameraPtz, neck: tuple[str, str, float]) -> dict[str, float]:
    """The joint targets (rad) a neck camera's ``camera_ptz`` sets (issue 20)."""
    pan_joint, tilt_joint, sign = neck
    out = {}
    if cmd.pan is not None:
        out[pan_joint] = math.radians(cmd.pan)
    if cmd.tilt is not None:
        out[tilt_joint] = sign * math.radians(cmd.tilt)
    return out


def _targets_in_force(applied: list[_Event], state: msg.State,
                      necks: dict[str, tuple[str, str, float]] | None = None) -> list[_Event]:
    """This station's joint targets the sampled robot was still moving toward.

    Targets are not in telemetry, so a seed puts every servo's target at its setpoint: a re-sync during a
    slew (timing jitter on a live link is enough to trigger one) would stop the phantom short and it would
    stop leading. Re-applied: the last ``joint_target`` per joint that had arrived by the sample, after the
    last command that drops targets, whose joint the sample shows moving toward it (one that someone else
    redirected is not, and is left to telemetry). A malformed one was refused and counted when it was first
    applied, and is not re-applied.
    """
    targets: dict[str, tuple[_Event, float]] = {}
    for e in applied:
        if e.kind != "cmd":
            continue
        if e.name in _TARGET_RESETS:
            targets.clear()
        elif e.name == "joint_target" or (e.name == "camera_ptz" and necks):
            try:
                cmd = prepare(e.name, dict(e.body)).request  # the node's own decode, discretes taken off
            except ProtocolError:
                continue
            if isinstance(cmd, msg.JointTarget):
                targets[cmd.joint] = (e, cmd.q)
            elif necks and cmd.camera in necks:
                # A neck camera's pan/tilt are its joints' targets (issue 20): re-applied like a joint_target.
                for joint, q in _neck_targets(cmd, necks[cmd.camera]).items():
                    targets[joint] = (e, q)
    out: list[_Event] = []
    for joint, (e, q) in targets.items():
        sample = state.joints.get(joint)
        if sample is not None and abs(sample.qd) > MOVING_RAD_S and (q - sample.q) * sample.qd > 0.0 and e not in out:
            out.append(e)
    # In the order they came: a joint_target after a neck camera's camera_ptz overrides it on replay as it did.
    order = {id(e): i for i, e in enumerate(applied)}
    return sorted(out, key=lambda e: order[id(e)])
