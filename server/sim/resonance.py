"""Modal analysis of the flexible RMS: its lightly damped modes at a held configuration, and the first-mode
frequency over a grid of shoulder pitch x elbow pitch (seed SS-05, Fig. 5: shoulder yaw 0, unloaded).

The physics is linearised where it stands: every servo holds its joint (setpoint = position), nothing moves,
and ``mujoco.mjd_transitionFD`` gives the discrete transition matrix ``A`` of one physics step. Its
eigenvalues ``z`` are the modes: ``s = log(z) / dt`` is the continuous pole, ``|s| / 2 pi`` the natural
frequency and ``-Re(s) / |s|`` the damping ratio. Only oscillatory poles count (a complex pair), and of those
only the ones that move the RMS: the share of the mode shape in the RMS's coordinates (its six joints and its
flex hinges) must be at least :data:`RMS_PARTICIPATION`, so that an FTS arm swinging on its own servos, or a
free ORU, is not taken for an arm mode. Contacts are switched off for the analysis (a copy of the model):
the modes are the structure's, not those of a contact the pose happens to make.

Models: ``payload="none"`` is the arm alone on its stand (``robots/spar_srms/scene.xml``: nothing on the end
effector); ``payload="fts"`` is the same stand scene with the FTS (450 kg, ``robots/nasa_fts``) attached at
``rms_ee_attach`` as in the composed scene, its joints at their home keyframe and held. The composed scene
(bay, ORUs) is not used for the table: its bay would touch the arm at some grid points, and the stand gives
the same arm without it. :func:`first_modes` works on any model and state, the composed scene's included.

Pure: numpy and MuJoCo, no bus, no sim loop; the server's World is used only through its model and data.
"""

from __future__ import annotations

import bisect
import copy
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import mujoco
import numpy as np

import robots

RMS_JOINTS: tuple[str, ...] = ("rms_shoulder_yaw", "rms_shoulder_pitch", "rms_elbow_pitch", "rms_wrist_pitch",
                               "rms_wrist_yaw", "rms_wrist_roll")
"""The six RMS joints, base to tip: the order of a ``q_rms`` sequence."""
RMS_PARTICIPATION = 0.5
"""Least share of a mode's strain energy in the RMS's coordinates for it to count as an RMS mode."""
TIP_SITE = "rms_end_effector"
TIP_ACCEL_SENSOR = "rms_tip_accel"
"""The tip accelerometer (site frame, m/s^2) the resonance tool reads; on the end-effector tip."""
FD_EPS = 1e-6
MIN_RAD_S = 2.0 * math.pi * 1e-3
"""Poles slower than 1 mHz are the finite differences' rounding of a pair of free (zero-frequency) modes."""
BRAKE_ARMATURE = 1e8
"""kg m^2 on a braked joint in :func:`modes`: a braked joint then moves ~1e-4 of the boom modes' rotation."""
Payload = Literal["none", "fts"]


class Mode(NamedTuple):
    """One lightly damped mode: natural frequency (Hz) and damping ratio."""

    freq_hz: float
    zeta: float


