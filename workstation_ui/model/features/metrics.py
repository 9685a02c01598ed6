"""The run metrics as the station shows them (issue 18 item 4; docs/recording.md, "Run metrics"): the live
metrics of the run so far, a NEW RUN that starts them again, and a summary of each procedure run as it ends
(outcome, time per step, move-and-wait), put before the operator without being asked.

The station hears less than a recorder: the refresh takes only the newest state (about 30 of the 60 a second),
so a caution shorter than a refresh can be missed and the times are good to a refresh period; ``fts-client
metrics`` on a recording gives the exact figures. Inputs come from every station and driver
(``<prefix>/station/*/input/**``): the bus thread only queues them (:meth:`RunMetricsDisplay.queue_input`),
and the refresh, the one thread that changes the model, feeds them in order before each state. Every time is
the station's wall clock when the message arrived.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from recording.metrics import RunMetrics, procedure_line
from recording.model import BusMessage
from server.protocol import messages as msg
from server.protocol.keys import Keys
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore

INPUT_QUEUE = 4096
"""Input samples kept between two refreshes: five devices at 50 Hz need about 10; a flood drops the oldest."""


@dataclass(frozen=True)
class Summary:
    """One ended procedure run, as the station announces it."""

    seq: int
    """Counts summaries since the station started: a view shows each new one once."""
    headline: str
    """``procedure oru_changeout: completed in 52.3 s, move-and-wait 40 %``."""
    ok: bool
    """It completed."""
    lines: tuple[str, ...]
    """Its message if it did not complete, then one line per step: ``3  12.5 s  Seat: Insert the ORU``."""


class RunMetricsDisplay(Feature):
    """The live run metrics and the summary of each procedure run as it ends.

    Args:
        core: The station's core (its wall clock stamps what arrives).
        keys: The bus's key prefix.
    """

    def __init__(self, core: StationCore, keys: Keys | None = None) -> None:
        self.core = core
        self.keys = keys or Keys()
        self.metrics = RunMetrics(self.keys)
        self._inputs: deque[BusMessage] = deque(maxlen=INPUT_QUEUE)
        self.summary: Summary | None = None
        self._summaries = 0
        self.run_started: float = core.wall_clock()

    # --- what arrives ------------------------------------------------------------------------------------

    def queue_input(self, key: str, payload: bytes) -> None:
        """An input sample heard on ``key``; safe from the bus thread (appending to a deque is atomic)."""
        self._inputs.append(BusMessage(_ns(self.core.wall_clock()), key, payload))

    def on_info(self, info: msg.Info) -> None:
        self.metrics.feed_info(info)

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        pending = []
        while self._inputs:
            pending.append(self._inputs.popleft())
        for sample in sorted(pending, key=lambda m: m.log_time_ns):
            self.metrics.feed(sample)
        # Read after the queue is emptied, so every sample fed was stamped before the state is.
        report = self.metrics.feed_state(_ns(self.core.wall_clock()), state)
        if report is not None and report.procedures:
            self._announce(report.procedures[-1])

    # --- operator actions ----------------------------------------------------------------------------------

    def new_run(self) -> None:
        """NEW RUN: forgets the metrics so far (a run under way counts again from its next status)."""
        self.metrics.reset()
        self._inputs.clear()
        self.summary = None
        self.run_started = self.core.wall_clock()
        self.core.note("run metrics: new run")
        self.core.bump()

    # --- what the view shows ---------------------------------------------------------------------------------

    def report(self) -> msg.RunMetrics:
        return self.metrics.report()

    def live_rows(self) -> list[tuple[str, str]]:
        """(label, value) rows of the run so far, for the METRICS folder."""
        r = self.report()
        rows = [("Task time", _s(r.task_time_s)),
                ("Move-and-wait", "--" if r.move_and_wait_fraction is None else
                 f"{100 * r.move_and_wait_fraction:.0f} % (wait {_s(r.wait_s)}, move {_s(r.move_s)})"),
                ("At rate limit", _s(r.limit_time_s.get("rate", 0.0))),
                ("At joint limit", _s(r.limit_time_s.get("joint", 0.0)))]
        rows += [(f"Min clearance {arm}", f"{d:.2f} m") for arm, d in r.min_clearance_m.items()]
        rows += [(f"Peak wrench {sensor}", f"{w.force_n:.1f} N, {w.torque_nm:.2f} N m")
                 for sensor, w in r.peak_wrench.items()]
        onsets = sorted(r.cw_counts.items(), key=lambda kv: (-kv[1], kv[0]))
        rows.append(("C&W onsets", ", ".join(f"{cw} x{n}" for cw, n in onsets) if onsets else "none"))
        rows += [(f"Procedure {i}", procedure_line(p).removeprefix("procedure "))
                 for i, p in enumerate(r.procedures, 1)]
        return rows

    # --- internals ---------------------------------------------------------------------------------------

    def _announce(self, p: msg.ProcedureMetrics) -> None:
        self._summaries += 1
        lines = [p.message] if p.message and p.outcome != "completed" else []
        lines += [f"{s.step}  {_s(s.seconds)}  {s.emove}: {s.title}" for s in p.steps]
        self.summary = Summary(self._summaries, procedure_line(p), p.outcome == "completed", tuple(lines))
        self.core.note(self.summary.headline, ok=self.summary.ok)
        self.core.bump()


def _ns(t: float) -> int:
    return int(round(t * 1e9)) if math.isfinite(t) else 0


def _s(seconds: float) -> str:
    return f"{seconds:.1f} s"
