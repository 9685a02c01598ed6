"""The composed MuJoCo world: Orbiter bay, RMS and FTS, with named accessors for actuated joints."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import mujoco
import numpy as np

import robots
from server.sim.config import JointControl, RobotControl, load_all
from server.sim.exceptions import UnknownNameError

_log = logging.getLogger(__name__)

BRAKE_SOLREF = (0.004, 1.0)
"""The brakes' friction constraint (time constant s, damping ratio): MuJoCo's default 0.02 s lets a braked
joint creep ~1e-3 rad/s under the ringing booms' torque; two physics steps is the stiffest MuJoCo advises."""
BRAKE_SOLIMP = (0.99, 0.999, 0.001)

# Joint groups are the units the primitive level commands and the modes apply to (ARCHITECTURE.md s.5).
GROUP_PREFIXES = (("fts_left_", "fts_left"), ("fts_right_", "fts_right"), ("fts_head_", "fts_head"),
                  ("rms_", "rms"))


def group_of(joint: str) -> str:
    """The joint group a joint name belongs to."""
    for prefix, group in GROUP_PREFIXES:
        if joint.startswith(prefix):
            return group
    raise UnknownNameError(f"joint {joint!r} belongs to no group")


@dataclass(frozen=True)
class ActuatedJoint:
    """An actuated joint and where its numbers live in ``MjModel``/``MjData``."""

    name: str
    group: str
    kind: str  # "hinge" or "slide"
    lower: float
    upper: float
    qpos_adr: int
    dof_adr: int
    actuator_id: int
    control: JointControl


