"""Force and torque: the wrist and end-effector sensors, load limiting, compliance and the force to reflect.

- **Sensors** (seed JL-02: 6-axis F/T sensors at the wrists; DM-01: the DEE began as an F/T sensor for the RMS).
  MuJoCo ``force`` and ``torque`` sensors at a site between the wrist and the hand (``fts_left_ft``,
  ``fts_right_ft``) and between the RMS snare and its payload (``rms_ft``) read what the hand, its fingers and
  what they grasp (or the payload) pass into the arm: contact, the grasp weld, inertia. :class:`ForceSensing`
  turns each into the *tool frame* (the ``frame`` site's axes, torque about its origin) as the force and torque
  the environment exerts on the tool, adds the sensor's power-up offset (``offset``, a strain-gauge bridge's zero
  error; assumption), low-pass filters it (first order, ``filter_hz``; sampled at the end of every stretch of
  physics steps the loop runs, at least at the 100 Hz tick) and takes off the bias a ``tare`` set. A real sensor
  needs the tare for its offset; here it also zeroes a preload (an ORU held pressed on its seat).
- **Load limiting** (DM-02: limit loads on the arm): :class:`ForceLimiter`. A sensor past its limit (force or
  torque) trips it: the arm it is on stops pushing (every commanded motion along the push is taken off, in the
  tool twist for the resolved modes and in the joint rates for the others), backs off along the wrench while the
  load stays above ``hold_fraction`` of the limit, then holds; it lets go once the load has fallen under
  ``release_fraction`` of the limit and the command no longer pushes. FORCE LIMIT (caution) names the sensor;
  past the overload level FORCE OVERLOAD is a warning. Direct and backup drive bypass the computer: there it
  only annunciates.
- **Compliance** (MC-03: guarded and compliant moves; KC-01's active stiffness): :class:`Compliance`, an
  admittance per FTS tool: the commanded pose yields to the sensed wrench as a spring and damper per tool axis,
  ``D x' + K x = W``, so at rest the tool stands off its commanded pose by ``W / K``. On while the arm's COMPLY
  switch is (the hand controllers fly it compliantly) or a tool move asks for it (an insertion).
- **Force reflection** (WH-30, MC-10, DC-02): :func:`reflect`, a device's wrench scaled to it and in its own
  axes; the bridge publishes it (server/bridge/feedback.py).

Numbers: ``control.toml`` ``[force]`` of each robot, sourced or marked assumptions in its README.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from server.sim.exceptions import OutOfRangeError, UnknownNameError
from server.sim.safety import Caution
from server.sim.world import World


def _six(value: Any, what: str) -> tuple[float, ...]:
    v = tuple(float(x) for x in value)
    if len(v) != 6 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{what} must be six finite numbers, got {value!r}")
    return v


@dataclass(frozen=True)
class SensorConfig:
    """One F/T sensor (``[[force.sensors]]``): the arm it is on, its MuJoCo site (``<name>_force`` and
    ``<name>_torque`` sensors there), the site whose frame it reports in, its limits, range and power-up offset."""

    name: str
    arm: str
    site: str
    frame: str
    force_limit_n: float
    torque_limit_nm: float
    force_overload_n: float
    torque_overload_nm: float
    force_range_n: float
    torque_range_nm: float
    offset: tuple[float, ...] = (0.0,) * 6
    source: str = ""

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SensorConfig:
        c = cls(name=str(d["name"]), arm=str(d["arm"]), site=str(d["site"]), frame=str(d["frame"]),
                force_limit_n=float(d["force_limit_n"]), torque_limit_nm=float(d["torque_limit_nm"]),
                force_overload_n=float(d["force_overload_n"]), torque_overload_nm=float(d["torque_overload_nm"]),
                force_range_n=float(d["force_range_n"]), torque_range_nm=float(d["torque_range_nm"]),
                offset=_six(d.get("offset", (0.0,) * 6), f"sensor {d.get('name')!r} offset"),
                source=str(d.get("source", "")))
        if not 0 < c.force_limit_n < c.force_overload_n <= c.force_range_n:
            raise ValueError(f"sensor {c.name!r}: need 0 < force_limit_n < force_overload_n <= force_range_n")
        if not 0 < c.torque_limit_nm < c.torque_overload_nm <= c.torque_range_nm:
            raise ValueError(f"sensor {c.name!r}: need 0 < torque_limit_nm < torque_overload_nm <= torque_range_nm")
        return c


@dataclass(frozen=True)
class FeedbackDevice:
    """How one force-reflecting device renders a wrench (``[force.feedback.<device>]``): device newtons per
    sensed newton and its largest force, likewise for torque, and the axes it renders in (``body``: the FTS body
    frame, as a mini-master maps onto its arm; ``hc``: the hand controllers' frame, the axes of their deflections)."""

    device: str
    force_scale: float
    torque_scale: float
    max_force_n: float
    max_torque_nm: float
    axes: str

    @classmethod
    def from_dict(cls, device: str, d: dict[str, Any]) -> FeedbackDevice:
        f = cls(device, float(d["force_scale"]), float(d["torque_scale"]), float(d["max_force_n"]),
                float(d["max_torque_nm"]), str(d["axes"]))
        if f.axes not in ("body", "hc"):
            raise ValueError(f"feedback device {device!r}: axes must be body or hc, not {f.axes!r}")
        return f


@dataclass(frozen=True)
class ForceConfig:
    """``[force]`` of every robot, merged (the FTS has the wrists, compliance and feedback; the RMS its sensor)."""

    sensors: tuple[SensorConfig, ...]
    filter_hz: float = 10.0
    back_off_m_s_per_n: float = 0.001
    back_off_max_m_s: float = 0.02
    back_off_rad_s_per_nm: float = 0.01
    back_off_max_rad_s: float = 0.05
    hold_fraction: float = 0.8
    release_fraction: float = 0.5
    stiffness: tuple[float, ...] = (300.0, 300.0, 1000.0, 30.0, 30.0, 30.0)
    damping: tuple[float, ...] = (300.0, 300.0, 600.0, 15.0, 15.0, 15.0)
    max_offset: tuple[float, float] = (0.1, 0.3)
    feedback: tuple[FeedbackDevice, ...] = ()

    @classmethod
    def from_world(cls, world: World) -> ForceConfig:
        sensors: list[SensorConfig] = []
        merged: dict[str, Any] = {}
        feedback: list[FeedbackDevice] = []
        for rc in world.controls.values():
            section = rc.extra.get("force")
            if not section:
                continue
            sensors += [SensorConfig.from_dict(s) for s in section.get("sensors", ())]
            for k, v in section.items():
                if k == "comply":
                    merged["stiffness"] = _six(v["stiffness"], "[force.comply] stiffness")
                    merged["damping"] = _six(v["damping"], "[force.comply] damping")
                    merged["max_offset"] = (float(v["max_offset_m"]), float(v["max_offset_rad"]))
                elif k == "feedback":
                    feedback += [FeedbackDevice.from_dict(dev, d) for dev, d in v.items()]
                elif k != "sensors":
                    merged[k] = float(v)
        config = cls(sensors=tuple(sensors), feedback=tuple(feedback), **merged)
        check_gains(config.stiffness, config.damping)
        return config


def check_gains(stiffness: Iterable[float], damping: Iterable[float]) -> None:
    """Raises OutOfRangeError unless every stiffness and damping is finite and positive."""
    for what, given in (("stiffness", stiffness), ("damping", damping)):
        values = tuple(given)
        if len(values) != 6 or not all(math.isfinite(v) and v > 0 for v in values):
            raise OutOfRangeError(f"compliance {what} must be six finite numbers > 0 (tool frame x, y, z, "
                                  f"then about x, y, z), got {values!r}")


_SKEW = np.zeros((3, 9))
"""``a @ _SKEW`` is the 3 x 3 cross-product matrix of ``a``, flattened (row-major)."""
for _i, _j, _k, _sign in ((0, 1, 2, -1.0), (0, 2, 1, 1.0), (1, 0, 2, 1.0), (1, 2, 0, -1.0), (2, 0, 1, -1.0),
                          (2, 1, 0, 1.0)):
    _SKEW[_k, 3 * _i + _j] = _sign  # entry (i, j) of [a]x is sign * a[k]


class ForceSensing:
    """The F/T sensors: sampled after physics steps, inertia taken off, filtered, tared, in their tool frames.

    A MuJoCo force/torque sensor reads what a real wrist sensor does: contact plus the inertia of everything beyond
    it (the hand and its load; the whole FTS at the RMS's snare, measured at up to 250 N and 160 N m while the loaded
    RMS starts and stops). A limiter or a compliance acting on that would react to the arm's own motion (and an
    admittance driven by its own inertia oscillates), so, as a flight F/T processor with a payload model does, the
    inertia is taken off before anything else: what is left is the wrench the environment exerts on the bodies
    beyond the sensor (contact, the grasp weld of what they hold, an applied push), which the model knows exactly
    (MuJoCo's ``cfrc_ext`` summed over those bodies). :meth:`raw` is the MuJoCo sensors' own reading, in the same
    frame and sign, for comparison: the two agree at rest."""

    def __init__(self, world: World, config: ForceConfig) -> None:
        m, d = world.model, world.data
        self.world = world
        self.config = config
        self.sensors = {s.name: s for s in config.sensors}
        self.names = tuple(self.sensors)
        n = len(self.names)
        adr = []
        select = np.zeros((n, m.nbody))
        roots = []
        for k, s in enumerate(config.sensors):
            for kind in ("force", "torque"):
                sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{s.site}_{kind}")
                if sid < 0:
                    raise UnknownNameError(f"force sensor {s.name!r}: no MuJoCo sensor {s.site}_{kind}")
                adr.extend(range(int(m.sensor_adr[sid]), int(m.sensor_adr[sid]) + 3))
            child = int(m.site_bodyid[m.site(s.site).id])
            for b in range(m.nbody):
                a = b
                while a > 0 and a != child:
                    a = int(m.body_parentid[a])
                select[k, b] = 1.0 if a == child else 0.0
            roots.append(int(m.body_rootid[child]))
        self._adr = np.array(adr, dtype=np.intp)
        self._select = select
        self._roots = np.array(roots, dtype=np.intp)
        # What can load a sensor: a contact (any, counted by MuJoCo), an applied push, or a weld or connect
        # equality on a body beyond it (a grasp). With none of them the reading is zero, known without numpy:
        # most periods of most runs, and numpy's calls cost most right after mj_step.
        beyond = {b for k in range(n) for b in range(m.nbody) if select[k, b]}
        self._eq_beyond = [i for i in range(m.neq)
                           if int(m.eq_type[i]) in (int(mujoco.mjtEq.mjEQ_WELD), int(mujoco.mjtEq.mjEQ_CONNECT))
                           and (int(m.eq_obj1id[i]) in beyond or int(m.eq_obj2id[i]) in beyond)]
        self._data = d
        self._eq_active = d.eq_active  # views kept: MjData's properties build a new array per read
        self._xfrc = d.xfrc_applied
        self._zero = True  # the filtered reading is exactly zero
        self.frame_site = {s.name: m.site(s.frame).id for s in config.sensors}
        self._tools = np.array([self.frame_site[s.name] for s in config.sensors], dtype=np.intp)
        # The sensor site and the tool frame are on one rigid body chain (the hand; the snare's attach body),
        # so the sensor's pose in the tool frame is a constant: found once.
        mujoco.mj_kinematics(m, d)
        self._r_ts = np.empty((n, 3, 3))
        self._p_st = np.empty((n, 3))
        for k, s in enumerate(config.sensors):
            site, tool = m.site(s.site).id, self.frame_site[s.name]
            r_tool = d.site_xmat[tool].reshape(3, 3)
            self._r_ts[k] = r_tool.T @ d.site_xmat[site].reshape(3, 3)
            self._p_st[k] = r_tool.T @ (d.site_xpos[site] - d.site_xpos[tool])  # sensor origin, tool frame
        self._offset = np.array([s.offset for s in config.sensors]).reshape(-1, 6)
        self._filtered: np.ndarray | None = None  # (n, 6) tool frame, inertia off, low-passed
        self._last_t = -math.inf
        self.bias = np.zeros((n, 6))

    def _external(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 6): force then torque (about the tool origin) the environment exerts beyond each sensor, tool frame.

        Every primitive period and more, so in a few batched products (np.cross and einsum cost several times
        their arithmetic on arrays this small)."""
        ext = self._select @ data.cfrc_ext  # com-based: torque about the tree's centre of mass, then force
        f_world = ext[:, 3:]
        lever = data.subtree_com[self._roots] - data.site_xpos[self._tools]
        skew = (lever @ _SKEW).reshape(-1, 3, 3)  # lever x f == skew @ f
        t_world = ext[:, :3] + np.matmul(skew, f_world[:, :, None])[:, :, 0]
        both = np.concatenate([f_world, t_world], axis=1).reshape(-1, 2, 3)
        r = data.site_xmat[self._tools].reshape(-1, 3, 3)
        return np.matmul(both, r).reshape(-1, 6)  # rows times R: R^T applied to each, world to tool axes

    def raw(self) -> np.ndarray:
        """(n, 6): the MuJoCo force and torque sensors now, unfiltered, inertia included, in the tool frames with
        the sign of :meth:`wrenches` (MuJoCo's sensor reads what the hand passes to the wrist: minus that)."""
        raw = self.world.data.sensordata[self._adr].reshape(-1, 6)
        f = -np.einsum("kij,kj->ki", self._r_ts, raw[:, :3])
        t = -np.einsum("kij,kj->ki", self._r_ts, raw[:, 3:]) + np.cross(self._p_st, f)  # tests and tools only
        return np.concatenate([f, t], axis=1)

    def _loaded(self, data: mujoco.MjData) -> bool:
        """Whether anything can load a sensor now (see ``__init__``); False means the reading is zero."""
        if data.ncon:
            return True
        eq = self._eq_active
        if any(eq[i] for i in self._eq_beyond):
            return True
        return bool(np.count_nonzero(self._xfrc)) if data is self._data else True  # count_nonzero: cheaper than any()

    def sample(self, data: mujoco.MjData) -> None:
        """Feeds the reading now to the filter (the sim time since the last sample sets its gain)."""
        now = data.time
        loaded = self._loaded(data)
        if self._filtered is None or now < self._last_t:
            self._filtered = self._external(data) if loaded else np.zeros((len(self.names), 6))
            self._zero = not loaded
        else:
            dt = now - self._last_t
            if dt <= 0.0:
                return
            if not loaded and self._zero:
                self._last_t = now
                return  # at rest at zero, and nothing new: the filter would change nothing
            x = self._external(data) if loaded else None
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.config.filter_hz * dt)
            if x is None:
                self._filtered *= 1.0 - alpha
                if float(np.max(np.abs(self._filtered))) < 1e-6:
                    self._filtered[:] = 0.0  # decayed below a micronewton: zero, so the rest above holds again
                    self._zero = True
            else:
                self._filtered += alpha * (x - self._filtered)
                self._zero = False
        self._last_t = now

    def _untared(self) -> np.ndarray:
        """(n, 6): force then torque on each tool, tool frame, filtered, offset included, bias not taken off."""
        if self._filtered is None:
            return self._offset.copy()
        return self._filtered + self._offset

    def wrenches(self) -> np.ndarray:
        """(n, 6) in :attr:`names` order: force (N) then torque (N m) on each tool, tool frame, filtered, tared."""
        return self._untared() - self.bias

    def wrench(self, name: str) -> np.ndarray:
        return self.wrenches()[self.names.index(name)]

    def wrench_world(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """A sensor's force and torque (about its tool frame's origin) in world axes."""
        w = self.wrench(name)
        r = self.world.data.site_xmat[self.frame_site[name]].reshape(3, 3)
        return r @ w[:3], r @ w[3:]

    def tare(self, name: str | None = None) -> dict[str, tuple[float, ...]]:
        """Makes the reading now each sensor's bias (``name``, or all); returns the biases set.

        Raises:
            UnknownNameError: For a sensor that does not exist.
        """
        if name is not None and name not in self.sensors:
            raise UnknownNameError(f"unknown force sensor {name!r}; sensors: {', '.join(self.names)}")
        raw = self._untared()
        out = {}
        for k, n in enumerate(self.names):
            if name is None or n == name:
                self.bias[k] = raw[k]
                out[n] = tuple(float(x) for x in raw[k])
        return out


@dataclass
class _Limit:
    level: str = "clear"
    limiting: bool = False
    pushing: bool = False  # the command pushed along the trip's direction this period
    push_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # unit, world: the way the arm pushed
    push_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))
    excess_force_n: float = 0.0  # above the hold level: how hard to back off
    excess_torque_nm: float = 0.0


