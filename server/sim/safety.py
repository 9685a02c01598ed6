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
        if world.joints[i].kind == "slide":
            continue  # a gripper's limits are its open and closed positions, where it rests by design
        name = world.joints[i].name
        if margin[i] < AT_LIMIT_FRACTION:
            out.append(Caution(f"joint_at_limit/{name}", "warning", f"{name.upper()} AT LIMIT"))
        else:
            out.append(Caution(f"joint_near_limit/{name}", "caution", f"{name.upper()} NEAR LIMIT"))
    return out


def rate_limit_cautions(world: World, clipped: np.ndarray) -> list[Caution]:
    """Cautions for joints whose commanded motion is being clipped at their rate limit (the servos keep the
    mask: a joint merely driven *at* its limit on purpose, as single-joint drive does, is not clipped)."""
    return [
        Caution(f"rate_limit/{world.joints[i].name}", "caution", f"{world.joints[i].name.upper()} RATE LIMIT")
        for i in np.flatnonzero(clipped)
    ]


class ContactMonitor:
    """Contacts of the RMS and FTS with Orbiter structure, and between their own parts, from MuJoCo's
    contact list (seed WH-33: collision detection for the FTS on the RMS; CA-05: say which parts).

    Contact with the worksite and the ORUs is the task itself and raises nothing; the Orbiter structure
    is the ``bay`` body. The two fingers of one gripper touch each other when it closes on nothing, so
    that pair is not self-collision.
    """

    STRUCTURE_BODIES = ("bay",)

    def __init__(self, world: World) -> None:
        m = world.model
        names = [m.body(b).name for b in range(m.nbody)]
        self._names = names
        self._robot = np.array([n.startswith(("rms_", "fts_")) and m.body_weldid[b] != 0
                                for b, n in enumerate(names)])
        self._structure = np.array([n in self.STRUCTURE_BODIES for n in names])
        self._gripper = [n.removesuffix("_follower") if n.endswith(("_finger", "_finger_follower")) else None
                         for n in names]
        self._geom_body = m.geom_bodyid.copy()
        self._data = world.data

    def cautions(self) -> list[Caution]:
        d = self._data
        out: dict[str, Caution] = {}
        for i in range(d.ncon):
            c = d.contact[i]
            if c.dist > 0:  # within margin, not touching
                continue
            a, b = int(self._geom_body[c.geom1]), int(self._geom_body[c.geom2])
            if self._robot[a] and self._structure[b] or self._robot[b] and self._structure[a]:
                part = self._names[a] if self._robot[a] else self._names[b]
                other = self._names[b] if self._robot[a] else self._names[a]
                key = f"contact/{part}:{other}"
                out[key] = Caution(key, "warning", f"CONTACT {part.upper()} / {other.upper()}")
            elif self._robot[a] and self._robot[b]:
                if self._gripper[a] is not None and self._gripper[a] == self._gripper[b]:
                    continue
                first, second = sorted((self._names[a], self._names[b]))
                key = f"self_collision/{first}:{second}"
                out[key] = Caution(key, "warning", f"SELF COLLISION {first.upper()} / {second.upper()}")
        return list(out.values())