def _flex_joint_ids(model: mujoco.MjModel) -> list[int]:
    actuated = {int(model.actuator_trnid[a, 0]) for a in range(model.nu)
                if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
    return [j for j in range(model.njnt) if model.joint(j).name.startswith("rms_") and j not in actuated]


def flex_dofs(model: mujoco.MjModel) -> np.ndarray:
    """DOF addresses of the RMS's passive flex joints (every ``rms_`` joint without an actuator)."""
    return np.array([int(model.jnt_dofadr[j]) for j in _flex_joint_ids(model)], dtype=int)


def rms_dofs(model: mujoco.MjModel) -> np.ndarray:
    """DOF addresses of every RMS joint, actuated and flex, in DOF order."""
    return np.array([int(model.jnt_dofadr[j]) for j in range(model.njnt)
                     if model.joint(j).name.startswith("rms_")], dtype=int)


def hold(model: mujoco.MjModel, data: mujoco.MjData, q_rms: Sequence[float] | Mapping[str, float] | None = None
         ) -> None:
    """Poses ``data`` for the analysis: the RMS joints at ``q_rms`` (a sequence in :data:`RMS_JOINTS` order, or
    joint values by name; ``None`` keeps them), flex undeflected, nothing moving, every position servo's
    setpoint at its joint (so the pose is an equilibrium in zero g), then ``mj_forward``.

    Raises:
        ValueError: ``q_rms`` has the wrong length or names a joint that is not an RMS joint.
    """
    if q_rms is not None:
        if isinstance(q_rms, Mapping):
            unknown = sorted(set(q_rms) - set(RMS_JOINTS))
            if unknown:
                raise ValueError(f"q_rms: {', '.join(unknown)} are not RMS joints ({', '.join(RMS_JOINTS)})")
            values = dict(q_rms)
        else:
            if len(q_rms) != len(RMS_JOINTS):
                raise ValueError(f"q_rms: expected {len(RMS_JOINTS)} values ({', '.join(RMS_JOINTS)}), "
                                 f"got {len(q_rms)}")
            values = dict(zip(RMS_JOINTS, q_rms, strict=True))
        for name, value in values.items():
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = float(value)
    for j in _flex_joint_ids(model):  # hinges: one qpos each
        data.qpos[model.jnt_qposadr[j]] = 0.0
    data.qvel[:] = 0.0
    data.act[:] = 0.0
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT) and int(model.actuator_biastype[a]) == \
                int(mujoco.mjtBias.mjBIAS_AFFINE):
            # A position servo's setpoint at its joint; a rate servo (velocity actuator) commanded still.
            data.ctrl[a] = 0.0 if _is_rate_servo(model, a) else data.qpos[model.jnt_qposadr[model.actuator_trnid[a, 0]]]
    mujoco.mj_forward(model, data)


def _is_rate_servo(model: mujoco.MjModel, a: int) -> bool:
    """A velocity actuator: force = kv (ctrl - qdot), no position term (server/sim/servo.py, "rate" servos)."""
    return (int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
            and model.actuator_biasprm[a, 1] == 0.0 and model.actuator_biasprm[a, 2] < 0.0)


def _hold_stiffness() -> dict[str, float]:
    """The position-hold stiffness ``kp`` (N m/rad) of every rate-servoed joint, by joint name (control.toml)."""
    out: dict[str, float] = {}
    for name in robots.ROBOT_NAMES:
        for joint in robots.load_control(name).get("joints", []):
            if joint.get("servo", "position") == "rate":
                out[str(joint["name"])] = float(joint["kp"])
    return out


def _holding_as_position_servos(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Each rate servo of ``model`` (a copy) made the linear servo it is when holding: the sim's hold loop
    (``u = (kp / kv) (setpoint - q)`` into the tach loop ``kv (u - qdot)``) is a stiffness kp and a damping kv, the
    position servo ``kp (setpoint - q) - kv qdot`` with its setpoint at the joint. The loop's 80 ms sampling is
    left out: its delay is a tenth of the slowest mode's period at most."""
    kp = _hold_stiffness()
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT) or not _is_rate_servo(model, a):
            continue
        j = int(model.actuator_trnid[a, 0])
        name = model.joint(j).name
        if name not in kp:
            continue
        model.actuator_gainprm[a, 0] = kp[name]
        model.actuator_biasprm[a, 1] = -kp[name]
        model.actuator_ctrllimited[a] = 0  # ctrl is a setpoint now, not a rate within the motor's limit
        data.ctrl[a] = data.qpos[model.jnt_qposadr[j]]


