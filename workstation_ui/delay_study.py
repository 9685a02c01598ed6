"""A robot and a station joined by a deterministic delayed link on one manual clock, for predictor tests
and bench/delay_tracking.py: no threads, no sockets, so delayed operation can be studied faster than real
time and reproducibly. The live system uses :mod:`server.link` on the bus instead.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from server.bridge.mapping import state_message
from server.bridge.verbs import INPUT_APPLY, VerbContext, decode_input, execute
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.sim import SimLoop
from server.sim.exceptions import SimError
from server.sim.world import World
from workstation_ui.predictor import Predictor


class DelayedRobot:
    """The robot side (a real :class:`SimLoop`) seen through ``d_up``/``d_down``, with the station's
    :class:`Predictor` fed exactly what a station would feed it. Commands and inputs reach the robot through
    the robot side's own dispatch (:mod:`server.bridge.verbs`), without authority; what it refuses is
    counted in :attr:`refused`.

    Args:
        world: The robot's world (reset here); the predictor builds its own.
        d_up: Uplink delay, s.
        d_down: Downlink delay, s.
        state_rate_hz: Telemetry rate.
    """

    def __init__(self, world: World, d_up: float, d_down: float, state_rate_hz: float = 60.0) -> None:
        world.reset()
        self.t = 1000.0
        self.d_up, self.d_down = d_up, d_down
        self.robot = SimLoop(world)
        self.pred = Predictor(clock=lambda: self.t)
        self._up: deque[tuple[float, Callable[[], None]]] = deque()
        self._down: deque[tuple[float, msg.State]] = deque()
        self._period = 1.0 / state_rate_hz
        self._next_state = self.t
        self.seq = 0
        self.truth: list[tuple[float, np.ndarray]] = []
        self.discretes: dict[str, bool] = {}
        self.refused: Counter[str] = Counter()
        self.step_s: list[float] = []
        """Wall time of each predictor step that did not re-synchronise (s)."""
        self.resync_s: list[float] = []
        """Wall time of each predictor step that re-synchronised: the re-sync and its replay (s)."""
        self.delayed: msg.State = self._publish()

    def command(self, verb: str, body: dict[str, Any], *, predicted: bool = True) -> None:
        """The station sends a command (``predicted=False``: someone else did, unknown to the predictor)."""
        if predicted:
            self.pred.on_command(verb, body, sent_at=self.t)
        self._up.append((self.t + self.d_up, lambda: self._robot_command(verb, dict(body))))

    def send_input(self, device: str, body: dict[str, Any]) -> None:
        """The station streams one input sample.

        Raises:
            KeyError: For an unknown input device.
        """
        if device not in msg.INPUTS:
            raise KeyError(f"unknown input device {device!r}")
        self.pred.on_input(device, body, sent_at=self.t)
        self._up.append((self.t + self.d_up, lambda: self._robot_input(device, body)))

    def _robot_command(self, verb: str, body: dict[str, Any]) -> None:
        try:
            outcome = execute(VerbContext(self.robot, self.discretes), verb, body)
        except (ProtocolError, SimError):
            self.refused[verb] += 1  # as the node would: the command changes nothing
            return
        if outcome.discretes is not None:
            self.discretes = outcome.discretes

    def _robot_input(self, device: str, body: dict[str, Any]) -> None:
        try:
            INPUT_APPLY[device](self.robot, decode_input(device, body))
        except (ProtocolError, SimError):
            self.refused[device] += 1

    def disturb(self, fn: Callable[[SimLoop], None]) -> None:
        """Something happens to the robot that no station commanded."""
        fn(self.robot)

    def _publish(self) -> msg.State:
        self.seq += 1
        link = {"delay_up_s": self.d_up, "delay_down_s": self.d_down, "jitter_s": 0.0, "loss": 0.0,
                "video_bps": 0.0, "in_flight": 0}
        state = state_message(self.robot.snapshot(), self.seq, None, wall_time=self.t, link=link)
        self._down.append((self.t + self.d_down, state))
        return state

    def run(self, seconds: float, each: Callable[[], None] | None = None, dt: float = 0.01,
            predict: bool = True) -> None:
        """Advances everything by ``seconds`` in ``dt`` steps; ``each`` runs after every step (the
        operator)."""
        for _ in range(int(round(seconds / dt))):
            self.t += dt
            while self._up and self._up[0][0] <= self.t + 1e-9:
                self._up.popleft()[1]()
            self.robot.tick(dt)
            self.truth.append((self.t, self.robot.world.q()))
            if self.t + 1e-9 >= self._next_state:
                self._publish()
                self._next_state += self._period
            while self._down and self._down[0][0] <= self.t + 1e-9:
                self.delayed = self._down.popleft()[1]
                self.pred.on_state(self.delayed)
            if predict:
                resyncs, start = self.pred.resyncs, time.perf_counter()
                self.pred.step(now=self.t)
                (self.step_s if self.pred.resyncs == resyncs else self.resync_s).append(time.perf_counter() - start)
            if each is not None:
                each()

    def truth_at(self, t: float) -> np.ndarray:
        """The robot's actual joint positions at robot time ``t`` (nearest step)."""
        times = np.fromiter((tt for tt, _ in self.truth), float, len(self.truth))
        return self.truth[int(np.argmin(np.abs(times - t)))][1]
