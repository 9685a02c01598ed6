"""Force reflection on the bus: ``<prefix>/feedback/<device>`` for every force-reflecting hand controller (seed
WH-30: "a high data rate for force-reflective hand controllers"; MC-10: reflection through the hand controller's
Jacobian), at its own rate, through the link like all telemetry (docs/bus.md, "Force and torque";
docs/devices.md, "Force reflection").

The loop thread takes only copies (:meth:`FeedbackStream.capture`: each device's sensor, its wrench row and the
two frames); scaling, encoding and the puts happen where the state's do (:meth:`FeedbackStream.emit`, on the
publisher thread when there is one)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys
from server.protocol.vocabulary import MASTER_DEVICES
from server.sim.force import FeedbackDevice, reflect
from server.sim.loop import SimLoop
from server.sim.modes import HC_MODES

MASTER_ARMS = {device: arm for arm, device in MASTER_DEVICES.items()}
"""Each mini-master's arm (the contract's own pairing)."""
IDLE_PERIOD_S = 0.1
"""How often a device that drives nothing gets its zeros (sim seconds)."""


class FeedbackJob(NamedTuple):
    """One round of feedback, copied on the loop thread."""

    sim_time: float
    rows: tuple[tuple[FeedbackDevice, str | None, np.ndarray | None, np.ndarray | None, np.ndarray | None], ...]


class FeedbackStream:
    """Which arm each device reflects and in which axes; a round every ``1 / rate_hz`` of sim time.

    - ``minimaster/left`` and ``minimaster/right`` reflect their arm's wrist sensor while that arm is in
      ``teleop`` (they drive it), in the FTS body frame (the frame a master's motion maps to);
    - ``thc`` and ``rhc`` reflect the sensor of the arm the hand controllers fly while it is in a hand-controller
      mode (the RMS's end-effector sensor for the RMS), in the hand controllers' frame (the axes their deflections
      are in, ``fts/state`` ``poses.hc_frame``);
    - any other time a device drives nothing and gets zeros, so a device that was pushing back lets go: in the
      first round after it stops driving, then every :data:`IDLE_PERIOD_S` (a keep-alive inside a driver's 0.2 s
      staleness, docs/devices.md), not every round: four puts a tick of zeros cost the robot side more than the
      rest of the stream.
    """

    def __init__(self, loop: SimLoop, bus: Bus, keys: Keys, rate_hz: float = 100.0,
                 clock: Callable[[], float] = time.time) -> None:
        self.loop = loop
        self.bus = bus
        self.keys = keys
        self.rate_hz = rate_hz
        self._clock = clock
        self.devices = dict(loop.force.feedback_devices)
        self._keys = {device: keys.feedback(device) for device in self.devices}
        self._next = loop.sim_time
        self._idle_next = dict.fromkeys(self.devices, -math.inf)  # sim time of an idle device's next keep-alive
        self._driving = dict.fromkeys(self.devices, False)
        self._any_driving = False
        self._idle_due = -math.inf  # the earliest keep-alive due
        self.seq = 0
        m = loop.world.model
        self._body_site = m.site("fts_body").id
        self._frame_site = dict(loop.force.sensing.frame_site)

    @property
    def enabled(self) -> bool:
        return self.rate_hz > 0 and bool(self.devices)

    def due(self) -> bool:
        # Half a period of slack: the rate is the tick rate, so without it a tick that lands a little early (the
        # loop's pacing jitter) would find its round not yet due and skip it, and the stream would run under rate.
        if not self.enabled or self.loop.sim_time + 0.5 / self.rate_hz + 1e-9 < self._next:
            return False
        if self._any_driving or self.loop.sim_time + 1e-9 >= self._idle_due:
            return True
        if not self._drives_something():
            self._skip_round()  # nobody drives an arm and no keep-alive is due: no round to take
            return False
        return True

    def _arm_of(self, device: str) -> str | None:
        """The arm ``device`` drives now: a master's own arm in teleop, the hand controllers' arm in one of its
        hand-controller modes; None when it drives nothing."""
        modes = self.loop.modes
        master_arm = MASTER_ARMS.get(device)
        if master_arm is not None:
            return master_arm if modes.get(master_arm) == "teleop" else None
        hc_arm = self.loop.rate_modes.hc.arm
        return hc_arm if hc_arm is not None and modes.get(hc_arm) in HC_MODES.get(hc_arm, ()) else None

    def _drives_something(self) -> bool:
        return any(self._arm_of(device) is not None for device in self.devices)

    def _skip_round(self) -> None:
        period = 1.0 / self.rate_hz
        while self._next <= self.loop.sim_time + 0.5 * period + 1e-9:  # skip missed slots, never burst
            self._next += period

    def capture(self) -> FeedbackJob:
        """The loop-thread half: each device's sensor, wrench and frames, copied; schedules the next round."""
        loop = self.loop
        self._skip_round()
        d = loop.world.data
        force = loop.force
        now = loop.sim_time
        wrenches: np.ndarray | None = None
        hc_axes: np.ndarray | None = None
        rows = []
        for device, dev in self.devices.items():
            sensor = force.sensor_of(self._arm_of(device))
            if sensor is None:
                if self._driving[device] or now + 1e-9 >= self._idle_next[device]:
                    rows.append((dev, None, None, None, None))
                    self._idle_next[device] = now + IDLE_PERIOD_S
                self._driving[device] = False
                continue
            self._driving[device] = True
            if dev.axes == "hc":
                if hc_axes is None:
                    hc_axes = loop.rate_modes.hc_frame_pose_world(loop.modes)[0]
                axes = hc_axes
            else:
                axes = d.site_xmat[self._body_site].reshape(3, 3).copy()
            if wrenches is None:
                wrenches = force.sensing.wrenches()
            r_tool = d.site_xmat[self._frame_site[sensor]].reshape(3, 3).copy()
            rows.append((dev, sensor, wrenches[force.sensing.names.index(sensor)], r_tool, axes))
        self._any_driving = any(self._driving.values())
        self._idle_due = min((self._idle_next[dev] for dev, driving in self._driving.items() if not driving),
                             default=math.inf)
        return FeedbackJob(now, tuple(rows))

    def emit(self, job: FeedbackJob) -> None:
        """Scales, encodes and puts one round (any thread)."""
        wall = self._clock()
        self.seq += 1  # one per round: a driver sees a gap in its own stream as a lost round
        for dev, sensor, wrench, r_tool, axes in job.rows:
            out = reflect(dev, sensor, wrench, r_tool, axes)
            force, torque = out["force"], out["torque"]
            if not math.isfinite(sum(force) + sum(torque)):  # type: ignore[arg-type]
                raise ProtocolError(f"feedback for {dev.device}: non-finite wrench from {sensor}")
            message = msg.ForceFeedback(dev.device, self.seq, job.sim_time, wall, out["sensor"],  # type: ignore[arg-type]
                                        force, torque, out["scale"], out["torque_scale"],  # type: ignore[arg-type]
                                        bool(out["saturated"]))
            # Checked above (a null sensor would send codec's own check walking the message every time).
            self.bus.put(self._keys[dev.device], codec.encode(message, assume_finite=True))