def _without_contacts(model: mujoco.MjModel) -> mujoco.MjModel:
    m = copy.copy(model)
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def stiffness_per_dof(model: mujoco.MjModel) -> np.ndarray:
    """Each DOF's stiffness to ground: a hinge's spring (``jnt_stiffness``) plus the position gain of a servo
    on it (``kp`` times gear squared). What :func:`modes` weighs a mode shape by to find whose it is."""
    k = np.zeros(model.nv)
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            k[model.jnt_dofadr[j]] += model.jnt_stiffness[j]
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
            j = model.actuator_trnid[a, 0]
            k[model.jnt_dofadr[j]] += -model.actuator_biasprm[a, 1] * model.actuator_gear[a, 0] ** 2
    return k


def modes(model: mujoco.MjModel, data: mujoco.MjData, braked: bool = False) -> list[tuple[Mode, float]]:
    """Every oscillatory mode of the physics linearised at ``data``'s state (as it is: see :func:`hold`), by
    ascending frequency, each with its share of the mode's strain energy (springs and servo gains,
    :func:`stiffness_per_dof`) in the RMS's coordinates: an RMS mode stores its energy in the booms and
    RMS servos, an FTS arm mode in the FTS's servos. Contacts are off (module docstring).

    ``braked``: the six RMS joints clamped (their reflected inertia made enormous), as brakes would hold
    them, so the modes are the flexible structure's alone; otherwise the servos hold them as the model's
    actuators do (their damping then damps the boom modes too: spar_srms/README.md, "Boom flexibility").
    """
    m = _without_contacts(model)
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, model, data)  # same sizes: the copy differs only in options, gains and armature
    _holding_as_position_servos(m, d)
    if braked:
        for name in RMS_JOINTS:
            m.dof_armature[m.jnt_dofadr[m.joint(name).id]] = BRAKE_ARMATURE
            a = m.actuator(name).id  # the servo off: its spring on the huge inertia would be a mode of its own
            m.actuator_gainprm[a, 0] = m.actuator_biasprm[a, 1] = m.actuator_biasprm[a, 2] = 0.0
    nv, na = m.nv, m.na
    a = np.zeros((2 * nv + na, 2 * nv + na))
    mujoco.mjd_transitionFD(m, d, FD_EPS, True, a, None, None, None)
    z, vec = np.linalg.eig(a)
    dt = float(m.opt.timestep)
    k = stiffness_per_dof(m)
    rms = np.zeros(nv, dtype=bool)
    rms[rms_dofs(m)] = True
    out = []
    for i in np.flatnonzero(z.imag > 1e-9):
        s = np.log(z[i]) / dt
        wn = abs(s)
        if wn < MIN_RAD_S:
            continue
        energy = k * np.abs(vec[:nv, i]) ** 2
        total = float(energy.sum())
        share = float(energy[rms].sum() / total) if total > 0.0 else 0.0
        out.append((Mode(float(wn / (2.0 * math.pi)), float(-s.real / wn)), share))
    out.sort(key=lambda x: x[0].freq_hz)
    return out


def first_modes(model: mujoco.MjModel, data: mujoco.MjData,
                q_rms: Sequence[float] | Mapping[str, float] | None = None, n: int = 3, braked: bool = False
                ) -> list[Mode]:
    """The ``n`` lowest RMS modes (Hz, damping ratio) with the arm held at ``q_rms``.

    Works on a copy of ``data`` (the caller's state is untouched): the RMS at ``q_rms`` (``None``: where it is),
    every other joint where it is, flex undeflected, every servo holding, at rest (:func:`hold`). For the
    server's world: ``first_modes(world.model, world.data, q)``. ``braked``: see :func:`modes`.
    """
    d = mujoco.MjData(model)
    mujoco.mj_copyData(d, model, data)
    hold(model, d, q_rms)
    return [mode for mode, share in modes(model, d, braked) if share >= RMS_PARTICIPATION][:n]


