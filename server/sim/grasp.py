"""Grasping ORUs: the FTS closes a gripper on an object's handle and an explicit weld holds it (issue 7).

Friction between two finger pads and a bar is a poor way to hold a 20 kg box through an RMS manoeuvre in
a 2 ms simulation, so a grasp is modelled as a constraint: the scene has one inactive weld equality per
hand and object (``grasp/<hand>/<object>``, robots/orbiter_payload_bay/scene.xml); grasping activates it
at the current relative pose (no jump), releasing deactivates it. A grasp is refused unless the handle is
between the fingers, i.e. within ``GRASP_RANGE_M`` of the tool site.

Receptacles latch: the scene has one inactive weld per latch site (the receptacle, the stow slot) and ORU
(``latch/<site>/<object>``). An ORU that starts, or is released, seated within ``LATCH_CAPTURE`` of a
latch site is latched there where it is; grasping it unlatches it. Without latches a released ORU in zero
gravity would drift off its seat on the last touch of the fingers.
"""

from __future__ import annotations

import mujoco
import numpy as np

from server.sim.exceptions import OutOfRangeError, UnknownNameError
from server.sim.modes import ORUS
from server.sim.world import World

GRASP_RANGE_M = 0.04
"""The handle's centre must be this close to the tool site (between the fingertips)."""
OBJECTS = ORUS
LATCH_CAPTURE = (0.005, 0.05)
"""An ORU within 5 mm and 0.05 rad (about 3 deg) of a latch site is latched there when released, and the
latch draws it onto the site: the receptacle's capture range (assumption). Outside it, a released ORU
floats free (zero g)."""


class Grasping:
    """Which object each FTS hand holds, and the welds that hold them."""

    def __init__(self, world: World) -> None:
        self.world = world
        m = world.model
        self.held: dict[str, str | None] = {"fts_left": None, "fts_right": None}
        self.latched: dict[str, str | None] = dict.fromkeys(OBJECTS)
        self._eq: dict[tuple[str, str], int] = {}
        self._latch: dict[tuple[str, str], int] = {}
        for i in range(m.neq):
            parts = m.equality(i).name.split("/")
            if parts[0] == "grasp" and parts[2] in OBJECTS:
                self._eq[(parts[1].removesuffix("_hand"), parts[2])] = i
            elif parts[0] == "latch" and parts[2] in OBJECTS:
                self._latch[(parts[1], parts[2])] = i
        for obj in OBJECTS:
            self._try_latch(obj)

    def handle_distance(self, arm: str, obj: str) -> float:
        d, m = self.world.data, self.world.model
        return float(np.linalg.norm(d.geom_xpos[m.geom(f"{obj}_handle").id] - d.site_xpos[m.site(f"{arm}_tool").id]))

    def grasp(self, arm: str, obj: str) -> None:
        """Holds ``obj`` in ``arm``'s hand where it is now.

        Raises:
            UnknownNameError: For an arm without a hand or an object that cannot be grasped.
            OutOfRangeError: If the hand already holds something, or the handle is not between the fingers.
        """
        if arm not in self.held:
            raise UnknownNameError(f"no hand on {arm!r}; hands: {', '.join(self.held)}")
        if (arm, obj) not in self._eq:
            raise UnknownNameError(f"{obj!r} cannot be grasped; objects: {', '.join(OBJECTS)}")
        if self.held[arm] is not None:
            raise OutOfRangeError(f"{arm} already holds {self.held[arm]}: release it first")
        holder = next((a for a, o in self.held.items() if o == obj), None)
        if holder is not None:
            raise OutOfRangeError(f"{obj} is already held by {holder}")
        dist = self.handle_distance(arm, obj)
        if dist > GRASP_RANGE_M:
            raise OutOfRangeError(f"{obj}'s handle is {dist * 100:.1f} cm from {arm}'s tool; "
                                  f"it must be within {GRASP_RANGE_M * 100:.0f} cm (between the fingers)")
        self._unlatch(obj)
        self._weld(self._eq[(arm, obj)], f"{arm}_hand", obj)
        self.held[arm] = obj

    def _weld(self, eid: int, body1: str, body2: str) -> None:
        """Activates weld ``eid`` holding ``body2`` where it is now relative to ``body1`` (no jump)."""
        m, d = self.world.model, self.world.data
        b1, b2 = m.body(body1).id, m.body(body2).id
        r1 = d.xmat[b1].reshape(3, 3)
        q1_inv = np.empty(4)
        mujoco.mju_negQuat(q1_inv, d.xquat[b1])
        rel_quat = np.empty(4)
        mujoco.mju_mulQuat(rel_quat, q1_inv, d.xquat[b2])
        m.eq_data[eid, 0:3] = 0.0  # anchor at body2's origin
        m.eq_data[eid, 3:6] = r1.T @ (d.xpos[b2] - d.xpos[b1])  # body2's pose in body1's frame
        m.eq_data[eid, 6:10] = rel_quat
        m.eq_data[eid, 10] = 1.0  # torque scale
        d.eq_active[eid] = 1

    def seat_error(self, obj: str, site: str) -> tuple[float, float]:
        """(metres, radians) between ``obj``'s frame and ``site``."""
        m, d = self.world.model, self.world.data
        b, sid = m.body(obj).id, m.site(site).id
        dist = float(np.linalg.norm(d.xpos[b] - d.site_xpos[sid]))
        rel = d.site_xmat[sid].reshape(3, 3).T @ d.xmat[b].reshape(3, 3)
        angle = float(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
        return dist, angle

    def _try_latch(self, obj: str) -> str | None:
        for (site, o), eid in self._latch.items():
            if o != obj:
                continue
            dist, angle = self.seat_error(obj, site)
            if dist <= LATCH_CAPTURE[0] and angle <= LATCH_CAPTURE[1]:
                m, d = self.world.model, self.world.data
                sid = m.site(site).id
                # The latch draws the ORU into its seat: the weld's pose is the site's, not where it was let go.
                m.eq_data[eid, 0:3] = 0.0
                m.eq_data[eid, 3:6] = m.site_pos[sid]
                m.eq_data[eid, 6:10] = m.site_quat[sid]
                m.eq_data[eid, 10] = 1.0
                d.eq_active[eid] = 1
                self.latched[obj] = site
                return site
        return None

    def relatch(self, latched: dict[str, str | None]) -> list[str]:
        """Sets every ORU's latch as ``latched`` says (object -> site or None), e.g. when a local model is
        seeded from telemetry; returns the objects it could not latch where asked (not in capture range)."""
        failed = []
        for obj in OBJECTS:
            self._unlatch(obj)
            site = latched.get(obj)
            if site is not None and self._try_latch(obj) != site:
                self._unlatch(obj)
                failed.append(obj)
        return failed

    def _unlatch(self, obj: str) -> None:
        site = self.latched.get(obj)
        if site is not None:
            self.world.data.eq_active[self._latch[(site, obj)]] = 0
            self.latched[obj] = None

    def release(self, arm: str) -> str | None:
        """Lets go; returns what the hand held (``None`` if nothing).

        Raises:
            UnknownNameError: For an arm without a hand.
        """
        if arm not in self.held:
            raise UnknownNameError(f"no hand on {arm!r}; hands: {', '.join(self.held)}")
        obj = self.held[arm]
        if obj is not None:
            self.world.data.eq_active[self._eq[(arm, obj)]] = 0
            self.held[arm] = None
            self._try_latch(obj)
        return obj
