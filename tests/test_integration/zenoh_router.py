"""A Zenoh router in a process of its own, for fault tests that kill it: ``python -m
tests.test_integration.zenoh_router ENDPOINT``. zenohd is not installed here; a router-mode session runs the
same routing code. Loopback only, scouting off (ZenohSettings' defaults)."""

from __future__ import annotations

import sys

from fts_workstation.cli import wait_for_signal
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings


def main() -> None:
    endpoint = sys.argv[1]
    bus = ZenohBus(ZenohSettings(mode="router", listen=(endpoint,)))
    print(f"router listening on {endpoint}", flush=True)
    try:
        wait_for_signal()  # SIGTERM from the test's cleanup; a fault test SIGKILLs it instead
    finally:
        bus.close()


if __name__ == "__main__":
    main()