def payload_model(payload: Payload) -> mujoco.MjModel:
    """The analysis model for ``payload`` (module docstring), with its "home" keyframe for the non-RMS joints.

    Raises:
        ValueError: ``payload`` is neither ``"none"`` nor ``"fts"``.
    """
    if payload == "none":
        return robots.load_model("spar_srms", flex=True)
    if payload != "fts":
        raise ValueError(f"payload: expected 'none' or 'fts', got {payload!r}")
    spec = robots.load_spec("spar_srms", flex=True)
    fts_dir = robots.robot_dir("nasa_fts")
    fts_file = robots.load_control("nasa_fts")["robot"]["model"]
    child = mujoco.MjSpec.from_file(str(fts_dir / fts_file))
    spec.body("rms_ee_attach").add_frame().attach_body(child.body("base"), "fts_", "")
    model = spec.compile()
    # The FTS joints at the FTS scene's home (a fixed-base scene: its qpos is exactly the FTS joints).
    fts = robots.load_model("nasa_fts")
    fts_data = mujoco.MjData(fts)
    key = mujoco.mj_name2id(fts, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key >= 0:
        mujoco.mj_resetDataKeyframe(fts, fts_data, key)
    home = np.array(model.qpos0)
    for j in range(fts.njnt):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"fts_{fts.joint(j).name}")
        if jid >= 0:
            home[model.jnt_qposadr[jid]] = fts_data.qpos[fts.jnt_qposadr[j]]
    model.qpos0[:] = home
    return model


@dataclass(frozen=True)
class ModeTable:
    """First-mode frequency (Hz) and damping ratio over shoulder pitch (rows) x elbow pitch (columns), rad."""

    payload: str
    shoulder_yaw: float
    shoulder_pitch: np.ndarray
    elbow_pitch: np.ndarray
    freq_hz: np.ndarray
    zeta: np.ndarray

    @property
    def spread(self) -> float:
        """Highest over lowest first-mode frequency of the grid (SS-05: about 2 unloaded)."""
        return float(np.nanmax(self.freq_hz) / np.nanmin(self.freq_hz))

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-able form (angles in rad) for a mode-table file."""
        return {"payload": self.payload, "shoulder_yaw": self.shoulder_yaw,
                "shoulder_pitch": self.shoulder_pitch.tolist(), "elbow_pitch": self.elbow_pitch.tolist(),
                "freq_hz": self.freq_hz.tolist(), "zeta": self.zeta.tolist()}

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> ModeTable:
        """The inverse of :meth:`to_dict`.

        Raises:
            ValueError: For a table whose grid and values do not fit together.
        """
        sp = np.asarray(d["shoulder_pitch"], dtype=float)
        ep = np.asarray(d["elbow_pitch"], dtype=float)
        freq = np.asarray(d["freq_hz"], dtype=float)
        zeta = np.asarray(d["zeta"], dtype=float)
        if freq.shape != (len(sp), len(ep)) or zeta.shape != freq.shape or len(sp) < 2 or len(ep) < 2 \
                or np.any(np.diff(sp) <= 0) or np.any(np.diff(ep) <= 0):
            raise ValueError("mode table: freq_hz and zeta must be shoulder_pitch x elbow_pitch, both ascending, "
                             "at least 2 x 2")
        return cls(str(d["payload"]), float(d["shoulder_yaw"]), sp, ep, freq, zeta)  # type: ignore[arg-type]

    @functools.cached_property
    def _grid(self) -> tuple[list[float], list[float], list[list[float]]]:
        """The grid as plain lists, a point without a mode as the table's mean: :meth:`lookup` runs at the state
        rate, where numpy's per-call overhead on a 5 x 6 grid cost 0.3 ms."""
        f = np.where(np.isfinite(self.freq_hz), self.freq_hz, np.nanmean(self.freq_hz))
        return [float(v) for v in self.shoulder_pitch], [float(v) for v in self.elbow_pitch], f.tolist()

    def lookup(self, shoulder_pitch: float, elbow_pitch: float) -> float:
        """The first-mode frequency at a configuration, bilinear between grid points and clamped to the grid
        (the AUTO shaper's estimate); a grid point without a mode counts as the table's mean."""
        sp, ep, f = self._grid
        x = min(max(float(shoulder_pitch), sp[0]), sp[-1])
        y = min(max(float(elbow_pitch), ep[0]), ep[-1])
        i = min(max(bisect.bisect_left(sp, x) - 1, 0), len(sp) - 2)
        k = min(max(bisect.bisect_left(ep, y) - 1, 0), len(ep) - 2)
        tx = (x - sp[i]) / (sp[i + 1] - sp[i])
        ty = (y - ep[k]) / (ep[k + 1] - ep[k])
        return ((1 - tx) * (1 - ty) * f[i][k] + tx * (1 - ty) * f[i + 1][k] + (1 - tx) * ty * f[i][k + 1]
                + tx * ty * f[i + 1][k + 1])


