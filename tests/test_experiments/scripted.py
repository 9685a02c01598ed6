"""A session driven on a manual clock, with a tool that follows the target at a chosen offset: every metric of a
run is then known by hand (RMS = the offset, exactly)."""

from __future__ import annotations

from pathlib import Path

from experiments import protocol
from experiments.session import Session
from server.protocol import messages as msg

T0 = 1_800_000_000.0
"""The session's wall-clock start (2027-01-15 08:00:00 UTC)."""
RATE_HZ = 30.0
"""The station's refresh."""

SMALL = """
name = "small"
description = "two conditions, one practice each"
subject = "S01"
seed = 3
practice = 1
duration_s = 6.0
countdown_s = 1.0
scored_from_s = 1.0
zeta = 0.5

[target]
max_hz = 0.2
amplitude_m = [0.04, 0.08]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0

[[trials]]
loop_delay_s = 2.0
predictor = true
"""


class Clock:
    def __init__(self, t: float = T0) -> None:
        self.t = t

    def advance(self, dt: float) -> float:
        self.t += dt
        return self.t


def small_session(root: Path | None = None, text: str = SMALL, filter_tau: float = 0.25) -> Session:
    return Session(protocol.parse(text), "", "afd", T0, root=root, protocol_text=text,
                   filter_tau_per_round_trip=filter_tau)


def run_once(session: Session, clock: Clock, offset_m: float, command: float = 0.5) -> msg.ExperimentRun:
    """One whole run from START to its close: the tool sits ``offset_m`` from the target at every instant, and
    its telemetry arrives at once (stamped when the sample is taken)."""
    run = session.begin(clock.t)
    clock.advance(session.protocol.countdown_s)
    session.start_running(clock.t)
    dt = 1.0 / RATE_HZ
    while not session.time_up(clock.t):
        x = session.target_at(clock.t) + offset_m
        session.tool(clock.t, x)
        session.sample(clock.t, session.target_at(clock.t), x, command)
        clock.advance(dt)
    session.end_running(clock.t)
    while not session.settled(clock.t, downlink_s=run.condition.loop_delay_s / 2):
        session.tool(clock.t, session.target_at(clock.t) + offset_m)
        clock.advance(dt)
    return session.close(clock.t)
