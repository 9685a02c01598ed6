"""``fts-client drive``: run a device driver (docs/devices.md).

Everything a user can get wrong (the mapping, a device node, the events file, an option) is checked before
the bus is opened and reported as one line naming it, with exit code 2; ``--list`` needs no workstation.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from devices.driver import DEFAULT_RATE_HZ, ClientOutputs, Driver, run
from devices.evdev_io import DeviceError, DeviceSource, EvdevSource, list_lines, load_events
from devices.mapping import SHIPPED, SOURCE_ID, Mapping, MappingError, load_mapping
from server.protocol.cli import Runner, Subcommand

if TYPE_CHECKING:
    from server.protocol.client import Client

MIN_RATE_HZ, MAX_RATE_HZ = 10.0, 500.0
"""The robot side holds an arm after 0.2 s without a sample: below 10 Hz a jittery stream would trip it."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mapping", action="append", metavar="FILE|NAME",
                        help=f"mapping TOML file, or a shipped one: {', '.join(SHIPPED)} (repeatable: each device "
                             "takes the first whose `match` names it)")
    parser.add_argument("--source", metavar="ID", default=None,
                        help="the samples' source id (default the mapping's `source`); the robot side sees "
                             "<station>/<ID>")
    parser.add_argument("--device", action="append", default=[], metavar="PATH",
                        help="drive this event node whatever its name (repeatable; default every device a "
                             "mapping's `match` names)")
    parser.add_argument("--rate", type=float, default=DEFAULT_RATE_HZ,
                        help=f"samples per second per stream while a device is present (default {DEFAULT_RATE_HZ:g})")
    parser.add_argument("--events", metavar="FILE", default=None,
                        help='replay a JSON-lines file of events ({"t", "type", "code", "value"}) as virtual '
                             "devices instead of reading /dev/input")
    parser.add_argument("--list", action="store_true", help="print the devices found with their axes and exit")


def _fail(message: str) -> int:
    print(f"fts-client drive: {message}", file=sys.stderr)
    return 2


def start(args: argparse.Namespace) -> int | Runner:
    """Checks the command line and the files and nodes it names; the drive itself runs on the client."""
    try:
        source: DeviceSource
        if args.events is not None:
            if args.device:
                return _fail("--events replays virtual devices: leave out --device")
            source = load_events(args.events)
        else:
            for path in args.device:
                if not Path(path).exists():
                    return _fail(f"--device {path}: no such device node")
            source = EvdevSource(paths=args.device)
        if args.list:
            print("\n".join(list_lines(source)), flush=True)
            return 0
        if not args.mapping:
            return _fail(f"--mapping FILE|NAME is required (shipped: {', '.join(SHIPPED)}), or --list")
        mappings = [load_mapping(spec) for spec in args.mapping]
        if args.source is not None and not SOURCE_ID.match(args.source):
            return _fail(f"--source {args.source!r}: use 1 to 64 letters, digits, '_', '-' or '.'")
        if not (math.isfinite(args.rate) and MIN_RATE_HZ <= args.rate <= MAX_RATE_HZ):
            return _fail(f"--rate {args.rate:g}: must be {MIN_RATE_HZ:g} to {MAX_RATE_HZ:g} Hz (the robot side "
                         "holds an arm after 0.2 s without a sample)")
        for path in args.device:
            source.open(path).close()  # an unreadable node is the user's to fix now, not a line later
    except (MappingError, DeviceError) as exc:
        return _fail(str(exc))

    def drive(client: Client) -> int:
        return _drive(client, mappings, source, args)

    return drive


def _drive(client: Client, mappings: list[Mapping], source: DeviceSource, args: argparse.Namespace) -> int:
    def say(line: str) -> None:
        print(line, flush=True)

    # The first state says the session reaches the robot side: samples put before that can be lost, and a
    # replayed file would start without it. No state: main's BusTimeout, exit 3.
    client.wait_for_state(timeout=args.timeout)
    station = client.sender
    say(f"drive: station {station}, {args.rate:g} Hz, mappings: {', '.join(m.name for m in mappings)}")
    outputs = ClientOutputs(client, say)
    driver = Driver(mappings, source, outputs, source_id=args.source, forced=args.device, say=say)
    driver.rescan(driver.clock())
    if not driver.channels:
        say("drive: no matching device yet; waiting for one (hot-plug)" if not source.finite
            else "drive: the events file has no device with an axis or button of the mapping")
        if source.finite:
            return 1
    stop = threading.Event()
    try:
        run(driver, args.rate, stop)
    finally:
        stop.set()
        driver.close()
        outputs.flush()
        outputs.close()
    return 0


DRIVE = Subcommand("drive", "run a device driver: joysticks, gamepads and 6-DOF mice through evdev (docs/devices.md)",
                   configure, start)
