"""Composition root of the robot side: the only place with threads, pacing and bus sessions."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported: headless, CPU only

from server.bridge.node import SimNode  # noqa: E402
from server.protocol.bus import Bus  # noqa: E402
from server.protocol.keys import DEFAULT_PREFIX, Keys  # noqa: E402
from server.sim.loop import SimLoop  # noqa: E402

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobotSideSettings:
    """Rates of the robot side.

    Attributes:
        tick_hz: Wall-clock rate of the loop thread; each tick advances the sim by the wall time passed.
        state_rate_hz: Telemetry rate (>= 50 Hz by contract).
        max_catch_up_s: After a stall longer than this, the sim drops the lost time instead of racing.
    """

    tick_hz: float = 100.0
    state_rate_hz: float = 60.0
    max_catch_up_s: float = 0.1
    prefix: str = DEFAULT_PREFIX


class RobotSide:
    """Runs a :class:`SimNode` on a bus in real time on its own thread.

    Args:
        bus: The bus to serve on; the caller owns it and closes it after :meth:`stop`.
        settings: Rates.
        loop: A prepared sim loop (a fresh one by default).
    """

    def __init__(self, bus: Bus, settings: RobotSideSettings | None = None, loop: SimLoop | None = None) -> None:
        self.settings = settings or RobotSideSettings()
        self.loop = loop or SimLoop()
        self.node = SimNode(self.loop, bus, Keys(self.settings.prefix), self.settings.state_rate_hz)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.wall_elapsed = 0.0
        self.sim_elapsed = 0.0
        self.dropped_s = 0.0

    def start(self) -> RobotSide:
        self._thread = threading.Thread(target=self._run, name="robot-side", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.node.close()

    def __enter__(self) -> RobotSide:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def real_time_factor(self) -> float:
        return self.sim_elapsed / self.wall_elapsed if self.wall_elapsed > 0 else 0.0

    def _run(self) -> None:
        period = 1.0 / self.settings.tick_hz
        start = last = time.monotonic()
        next_wake = start + period
        while not self._stop.is_set():
            now = time.monotonic()
            dt = now - last
            last = now
            if dt > self.settings.max_catch_up_s:
                self.dropped_s += dt - self.settings.max_catch_up_s
                dt = self.settings.max_catch_up_s
            t0 = self.loop.sim_time
            try:
                self.node.step(dt)
            except Exception:  # the loop must outlive any bug in one tick; it is logged, never silent
                _log.exception("robot-side tick failed")
            self.sim_elapsed += self.loop.sim_time - t0
            self.wall_elapsed = time.monotonic() - start
            # Pace with sleep, never a busy wait: a spinning thread starves Zenoh's callback threads
            # of the GIL (STACK-NOTES, Zenoh GIL pitfall).
            next_wake += period
            delay = next_wake - time.monotonic()
            if delay > 0:
                self._stop.wait(delay)
            else:
                next_wake = time.monotonic()


def build_parser() -> argparse.ArgumentParser:
    from server.protocol.zenoh_bus import DEFAULT_ENDPOINT, add_zenoh_arguments

    parser = argparse.ArgumentParser(prog="fts-workstation sim", description="Run the robot side only.")
    parser.add_argument("--prefix", default=DEFAULT_PREFIX, help="key prefix (default %(default)s)")
    parser.add_argument("--state-rate", type=float, default=60.0, help="telemetry rate in Hz")
    add_zenoh_arguments(parser, default_listen=(DEFAULT_ENDPOINT,))
    return parser


def wait_for_signal() -> None:
    """Blocks until SIGINT or SIGTERM."""
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    done.wait()


def main(argv: list[str] | None = None) -> int:
    from server.protocol.zenoh_bus import ZenohBus, settings_from_args

    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    bus = ZenohBus(settings_from_args(args))
    side = RobotSide(bus, RobotSideSettings(state_rate_hz=args.state_rate, prefix=args.prefix)).start()
    _log.info("robot side running; zenoh listen=%s connect=%s", bus.settings.listen, bus.settings.connect)
    try:
        wait_for_signal()
    finally:
        side.stop()
        bus.close()
    return 0
