"""``fts-client play FILE... [--speed S] [--fast] [--from T] [--to T]``: a recording back onto the bus
(docs/recording.md, "Replay"), with its timing or as fast as possible, for headless tests and scripts.

The player is the robot side while it plays: it serves the recording's ``<prefix>/info``, answers the ``replay``
verb (a station on the bus shows the timeline and drives it) and refuses every other verb, read-only. A file that
cannot be read is one line and exit 2, before the bus opens.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from typing import TYPE_CHECKING

from recording.player import Player
from recording.reader import Recording, RecordingError, open_recording
from server.protocol import messages as msg
from server.protocol.bus import Bus
from server.protocol.cli import Runner, Subcommand

if TYPE_CHECKING:
    from server.protocol.client import Client

SETTLE_S = 0.5
"""Wait this long after connecting before the first put: a Zenoh session learns the others' subscriptions
just after it opens, and what it puts before that reaches nobody."""
DRAIN_S = 0.3
"""And this long after the last put before the session closes, so the last messages leave the process."""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="MCAP files or directories of them, played as one")
    parser.add_argument("--speed", type=float, default=1.0,
                        help=f"playback speed ({', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}; default 1)")
    parser.add_argument("--fast", action="store_true", help="ignore the timing: put everything as fast as possible")
    parser.add_argument("--from", dest="start", type=float, default=0.0, metavar="T",
                        help="start T seconds into the recording (the latest state, panels... before it go first)")
    parser.add_argument("--to", dest="end", type=float, default=None, metavar="T",
                        help="stop T seconds into the recording (default its end)")


def _fail(text: str) -> int:
    print(f"fts-client play: {text}", file=sys.stderr)
    return 2


def start(args: argparse.Namespace) -> int | Runner:
    if args.speed not in msg.REPLAY_SPEEDS:
        return _fail(f"--speed {args.speed:g}: one of {', '.join(f'{s:g}' for s in msg.REPLAY_SPEEDS)}")
    for name, value in (("--from", args.start), ("--to", args.end)):
        if value is not None and not (math.isfinite(value) and value >= 0):
            return _fail(f"{name} {value:g}: seconds from the recording's start, >= 0")
    if args.end is not None and args.end < args.start:
        return _fail(f"--to {args.end:g} is before --from {args.start:g}")
    try:
        recording = open_recording(args.files)
    except (RecordingError, OSError) as exc:
        return _fail(str(exc))
    if not recording.messages:
        return _fail(f"{', '.join(args.files)}: no messages to play")

    def run(client: Client) -> int:
        return play(client, recording, args)

    return run


def lossless_bus(bus: Bus, prefix: str) -> Bus | None:
    """A second session like ``bus``'s whose puts under ``prefix`` block instead of dropping, or None for a bus
    without Zenoh settings (a MemoryBus drops nothing).

    The bus drops what a congested link cannot take at once, for telemetry that is latest-wins; with express
    puts a Zenoh link queues two messages, so a burst of a recording's same-instant messages (a state and the
    four feedback streams) loses some whenever the sender's network thread is a millisecond late. A replay is
    for analysis: every message must arrive. The session's class is the given bus's own, so this module needs
    no Zenoh import (the recording package stays off it).
    """
    settings = getattr(bus, "settings", None)
    if settings is None or not dataclasses.is_dataclass(settings) or not hasattr(settings, "extra"):
        return None
    block = [{"key_exprs": [f"{prefix}/**"], "config": {"congestion_control": "block"}}]
    extra = {**settings.extra, "qos/publication": json.dumps(block)}
    return type(bus)(dataclasses.replace(settings, extra=extra))  # type: ignore[call-arg]


def play(client: Client, recording: Recording, args: argparse.Namespace) -> int:
    own = lossless_bus(client.bus, client.keys.prefix)
    bus = own or client.bus
    time.sleep(SETTLE_S)
    player = Player(bus, recording, client.keys, speed=args.speed, fast=args.fast, start_s=args.start,
                    end_s=args.end)
    t0 = time.monotonic()
    player.start()
    try:
        player.wait()
        time.sleep(DRAIN_S)
    except KeyboardInterrupt:
        pass
    finally:
        player.stop()
        if own is not None:
            own.close()
    stats = player.stats()
    print(f"played {stats.sent} messages of {player.name} ({stats.position_s - args.start:.1f} s of the recording) "
          f"in {time.monotonic() - t0 - DRAIN_S:.1f} s", flush=True)
    return 0


PLAY = Subcommand("play", "put a recording (MCAP) back on the bus with its timing or --fast, as its robot side "
                  "(docs/recording.md)", configure, start)
