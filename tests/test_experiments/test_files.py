"""A session's files: traces and session.json round trip; a broken file is refused with where it broke."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from experiments import files
from experiments.metrics import Trace
from server.protocol import messages as msg


def _trace() -> Trace:
    tr = Trace()
    tr.append(0.0, 0.0, 0.001, 0.0)
    tr.append(0.0333333, 0.0123456789, -0.25, 0.5, 0.01, 0.02)
    tr.append(0.0666667, -0.1, 1e-9, -1.0, math.nan, 0.03)
    return tr


def test_a_trace_round_trips_with_what_the_display_did_not_show(tmp_path: Path) -> None:
    path = tmp_path / files.trace_name(3)
    assert path.name == "run-03.csv"
    files.write_trace(path, _trace())
    lines = path.read_text(encoding="utf-8").splitlines()
    assert lines[0] == ",".join(files.COLUMNS)
    assert lines[1] == "0,0,0.001,0,,"
    back = files.read_trace(path)
    original = _trace()
    for column in ("t", "target", "tool", "command", "target_seen", "tool_seen"):
        got, want = getattr(back, column), getattr(original, column)
        assert len(got) == 3
        for g, w in zip(got, want, strict=True):
            assert (math.isnan(g) and math.isnan(w)) or g == pytest.approx(w, rel=1e-5, abs=1e-12)
    assert not list(tmp_path.glob("*.tmp"))  # written through a temporary file, renamed


@pytest.mark.parametrize(("text", "where"), [
    ("t,target,tool\n", "header"),
    ("", "header"),
    (",".join(files.COLUMNS) + "\n0,0,0,0,,\n1,2,3\n", ":3: 3 columns"),
    (",".join(files.COLUMNS) + "\n0,0,zero,0,,\n", ":2: not a number"),
])
def test_a_bad_csv_is_refused(tmp_path: Path, text: str, where: str) -> None:
    path = tmp_path / "run-01.csv"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=where) as caught:
        files.read_trace(path)
    assert str(path) in str(caught.value)


def _run(n: int, csv: str | None) -> msg.ExperimentRun:
    cond = msg.ExperimentCondition(condition=1, attempt=n, attempts=2, loop_delay_s=2.0, predictor=True,
                                   filter=False, rate_limit=False, max_hz=0.03, duration_s=60.0, input="keys")
    return msg.ExperimentRun(run=n, condition=cond, metrics=None, csv=csv, rating="marginal", comment="é ok")


def test_session_json_round_trips_and_skips_missing_traces(tmp_path: Path) -> None:
    session = files.SessionFile(protocol="ms05", subject="S01", station="afd", started_wall_time=1.8e9, zeta=0.5,
                                runs=(_run(1, "run-01.csv"), _run(2, "run-02.csv"), _run(3, None)),
                                filter_tau_per_round_trip=0.25)
    files.write_session(tmp_path, session)
    assert files.read_session(tmp_path) == session
    files.write_trace(tmp_path / "run-01.csv", _trace())
    (tmp_path / "run-02.csv").write_text("broken\n", encoding="utf-8")
    traces = files.read_traces(tmp_path, session)
    assert list(traces) == [1] and len(traces[1]) == 3


def test_folder_names_sort_by_time() -> None:
    assert files.folder_name("S01", 1_800_000_000.0) == "S01-20270115T080000"
    assert files.folder_name("", 0.0) == "subject-19700101T000000"


@pytest.mark.parametrize(("content", "problem"), [
    (None, "no session.json"),
    (b"{not json", "not JSON"),
    (b'{"protocol": "x"}', "missing required field"),
    (b'{"protocol": "x", "subject": "s", "station": "a", "started_wall_time": 0, "zeta": 0.5, "extra": 1}',
     "unknown field"),
])
def test_a_bad_session_file_is_refused(tmp_path: Path, content: bytes | None, problem: str) -> None:
    if content is not None:
        (tmp_path / files.SESSION_FILE).write_bytes(content)
    with pytest.raises(ValueError, match=problem):
        files.read_session(tmp_path)