TABLE_FILE = "first_modes.json"
"""The first-mode tables in ``robots/spar_srms/``: ``{"none": table, "fts": table}``, written by
``python -m server.sim.resonance --write`` and read by the AUTO shaper (server/sim/rate_modes.py)."""
TABLE_SHOULDER_DEG = (10.0, 40.0, 70.0, 100.0, 130.0)
TABLE_ELBOW_DEG = (-150.0, -120.0, -90.0, -60.0, -40.0, -20.0)


def mode_table(shoulder_pitch: Sequence[float], elbow_pitch: Sequence[float], payload: Payload = "none",
               shoulder_yaw: float = 0.0, wrist: tuple[float, float, float] = (0.0, 0.0, 0.0),
               model: mujoco.MjModel | None = None, braked: bool = False) -> ModeTable:
    """The first RMS mode at every (shoulder pitch, elbow pitch) of the grid (rad), wrist at ``wrist``.

    ``model`` defaults to :func:`payload_model` of ``payload``; a grid point with no RMS mode is NaN.
    """
    m = payload_model(payload) if model is None else model
    d = mujoco.MjData(m)
    sp, ep = np.asarray(shoulder_pitch, dtype=float), np.asarray(elbow_pitch, dtype=float)
    freq = np.full((len(sp), len(ep)), np.nan)
    zeta = np.full_like(freq, np.nan)
    for i, pitch in enumerate(sp.tolist()):
        for k, elbow in enumerate(ep.tolist()):
            mujoco.mj_resetData(m, d)
            found = first_modes(m, d, (shoulder_yaw, pitch, elbow, *wrist), n=1, braked=braked)
            if found:
                freq[i, k], zeta[i, k] = found[0]
    return ModeTable(payload, float(shoulder_yaw), sp, ep, freq, zeta)


def load_tables() -> dict[str, ModeTable]:
    """The committed first-mode tables by payload; empty if the file is not there.

    Raises:
        ValueError: For a malformed file.
    """
    import json

    path = robots.robot_dir("spar_srms") / TABLE_FILE
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    return {payload: ModeTable.from_dict(table) for payload, table in raw.items()}


def write_tables() -> dict[str, ModeTable]:
    """Computes the tables over :data:`TABLE_SHOULDER_DEG` x :data:`TABLE_ELBOW_DEG` (unloaded and with the
    FTS) and writes them to ``robots/spar_srms/first_modes.json``."""
    import json

    sp = np.radians(TABLE_SHOULDER_DEG)
    ep = np.radians(TABLE_ELBOW_DEG)
    tables = {payload: mode_table(sp, ep, payload) for payload in ("none", "fts")}  # type: ignore[arg-type]
    path = robots.robot_dir("spar_srms") / TABLE_FILE
    path.write_text(json.dumps({p: t.to_dict() for p, t in tables.items()}, indent=1) + "\n", encoding="utf-8")
    return tables


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--write"]:
        raise SystemExit(f"usage: python -m server.sim.resonance --write  (recomputes robots/spar_srms/{TABLE_FILE})")
    for payload, table in write_tables().items():
        low, high = np.nanmin(table.freq_hz), np.nanmax(table.freq_hz)
        print(f"{payload}: {low:.3f}-{high:.3f} Hz, spread {table.spread:.2f}x")
