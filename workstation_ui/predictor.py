"""The station's predictor: a local copy of the robot model run ahead on the operator's own commands, so the
operator sees now where the robot will be once those commands arrive (seed DIGEST 2.2, McLaughlin and
Staunton: predictive displays; Sheridan's and Bejczy's phantom robot; ARCHITECTURE.md section 7).

- The model is the robot side's own sim core (:class:`server.sim.SimLoop`: modes, teleop, mink rate
  resolution, rate limits) with the plant replaced by a first-order model of each position servo
  (time constant ``kv / kp`` from control.toml) on the kinematics: no contact dynamics, microseconds a
  step. It runs at *robot time* ``now + delay_up``: a command sent now is applied now, which is when the
  robot will apply it, so the phantom leads the delayed telemetry by one round trip during motion and the
  two coincide at rest once the last command's effect has come back.
- Every delayed telemetry sample (time-tagged with the robot's publication ``wall_time``) is compared
  with what the predictor said for that instant. If they disagree by more than a tolerance (an
  unmodelled disturbance, a command from another station, a refusal), or every ``resync_interval_s``,
  the predictor re-synchronises: it restarts from the sample and replays every command and input the
  station sent since, each at its arrival time (sent + delay_up), and re-applies the station's joint
  targets the sample was still moving toward (targets are not in telemetry). So it recovers within one
  downlink delay of the disturbance's first sample.

Clocks: station and robot stamp with ``time.time()``; on one machine they are one clock, across machines
they need NTP (docs/deploy.md).
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from server.protocol import messages as msg
from server.sim.exceptions import SimError
from server.sim.loop import SimLoop
from server.sim.modes import ARM_GROUPS, LOADED_MODES
from server.sim.rate_modes import FlyTo, HcSettings
from server.sim.world import World

TICK_S = 0.01
"""The predictor advances in the robot side's tick (100 Hz): inputs take effect per tick, latest wins."""
HISTORY_S = 25.0
"""How much predicted history to keep for comparison: more than the longest round trip (2 x 10 s) + jitter."""

MOVING_RAD_S = 1e-3
"""A joint slower than this (rad/s, or m/s for a slide) in a telemetry sample is at rest."""
_TARGET_RESETS = frozenset({"mode", "estop", "reset"})
"""Commands after which the robot side holds every servo where it is, dropping earlier joint targets (a mode
change is bumpless per arm; treating it as every arm's only means re-applying fewer targets)."""

_INPUT_KINDS = {"minimaster/left": "minimaster", "minimaster/right": "minimaster", "thc": "thc", "rhc": "rhc",
                "rms_joint": "rms_joint"}


