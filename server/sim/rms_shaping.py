"""The RMS's command shaping as its rate modes run it (seed SS-01..SS-10): one impulse sequence on all six joints
at the 80 ms servo period (:class:`~server.sim.shaping.CommandShaping`), AUTO's first-mode estimate from the
committed mode table, and what each shaped mode carries between periods: single-joint mode's command after the
acceleration limit (ramped, then shaped) and, for a resolved mode shaped on its joint rates (SS-10 a), the
unshaped joint path the resolver plans from. :class:`~server.sim.rate_modes.RateModes` decides when to shape;
this is where the shaping's own state lives, so a model restarting mid-move (the station's predictor) can save
and restore it in one piece."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from server.sim.resonance import RMS_JOINTS, ModeTable, load_tables
from server.sim.shaping import DEFAULT_FREQ_HZ, CommandShaping, ShapedCommand
from server.sim.world import World


class ShapingMemory(NamedTuple):
    """:meth:`RmsShaping.memory`: the sequence's design, its history of commands and where it is in it, and the
    two shaped paths."""

    design: ShapedCommand
    history: np.ndarray
    head: int
    ramped: np.ndarray
    unshaped: np.ndarray


class RmsShaping:
    """The RMS's shaping state (module docstring).

    Args:
        world: The world; its RMS joints are the six of :data:`~server.sim.resonance.RMS_JOINTS`.
        setpoints: The servos' setpoint array (read, never written: the unshaped path starts from it).
        rms_index: The RMS joints' indices in ``world.joints``.
    """

    def __init__(self, world: World, setpoints: np.ndarray, rms_index: np.ndarray) -> None:
        self._world = world
        self._setpoints = setpoints
        self._index = rms_index
        # AUTO's estimate: the table with the FTS on the end effector (the composed scene always has it).
        self.mode_table: ModeTable | None = load_tables().get("fts")
        self._pitch = (int(world.qpos_adr[world.joint_index["rms_shoulder_pitch"]]),
                       int(world.qpos_adr[world.joint_index["rms_elbow_pitch"]]))  # qpos addresses
        self.command = CommandShaping(world.controls["spar_srms"].primitive_period_s, len(RMS_JOINTS),
                                      self.first_mode_estimate_hz)
        self.ramped = np.zeros(len(rms_index))
        """Single-joint mode's command after the acceleration limit, before shaping (:meth:`joint_drive`)."""
        self.unshaped = setpoints[rms_index].copy()
        """The RMS setpoints the unshaped joint rates would have reached (option ``joint``): what the resolver
        plans from, so the shaped drive stays open loop, as the DRS shaped its straight-line joint paths."""

    def first_mode_estimate_hz(self) -> float:
        """The RMS's first mode where the arm is now (the table, bilinear in shoulder and elbow pitch), or
        :data:`~server.sim.shaping.DEFAULT_FREQ_HZ` without a table."""
        if self.mode_table is None:
            return DEFAULT_FREQ_HZ
        qpos = self._world.data.qpos
        return self.mode_table.lookup(float(qpos[self._pitch[0]]), float(qpos[self._pitch[1]]))

    def restart(self) -> None:
        """The RMS starts anew (a mode entered, a goal given up, a stop): the shaper from rest, one path again."""
        self.command.reset()
        self.unshaped = self._setpoints[self._index].copy()
        self.ramped = np.zeros(len(self._index))

    def joint_drive(self, rates: np.ndarray, dv: np.ndarray) -> np.ndarray:
        """Single-joint mode's shaped rates for this period: the operator's ``rates`` within ``dv`` (rad/s) of the
        last ramped command, then shaped. Ramp, then shape: the acceleration limit and the convolution are both
        linear there, so the sequence cancels the ramped command's ringing (limiting the shaped staircase
        instead would bend each of its steps), and a convex mix of ramped rates stays inside both limits."""
        self.ramped = np.minimum(np.maximum(rates, self.ramped - dv), self.ramped + dv)
        return self.command.step(self.ramped)

    def plan_from(self, setpoints: np.ndarray) -> np.ndarray:
        """The setpoints a joint-shaped resolver plans from: ``setpoints`` with the RMS's on the unshaped path."""
        out = setpoints.copy()
        out[self._index] = self.unshaped
        return out

    def joint_rates(self, qdot: np.ndarray, period_s: float) -> np.ndarray:
        """SS-10 (a): the resolver's unshaped joint rates ``qdot`` advance the unshaped path; the shaped ones (a
        convex mix of past ones, so inside the rate limits) are driven. Both paths end at the same place once the
        sequence has run out, and at rest they are one path again."""
        w = self._world
        self.unshaped = np.clip(self.unshaped + qdot * period_s, w.lower[self._index], w.upper[self._index])
        shaped = self.command.step(qdot)
        if self.command.settled and not shaped.any():
            self.unshaped = self._setpoints[self._index].copy()
        return shaped

    def twist(self, twist: np.ndarray) -> np.ndarray:
        """SS-10 (b): the Cartesian command shaped before resolution."""
        return self.command.step(twist)

    def memory(self) -> ShapingMemory | None:
        """The shaping state at this instant, or None when nothing of a command is still being shaped (a model
        restarting from an earlier instant puts it back with :meth:`recall`)."""
        f = self.command.filter
        if f is None or f.settled:
            return None
        history, head = f.memory()
        return ShapingMemory(f, history, head, self.ramped.copy(), self.unshaped.copy())

    def recall(self, memory: ShapingMemory) -> None:
        """Puts back a :meth:`memory`; nothing changes if the design has changed since."""
        f = self.command.filter
        if f is not memory.design or f is None:
            return
        f.recall(memory.history, memory.head)
        self.ramped = memory.ramped.copy()
        self.unshaped = memory.unshaped.copy()

    def resume(self, rates: np.ndarray) -> None:
        """As if ``rates`` (RMS joint order) had been commanded for the whole sequence: a model restarting the RMS
        mid-move in a joint-drive mode carries on at them instead of ramping up again from rest."""
        self.ramped = np.asarray(rates, dtype=float).copy()
        self.command.prime(self.ramped)
