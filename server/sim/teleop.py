"""Replica mini-master teleoperation of one FTS arm, joint to joint (seed WH-25, WH-26).

- The slave follows ``scale * master + offset + index`` joint by joint, through the servos' rate limits.
- Freeze (WH-26): the slave holds while the master moves; unfreezing re-indexes (``index`` absorbs the
  difference) so the slave does not jump.
- Guard: on entering teleop, if master and slave disagree by more than ``align_tolerance`` on any joint,
  the slave holds until they agree (or the operator re-indexes with freeze); a caution says so.
- A master stream older than ``stale_after`` holds the arm and raises ``input_stale``.
- The master's open/close switches drive the gripper to its open or closed limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from server.sim.safety import Caution


@dataclass(frozen=True)
class TeleopConfig:
    scale: np.ndarray
    offset: np.ndarray
    align_tolerance: float  # rad
    stale_after: float  # s

    @classmethod
    def from_dict(cls, d: dict) -> TeleopConfig:
        scale, offset = np.asarray(d["scale"], float), np.asarray(d["offset"], float)
        if scale.shape != (7,) or offset.shape != (7,):
            raise ValueError("teleop scale and offset need 7 values each, one per arm joint")
        return cls(scale, offset, math.radians(float(d["align_tolerance_deg"])), float(d["stale_after_s"]))


@dataclass
class MasterSample:
    q: np.ndarray
    freeze: bool
    grip: str | None
    received: float  # sim time


@dataclass
class ArmTeleop:
    """Teleop state of one arm; pure: the loop feeds it samples and asks it for targets."""

    arm: str
    config: TeleopConfig
    sample: MasterSample | None = None
    index: np.ndarray = field(default_factory=lambda: np.zeros(7))
    aligned: bool = False
    frozen: bool = False
    stale: bool = False

    def enter(self) -> None:
        """Mode entry: the guard applies again and no re-index is carried over."""
        self.index = np.zeros(7)
        self.aligned = False
        self.frozen = False

    def offer(self, q: np.ndarray, freeze: bool, grip: str | None, now: float) -> None:
        self.sample = MasterSample(np.asarray(q, float), freeze, grip, now)

    def targets(self, slave: np.ndarray, now: float) -> np.ndarray | None:
        """Joint targets for the arm's 7 joints, or ``None`` to hold where it is.

        Args:
            slave: The arm's current setpoints (where it is being held).
            now: Sim time.
        """
        s = self.sample
        self.stale = s is None or now - s.received > self.config.stale_after
        if self.stale:
            return None
        mapped = self.config.scale * s.q + self.config.offset
        if s.freeze:
            self.frozen = True
            return None
        if self.frozen:
            # Unfreeze: re-index so the slave stays where it is and follows the master from here.
            self.frozen = False
            self.index = slave - mapped
            self.aligned = True
        commanded = mapped + self.index
        if not self.aligned:
            if np.max(np.abs(commanded - slave)) > self.config.align_tolerance:
                return None
            self.aligned = True
        return commanded

    def cautions(self) -> list[Caution]:
        side = self.arm.removeprefix("fts_")
        out = []
        if self.stale:
            out.append(Caution(f"input_stale/minimaster_{side}", "caution", f"{side.upper()} MASTER STALE"))
        elif not self.aligned and not self.frozen:
            out.append(Caution(f"teleop_misaligned/{self.arm}", "caution", f"{side.upper()} MASTER NOT ALIGNED"))
        return out