class ServoLagLoop(SimLoop):
    """A :class:`SimLoop` whose plant is each joint following its setpoint with a first-order lag."""

    def __init__(self, world: World | None = None) -> None:
        super().__init__(world)
        w = self.world
        self.tau = np.array([j.control.kv / j.control.kp for j in w.joints])
        self.q_est = w.q()

    def _advance(self, steps: int) -> None:
        w = self.world
        dt = steps * w.dt
        before = self.q_est.copy()
        self.q_est += (self.servos.setpoint - self.q_est) * (1.0 - np.exp(-dt / self.tau))
        d = w.data
        d.qpos[w.qpos_adr] = self.q_est
        d.qvel[w.dof_adr] = (self.q_est - before) / dt
        d.time += dt
        mujoco.mj_kinematics(w.model, d)
        mujoco.mj_camlight(w.model, d)

    def seed(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Puts the plant at measured ``q``/``qd``; setpoints where a lagging servo must have them."""
        w = self.world
        self.q_est = np.asarray(q, float).copy()
        setpoint = np.clip(self.q_est + self.tau * np.asarray(qd, float), w.lower, w.upper)
        self.servos.setpoint[:] = setpoint
        self.servos.target[:] = setpoint
        self.servos.setpoint_rate[:] = qd
        w.data.qpos[w.qpos_adr] = self.q_est
        w.data.qvel[w.dof_adr] = qd
        mujoco.mj_kinematics(w.model, w.data)
        mujoco.mj_camlight(w.model, w.data)


@dataclass(frozen=True)
class _Event:
    arrival: float  # robot wall time the robot side applies it
    kind: str  # "cmd" or an input kind
    name: str  # verb or device
    body: dict[str, Any]


class Predictor:
    """Runs the local model ahead; feed it the station's commands, inputs and the delayed telemetry.

    Thread-safe: bus and view threads call the ``on_*`` methods; one thread calls :meth:`step`.

    Args:
        world: The model (a fresh scene by default).
        clock: Wall clock (``time.time``), injectable for tests.
        resync_interval_s: Re-synchronise at least this often even when nothing disagrees.
        tolerance_rad: Joint disagreement with telemetry that forces a re-synchronisation.
    """

    def __init__(self, world: World | None = None, clock: Callable[[], float] = time.time,
                 resync_interval_s: float = 2.0, tolerance_rad: float = math.radians(0.5)) -> None:
        self.loop = ServoLagLoop(world)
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
        self.delay_up = 0.0
        self.delay_down = 0.0
        self.t_robot: float | None = None  # robot wall time the predicted state is for
        self._history_t: deque[float] = deque()
        self._history_q: deque[np.ndarray] = deque()
        self._next_event = 0
        self._last_resync = -math.inf
        self.resyncs = 0
        self.divergence = 0.0  # rad, telemetry vs prediction at the last comparison (weighted by _tol)
        self._latest_input: dict[str, _Event] = {}

    # --- what the station tells it (any thread) -----------------------------------------------------------

    def on_command(self, verb: str, body: dict[str, Any], sent_at: float | None = None) -> None:
        self._add(_Event(self._sent(sent_at) + self.delay_up, "cmd", verb, dict(body)))

    def on_input(self, device: str, body: dict[str, Any], sent_at: float | None = None) -> None:
        kind = _INPUT_KINDS.get(device)
        if kind is not None:
            self._add(_Event(self._sent(sent_at) + self.delay_up, kind, device, dict(body)))

    def on_state(self, state: msg.State) -> None:
        with self._lock:
            if self._latest_state is None or state.wall_time > self._latest_state.wall_time:
                self._latest_state = state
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
            events = list(self._events)
        if state is not None:
            if state.link is not None:
                self.delay_up, self.delay_down = state.link.delay_up_s, state.link.delay_down_s
            if self.t_robot is None or self._disagrees(state) or now - self._last_resync >= self.resync_interval_s:
                self._resync(state, events, now)
        if self.t_robot is None:
            return
        self._run_to(now + self.delay_up, events)
        self._trim(now)

    def _disagrees(self, state: msg.State) -> bool:
        if state.estop != self.loop.estop or any(self.loop.modes.get(a) != m for a, m in state.mode.items()):
            return True
        q_pred = self._predicted_at(state.wall_time)
        if q_pred is None:
            return True
        q = np.array([state.joints[n].q if n in state.joints else q_pred[i] for i, n in enumerate(self.joint_names)])
        self.divergence = float(np.max(np.abs(q - q_pred) / self._tol)) * self.tolerance
        return bool(np.any(np.abs(q - q_pred) > self._tol))

    def _predicted_at(self, t: float) -> np.ndarray | None:
        times = self._history_t
        if not times or t < times[0] or t > times[-1] + TICK_S:
            return None
        i = min(bisect.bisect_left(times, t), len(times) - 1)
        return self._history_q[i]

    def _resync(self, state: msg.State, events: list[_Event], now: float) -> None:
        lp = self.loop
        names = self.joint_names
        q = np.array([state.joints[n].q if n in state.joints else lp.q_est[i] for i, n in enumerate(names)])
        qd = np.array([state.joints[n].qd if n in state.joints else 0.0 for n in names])
        lp.seed(q, qd)
        lp.estop = state.estop
        for arm, mode in state.mode.items():
            self._enter(arm, mode)
        if state.hc is not None:
            lp.rate_modes.hc = HcSettings(state.hc.arm, state.hc.frame, state.hc.camera, state.hc.scale)
        if state.fly_to is not None:
            r = np.empty(9)
            mujoco.mju_quat2Mat(r, np.asarray(state.fly_to.quat, float))
            lp.rate_modes.fly_to = FlyTo(r.reshape(3, 3), np.asarray(state.fly_to.position, float),
                                         state.fly_to.status)
        else:
            lp.rate_modes.fly_to = None
        self.t_robot = state.wall_time
        self._history_t.clear()
        self._history_q.clear()
        # Streams that were live at the sample keep going: give each device its last sample again.
        arrivals = [e.arrival for e in events]
        self._next_event = bisect.bisect_right(arrivals, state.wall_time)
        for e in reversed(events[: self._next_event]):
            if e.kind != "cmd" and e.name not in self._latest_input:
                self._latest_input[e.name] = e
        for e in self._latest_input.values():
            self._apply(e)
        self._latest_input.clear()
        for e in _targets_in_force(events[: self._next_event], state):
            self._apply(e)
        self._last_resync = now
        self.resyncs += 1

    def _enter(self, arm: str, mode: str) -> None:
        """Puts ``arm`` in ``mode`` from the seeded setpoints, as the robot side's mode entry does, and
        re-indexes teleop on the next master sample (the robot's index is not in telemetry)."""
        lp = self.loop
        for group in ARM_GROUPS.get(arm, ()):
            lp.servos.set_loaded(group, arm == "rms" and mode in LOADED_MODES)
        lp.modes[arm] = mode
        if mode == "teleop" and arm in lp.teleop:
            lp.teleop[arm].enter()
            lp.teleop[arm].frozen = True  # the first unfrozen sample re-indexes: no jump
        lp.rate_modes.enter(arm, mode, lp.sim_time)
        if mode == "stow":
            idx = lp._arm_joints[arm]
            lp.servos.target[idx] = lp._stow_q[idx]

    def _run_to(self, t_end: float, events: list[_Event]) -> None:
        assert self.t_robot is not None
        while self.t_robot < t_end - 1e-9:
            dt = min(TICK_S, t_end - self.t_robot)
            tick_end = self.t_robot + dt
            while self._next_event < len(events) and events[self._next_event].arrival <= tick_end:
                self._apply(events[self._next_event])
                self._next_event += 1
            self.loop.tick(dt)
            self.t_robot = tick_end
            self._history_t.append(tick_end)
            self._history_q.append(self.loop.q_est.copy())

    def _apply(self, e: _Event) -> None:
        apply(self.loop, e.kind, e.name, e.body)

    def _trim(self, now: float) -> None:
        horizon = now - HISTORY_S
        while self._history_t and self._history_t[0] < horizon:
            self._history_t.popleft()
            self._history_q.popleft()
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
        return dict(zip(self.joint_names, self.loop.q_est.tolist(), strict=True))

    def pose(self, site: str) -> tuple[np.ndarray, np.ndarray]:
        """Predicted world pose (R, p) of a site, e.g. a tool, for overlays."""
        d, m = self.loop.world.data, self.loop.world.model
        sid = m.site(site).id
        return d.site_xmat[sid].reshape(3, 3).copy(), d.site_xpos[sid].copy()

    @property
    def lead_s(self) -> float:
        """How far ahead of the delayed telemetry the phantom is: one round trip."""
        return self.delay_up + self.delay_down


def _targets_in_force(applied: list[_Event], state: msg.State) -> list[_Event]:
    """This station's joint targets the sampled robot was still moving toward.

    Targets are not in telemetry, so a seed puts every servo's target at its setpoint: a re-sync during a
    slew (timing jitter on a live link is enough to trigger one) would stop the phantom short and it would
    stop leading. Re-applied: the last ``joint_target`` per joint that had arrived by the sample, after the
    last command that drops targets, whose joint the sample shows moving toward it (one that someone else
    redirected is not, and is left to telemetry).
    """
    targets: dict[str, _Event] = {}
    for e in applied:
        if e.kind != "cmd":
            continue
        if e.name in _TARGET_RESETS:
            targets.clear()
        elif e.name == "joint_target":
            targets[str(e.body.get("joint"))] = e
    out = []
    for joint, e in targets.items():
        sample = state.joints.get(joint)
        try:
            goal = float(e.body["q"])
        except (KeyError, TypeError, ValueError):
            continue
        if sample is not None and abs(sample.qd) > MOVING_RAD_S and (goal - sample.q) * sample.qd > 0.0:
            out.append(e)
    return out


def apply(loop: SimLoop, kind: str, name: str, body: dict[str, Any]) -> None:
    """Applies one command (``kind`` ``"cmd"``, ``name`` its verb) or input (``kind`` from the device) to a
    sim loop, as the robot side's node would; what the robot side would refuse is ignored."""
    b = body
    try:
        if kind == "cmd":
            if name == "joint_target":
                loop.set_joint_target(str(b["joint"]), float(b["q"]))
            elif name == "mode":
                loop.set_mode(str(b["arm"]), str(b["mode"]))
            elif name == "hand_controller":
                loop.set_hand_controller(b.get("arm"), b.get("frame"), b.get("camera"), b.get("scale"))
            elif name == "fly_to":
                loop.set_fly_to(np.asarray(b["position"], float), np.asarray(b["quat"], float))
            elif name == "move_tool":
                position, quat = loop.frame_to_world(str(b.get("frame", "world")), b["position"], b["quat"])
                loop.set_tool_goal(str(b["arm"]), np.asarray(position), np.asarray(quat), b.get("until_contact"),
                                   b.get("max_speed"))
            elif name == "grasp":
                loop.grasp(str(b["arm"]), str(b["object"]))
            elif name == "release":
                loop.release(str(b["arm"]))
            elif name == "estop":
                loop.emergency_stop()
            elif name == "reset":
                loop.reset()
        elif kind == "minimaster":
            arm = "fts_left" if name.endswith("left") else "fts_right"
            loop.teleop_input(arm, np.asarray(b["q"], float), bool(b.get("freeze", False)), b.get("grip"))
        elif kind == "thc":
            loop.hand_input("thc", np.asarray(b["v"], float))
        elif kind == "rhc":
            loop.hand_input("rhc", np.asarray(b["w"], float))
        elif kind == "rms_joint":
            loop.hand_input("rms_joint", [float(b["rate"])], joint=str(b["joint"]))
    except (SimError, KeyError, TypeError, ValueError):
        pass  # the robot side refuses it too; telemetry will show what really happened


def input_kind(device: str) -> str | None:
    return _INPUT_KINDS.get(device)

