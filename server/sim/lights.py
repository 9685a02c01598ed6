"""Operator-switched lights: the bay floods (seed TR-05: the operator controls the bay lights) and the FTS
work-site lights (WH-22 (d): the panel switches "FTS work-site lighting").

Each light has a level from 0 (off) to 1 (as modelled); in between it is dimmed, its diffuse, specular
and ambient colours scaled by the level. The level is written into ``model.light_active`` and the
model's light colours, so rendering sees it.

The renderer's light limit: MuJoCo's OpenGL renderer uses only the first
:data:`~server.sim.cameras.MAX_RENDER_LIGHTS` (8) active lights, headlight included, and silently drops
the rest. The composed scene has 9 lights (the sun, 6 floods, 2 work lights) with the headlight off, so
not every combination fits. Rather than let a light the operator switched on silently fail to show, the
bank refuses to switch on one light more than fits (``max_on``: 7 operator lights, because the sun is
always on) with an error that says which lights are on; dimmed lights count as on.
"""

from __future__ import annotations

import math
import weakref

import mujoco
import numpy as np

from server.sim.cameras import MAX_RENDER_LIGHTS
from server.sim.exceptions import OutOfRangeError, SimError, UnknownNameError
from server.sim.world import World


class LightBudgetError(OutOfRangeError):
    """Switching on one more light than the renderer can show."""


# Modelled (MJCF) light colours and states per World, recorded once (as in cameras.py), so a bank on a
# reused World starts from the model's values rather than from a previous bank's dimming.
_PRISTINE: weakref.WeakKeyDictionary[World, tuple[np.ndarray, ...]] = weakref.WeakKeyDictionary()


class LightBank:
    """Levels (0..1) of the lights named in the robots' ``control.toml`` ``[lights] names``.

    Args:
        world: The world whose model's light parameters this bank owns.

    Raises:
        SimError: If the model starts with more lights on than the renderer shows.
    """

    def __init__(self, world: World) -> None:
        m = world.model
        self._model = m
        if world not in _PRISTINE:
            _PRISTINE[world] = (m.light_active.copy(), m.light_diffuse.copy(), m.light_specular.copy(),
                                m.light_ambient.copy())
        self._active0, self._diffuse0, self._specular0, self._ambient0 = _PRISTINE[world]
        self.names: tuple[str, ...] = tuple(world.lights)
        ids = []
        for name in self.names:
            lid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, name)
            if lid < 0:
                raise UnknownNameError(f"control.toml names light {name!r}, not in the model")
            ids.append(lid)
        self._ids = dict(zip(self.names, ids, strict=True))
        # Lights nobody switches (the sun) and the headlight take renderer slots all the time.
        fixed = [m.light(i).name for i in range(m.nlight) if self._active0[i] and i not in ids]
        if m.vis.headlight.active:
            fixed.append("the headlight")
        self.fixed: tuple[str, ...] = tuple(fixed)
        """Lights that are always on, and so always take renderer slots."""
        self.max_on = MAX_RENDER_LIGHTS - len(fixed)
        """How many of these lights may be on (or dimmed) at once."""
        self._levels = {name: (1.0 if self._active0[lid] else 0.0) for name, lid in self._ids.items()}
        if self.on_count > self.max_on:
            raise SimError(f"the model starts with {self.on_count} switchable lights on, but only {self.max_on} "
                           f"fit in the renderer's {MAX_RENDER_LIGHTS} lights")
        m.light_active[:] = self._active0
        m.light_diffuse[:] = self._diffuse0
        m.light_specular[:] = self._specular0
        m.light_ambient[:] = self._ambient0
        self._report = dict(self._levels)

    @property
    def on_count(self) -> int:
        return sum(1 for v in self._levels.values() if v > 0)

    def levels(self) -> dict[str, float]:
        """Level by light. The dict is replaced, never mutated: treat it as read-only."""
        return self._report

    def set_level(self, light: str, level: float) -> float:
        """Sets ``light`` to ``level`` (0 off, 1 full, in between dimmed) and returns it.

        Raises:
            UnknownNameError: For a light that is not operator-switched (naming those that are).
            OutOfRangeError: For a level outside [0, 1] or not finite.
            LightBudgetError: For switching on a light when ``max_on`` lights are already on.
        Nothing changes unless the command is valid.
        """
        lid = self._ids.get(light)
        if lid is None:
            raise UnknownNameError(f"unknown light {light!r}; switchable lights: {', '.join(self.names)}")
        if not math.isfinite(level) or not 0.0 <= level <= 1.0:
            raise OutOfRangeError(f"level {level!r} for {light} is outside [0, 1] (0 off, 1 full)")
        if level > 0 and self._levels[light] == 0 and self.on_count >= self.max_on:
            on = ", ".join(n for n, v in self._levels.items() if v > 0)
            fixed = (f" and {' and '.join(self.fixed)} {'is' if len(self.fixed) == 1 else 'are'} always on"
                     if self.fixed else "")
            raise LightBudgetError(
                f"cannot switch {light} on: at most {self.max_on} of these lights can be on (or dimmed) at once, "
                f"because MuJoCo renders only {MAX_RENDER_LIGHTS} lights{fixed}; on now: {on}; switch one off first")
        self._levels[light] = float(level)
        m = self._model
        m.light_active[lid] = level > 0
        m.light_diffuse[lid] = self._diffuse0[lid] * level
        m.light_specular[lid] = self._specular0[lid] * level
        m.light_ambient[lid] = self._ambient0[lid] * level
        self._report = dict(self._levels)
        return float(level)
