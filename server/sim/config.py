"""Robot control parameters, read from each robot's ``control.toml`` into frozen dataclasses."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import robots


@dataclass(frozen=True)
class JointControl:
    """Servo and primitive-level parameters of one actuated joint."""

    name: str
    kp: float
    kv: float
    torque_limit: float
    rate_limit: float
    rate_limit_loaded: float | None = None
    servo: str = "position"
    """``position``: a MuJoCo position actuator, ctrl the setpoint (gains kp, kv). ``rate``: a velocity actuator,
    a rate loop with tachometer feedback (gain kv), ctrl the commanded rate, with the sim's position-hold loop of
    stiffness kp around it once per primitive period (server/sim/servo.py)."""
    brake_torque: float | None = None
    """Slip torque (N m) of the joint's brake, or None for a joint without one (server/sim/servo.py: a set brake
    is a joint friction of this size)."""

    @property
    def command_limit(self) -> float:
        """A rate servo's largest commanded rate (its ctrlrange): :data:`RATE_COMMAND_LIMIT` x the rate limit."""
        return RATE_COMMAND_LIMIT * self.rate_limit

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> JointControl:
        return cls(
            name=str(d["name"]),
            kp=float(d["kp"]),
            kv=float(d["kv"]),
            torque_limit=float(d["torque_limit"]),
            rate_limit=float(d["rate_limit"]),
            rate_limit_loaded=float(d["rate_limit_loaded"]) if "rate_limit_loaded" in d else None,
            servo=_servo(d),
            brake_torque=_brake_torque(d),
        )


SERVOS = ("position", "rate")
RATE_COMMAND_LIMIT = 1.5
"""A rate servo's command (its setpoint rate plus the hold term) stays within this multiple of the joint's
unloaded rate limit, the actuator's ctrlrange: the hold loop catches up after a push no faster than the motor is
rated for (assumption)."""


def _brake_torque(d: dict[str, Any]) -> float | None:
    if "brake_torque" not in d:
        return None
    torque = d["brake_torque"]
    if isinstance(torque, bool) or not isinstance(torque, int | float) or not torque > 0:
        raise ValueError(f"joint {d.get('name')!r}: brake_torque = {torque!r}; expected a slip torque > 0 (N m)")
    return float(torque)


def _servo(d: dict[str, Any]) -> str:
    servo = str(d.get("servo", "position"))
    if servo not in SERVOS:
        raise ValueError(f"joint {d.get('name')!r}: servo = {servo!r}; servos: {', '.join(SERVOS)}")
    return servo


@dataclass(frozen=True)
class PtzControl:
    """Pan/tilt/zoom limits and slew rates of one camera (``[cameras.ptz.<name>]``), in degrees.

    Pan and tilt are offsets from the camera's modelled (MJCF) pointing; ``fovy`` is the vertical field
    of view, which is what zoom changes. The seed gives none of these numbers (NIS, DIGEST 3.4).

    A camera on a pan/tilt neck (the FTS head, WH-18) names its joints instead (``pan_joint``,
    ``tilt_joint``; ``tilt_sign`` -1 where the joint's + lowers the view): its pan and tilt are those joints'
    angles, their limits the joint ranges (``pan``/``tilt`` here may only narrow them) and their rates the
    joints' rate limits, all resolved against the model by :class:`server.sim.cameras.CameraRig`.
    """

    name: str
    pan: tuple[float, float]
    tilt: tuple[float, float]
    fovy: tuple[float, float]
    pan_rate: float
    tilt_rate: float
    zoom_rate: float
    pan_joint: str | None = None
    tilt_joint: str | None = None
    tilt_sign: float = 1.0

    @property
    def joints(self) -> tuple[str, ...]:
        """The neck joints that point it (none for a camera whose own orientation pans and tilts)."""
        return tuple(j for j in (self.pan_joint, self.tilt_joint) if j is not None)

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> PtzControl:
        def span(key: str, default: tuple[float, float] | None = None) -> tuple[float, float]:
            if key not in d and default is not None:
                return default
            lo, hi = (float(v) for v in d[key])
            if not lo <= hi:
                raise ValueError(f"[cameras.ptz.{name}] {key} = [{lo}, {hi}] is not an interval")
            return lo, hi

        if "pan_joint" in d or "tilt_joint" in d:
            if not ("pan_joint" in d and "tilt_joint" in d):
                raise ValueError(f"[cameras.ptz.{name}]: a neck needs both pan_joint and tilt_joint")
            if "pan_rate" in d or "tilt_rate" in d:
                raise ValueError(f"[cameras.ptz.{name}]: a neck slews at its joints' rate_limit; "
                                 f"pan_rate/tilt_rate do not apply")
            sign = float(d.get("tilt_sign", 1.0))
            if sign not in (1.0, -1.0):
                raise ValueError(f"[cameras.ptz.{name}] tilt_sign = {sign!r}; expected 1 or -1")
            wide = (-math.inf, math.inf)
            out = cls(name=name, pan=span("pan", wide), tilt=span("tilt", wide), fovy=span("fovy"),
                      pan_rate=math.inf, tilt_rate=math.inf, zoom_rate=float(d["zoom_rate"]),
                      pan_joint=str(d["pan_joint"]), tilt_joint=str(d["tilt_joint"]), tilt_sign=sign)
        else:
            rate = float(d["pan_rate"])
            out = cls(name=name, pan=span("pan"), tilt=span("tilt"), fovy=span("fovy"), pan_rate=rate,
                      tilt_rate=float(d.get("tilt_rate", rate)), zoom_rate=float(d["zoom_rate"]))
        if min(out.pan_rate, out.tilt_rate, out.zoom_rate) <= 0 or not 0 < out.fovy[0]:
            raise ValueError(f"[cameras.ptz.{name}]: rates and fovy must be positive")
        return out


@dataclass(frozen=True)
class RobotControl:
    """One robot folder's ``control.toml``."""

    robot: str
    primitive_period_s: float
    ramp_time_s: float
    keyframe: str
    sites: dict[str, str]
    joints: tuple[JointControl, ...]
    cameras: tuple[str, ...] = ()
    lights: tuple[str, ...] = ()
    ptz: tuple[PtzControl, ...] = ()
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, robot: str, d: dict[str, Any]) -> RobotControl:
        known = {"robot", "sites", "joints", "cameras", "lights"}
        return cls(
            robot=robot,
            primitive_period_s=float(d["robot"]["primitive_period_s"]),
            ramp_time_s=float(d["robot"].get("ramp_time_s", 0.0)),
            keyframe=str(d["robot"].get("keyframe", "home")),
            sites={str(k): str(v) for k, v in d.get("sites", {}).items()},
            joints=tuple(JointControl.from_dict(j) for j in d.get("joints", [])),
            cameras=tuple(d.get("cameras", {}).get("names", [])),
            lights=tuple(d.get("lights", {}).get("names", [])),
            ptz=tuple(PtzControl.from_dict(str(k), v) for k, v in d.get("cameras", {}).get("ptz", {}).items()),
            extra={k: v for k, v in d.items() if k not in known},
        )


def load_all() -> dict[str, RobotControl]:
    """Every robot's control parameters, by robot folder name."""
    return {name: RobotControl.from_dict(name, robots.load_control(name)) for name in robots.ROBOT_NAMES}
