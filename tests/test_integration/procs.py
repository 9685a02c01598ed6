"""Start project processes for integration tests and stop them by their own handles."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def python_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONUNBUFFERED"] = "1"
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
def robot_side(log: Path, *args: str, timeout: float = 3.0) -> Iterator[tuple[str, object, subprocess.Popen]]:
    """A robot side (``python -m server``) on a free loopback port, with ``args``; yields its endpoint, a
    connected Client (``timeout`` for replies) and the process, once the first state has arrived."""
    from server.protocol.client import Client
    from tests.conftest import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with running(["server", "--zenoh-listen", endpoint, *args], log) as proc:
        with Client(connect=[endpoint], timeout=timeout) as client:
            try:
                client.wait_for_state(timeout=60.0)
            except Exception:
                raise AssertionError(f"sim did not start:\n{log.read_text()}") from None
            yield endpoint, client, proc

