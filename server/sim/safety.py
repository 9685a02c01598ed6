"""Caution-and-warning conditions the robot side computes from its own state (seed WH-29)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.sim.world import World

NEAR_LIMIT_FRACTION = 0.05
"""A joint within this fraction of its travel from a limit raises a caution (assumption)."""
AT_LIMIT_FRACTION = 0.005
"""Within this fraction it is at the limit: a warning (assumption)."""


@dataclass(frozen=True)
class Caution:
    """An active condition; ``level`` is ``caution`` or ``warning``."""

    id: str
    level: str
    text: str


def joint_limit_cautions(world: World, q: np.ndarray) -> list[Caution]:
    """Near-limit cautions and at-limit warnings for the joints in ``q`` (world joint order)."""
    span = world.upper - world.lower
    margin = np.minimum(q - world.lower, world.upper - q) / span
    out = []
    for i in np.flatnonzero(margin < NEAR_LIMIT_FRACTION):
        name = world.joints[i].name
        if margin[i] < AT_LIMIT_FRACTION:
            out.append(Caution(f"joint_at_limit/{name}", "warning", f"{name.upper()} AT LIMIT"))
        else:
            out.append(Caution(f"joint_near_limit/{name}", "caution", f"{name.upper()} NEAR LIMIT"))
    return out
