"""Collision avoidance by clearance (issue 16): the rules that act on the distances :mod:`server.sim.clearance`
measures, slowing and stopping each arm's commanded motion toward what it approaches.

The seed's rules are distances: the RMS operator slows the payload within 5 ft of structure and keeps at least
2 ft from it (ES-04); a collision checker grows obstacles by the arm's stopping distance (CA-03, CA-07) and asks
the operator for support when it finds one (CA-02); KRITIC perturbs the operator's command so it stays safe and
surprises nobody (KR-01), with exclusionary regions never entered and cautionary ones contacted only under set
conditions (KR-02). Here:

- Rules are data (``[[clearance.rules]]`` in each robot's ``control.toml``): the parts a rule covers, what they
  approach (structure classes or other parts), the caution distance (the slow-down starts), the stop distance,
  and for a cautionary contact (a hand on what it grasps, a held ORU into its receptacle) a creep speed instead
  of a stop. A rule from a robot's file governs that robot's joints only: the RMS's rules judge what the RMS's
  motion does to every part it carries, the FTS's what an FTS arm's own joints do.
- Once a primitive period, for each governed arm and each near pair: the approach speed the arm's commanded
  joint rates give the pair, ``-n . (J_a - J_b) qdot`` (n from the closest point of b to that of a, J the point
  Jacobians of the arm's joints), is scaled by ``(d - d_stop) / (d_caution - d_stop)``, clamped to [0, 1], where
  ``d_stop`` is the stop distance grown by the stopping distance at the current approach speed,
  ``v**2 / (2 a)`` (CA-03, CA-06): so the arm slows smoothly with distance and comes to rest before the limit,
  not at it. Only the approaching part of the command is taken away (the joint rates are projected off the
  pair's gradient), so motion away from the obstacle or along it is free.
- Direct and backup drive bypass the computer (ES-03), so they are never slowed: the rules only annunciate.
  The CLEARANCE INHIBIT backup switch (WH-28) overrides the slow-down the same way, logged and annunciated.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import mujoco
import numpy as np

from server.sim.clearance import PARTS, STRUCTURE_CLASSES, Approach, ClearanceMonitor
from server.sim.modes import ARMS
from server.sim.safety import Caution
from server.sim.servo import Servos
from server.sim.world import World, run_or_index

GOVERNED_GROUPS = {"spar_srms": ("rms",), "nasa_fts": ("fts_left", "fts_right")}
"""The joint groups each robot's rules govern."""
MOVED_BY = {"rms": frozenset(PARTS), "fts_left": frozenset({"fts_left", "fts_left_hand"}),
            "fts_right": frozenset({"fts_right", "fts_right_hand"})}
"""The parts each governed group's joints move (the RMS carries everything)."""
STOPPED_RATE = 1e-6
"""An approach speed (m/s) at or under this is no motion toward the obstacle."""
SEPARATION_S = 1.0
SEPARATION_M_S = 0.02
"""Inside a stop distance a moving arm's command must open the gap by at least the shortfall over
``SEPARATION_S``, at most ``SEPARATION_M_S`` (the velocity damper of mink's collision-avoidance limit, with a
gentle gain: it only steers what the operator commands, it never moves a held arm)."""
IDLE_S = 0.5
"""With nothing commanded to move, the distances are measured this often (for the display) instead of every
primitive period: the rules act only on commanded motion."""
WARNING_HOLD_S = 0.5
"""A slow-down or stop stays annunciated this long after the last period it acted in, so a command that hovers at
the margin does not flicker the legend."""
_ORDER = {"clear": 0, "caution": 1, "warning": 2}


@dataclass(frozen=True)
class Rule:
    """One clearance rule (module docstring): ``parts`` approaching ``against`` (classes of structure or parts)
    slow from ``caution_m`` and stop at ``stop_m``; with ``creep_m_s`` they may close the last of it (contact
    included) at up to that speed instead (KR-02, a cautionary region)."""

    name: str
    parts: frozenset[str]
    against: frozenset[str]
    caution_m: float
    stop_m: float
    creep_m_s: float | None = None
    source: str = ""

    def covers(self, a: str, b: str) -> bool:
        return (a in self.parts and b in self.against) or (b in self.parts and a in self.against)