class ForceLimiter:
    """Load limiting per sensor (module docstring): which arm is held back, the push taken off its commands, the
    back-off, FORCE LIMIT and FORCE OVERLOAD."""

    def __init__(self, world: World, sensing: ForceSensing) -> None:
        self.world = world
        self.sensing = sensing
        self.config = sensing.config
        self.by_arm = {s.arm: s.name for s in sensing.config.sensors}
        self.state = {n: _Limit() for n in sensing.names}
        m = world.model
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))

    def update(self, arms: Iterable[str]) -> None:
        """Judges the sensors of ``arms`` (those whose primitive period starts): trip, hold, release. Every
        period: the norms on Python floats (a rotation keeps them, so the tool frame's do), the world directions
        only once a sensor is past a limit."""
        wrenches = None
        config = self.config
        for arm in arms:
            name = self.by_arm.get(arm)
            if name is None:
                continue
            if wrenches is None:
                wrenches = self.sensing.wrenches().tolist()
            s, st = self.sensing.sensors[name], self.state[name]
            fx, fy, fz, tx, ty, tz = wrenches[self.sensing.names.index(name)]
            fn, tn = math.sqrt(fx * fx + fy * fy + fz * fz), math.sqrt(tx * tx + ty * ty + tz * tz)
            over = fn > s.force_limit_n or tn > s.torque_limit_nm
            if not over and not st.limiting:
                st.level = "clear"
                st.pushing = False
                continue
            st.level = "overload" if fn > s.force_overload_n or tn > s.torque_overload_nm else "limit"
            if over:
                f_world, t_world = self.sensing.wrench_world(name)
                # The arm pushes against what pushes back: along minus the force on the tool.
                st.push_force = -f_world / fn if fn > s.force_limit_n * 0.5 else np.zeros(3)
                st.push_torque = -t_world / tn if tn > s.torque_limit_nm * 0.5 else np.zeros(3)
                st.limiting = True
            elif not st.pushing and fn < config.release_fraction * s.force_limit_n \
                    and tn < config.release_fraction * s.torque_limit_nm:
                st.limiting = False
                st.level = "clear"
            st.excess_force_n = max(0.0, fn - config.hold_fraction * s.force_limit_n) if st.limiting else 0.0
            st.excess_torque_nm = max(0.0, tn - config.hold_fraction * s.torque_limit_nm) if st.limiting else 0.0
            st.pushing = False

    def limiting(self, arm: str) -> bool:
        name = self.by_arm.get(arm)
        return name is not None and self.state[name].limiting

    def pushed(self, arm: str) -> bool:
        """Whether ``arm``'s command this period pushed along a limited load (and lost that part)."""
        name = self.by_arm.get(arm)
        return name is not None and self.state[name].limiting and self.state[name].pushing

    def _back_off(self, st: _Limit) -> tuple[float, float]:
        c = self.config
        return (min(c.back_off_m_s_per_n * st.excess_force_n, c.back_off_max_m_s),
                min(c.back_off_rad_s_per_nm * st.excess_torque_nm, c.back_off_max_rad_s))

    def twist(self, arm: str, twist_world: np.ndarray) -> np.ndarray:
        """A resolved arm's commanded twist (world axes, linear then angular) with the push taken off and the
        back-off added; the same array while the arm is not limited."""
        name = self.by_arm.get(arm)
        if name is None or not self.state[name].limiting:
            return twist_world
        st = self.state[name]
        v, w = twist_world[:3].copy(), twist_world[3:].copy()
        for part, u in ((v, st.push_force), (w, st.push_torque)):
            c = float(part @ u)
            if c > 0.0:
                st.pushing = True
                part[:] = part - c * u  # in place: v and w themselves
        back_v, back_w = self._back_off(st)
        v -= back_v * st.push_force
        w -= back_w * st.push_torque
        return np.concatenate([v, w])

    def _jacobian(self, arm: str, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m, d = self.world.model, self.world.data
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.sensing.frame_site[self.by_arm[arm]])
        dofs = self.world.dof_adr[idx]
        return self._jacp[:, dofs], self._jacr[:, dofs]

    def govern(self, group: str, idx: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Joint rates of ``group`` with the push along the trip's wrench taken off (the same array while the arm
        is not limited)."""
        name = self.by_arm.get(group)
        if name is None or not self.state[name].limiting:
            return rate
        st = self.state[name]
        jp, jr = self._jacobian(group, idx)
        out = np.array(rate, dtype=float)
        for jac, u in ((jp, st.push_force), (jr, st.push_torque)):
            if not u.any():
                continue
            a = u @ jac
            aa = float(a @ a)
            c = float(a @ out)
            if c > 0.0 and aa > 1e-12:
                st.pushing = True
                out -= (c / aa) * a
        return out

    def back_off_rates(self, group: str, idx: np.ndarray) -> np.ndarray | None:
        """Joint rates that back a limited arm's tool off along the wrench (None: nothing to back off), for the
        modes that do not resolve a twist (teleop, hold, joint drive)."""
        name = self.by_arm.get(group)
        if name is None or not self.state[name].limiting:
            return None
        st = self.state[name]
        back_v, back_w = self._back_off(st)
        if back_v <= 0.0 and back_w <= 0.0:
            return None
        jp, jr = self._jacobian(group, idx)
        jac = np.vstack([jp, jr])
        twist = np.concatenate([-back_v * st.push_force, -back_w * st.push_torque])
        # Damped least squares: near a singularity a small twist must not ask for large joint rates.
        jjt = jac @ jac.T + 1e-4 * np.eye(6)
        return jac.T @ np.linalg.solve(jjt, twist)

    def cautions(self) -> list[Caution]:
        out = []
        for name, st in self.state.items():
            label = _label(name)
            if st.level == "overload":
                out.append(Caution(f"force_overload/{name}", "warning", f"FORCE OVERLOAD {label}"))
            elif st.level == "limit":
                out.append(Caution(f"force_limit/{name}", "caution", f"FORCE LIMIT {label}"))
        return out


def _label(name: str) -> str:
    return {"fts_left": "L WRIST", "fts_right": "R WRIST", "rms": "RMS EE"}.get(name, name.upper())


@dataclass
class _Comply:
    on: bool = False
    stiffness: np.ndarray = field(default_factory=lambda: np.ones(6))
    damping: np.ndarray = field(default_factory=lambda: np.ones(6))
    goal_gains: tuple[np.ndarray, np.ndarray] | None = None  # a tool move's own, while it flies
    offset: np.ndarray = field(default_factory=lambda: np.zeros(6))  # tool frame: m, then rad


class Compliance:
    """Admittance of each FTS tool (module docstring): the offset the sensed wrench pushes the commanded pose by."""

    def __init__(self, sensing: ForceSensing, arms: Iterable[str]) -> None:
        self.sensing = sensing
        c = sensing.config
        self.arms = {a: _Comply(stiffness=np.array(c.stiffness), damping=np.array(c.damping)) for a in arms}

    def _arm(self, arm: str) -> _Comply:
        s = self.arms.get(arm)
        if s is None:
            raise UnknownNameError(f"compliance is for the FTS tools ({', '.join(self.arms)}), not {arm!r}")
        return s

    def set(self, arm: str, on: bool, stiffness: Iterable[float] | None = None,
            damping: Iterable[float] | None = None) -> None:
        """The COMPLY switch of ``arm``, and new gains if given (validated before anything changes)."""
        k, b = self.goal_gains(arm, stiffness, damping)
        s = self.arms[arm]
        s.on, s.stiffness, s.damping = bool(on), k, b

    def goal_gains(self, arm: str, stiffness: Iterable[float] | None,
                   damping: Iterable[float] | None) -> tuple[np.ndarray, np.ndarray]:
        """Gains given for ``arm`` (a tool move's own, or its switch's new ones), the arm's own for any omitted,
        validated.

        Raises:
            UnknownNameError: For an arm without a compliant tool.
            OutOfRangeError: For gains that are not six finite positive numbers each.
        """
        s = self._arm(arm)
        k = np.array(tuple(stiffness), dtype=float) if stiffness is not None else s.stiffness
        b = np.array(tuple(damping), dtype=float) if damping is not None else s.damping
        check_gains(k.tolist(), b.tolist())
        return k, b

    def active(self, arm: str) -> bool:
        s = self.arms.get(arm)
        return s is not None and (s.on or s.goal_gains is not None)

    def engaged(self, arm: str) -> bool:
        """Whether :meth:`step` has anything to do for ``arm``: compliance acts, or an offset is left to return."""
        s = self.arms.get(arm)
        return s is not None and (s.on or s.goal_gains is not None or bool(s.offset.any()))

    def begin_move(self, arm: str, gains: tuple[np.ndarray, np.ndarray] | None) -> None:
        """A tool move starts, compliant with ``gains`` (from :meth:`goal_gains`) or not (None)."""
        if arm in self.arms:
            self.arms[arm].goal_gains = gains

    def end_move(self, arm: str) -> None:
        """A tool move is over: its own compliance ends; the offset goes too unless the COMPLY switch keeps
        acting (the resolver has taken the pose the tool is at, offset and all, as its commanded one)."""
        s = self.arms.get(arm)
        if s is not None:
            s.goal_gains = None
            if not s.on:
                s.offset[:] = 0.0

    def restart(self, arm: str) -> None:
        """A mode change: no move's compliance and no offset carries over."""
        s = self.arms.get(arm)
        if s is not None:
            s.goal_gains = None
            s.offset[:] = 0.0

    def step(self, arm: str, period: float) -> np.ndarray | None:
        """The admittance's twist for this period (world axes, linear then angular) and the offset it moves the
        commanded pose by; None while compliance is off and nothing is left to return. The offset follows
        ``D x' + K x = W`` exactly over the period (an exponential step: stable for any gains and period)."""
        s = self.arms.get(arm)
        if s is None:
            return None
        active = s.on or s.goal_gains is not None
        if not active and not s.offset.any():
            return None
        k, b = s.goal_gains if s.goal_gains is not None else (s.stiffness, s.damping)
        if active:
            w = self.sensing.wrench(arm)
            target = w / k
        else:
            target = np.zeros(6)  # switched off: the offset returns to the commanded pose
        decay = np.exp(-k * period / b)
        new = target + (s.offset - target) * decay
        max_m, max_rad = self.sensing.config.max_offset
        new[:3] = np.clip(new[:3], -max_m, max_m)
        new[3:] = np.clip(new[3:], -max_rad, max_rad)
        if not active and float(np.max(np.abs(new))) < 1e-6:
            new[:] = 0.0
        rate_tool = (new - s.offset) / period
        s.offset = new
        r = self.sensing.world.data.site_xmat[self.sensing.frame_site[arm]].reshape(3, 3)
        return np.concatenate([r @ rate_tool[:3], r @ rate_tool[3:]])

    def offset_world(self, arm: str) -> tuple[np.ndarray, np.ndarray] | None:
        """The compliance offset of ``arm``'s commanded pose, world axes (m; rotation vector, rad), or None."""
        s = self.arms.get(arm)
        if s is None or not s.offset.any():
            return None
        r = self.sensing.world.data.site_xmat[self.sensing.frame_site[arm]].reshape(3, 3)
        return r @ s.offset[:3], r @ s.offset[3:]

    def state(self, arm: str) -> dict[str, object]:
        s = self.arms[arm]
        k, b = s.goal_gains if s.goal_gains is not None else (s.stiffness, s.damping)
        return {"on": s.on, "active": s.on or s.goal_gains is not None, "stiffness": tuple(k.tolist()),
                "damping": tuple(b.tolist()), "offset": tuple(s.offset.tolist())}


