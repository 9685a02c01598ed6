"""Shared fixtures: free loopback ports, Zenoh settings, artefact folder."""

from __future__ import annotations

import fcntl
import itertools
import os
import random
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ARTIFACTS = Path(__file__).resolve().parent.parent / "artifacts"


# Ports handed out come from a block of their own per xdist worker, below the kernel's ephemeral range
# (/proc/sys/net/ipv4/ip_local_port_range, 32768-60999 by default), and in turn within it. A port picked by bind(0)
# and released could be picked again by the other worker, or taken as the local end of any outgoing connection
# (every Zenoh session makes some), before the process it is meant for binds it; and viser silently serves on the
# next port when its own is taken (STACK-NOTES s.1), so a page test could reach another test's workstation.
_PORT_BASE = 20000
_PORT_BLOCK = 1500  # ports a worker cycles through before it comes back to one: longer than any TIME_WAIT
_PORT_WORKERS = 8  # blocks below 32000


def _port_block() -> range:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # gw0, gw1, ...; unset without xdist
    index = int(worker[2:]) + 1 if worker.startswith("gw") and worker[2:].isdigit() else 0
    start = _PORT_BASE + (index % _PORT_WORKERS) * _PORT_BLOCK
    return range(start, start + _PORT_BLOCK)


_block = _port_block()
# Another run (another checkout's suite on the same machine) may use the same block: start at a place of our own.
_turns = itertools.count(random.Random(os.getpid()).randrange(len(_block)))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now and that no other caller in this run is handed (see above): the
    next one of this worker's block that a plain bind (no SO_REUSEADDR, so not one in TIME_WAIT either) takes."""
    for _ in range(len(_block)):
        port = _block[next(_turns) % len(_block)]
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        return port
    raise RuntimeError(f"no free port in {_block.start}-{_block.stop - 1}")


@pytest.fixture
def zenoh_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


# A module marked `solo` measures wall-clock rates or delays (a loop keeping real time, a stream's rate, a link's
# delay): under xdist it runs while the other worker runs nothing, so the suite's own load is not what it measures.
# Each worker holds a lock on one file of this run from the set-up of a module's first test to the tear-down of its
# last (where its module fixtures stop): shared for a module, exclusive for a solo one. A worker holds one module's
# lock at a time, so no two workers wait on each other. It is taken around pytest-timeout's own wrapper, so a wait
# for the other worker's module does not count toward a test's timeout.
#
# A browser module (marked `browser`) also holds a second lock, exclusive: two headless chromiums on software WebGL and
# their two workstations took both cores between them, and real-time waits ran out (the suite's first runs on two
# workers). So one browser module runs at a time, beside the other worker's unit and bus tests. The locks are always
# taken in the same order (the machine's, then the browser's), so two workers never wait on each other.
class _Held:
    """The module this worker holds the locks for, and the lock files."""

    module: pytest.Module | None = None
    lock: IO[str] | None = None
    browser: IO[str] | None = None


def _module_of(item: pytest.Item | None) -> pytest.Module | None:
    return None if item is None else item.getparent(pytest.Module)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    if "PYTEST_XDIST_WORKER" not in os.environ:
        yield
        return
    module = _module_of(item)
    if _Held.lock is None or _Held.module is not module:
        # Each worker's base temp is <run's temp>/popen-gw<N>: its parent is this run's, shared by its workers.
        path = item.config._tmp_path_factory.getbasetemp().parent / "machine.lock"  # noqa: SLF001
        lock = path.open("a")
        solo = module is not None and module.get_closest_marker("solo") is not None
        fcntl.flock(lock, fcntl.LOCK_EX if solo else fcntl.LOCK_SH)
        _Held.module, _Held.lock = module, lock
        if module is not None and module.get_closest_marker("browser") is not None:
            _Held.browser = path.with_name("browser.lock").open("a")
            fcntl.flock(_Held.browser, fcntl.LOCK_EX)
    try:
        yield
    finally:
        if _module_of(nextitem) is not module and _Held.lock is not None:
            for held in (_Held.browser, _Held.lock):
                if held is not None:
                    fcntl.flock(held, fcntl.LOCK_UN)
                    held.close()
            _Held.module, _Held.lock, _Held.browser = None, None, None