@dataclass(frozen=True)
class RobotRules:
    """A robot's ``[clearance]``: its rules, first match wins, and the deceleration its stopping distance is
    computed with."""

    rules: tuple[Rule, ...]
    decel_m_s2: float

    @classmethod
    def from_dict(cls, robot: str, table: Mapping[str, object]) -> RobotRules:
        """Raises:
            ValueError: For a malformed table, naming the robot, the rule and the field."""
        known = set(PARTS) | set(STRUCTURE_CLASSES)
        decel = _positive(robot, "decel_m_s2", table.get("decel_m_s2"))
        rules = []
        raw = table.get("rules", [])
        if not isinstance(raw, list):
            raise ValueError(f"{robot} [clearance] rules must be an array of tables")
        for i, r in enumerate(raw):
            where = f"{robot} [[clearance.rules]] {i + 1}"
            if not isinstance(r, dict):
                raise ValueError(f"{where} must be a table")
            extra = set(r) - {"name", "parts", "against", "caution_m", "stop_m", "creep_m_s", "source"}
            if extra:
                raise ValueError(f"{where}: unknown keys {sorted(extra)}")
            name = r.get("name")
            if not isinstance(name, str) or not name:
                raise ValueError(f"{where}: name must be a non-empty string")
            sides = {}
            for key in ("parts", "against"):
                names = r.get(key)
                if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
                    raise ValueError(f"{where} ({name}): {key} must be a non-empty list of names")
                unknown = sorted(set(names) - known)
                if unknown:
                    raise ValueError(f"{where} ({name}): unknown {key} {unknown}; known: {sorted(known)}")
                sides[key] = frozenset(names)
            unknown_parts = sides["parts"] - set(PARTS)
            if unknown_parts:
                raise ValueError(f"{where} ({name}): parts must be moving parts, not {sorted(unknown_parts)}")
            caution = _positive(where, "caution_m", r.get("caution_m"))
            stop = r.get("stop_m")
            if not isinstance(stop, int | float) or not math.isfinite(stop) or not 0 <= stop < caution:
                raise ValueError(f"{where} ({name}): stop_m must be >= 0 and under caution_m, got {stop!r}")
            creep = r.get("creep_m_s")
            creep_m_s = None if creep is None else _positive(where, "creep_m_s", creep)
            rules.append(Rule(name, sides["parts"], sides["against"], caution, float(stop), creep_m_s,
                              str(r.get("source", ""))))
        return cls(tuple(rules), decel)


def _positive(where: str, key: str, value: object) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{where}: {key} must be a positive number, got {value!r}")
    return float(value)


