"""``fts-client metrics FILE...``: a recording's run metrics as a table, CSV or JSON (docs/recording.md, "Run
metrics"). Reads the files here and needs no bus.

The metrics are always recomputed from the recorded messages, so a recording made before a definition changed
reads with today's; the ``<prefix>/metrics`` message the recorder wrote is only compared with them, and a
difference is said (not hidden).
"""

from __future__ import annotations

import argparse
import sys

from recording.metrics import RunMetrics, format_table, rows, to_csv
from recording.reader import RecordingError, open_recording
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.cli import Subcommand
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys

COMPARE_IGNORES = frozenset({"states"})
"""Not compared with the recorded report: a rotation re-logs the latest state at the new file's start (so
Foxglove shows it), which the reader returns and the recorder's own metrics never saw."""


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="MCAP files or directories of rotated files")
    p.add_argument("--csv", metavar="OUT", help="also write the metrics as CSV (metric,key,value,unit) to OUT; "
                                                "'-' for standard output")
    p.add_argument("--json", action="store_true", help="print the RunMetrics message as JSON instead of the table")


def start(args: argparse.Namespace) -> int:
    keys = Keys(args.prefix)
    try:
        recording = open_recording(args.files)
    except (RecordingError, OSError) as exc:
        print(f"fts-client metrics: {exc}", file=sys.stderr)
        return 2
    metrics = RunMetrics(keys)
    recorded: msg.RunMetrics | None = None
    for m in recording.messages:
        if m.topic == keys.metrics:
            try:
                recorded = codec.decode(msg.RunMetrics, m.payload)
            except ProtocolError:
                recorded = None
            continue
        metrics.feed(m)
    report = metrics.report()
    if args.json:
        print(codec.encode(report).decode())
    else:
        for path in recording.truncated:
            print(f"{path}: its writer did not finish it; read up to its last whole chunk")
        print(format_table(report))
        if metrics.bad:
            print("skipped (did not decode): " + ", ".join(f"{t} {n}" for t, n in sorted(metrics.bad.items())))
    if recorded is not None:
        diffs = differences(recorded, report)
        if diffs:
            print(f"note: the metrics recorded in the file differ from these, recomputed: {'; '.join(diffs)}",
                  file=sys.stderr if args.json else sys.stdout)
    if args.csv is not None:
        text = to_csv(report)
        if args.csv == "-":
            sys.stdout.write(text)
        else:
            try:
                with open(args.csv, "w", newline="") as f:
                    f.write(text)
            except OSError as exc:
                print(f"fts-client metrics: cannot write {args.csv}: {exc.strerror or exc}", file=sys.stderr)
                return 2
    return 0


def differences(recorded: msg.RunMetrics, computed: msg.RunMetrics) -> list[str]:
    """``metric[key] recorded X, recomputed Y`` for each row that differs (past float rounding)."""
    old = {(metric, key): value for metric, key, value, _ in rows(recorded) if metric not in COMPARE_IGNORES}
    new = {(metric, key): value for metric, key, value, _ in rows(computed) if metric not in COMPARE_IGNORES}
    out = []
    for name in sorted(old.keys() | new.keys()):
        a, b = old.get(name), new.get(name)
        if isinstance(a, float) and isinstance(b, float) and abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b)):
            continue
        if a != b:
            metric, key = name
            out.append(f"{metric}{f'[{key}]' if key else ''} recorded {a}, recomputed {b}")
    return out


METRICS = Subcommand("metrics", "a recording's run metrics (task time, move-and-wait, limits, C&W, clearance, "
                                "wrench, procedure steps) as a table, --csv or --json (needs no workstation)",
                     configure, start)