class ForceControl:
    """The sensors, the limiter and the compliance together, as the loop runs them."""

    def __init__(self, world: World, config: ForceConfig | None = None) -> None:
        self.config = config or ForceConfig.from_world(world)
        self.sensing = ForceSensing(world, self.config)
        self.limiter = ForceLimiter(world, self.sensing)
        self.compliance = Compliance(self.sensing, [s.arm for s in self.config.sensors if s.arm != "rms"])
        self.feedback_devices: Mapping[str, FeedbackDevice] = {f.device: f for f in self.config.feedback}
        self._state: dict[str, dict[str, object]] | None = None
        self._state_key: object = None
        self._compliance: dict[str, dict[str, object]] | None = None
        self._compliance_key: object = None

    def guard_force(self, arm: str, reference: np.ndarray | None) -> float:
        """The force (N) an arm's wrist sensor reads beyond ``reference`` (a guarded move's reading as it began)."""
        name = self.limiter.by_arm.get(arm)
        if name is None:
            return 0.0
        w = self.sensing.wrench(name)
        return float(np.linalg.norm(w[:3] - (reference[:3] if reference is not None else 0.0)))

    def wrench_now(self, arm: str) -> np.ndarray | None:
        name = self.limiter.by_arm.get(arm)
        return None if name is None else self.sensing.wrench(name).copy()

    def state(self) -> dict[str, dict[str, object]]:
        """``fts/state`` ``wrench``: per sensor, force and torque (tool frame), level, limiting. Built at the
        telemetry rate on the loop thread, so while nothing loads the sensors and nothing changed the last one is
        handed out again (snapshots only read it)."""
        sensing = self.sensing
        levels = tuple((st.level, st.limiting) for st in self.limiter.state.values())
        key = (levels, sensing.bias.tobytes()) if sensing._zero else None
        if key is not None and key == self._state_key and self._state is not None:
            return self._state
        w = sensing.wrenches().tolist()
        out: dict[str, dict[str, object]] = {}
        for k, name in enumerate(sensing.names):
            st = self.limiter.state[name]
            row = w[k]
            out[name] = {"force": tuple(row[:3]), "torque": tuple(row[3:]), "level": st.level,
                         "limiting": st.limiting}
        self._state, self._state_key = out, key
        return out

    def compliance_state(self) -> dict[str, dict[str, object]]:
        """``fts/state`` ``compliance``; the last one again while no offset is held and no setting changed."""
        arms = self.compliance.arms
        key = None
        if not any(c.offset.any() for c in arms.values()):
            key = tuple((c.on, id(c.stiffness), id(c.damping), id(c.goal_gains)) for c in arms.values())
        if key is not None and key == self._compliance_key and self._compliance is not None:
            return self._compliance
        self._compliance = {arm: self.compliance.state(arm) for arm in arms}
        self._compliance_key = key
        return self._compliance

    def sensor_of(self, arm: str | None) -> str | None:
        return self.limiter.by_arm.get(arm) if arm is not None else None


