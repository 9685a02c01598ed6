"""A session's folder (docs/experiments.md, "What is recorded"): ``protocol.toml`` (the protocol as run),
``session.json`` (the session and every run ended so far: condition, metrics, rating, comment) and one CSV trace
per run (``run-NN.csv``: time, target, tool, command and what the display showed). ``session.json`` is rewritten
whole after each run (to a temporary file, then renamed), so a session cut short leaves every run it finished.
"""

from __future__ import annotations

import csv
import math
import os
import time
from pathlib import Path

import msgspec

from experiments.metrics import Trace
from server.protocol import messages as msg

SESSION_FILE = "session.json"
PROTOCOL_FILE = "protocol.toml"
FORMAT = 1
COLUMNS = ("t_s", "target_m", "tool_m", "command", "target_seen_m", "tool_seen_m")


class SessionFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``session.json``."""

    protocol: str
    subject: str
    station: str
    started_wall_time: float
    zeta: float
    """The damping the runs' ``bound_hz`` is reported at."""
    runs: tuple[msg.ExperimentRun, ...] = ()
    description: str = ""
    axis: str = "y"
    arm: str = "fts_left"
    filter_tau_per_round_trip: float = 0.0
    """The station's FILTER rule (time constant / loop delay), so the report draws its corner."""
    format: int = FORMAT


def folder_name(subject: str, wall_time: float) -> str:
    """``<subject>-<UTC YYYYmmddTHHMMSS>``: one folder per session, sorted by time."""
    return f"{subject or 'subject'}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime(wall_time))}"


def trace_name(run: int) -> str:
    return f"run-{run:02d}.csv"


def write_trace(path: Path, trace: Trace) -> None:
    """One run's trace as CSV (a header row, then a row per sample; what the display showed is empty where it
    showed nothing)."""
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for row in zip(trace.t, trace.target, trace.tool, trace.command, trace.target_seen, trace.tool_seen,
                       strict=True):
            w.writerow(["" if not math.isfinite(v) else f"{v:.6g}" for v in row])
    os.replace(tmp, path)


def read_trace(path: Path) -> Trace:
    """A trace written by :func:`write_trace`.

    Raises:
        ValueError: For a file whose header or rows are not a trace's.
    """
    trace = Trace()
    with path.open(newline="", encoding="utf-8") as f:
        rows = csv.reader(f)
        header = tuple(next(rows, ()))
        if header != COLUMNS:
            raise ValueError(f"{path}: header {header!r} is not {COLUMNS!r}")
        for n, row in enumerate(rows, 2):
            if len(row) != len(COLUMNS):
                raise ValueError(f"{path}:{n}: {len(row)} columns, expected {len(COLUMNS)}")
            try:
                values = [float(v) if v else math.nan for v in row]
            except ValueError:
                raise ValueError(f"{path}:{n}: not a number in {row!r}") from None
            trace.append(*values)
    return trace


def write_session(folder: Path, session: SessionFile) -> None:
    tmp = folder / (SESSION_FILE + ".tmp")
    tmp.write_bytes(msgspec.json.format(msgspec.json.encode(session), indent=2))
    os.replace(tmp, folder / SESSION_FILE)


def read_session(folder: str | Path) -> SessionFile:
    """A session's ``session.json``.

    Raises:
        ValueError: For a folder without one, or one that is not a session's.
    """
    path = Path(folder) / SESSION_FILE
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"{folder}: no {SESSION_FILE} ({exc.strerror})") from None
    try:
        return msgspec.json.decode(data, type=SessionFile)
    except msgspec.ValidationError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except msgspec.DecodeError as exc:
        raise ValueError(f"{path}: not JSON: {exc}") from None


def read_traces(folder: str | Path, session: SessionFile) -> dict[int, Trace]:
    """Every run's trace that is there, by run number (a missing or broken file is left out)."""
    out: dict[int, Trace] = {}
    for run in session.runs:
        if run.csv is None:
            continue
        try:
            out[run.run] = read_trace(Path(folder) / run.csv)
        except (OSError, ValueError):
            continue
    return out
