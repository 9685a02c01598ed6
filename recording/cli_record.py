"""``fts-client record``: a station's inputs to a JSON-lines file for ``fts-client replay`` (``FILE``), or every
bus message to MCAP (``--mcap FILE``) with the same recorder as ``fts-workstation --record`` (docs/recording.md).

A client records what reaches it, at its end of the link: pointed at a remote workstation it records what that
workstation's stations see.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from server.protocol.cli import Runner, Subcommand

if TYPE_CHECKING:
    from recording.recorder import RecordSettings
    from server.protocol.client import Client

INPUTS_SECONDS = 10.0
"""How long the JSON-lines input recording listens without ``--seconds``."""


def _fail(message: str) -> int:
    print(f"fts-client record: {message}", file=sys.stderr)
    return 2


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", nargs="?", type=Path, default=None,
                        help="record every station's inputs (fts/station/*/input/**) to this JSON-lines file, "
                             "for fts-client replay")
    parser.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                        help="record every bus message (state, info, video, commands, inputs, logs) to this MCAP "
                             "file instead")
    parser.add_argument("--seconds", type=float, default=None, metavar="S",
                        help=f"how long to record (default {INPUTS_SECONDS:g} s for inputs; with --mcap until "
                             "interrupted)")
    parser.add_argument("--no-video", action="store_true", help="with --mcap: leave the camera frames out")
    parser.add_argument("--max-mb", type=float, default=None, metavar="N",
                        help="with --mcap: start a new file (FILE-002.mcap, ...) after N MiB (default: one file)")


def _start(args: argparse.Namespace) -> int | Runner:
    if (args.file is None) == (args.mcap is None):
        return _fail("give a FILE (inputs, JSON lines) or --mcap FILE (everything), one of the two")
    if args.seconds is not None and not (math.isfinite(args.seconds) and args.seconds > 0):
        return _fail(f"--seconds {args.seconds:g}: must be a positive number of seconds")
    if args.mcap is None:
        if args.no_video or args.max_mb is not None:
            return _fail("--no-video and --max-mb apply to --mcap only")
        return lambda client: _record_inputs(client, args.file, args.seconds or INPUTS_SECONDS)
    from recording.recorder import MIB, RecordSettings

    if args.max_mb is not None and not (math.isfinite(args.max_mb) and args.max_mb >= 0.0625):
        return _fail(f"--max-mb {args.max_mb:g}: at least 0.0625 (64 KiB)")
    settings = RecordSettings(path=args.mcap, max_bytes=None if args.max_mb is None else int(args.max_mb * MIB),
                              max_seconds=None, video=not args.no_video)
    return lambda client: _record_mcap(client, settings, args.seconds)


def _record_inputs(client: Client, path: Path, seconds: float) -> int:
    from server.protocol.replay import record

    print(f"recorded {record(client.bus, path, seconds, client.keys)} samples", flush=True)
    return 0


def _record_mcap(client: Client, settings: RecordSettings, seconds: float | None) -> int:
    from recording.recorder import Recorder, RecorderError

    try:
        recorder = Recorder(client.bus, client.keys, record=settings).start()
    except RecorderError as exc:
        return _fail(str(exc))
    print(f"recording to {settings.path}" + ("" if seconds is None else f" for {seconds:g} s")
          + " (Ctrl-C stops)", flush=True)
    try:
        deadline = math.inf if seconds is None else time.monotonic() + seconds
        while time.monotonic() < deadline and recorder.status().error is None:
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))
    except KeyboardInterrupt:
        pass  # the way to end an open-ended recording: close the file properly
    finally:
        status = recorder.stop()
    files = ", ".join(str(f) for f in status.files)
    print(f"recorded {status.messages} messages to {files}"
          + (f" ({status.dropped} dropped: the writer fell behind)" if status.dropped else ""), flush=True)
    if status.error is not None:
        print(f"fts-client record: {status.error}", file=sys.stderr)
        return 1
    return 0


RECORD = Subcommand("record", "record every station's inputs to a JSON-lines file for replay (FILE), or every bus "
                    "message to MCAP (--mcap FILE; docs/recording.md)", _configure, _start)
