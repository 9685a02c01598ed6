"""The RMS tip's deflection from its rigid kinematics and the vibration left after a move (issue 15; seed
SS-04, SS-08): what ``fts/state`` ``rms_tip`` reports and what lights RMS OSCILLATION.

The flexible booms are passive hinges inside the RMS's chain (``robots/spar_srms`` ``control.toml [flex]``,
``World.flex_joints``). The tip's deflection is, to first order in their small angles,
``sum_j theta_j axis_j x (tip - anchor_j)`` in world axes: where the tip is against where the rigid arm at the
same joint angles would put it, from what the physics step already computed (no second kinematics pass).
A model without passive RMS hinges (the rigid arm) reports zero and never lights the caution.

The vibration amplitude is the largest distance of the deflection from its mean over the last
:data:`WINDOW_S`, sampled once per RMS servo period; RMS OSCILLATION lights when it stays above
``threshold_m`` while the arm has been commanded still for :data:`QUIET_S` (motion itself deflects the
booms: only ringing after the move is a caution).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from server.sim.safety import Caution
from server.sim.world import World

WINDOW_S = 2.0
"""Long enough to hold several periods of the first mode (0.3-1 Hz unloaded; lower loaded)."""
QUIET_S = 1.0
"""How long the arm must have been commanded still before ringing counts as RMS OSCILLATION (assumption)."""
THRESHOLD_M = 0.01
"""Tip vibration amplitude that lights RMS OSCILLATION: 1 cm (assumption; the seed's tip accuracy is 2 in,
TR-07, so a quarter of it)."""


def tip_deflection(data: mujoco.MjData, joint_ids: np.ndarray, qpos_adr: np.ndarray, tip_site: int) -> np.ndarray:
    """The tip's offset (world axes, m) from where the rigid arm at the same joint angles would put it, to first
    order in the flex hinges' angles: ``sum_j theta_j axis_j x (tip - anchor_j)``, from ``data``'s kinematics."""
    # The cross products on floats: np.cross's own overhead is most of this at a dozen hinges (the same arithmetic).
    tx, ty, tz = data.site_xpos[tip_site].tolist()
    rows = [(ay * (tz - pz) - az * (ty - py), az * (tx - px) - ax * (tz - pz), ax * (ty - py) - ay * (tx - px))
            for (ax, ay, az), (px, py, pz) in zip(data.xaxis[joint_ids].tolist(), data.xanchor[joint_ids].tolist(),
                                                  strict=True)]
    return data.qpos[qpos_adr] @ np.array(rows).reshape(len(rows), 3)


class TipVibration:
    """Measures the RMS tip's deflection and vibration once per servo period; pure (the loop feeds it).

    Args:
        world: The world.
        tip_site: The site whose deflection is measured.
        period_s: How often :meth:`update` is called.
        threshold_m: See :data:`THRESHOLD_M`.
    """

    def __init__(self, world: World, tip_site: str = "rms_end_effector", period_s: float = 0.08,
                 threshold_m: float = THRESHOLD_M) -> None:
        m = world.model
        # The world's flex hinges (control.toml [flex], as loaded: none with the booms welded rigid).
        self.joint_ids = np.array([m.joint(j).id for j in world.flex_joints], dtype=int)
        self._qpos_adr = world.flex_qpos_adr
        self._tip = m.site(tip_site).id
        self.threshold_m = threshold_m
        # The window's samples, oldest first, in a ring written twice over (each sample at i and i + n), so the window
        # is always one contiguous slice, without copying the samples into an array each period.
        self._window = max(2, int(round(WINDOW_S / period_s)))
        self._ring = np.zeros((2 * self._window, 3))
        self._count = 0  # samples taken, up to the window
        self._next = 0  # where the next sample goes
        self.deflection = np.zeros(3)
        self.amplitude = 0.0
        self._state: dict[str, object] = {"deflection": (0.0, 0.0, 0.0), "deflection_m": 0.0, "vibration_m": 0.0}
        self._still_since: float | None = None
        self._now = 0.0

    @property
    def flexible(self) -> bool:
        return len(self.joint_ids) > 0

    def update(self, data: mujoco.MjData, moving: bool, now: float) -> None:
        """One sample: the deflection now, the window's amplitude, and whether the arm is commanded still."""
        self._now = now
        if moving:
            self._still_since = None
        elif self._still_since is None:
            self._still_since = now
        if not self.flexible:
            return
        self.deflection = deflection = tip_deflection(data, self.joint_ids, self._qpos_adr, self._tip)
        n, i = self._window, self._next
        ring = self._ring
        ring[i] = deflection
        ring[i + n] = deflection
        self._next = (i + 1) % n
        self._count = min(self._count + 1, n)
        window = ring[self._next:self._next + n] if self._count == n else ring[:self._count]
        # The largest distance from the window's mean, spelled as np.linalg.norm and mean spell it (same arithmetic,
        # a third of the calls: this runs every RMS period).
        off = window - np.add.reduce(window, axis=0) / self._count
        self.amplitude = float(np.sqrt(np.add.reduce(off * off, axis=1)).max())
        d = deflection.tolist()
        self._state = {"deflection": (d[0], d[1], d[2]), "deflection_m": math.sqrt(deflection.dot(deflection)),
                       "vibration_m": self.amplitude}

    def ringing(self) -> bool:
        """Whether the tip rings above the threshold with the arm commanded still for :data:`QUIET_S`."""
        return (self._still_since is not None and self._now - self._still_since >= QUIET_S
                and self.amplitude > self.threshold_m)

    def cautions(self) -> list[Caution]:
        if not self.ringing():
            return []
        return [Caution("rms_oscillation", "caution", "RMS OSCILLATION")]

    def state(self) -> dict[str, object]:
        """``fts/state`` ``rms_tip``: the deflection (world axes, m), its size, the vibration amplitude (m), as
        of the last servo period (built there, so the 60 Hz state only takes it)."""
        return self._state
