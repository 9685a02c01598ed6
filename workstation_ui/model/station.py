"""StationModel: what one workstation knows and shows, and the commands its controls send.

All mutation happens on the station loop's thread: views and bus callbacks call :meth:`post` or hand in
telemetry, and :meth:`poll` applies them at a fixed point of each refresh (ARCHITECTURE.md section 2).
"""

from __future__ import annotations

import math
import queue
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from server.protocol import messages as msg
from workstation_ui.model.commands import CommandSink

STALE_AFTER_S = 0.5
"""Telemetry older than this marks the link stale on the panel (assumption; ~25 missed states)."""


@dataclass(frozen=True)
class JointRow:
    """One line of the joint readout: position and rate in display units, and where q sits in its travel."""

    name: str
    group: str
    q: float  # deg for hinges, mm for slides
    qd: float  # deg/s or mm/s
    unit: str
    fraction: float | None  # 0 at the lower limit, 1 at the upper; None until limits are known


@dataclass(frozen=True)
class LogEntry:
    wall_time: float
    text: str
    ok: bool


class StationModel:
    """The station's state: latest telemetry, joint metadata, command log.

    Args:
        station_id: This station's id, stamped on every command it sends.
        sink: Where commands go.
        clock: Monotonic clock, injectable for tests.
    """

    def __init__(self, station_id: str, sink: CommandSink, clock: Callable[[], float] = time.monotonic) -> None:
        self.station_id = station_id
        self._sink = sink
        self._clock = clock
        self._inbox: queue.SimpleQueue[Callable[[], None]] = queue.SimpleQueue()
        self.state: msg.State | None = None
        self.state_received_at: float | None = None
        self.info: msg.Info | None = None
        self._joint_info: dict[str, msg.JointInfo] = {}
        self.log: deque[LogEntry] = deque(maxlen=200)
        self.revision = 0  # bumps on every change a view should redraw

    # --- inputs from the bus ---------------------------------------------------------------------------

    def apply_state(self, state: msg.State, received_at: float | None = None) -> None:
        last = self.state
        if last is not None and state.seq <= last.seq and state.wall_time <= last.wall_time:
            return  # a late duplicate; a lower seq stamped later means the robot side restarted
        self.state = state
        self.state_received_at = self._clock() if received_at is None else received_at
        self.revision += 1

    def apply_info(self, info: msg.Info) -> None:
        self.info = info
        self._joint_info = {j.name: j for j in info.joints}
        self.revision += 1

    # --- inputs from views (any thread) ----------------------------------------------------------------

    def post(self, action: Callable[[], Any]) -> None:
        """Queues an operator action for the next :meth:`poll`; safe from any thread."""
        self._inbox.put(action)

    def poll(self) -> None:
        """Runs queued actions; called by the station loop."""
        while True:
            try:
                action = self._inbox.get_nowait()
            except queue.Empty:
                return
            action()

    # --- operator actions -------------------------------------------------------------------------------

    def press_estop(self) -> Future[msg.Reply]:
        return self._send("estop", {})

    def press_reset(self) -> Future[msg.Reply]:
        return self._send("reset", {})

    def set_joint_target(self, joint: str, q: float) -> Future[msg.Reply]:
        return self._send("joint_target", {"joint": joint, "q": q})

    # --- what views show ------------------------------------------------------------------------------

    @property
    def estop_active(self) -> bool:
        return bool(self.state and self.state.estop)

    def telemetry_age(self) -> float | None:
        if self.state_received_at is None:
            return None
        return max(0.0, self._clock() - self.state_received_at)

    def link_ok(self) -> bool:
        age = self.telemetry_age()
        return age is not None and age < STALE_AFTER_S

    def joint_rows(self, names: Sequence[str] | None = None) -> list[JointRow]:
        if self.state is None:
            return []
        rows = []
        for name, sample in self.state.joints.items():
            if names is not None and name not in names:
                continue
            info = self._joint_info.get(name)
            slide = info is not None and info.kind == "slide"
            scale, unit = (1000.0, "mm") if slide else (180.0 / math.pi, "deg")
            fraction = None
            if info is not None and info.upper > info.lower:
                fraction = min(1.0, max(0.0, (sample.q - info.lower) / (info.upper - info.lower)))
            group = info.group if info is not None else name.split("_")[0]
            rows.append(JointRow(name, group, sample.q * scale, sample.qd * scale, unit, fraction))
        return rows

    def _send(self, verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        body = {**body, "station": self.station_id}
        future = self._sink.send(verb, body)
        # The reply lands on a bus thread; log it via the inbox so the log is only touched in poll().
        future.add_done_callback(lambda f: self.post(lambda: self._record(verb, f.result())))
        return future

    def _record(self, verb: str, reply: msg.Reply) -> None:
        text = f"{verb.upper()}: " + ("ok" if reply.ok else f"REFUSED: {reply.error}")
        self.log.append(LogEntry(time.time(), text, reply.ok))
        self.revision += 1