class World:
    """Owns the physics ``MjModel``/``MjData`` of the composed scene.

    Servo gains and torque limits are taken from the robots' ``control.toml`` files, the one source of
    truth for them, and written into the compiled model.
    """

    def __init__(self, controls: dict[str, RobotControl] | None = None, flex: bool | None = None,
                 regions: tuple[robots.RegionSpec, ...] | None = None) -> None:
        self.controls = controls or load_all()
        self.regions: tuple[robots.RegionSpec, ...] = robots.load_regions() if regions is None else tuple(regions)
        """The keep-out and caution regions the model was built with (by default the scene's regions.toml)."""
        # flex: the RMS booms' passive flex joints in (True) or welded out (False); None: control.toml decides.
        self.model: mujoco.MjModel = robots.load_scene_model(flex, self.regions)
        self.data = mujoco.MjData(self.model)
        self.region_geoms: dict[str, int] = {
            r.name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, r.geom_name) for r in self.regions}
        """Each region's geom id, by region name: what ``mj_geomDistance`` measures it by."""
        self.joints: tuple[ActuatedJoint, ...] = tuple(self._actuated_joints())
        self.joint_index = {j.name: i for i, j in enumerate(self.joints)}
        self.qpos_adr = np.array([j.qpos_adr for j in self.joints], dtype=int)
        self.dof_adr = np.array([j.dof_adr for j in self.joints], dtype=int)
        self.actuator_ids = np.array([j.actuator_id for j in self.joints], dtype=int)
        self.lower = np.array([j.lower for j in self.joints])
        self.upper = np.array([j.upper for j in self.joints])
        self.rate_servo = np.array([j.control.servo == "rate" for j in self.joints], dtype=bool)
        """Joints on rate servos (the RMS): their ctrl is a commanded rate, not a setpoint."""
        # Read at the telemetry rate and every primitive period: where the actuated joints are one run of
        # qpos/qvel (the composed scene has them first), a slice copies a view instead of gathering.
        self._q_at = run_or_index(self.qpos_adr)
        self._qd_at = run_or_index(self.dof_adr)
        self._dt = float(self.model.opt.timestep)
        # The passive flex hinges (booms, end-effector interface): in no [[joints]] table, so not part of the
        # contract (fts/state.joints, fts/info); kinematics that stand for a robot's own computer leave them
        # out (server/sim/cartesian.py).
        flex_tables = {name: robots.flex_joints(name) for name in self.controls}
        self.flex_joints: tuple[str, ...] = tuple(j for joints in flex_tables.values() for j in joints
                                                  if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0)
        self.flex_qpos_adr = np.array([self.model.jnt_qposadr[self.model.joint(j).id] for j in self.flex_joints],
                                      dtype=int)
        self.cameras = tuple(c for rc in self.controls.values() for c in rc.cameras)
        self.lights = tuple(name for rc in self.controls.values() for name in rc.lights)
        self.keyframe = self.controls["orbiter_payload_bay"].keyframe if "orbiter_payload_bay" in self.controls \
            else "home"
        self.reset()

    @property
    def dt(self) -> float:
        # Read several times a tick; ``model.opt`` builds a wrapper object on every access. The timestep is
        # fixed once the model is compiled.
        return self._dt

    def reset(self) -> None:
        """Resets to the home keyframe with every servo setpoint at the home pose."""
        key_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, self.keyframe)
        if key_id >= 0:
            mujoco.mj_resetDataKeyframe(self.model, self.data, key_id)
        else:
            mujoco.mj_resetData(self.model, self.data)
        # Position servos hold where they are; rate servos are commanded still.
        self.data.ctrl[self.actuator_ids] = np.where(self.rate_servo, 0.0, self.data.qpos[self.qpos_adr])
        mujoco.mj_forward(self.model, self.data)

    def joint(self, name: str) -> ActuatedJoint:
        """The actuated joint called ``name``.

        Raises:
            UnknownNameError: Naming the closest known joints.
        """
        try:
            return self.joints[self.joint_index[name]]
        except KeyError:
            raise UnknownNameError(
                f"unknown joint {name!r}; known joints: {', '.join(j.name for j in self.joints)}"
            ) from None

    def q(self) -> np.ndarray:
        return self.data.qpos[self._q_at].copy()

    def qd(self) -> np.ndarray:
        return self.data.qvel[self._qd_at].copy()

    def _actuated_joints(self) -> list[ActuatedJoint]:
        m = self.model
        by_name = {jc.name: jc for rc in self.controls.values() for jc in rc.joints}
        out = []
        for name, jc in by_name.items():
            jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            aid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if jid < 0 or aid < 0:
                raise UnknownNameError(f"control.toml names joint {name!r} but the scene lacks it or its actuator")
            # Gains live in control.toml; a position actuator is gain kp, bias (0, -kp, -kv), a velocity
            # actuator (a rate servo) gain kv, bias (0, 0, -kv).
            rate = jc.servo == "rate"
            m.actuator_gainprm[aid, 0] = jc.kv if rate else jc.kp
            m.actuator_biasprm[aid, 1] = 0.0 if rate else -jc.kp
            m.actuator_biasprm[aid, 2] = -jc.kv
            m.actuator_forcerange[aid] = (-jc.torque_limit, jc.torque_limit)
            m.actuator_forcelimited[aid] = 1
            if rate:
                m.actuator_ctrlrange[aid] = (-jc.command_limit, jc.command_limit)
                m.actuator_ctrllimited[aid] = 1
            if jc.brake_torque is not None:
                # The brake's friction is off (0) until Servos sets it; its constraint is made stiff once here.
                dof = m.jnt_dofadr[jid]
                m.dof_solref[dof] = BRAKE_SOLREF
                m.dof_solimp[dof, :3] = BRAKE_SOLIMP
                m.dof_frictionloss[dof] = 0.0
            kind = "slide" if m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_SLIDE else "hinge"
            lower, upper = (float(v) for v in m.jnt_range[jid])
            out.append(ActuatedJoint(name, group_of(name), kind, lower, upper, int(m.jnt_qposadr[jid]),
                                     int(m.jnt_dofadr[jid]), aid, jc))
        return out


def run_or_index(index: np.ndarray) -> np.ndarray | slice:
    """``index`` as a slice if it is one consecutive run, else itself."""
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index