def reflect(dev: FeedbackDevice, sensor: str | None, wrench_tool: np.ndarray | None, r_tool_world: np.ndarray | None,
            axes_world: np.ndarray | None) -> dict[str, object]:
    """What ``dev`` should render of ``sensor``'s wrench (tool frame; None: zeros): scaled to the device, clipped to
    its largest force and torque, in its axes (``axes_world``: its axes as columns in world coordinates). Pure, so
    the bridge can finish it off the loop thread."""
    if sensor is None or wrench_tool is None or r_tool_world is None or axes_world is None:
        zero = (0.0, 0.0, 0.0)
        return {"sensor": None, "force": zero, "torque": zero, "scale": dev.force_scale,
                "torque_scale": dev.torque_scale, "saturated": False}
    # Both vectors in one product (columns: force, torque), then the scaling on floats: at 100 Hz per device,
    # numpy's per-call cost is most of the work.
    rows = ((axes_world.T @ r_tool_world) @ wrench_tool.reshape(2, 3).T).tolist()
    out = []
    saturated = False
    for col, scale, cap in ((0, dev.force_scale, dev.max_force_n), (1, dev.torque_scale, dev.max_torque_nm)):
        v = [rows[0][col] * scale, rows[1][col] * scale, rows[2][col] * scale]
        n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if n > cap:
            k = cap / n if cap > 0 else 0.0
            v = [x * k for x in v]
            saturated = saturated or cap > 0
        out.append((v[0], v[1], v[2]))
    return {"sensor": sensor, "force": out[0], "torque": out[1], "scale": dev.force_scale,
            "torque_scale": dev.torque_scale, "saturated": saturated}