@dataclass
class ClearanceGovernor:
    """Applies the rules (module docstring) to the joint rates of each governed arm; the loop owns one.

    Args:
        world: The world.
        monitor: The distances, measured (:meth:`measure`) before the arms' primitives run.
        rules: Each governed group's rules (from its robot's ``control.toml``).
        servos: The servos whose commanded motion decides what :meth:`measure` measures; None: everything, each
            time it is asked.
    """

    world: World
    monitor: ClearanceMonitor
    rules: dict[str, RobotRules]
    servos: Servos | None = None
    inhibited: bool = False
    """The CLEARANCE INHIBIT backup switch: the rules annunciate and do not slow."""
    scale: dict[str, float] = field(default_factory=dict)
    """Per governed arm: the smallest factor any rule scaled its approach by this period (1: free)."""
    stopped_since: dict[str, float] = field(default_factory=dict)
    """Per governed arm: since when (sim time) a rule has stopped its motion toward something, every period."""

    def __post_init__(self) -> None:
        w = self.world
        self._dof_cache: dict[bytes, np.ndarray] = {}
        self._nv = w.model.nv
        self._jac_a = np.zeros((3, self._nv))
        self._jac_b = np.zeros((3, self._nv))
        self._rule_cache: dict[tuple[str, str, str], Rule | None] = {}
        self._geom_body: list[int] = w.model.geom_bodyid.tolist()
        self._pair_rules: dict[tuple[str, str], list[Rule]] = {}
        self._verdicts: dict[int, tuple[Approach, str, Rule | None]] = {}  # per answer: its verdict by distance
        self._verdicts_lock = threading.Lock()
        # Per group, per pair of parts: the rule that judges the group's motion of it (None: none, or the group moves
        # neither part).
        self._group_pair_rules: dict[str, dict[tuple[str, str], Rule | None]] = {}
        self._gradients: dict[int, tuple[Approach, np.ndarray]] = {}  # per answer of the monitor (see _pick)
        # Per group and joints, per answer: what the answer gives them (see _pick).
        self._picks: dict[tuple[str, bytes], dict[int, tuple[Approach, Rule | None, np.ndarray | None,
                                                               np.ndarray | None]]] = {}
        self._reach = {g: max((r.caution_m for r in rr.rules), default=0.0) for g, rr in self.rules.items()}
        self._acted: dict[tuple[str, str], tuple[str, float]] = {}  # (part, object) -> (level, sim time) last acted
        self._widest = max(self._reach.values(), default=0.0)
        self._deepest_stop = max((r.stop_m for rr in self.rules.values() for r in rr.rules), default=0.0)
        self._governed: set[str] = set()  # groups govern() saw this period
        # What cautions() and state() last made, and of what: they run at the telemetry rate, the distances change
        # only once a primitive period, and the verdicts' half-second hold a little later.
        self._report_key: tuple[object, ...] | None = None
        self._last_acted = -math.inf  # when a rule last slowed or stopped anything
        self._pending: PendingReport | None = None
        self.scale = dict.fromkeys(self.rules, 1.0)
        self._measured_at = -math.inf
        self._speed = np.zeros(self._nv)  # scratch for measure's check of the joint speeds
        self._qvel = w.data.qvel  # a view of the world's one MjData: taken once, not every period
        # Per group: the monitor's answers its last constraints were found in, for which joints, and what was found
        # (see _constraints).
        self._constraint_cache: dict[str, tuple[object, bytes, list[tuple[Approach, Rule]], np.ndarray,
                                                np.ndarray]] = {}
        self._caution_cache: dict[tuple[str, str, str], Caution] = {}  # (level, part, object): its Caution
        self._arm_runs = ({arm: run_or_index(self.servos.group_index[arm]) for arm in ARMS}
                          if self.servos is not None else {})
        # Each arm's joints as (start, stop), where every arm's are one run (None otherwise).
        runs = self._arm_runs.values()
        self._arm_spans = ({arm: (at.start, at.stop) for arm, at in self._arm_runs.items()}
                           if all(isinstance(at, slice) and at.step in (None, 1) for at in runs) else None)

    @classmethod
    def from_world(cls, world: World, monitor: ClearanceMonitor, servos: Servos | None = None) -> ClearanceGovernor:
        """The rules of every robot of ``world`` that has a ``[clearance]`` table."""
        rules: dict[str, RobotRules] = {}
        for robot, groups in GOVERNED_GROUPS.items():
            table = world.controls[robot].extra.get("clearance") if robot in world.controls else None
            if table:
                robot_rules = RobotRules.from_dict(robot, table)
                for group in groups:
                    rules[group] = robot_rules
        return cls(world, monitor, rules, servos)

    def measure(self, due_groups: Iterable[str], estop: bool, held: Mapping[str, str | None], now: float) -> None:
        """Measures the clearances for this period's primitives: every pair at the RMS's period while it moves (its
        motion moves every part), the pairs of the FTS arms that are moving at theirs, and every :data:`IDLE_S`
        with nothing commanded to move (for the display, while anything still moves: the booms ringing after a
        stop)."""
        due = due_groups if isinstance(due_groups, list) else list(due_groups)  # a few names: a list is enough
        moving: list[str] = []
        if not estop and self.servos is not None:
            rate = self.servos.setpoint_rate
            ahead = self.servos.target != self.servos.setpoint
            # An arm is moving if its setpoints moved last period or have somewhere to go. An arm about to start (a
            # first hand-controller sample) is measured from its next period on: until then the answers it is judged
            # by are from when it last moved, and exact, since nothing moved it since. This runs every period, after
            # physics, where each numpy call costs a few microseconds: one array of what moves, read per arm as a
            # slice of a list.
            np.logical_or(ahead, rate, out=ahead)
            if self._arm_spans is not None:
                active = ahead.tolist()
                if any(active):
                    moving = [arm for arm, (start, stop) in self._arm_spans.items() if any(active[start:stop])]
            elif np.count_nonzero(ahead):
                moving = [arm for arm, at in self._arm_runs.items() if np.count_nonzero(ahead[at])]
        data = self.world.data
        if not moving:
            if now - self._measured_at >= IDLE_S and (
                    self.monitor.updates == 0 or float(np.abs(self._qvel, out=self._speed).max()) > 1e-3):
                self.monitor.update(data, held)
                self._measured_at = now
            return
        if "rms" in due and "rms" in moving:
            parts = None
        else:
            arms = [a for a in moving if a in due and a != "rms"]
            if not arms:
                return
            parts = frozenset().union(*(MOVED_BY[a] for a in arms))
        self.monitor.update(data, held, parts)
        self._measured_at = now

    def rule(self, group: str, a: str, b: str) -> Rule | None:
        """The first of ``group``'s rules that covers the pair (a, b)."""
        key = (group, a, b)
        if key not in self._rule_cache:
            rr = self.rules.get(group)
            self._rule_cache[key] = next((r for r in rr.rules if r.covers(a, b)), None) if rr else None
        return self._rule_cache[key]

    def govern(self, group: str, idx: np.ndarray, rate: np.ndarray, now: float) -> np.ndarray:
        """``rate`` (rad/s, of the joints ``idx`` of ``group``, world joint order) with its motion toward every near
        obstacle scaled by the rules (the same array if nothing changed it); unchanged for a group without rules,
        while inhibited, or with nothing near."""
        reach = self._reach.get(group)
        if reach is None:
            return rate
        # Nothing commanded, nothing to slow (and a held arm is never moved: the rules only steer commands); nothing
        # within the group's widest caution distance (the answers are closest first), nothing to judge.
        approaches = self.monitor.approaches
        near = bool(approaches) and approaches[0].distance_m < reach and np.count_nonzero(rate) > 0
        pairs, grads, closing = self._constraints(group, reach, idx) if near else ([], None, None)
        stopped = False
        lowest = 1.0
        if pairs:
            decel = self.rules[group].decel_m_s2
            # Each pair's approach speed this command gives it, and its allowed one, from the command as given (a
            # second pair's scaling must not compound on the first's): one product for all the pairs, the rest on
            # floats (a numpy call costs more than its arithmetic at this size).
            approach = (-(grads @ rate)).tolist()
            s_now_all = closing.tolist()
            allowed_all: list[float] = []
            for (x, rule), s, s_now in zip(pairs, approach, s_now_all, strict=True):
                if x.distance_m < rule.stop_m and rule.creep_m_s is None:
                    # Inside the stop distance (the booms rang it in, or motion sliding along the structure crept
                    # under it): a command that moves the arm at all must open the gap again, gently.
                    allowed_all.append(-min(SEPARATION_M_S, (rule.stop_m - x.distance_m) / SEPARATION_S))
                    self._act((x.part_a, x.object), "warning", now)
                    lowest = 0.0
                    stopped |= s > STOPPED_RATE  # the command presses on toward it: held back
                    continue
                if s <= STOPPED_RATE:
                    allowed_all.append(math.inf)
                    continue
                stop = rule.stop_m + s_now * s_now / (2.0 * decel)  # grown by the stopping distance (CA-07)
                k = (x.distance_m - stop) / (rule.caution_m - stop) if rule.caution_m > stop else 0.0
                k = min(max(k, 0.0), 1.0)
                allowed = k * s
                if rule.creep_m_s is not None:
                    allowed = max(allowed, min(s, rule.creep_m_s))
                level = "warning" if allowed <= STOPPED_RATE else "caution"
                stopped |= level == "warning"
                self._act((x.part_a, x.object), level, now)
                allowed_all.append(allowed)
            now_approach = approach  # the approach speeds of ``rate`` as it now is
            if not self.inhibited:
                # Take off each pair's excess approach along its gradient (what is left of the motion, along or away
                # from the obstacle, stays); projections one after another can undo each other, so any pair still
                # approached faster than allowed then scales the whole command down (approach is linear in it).
                for i, allowed in enumerate(allowed_all):
                    s = now_approach[i]
                    if s > allowed:
                        grad = grads[i]
                        rate = rate + (s - allowed) / float(grad @ grad) * grad
                        now_approach = (-(grads @ rate)).tolist()
                factor = 1.0
                for s, allowed in zip(now_approach, allowed_all, strict=True):
                    if s > allowed + STOPPED_RATE:
                        factor = min(factor, max(allowed, 0.0) / s)
                if factor < 1.0:
                    rate = rate * factor
                    now_approach = (-(grads @ rate)).tolist()
            for s0, s, allowed in zip(approach, now_approach, allowed_all, strict=True):
                if s0 > STOPPED_RATE:
                    lowest = min(lowest, max(min(s, allowed), 0.0) / s0)
        self.scale[group] = lowest
        self._governed.add(group)
        if stopped:
            self.stopped_since.setdefault(group, now)
        else:
            self.stopped_since.pop(group, None)
        return rate

    def _act(self, key: tuple[str, str], level: str, now: float) -> None:
        """Records that a rule slowed (caution) or stopped (warning) an arm toward ``key`` (part, object) now."""
        last = self._acted.get(key)
        if last is None or last[1] < now or level == "warning":
            self._acted[key] = (level, now)
            self._last_acted = now

    def _dofs_of(self, idx: np.ndarray) -> tuple[bytes, np.ndarray]:
        key = idx.tobytes()
        dofs = self._dof_cache.get(key)
        if dofs is None:
            dofs = self._dof_cache[key] = self.world.dof_adr[idx]
        return key, dofs

    def _constraints(self, group: str, reach: float, idx: np.ndarray
                     ) -> tuple[list[tuple[Approach, Rule]], np.ndarray | None, np.ndarray | None]:
        """The near pairs a rule of ``group`` covers, with the rule, skipping pairs the joints ``idx`` do not move;
        the gradient of each one's distance in those joints' rates (m per rad, one row a pair); and how fast each
        closes now (m/s). What the pairs and gradients are changes only with the monitor's answers, so they are kept
        until it answers again; how fast each closes is the joints' speeds of now."""
        key, dofs = self._dofs_of(idx)
        approaches = self.monitor.approaches
        cached = self._constraint_cache.get(group)
        if cached is not None and cached[0] is approaches and cached[1] == key:
            _, _, pairs, grads, grads_all = cached
        else:
            pairs, grads, grads_all = self._find_constraints(group, reach, key, dofs)
            self._constraint_cache[group] = (approaches, key, pairs, grads, grads_all)
        if not pairs:
            return pairs, None, None
        # How fast each pair closes now, the flexible booms' ringing included (the stopping margin must cover it: the
        # servos hold the joints, not the booms).
        closing = np.maximum(-(grads_all @ self._qvel), 0.0)
        return pairs, grads, closing

    def _find_constraints(self, group: str, reach: float, key: bytes, dofs: np.ndarray
                          ) -> tuple[list[tuple[Approach, Rule]], np.ndarray, np.ndarray]:
        """:meth:`_constraints`' pairs, their gradients in the joints at ``dofs`` and over every DOF. What a pair
        contributes is kept with the monitor's answer for it (most answers outlive a period), per group and joints."""
        m, d = self.world.model, self.world.data
        picks = self._picks.setdefault((group, key), {})
        fresh: dict[int, tuple[Approach, Rule | None, np.ndarray | None, np.ndarray | None]] = {}
        pairs: list[tuple[Approach, Rule]] = []
        rows_all: list[np.ndarray] = []
        rows: list[np.ndarray] = []
        for x in self.monitor.approaches:
            if x.distance_m >= reach:
                break  # closest first
            pick = picks.get(id(x))
            if pick is None or pick[0] is not x:
                pick = fresh[id(x)] = self._pick(group, x, dofs, m, d)
            if pick[1] is not None:
                pairs.append((x, pick[1]))
                rows_all.append(pick[2])
                rows.append(pick[3])
        if fresh:
            # Keyed by the answer object (kept alive with it, so its id is not reused): the monitor replaces the
            # object when it measures the pair again.
            live = {id(x) for x in self.monitor.approaches}
            self._picks[group, key] = {k: v for k, v in picks.items() if k in live}
            self._picks[group, key].update(fresh)
        if not rows:
            return [], np.zeros((0, len(dofs))), np.zeros((0, self._nv))
        return pairs, np.array(rows), np.array(rows_all)

    def _pick(self, group: str, x: Approach, dofs: np.ndarray, m: mujoco.MjModel, d: mujoco.MjData
              ) -> tuple[Approach, Rule | None, np.ndarray | None, np.ndarray | None]:
        """What the answer ``x`` gives ``group``'s joints at ``dofs``: (x, rule, gradient over every DOF, over those
        joints), or (x, None, None, None) for a pair no rule of the group covers within its caution distance, one
        without a normal, or one those joints do not move."""
        none = (x, None, None, None)
        rules = self._group_pair_rules.setdefault(group, {})
        pair = (x.part_a, x.part_b)
        rule = rules.get(pair, False)
        if rule is False:  # first time: the group's rule for it, if the group moves either part
            moved = MOVED_BY.get(group, frozenset(PARTS))
            rule = rules[pair] = (self.rule(group, *pair) if x.part_a in moved or x.part_b in moved else None)
        if rule is None or x.distance_m >= rule.caution_m:
            return none
        cached = self._gradients.get(id(x))
        if cached is not None and cached[0] is x:
            grad_all = cached[1]  # another group's pick of the same answer
        else:
            grad_all = self._gradient(x, m, d)
            if grad_all is None:
                return none
            if len(self._gradients) > 4 * len(self.monitor.approaches) + 16:
                live = {id(a) for a in self.monitor.approaches}
                self._gradients = {k: v for k, v in self._gradients.items() if k in live}
            self._gradients[id(x)] = (x, grad_all)
        grad = grad_all[dofs]
        if float(grad @ grad) < 1e-12:
            return none  # these joints do not move the pair
        return x, rule, grad_all, grad

    def _gradient(self, x: Approach, m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray | None:
        """The gradient of the pair's distance over every DOF (the booms' flex included): the unit normal between
        the closest points times the difference of their point Jacobians; None where there is no normal."""
        a, b = x.point_a_world, x.point_b_world
        nx, ny, nz = a[0] - b[0], a[1] - b[1], a[2] - b[2]  # on floats: a handful of numpy calls fewer a pair
        length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if length < 1e-9:  # touching: the normal from the geoms' centres
            (ax, ay, az), (bx, by, bz) = d.geom_xpos[x.geom_a].tolist(), d.geom_xpos[x.geom_b].tolist()
            nx, ny, nz = ax - bx, ay - by, az - bz
            length = math.sqrt(nx * nx + ny * ny + nz * nz)
        if length < 1e-12:
            return None
        if x.distance_m < 0.0:
            length = -length  # interpenetrating: the closest points are crossed over
        n = np.array((nx / length, ny / length, nz / length))
        body = self._geom_body
        mujoco.mj_jac(m, d, self._jac_a, None, np.array(a), body[x.geom_a])
        if x.part_b in PARTS:
            mujoco.mj_jac(m, d, self._jac_b, None, np.array(b), body[x.geom_b])
            return n @ np.subtract(self._jac_a, self._jac_b, out=self._jac_b)
        return n @ self._jac_a

    # --- reporting -------------------------------------------------------------------------------------------

    def verdict(self, x: Approach, now: float) -> tuple[str, Rule | None]:
        """The level of a pair (``clear``, ``caution``, ``warning``) and the rule that sets it, over every governed
        group: ``warning`` inside a (non-creep) stop distance or where a rule stopped an arm toward it lately,
        ``caution`` inside a caution distance, else ``clear``."""
        acted = self._acted.get((x.part_a, x.object))
        return self._verdict(x, acted is not None and now - acted[1] <= WARNING_HOLD_S and acted[0] == "warning")

    def _verdict(self, x: Approach, stopped: bool) -> tuple[str, Rule | None]:
        """:meth:`verdict`, told whether a rule stopped an arm toward the pair lately (then every rule says
        ``warning`` and the first is chosen); otherwise it depends on the answer alone, so it is kept with it."""
        key = (x.part_a, x.part_b)
        rules = self._pair_rules.get(key)
        if rules is None:
            # The distinct rules of every governed group for this pair (the two FTS arms share theirs).
            found = [r for g in self.rules if (r := self.rule(g, *key)) is not None]
            rules = self._pair_rules[key] = list({id(r): r for r in found}.values())
        if stopped:
            return ("warning", rules[0]) if rules else ("clear", None)
        kept = self._verdicts.get(id(x))
        if kept is not None and kept[0] is x:
            return kept[1], kept[2]
        level, chosen = "clear", None
        for rule in rules:
            this = "clear"
            if x.distance_m < rule.caution_m:
                this = "caution"
            if rule.creep_m_s is None and x.distance_m < rule.stop_m:
                this = "warning"
            if chosen is None or _ORDER[this] > _ORDER[level]:
                level, chosen = this, rule
        with self._verdicts_lock:  # reports are finished on the publisher thread, verdicts asked on the loop's
            if len(self._verdicts) > 4 * len(self.monitor.approaches) + 16:
                # Keyed by the answer object (kept alive with it, so its id is not reused): the monitor's current
                # answers' only, now and then.
                live = {id(a) for a in self.monitor.approaches}
                self._verdicts = {k: v for k, v in self._verdicts.items() if k in live}
            self._verdicts[id(x)] = (x, level, chosen)
        return level, chosen

    def report(self, now: float, reported: int) -> tuple[list[Caution], dict[str, object]]:
        """:meth:`cautions` and :meth:`state` together (:meth:`report_later`, finished here)."""
        return self.report_later(now, reported).finish()

    def report_later(self, now: float, reported: int) -> PendingReport:
        """:meth:`report` as of now, to be finished on any thread (the state publisher's: the loop thread only takes
        what it reads), remade only when the distances, the rules' last actions or the inhibit switch changed, or
        a tenth of a second passed (a verdict's hold expiring)."""
        # A verdict's hold expiring changes the report with time alone; with nothing acted on lately, nothing does.
        expiring = int(now * 10.0) if now - self._last_acted <= WARNING_HOLD_S + 0.1 else None
        key = (self.monitor.updates, self._last_acted, self.inhibited, tuple(self.scale.values()), expiring, reported)
        if key != self._report_key or self._pending is None:
            # The monitor replaces its answers (and their list and minima) rather than changing them: references
            # are a snapshot; the rules' own records are copied.
            self._pending = PendingReport(self, (self.monitor.approaches, self.monitor.min_by_arm, dict(self._acted),
                                                 dict(self.scale), self.inhibited, now, reported))
            self._report_key = key
        return self._pending

    def cautions(self, now: float) -> list[Caution]:
        """PROXIMITY (caution): a rule slowed an arm toward something in the last half second; CLEARANCE (warning):
        an arm is inside a stop distance, or a rule stopped it toward something; CLEARANCE INHIBIT while the switch
        is on. Each names the parts (CA-05: which objects are involved)."""
        return self._cautions(self.monitor.approaches, self._acted, self.inhibited, now)

    def _cautions(self, approaches: list[Approach], acted_at: Mapping[tuple[str, str], tuple[str, float]],
                  inhibited: bool, now: float) -> list[Caution]:
        out: list[Caution] = []
        seen: set[str] = set()
        for x in approaches:
            if x.distance_m >= self._widest:
                break  # closest first: no rule reaches further
            acted = acted_at.get((x.part_a, x.object))
            recent = acted is not None and now - acted[1] <= WARNING_HOLD_S
            if not recent and x.distance_m >= self._deepest_stop:
                continue  # neither inside a stop distance nor approached lately: nothing to annunciate
            level, rule = self._verdict(x, recent and acted is not None and acted[0] == "warning")
            if rule is None or level == "clear":
                continue
            if level == "caution" and not recent:
                continue  # near, not approached: no nuisance caution (CA-06)
            key = (level, x.part_a, x.object)
            caution = self._caution_cache.get(key)
            if caution is None:  # one per pair and level, reused: they are immutable, and built at the state rate
                kind = "clearance" if level == "warning" else "proximity"
                text = f"{'CLEARANCE' if level == 'warning' else 'PROXIMITY'} {_label(x.part_a)} - {_label(x.object)}"
                caution = self._caution_cache[key] = Caution(f"{kind}/{x.part_a}/{x.object}", level, text)
            if caution.id in seen:
                continue
            seen.add(caution.id)
            out.append(caution)
        if inhibited:
            out.append(Caution("clearance_inhibit", "caution", "CLEARANCE INHIBIT"))
        return out

    def state(self, now: float, reported: int) -> dict[str, object]:
        """``fts/state`` ``clearance``: the monitor's closest pairs with each one's level and rule, the minimum per
        arm, the scale per governed arm, and the inhibit switch."""
        return self._state(self.monitor.approaches, self.monitor.min_by_arm, self._acted, self.scale, self.inhibited,
                           now, reported)

    def _state(self, approaches: list[Approach], min_by_arm: Mapping[str, float],
               acted_at: Mapping[tuple[str, str], tuple[str, float]], scale: Mapping[str, float], inhibited: bool,
               now: float, reported: int) -> dict[str, object]:
        pairs = []
        for x in approaches[:reported]:
            acted = acted_at.get((x.part_a, x.object))
            level, rule = self._verdict(x, acted is not None and now - acted[1] <= WARNING_HOLD_S
                                        and acted[0] == "warning")
            pairs.append({"a": x.part_a, "b": x.part_b, "object": x.object, "distance_m": x.distance_m,
                          "point_a": x.point_a_world, "point_b": x.point_b_world, "level": level,
                          "rule": rule.name if rule else None, "caution_m": rule.caution_m if rule else None,
                          "stop_m": rule.stop_m if rule else None})
        return {"range_m": self.monitor.range_m, "pairs": pairs, "min_m": dict(min_by_arm), "scale": dict(scale),
                "inhibit": inhibited}

    def _finish(self, approaches: list[Approach], min_by_arm: Mapping[str, float],
                acted: Mapping[tuple[str, str], tuple[str, float]], scale: Mapping[str, float], inhibited: bool,
                now: float, reported: int) -> tuple[list[Caution], dict[str, object]]:
        return (self._cautions(approaches, acted, inhibited, now),
                self._state(approaches, min_by_arm, acted, scale, inhibited, now, reported))

    def end_period(self, groups: Iterable[str]) -> None:
        """The primitive period of ``groups`` is over: those no rule judged this period (holding, stopping, not
        commanded) are free again."""
        for g in groups:
            if g in self.scale and g not in self._governed:
                self.scale[g] = 1.0
                self.stopped_since.pop(g, None)
        self._governed.clear()


class PendingReport:
    """One state capture's clearance report (:meth:`ClearanceGovernor.report_later`): what it reads, taken on the
    loop thread; :meth:`finish` makes the cautions and the ``fts/state`` ``clearance`` block from it, once, on any
    thread."""

    __slots__ = ("_args", "_governor", "_result")

    def __init__(self, governor: ClearanceGovernor, args: tuple) -> None:
        self._governor = governor
        self._args = args
        self._result: tuple[list[Caution], dict[str, object]] | None = None

    def finish(self) -> tuple[list[Caution], dict[str, object]]:
        """The cautions (a new list) and the state block."""
        result = self._result
        if result is None:  # two threads finishing it at once make the same report twice, harmlessly
            result = self._result = self._governor._finish(*self._args)
        return list(result[0]), result[1]


def _label(name: str) -> str:
    return name.upper().replace("_", " ")
