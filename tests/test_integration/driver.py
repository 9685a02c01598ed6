"""A misbehaving or dying client for robustness tests: ``python -m tests.test_integration.driver``.

- ``flood``: 1 kHz hand-controller samples plus garbage, unknown devices and oversized payloads.
- ``drive``: takes command authority as ``--station`` and streams a THC deflection at 50 Hz until killed.
"""

from __future__ import annotations

import argparse
import json
import time

from server.protocol import messages as m
from server.protocol.client import Client


def flood(client: Client, seconds: float) -> int:
    bus, keys = client.bus, client.keys
    junk = [b"{oops", b'{"v": [NaN, 0, 0]}', b'{"v": [5, 0, 0]}', b"\xff" * 64, b"[" * 5000,
            json.dumps({"v": [0, 0, 0], "pad": "x" * 1_000_000}).encode()]
    sent = 0
    end = time.monotonic() + seconds
    next_t = time.monotonic()
    while time.monotonic() < end:
        bus.put(keys.station_input(client.sender, "thc"), json.dumps({"v": [0.0, 0.0, 0.0]}).encode())
        bus.put(keys.station_input(client.sender, "rhc"), junk[sent % len(junk)])
        bus.put(keys.station_input(client.sender, "no_such_device"), b"{}")
        sent += 1
        next_t += 0.001
        delay = next_t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return sent


def drive(client: Client) -> None:
    client.authority("request")
    client.cmd("mode", arm="rms", mode="orbiter_unloaded")
    print("driving", flush=True)
    while True:
        client.send_input("thc", m.TranslationInput(v=(0.0, 0.0, 0.5)))
        client.send_input("rhc", m.RotationInput(w=(0.0, 0.0, 0.0)))
        time.sleep(0.02)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=("flood", "drive"))
    parser.add_argument("--connect", required=True)
    parser.add_argument("--station", default=None)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    with Client(connect=[args.connect], station=args.station, timeout=5.0) as client:
        if args.mode == "flood":
            print(f"flooded {flood(client, args.seconds)}", flush=True)
        else:
            drive(client)


if __name__ == "__main__":
    main()
