"""Start project processes for integration tests and stop them by their own handles."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from server.protocol.client import Client

ROOT = Path(__file__).resolve().parents[2]


def assert_nothing_reaches(stranger: Client) -> None:
    """A session the robot side refused (no or bad credentials, no valid certificate): no state, no info, and
    its E-STOP reaches nobody."""
    import pytest

    from server.protocol import BusTimeout

    with pytest.raises(BusTimeout):
        stranger.wait_for_state(timeout=1.5)
    with pytest.raises(BusTimeout):
        stranger.info()
    with pytest.raises(BusTimeout):
        stranger.cmd("estop")


@dataclass
class Topology:
    """A robot side reached directly or through a router, as the access-control and TLS tests run it."""

    name: str
    endpoint: str  # where stations and observers connect: the robot side itself, or the router
    mode: str  # their Zenoh mode: peers to a listening robot side, clients of a router
    station: Client  # station afd (its user or its certificate), open for the whole module
    log: Path

# ``python -m`` arguments of the ``fts-workstation`` roles (fts_workstation/cli.py).
EMBEDDED = ("fts_workstation",)
SIM = ("fts_workstation", "sim")
STATION = ("fts_workstation", "station")


def python_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONUNBUFFERED"] = "1"
    # This checkout's packages first, whichever checkout the virtualenv's editable install maps: a child
    # must run the code under test (and find a top-level package the install does not know yet).
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


@contextmanager
def running(args: Sequence[str], log: Path) -> Iterator[subprocess.Popen]:
    """Runs ``python -m <args>`` with output to ``log``; terminates it (then kills) on exit."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=python_env(), stdout=out,
                                stderr=subprocess.STDOUT)
        try:
            yield proc
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)


def run_cli(args: Sequence[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=python_env(), capture_output=True,
                          text=True, timeout=timeout, check=False)


def wait_for(predicate, timeout: float, what: str) -> None:  # noqa: ANN001
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@contextmanager
def sim_process(log: Path, *args: str) -> Iterator[tuple[str, subprocess.Popen]]:
    """The robot side in another process (``fts-workstation sim``, with ``args``) listening on a free loopback
    endpoint; yields the endpoint and the process as soon as it runs (it may not publish yet)."""
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with running([*SIM, "--zenoh-listen", endpoint, *args], log) as proc:
        yield endpoint, proc


@contextmanager
def robot_side(log: Path, *args: str, timeout: float = 3.0) -> Iterator[tuple[str, object, subprocess.Popen]]:
    """:func:`sim_process` with a connected Client (``timeout`` for replies); yields the endpoint, the client
    and the process once the first state has arrived (else fails with the robot side's log)."""
    from server.protocol.client import Client

    with sim_process(log, *args) as (endpoint, proc):
        with Client(connect=[endpoint], timeout=timeout) as client:
            try:
                client.wait_for_state(timeout=60.0)
            except Exception:
                raise AssertionError(f"sim did not start:\n{log.read_text()}") from None
            yield endpoint, client, proc



ROUTER = ("tests.test_integration.zenoh_router",)


@contextmanager
def router_process(log: Path, endpoint: str, timeout: float = 20.0) -> Iterator[subprocess.Popen]:
    """A Zenoh router in its own process listening on ``endpoint`` (so a test can kill it: a crash, not a
    goodbye); yields it once it listens."""
    with running([*ROUTER, endpoint], log) as proc:
        wait_for(lambda: "router listening" in log.read_text() or proc.poll() is not None, timeout, "the router")
        if proc.poll() is not None:
            raise AssertionError(f"the router exited:\n{log.read_text()}")
        yield proc


def kill(proc: subprocess.Popen) -> None:
    """SIGKILL and reap: the process dies as in a crash, with no chance to say goodbye on the bus."""
    proc.kill()
    proc.wait(timeout=10)


def station_args(station_id: str, connect: str, port: int, *extra: str, listen: str | None = None,
                 mode: str | None = None) -> list[str]:
    """``python -m`` arguments of a station process (``fts-workstation station``) connecting to ``connect``,
    its page on ``port``; ``listen`` also lets peers (a test's client) reach it directly, ``mode`` is its
    Zenoh mode (``client`` behind a router)."""
    args = [*STATION, "--station-id", station_id, "--connect", connect, "--port", str(port)]
    if listen is not None:
        args += ["--zenoh-listen", listen]
    if mode is not None:
        args += ["--zenoh-mode", mode]
    return [*args, *extra]


@contextmanager
def bus_client(connect: Sequence[str], *, mode: str = "peer", station: str | None = None,
               timeout: float = 3.0) -> Iterator[Client]:
    """A :class:`~server.protocol.client.Client` on its own Zenoh session in ``mode`` (``client`` behind a
    router; ``Client(connect=...)`` is always a peer), closed with its session."""
    from server.protocol.client import Client
    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

    bus = ZenohBus(ZenohSettings(mode=mode, connect=tuple(connect)))
    try:
        with Client(bus=bus, station=station, timeout=timeout) as client:
            yield client
    finally:
        bus.close()
