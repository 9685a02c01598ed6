"""The session report: a session run on a manual clock, then its folder printed and drawn."""

from __future__ import annotations

import re
import struct
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from experiments import files, report
from server.protocol import messages as msg
from tests.test_experiments.scripted import Clock, run_once, small_session

PROTOCOL = """
name = "paper"
description = "three delays"
subject = "P07"
seed = 2
randomise = false
practice = 1
duration_s = 6.0
countdown_s = 1.0
scored_from_s = 1.0
zeta = 0.5

[target]
max_hz = 0.03
amplitude_m = [0.04, 0.08]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0

[[trials]]
loop_delay_s = 2.0
target = { max_hz = 0.2 }

[[trials]]
loop_delay_s = 4.0
predictor = true
practice = 0
"""
# Runs in order: 1-2 at no delay (offsets 2 and 1 cm), 3-4 at 2 s and a 0.2 Hz cap (3 then 5 cm), ABORT, 5 at
# 4 s with the predictor (4 cm).
PLAN = [(0.02, "satisfactory", ""), (0.01, "satisfactory", "easy"), (0.03, "marginal", ""),
        (0.05, "unsatisfactory", "lost it"), (0.04, "marginal", "")]
PNG = b"\x89PNG\r\n\x1a\n"
LOW_DPI = 40


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    s, clock = small_session(tmp_path_factory.mktemp("sessions"), text=PROTOCOL), Clock()
    for n, (offset, rating, comment) in enumerate(PLAN):
        if n == 4:
            s.begin(clock.t)
            s.abort(clock.advance(0.5), "restarted")
        run_once(s, clock, offset)
        s.rate(rating, comment)
    assert s.phase == "done" and s.folder is not None
    return s.folder


def _lines(text: str, start: str) -> list[str]:
    return [line for line in text.splitlines() if line.lstrip().startswith(start)]


def test_load_reads_the_session_and_its_traces(folder: Path) -> None:
    rep = report.load(folder)
    assert rep.folder == folder and rep.session.subject == "P07" and rep.session.protocol == "paper"
    assert [r.run for r in rep.session.runs] == [1, 2, 3, 4, 5, 5]
    assert sorted(rep.traces) == [1, 2, 3, 4, 5]
    assert report.load(str(folder)).session == rep.session


def test_format_report_has_the_session_runs_summary_and_bound(folder: Path) -> None:
    text = report.format_report(report.load(folder))
    assert "protocol  paper: three delays" in text
    assert "subject   P07    station afd    started 2027-01-15 08:00:00 UTC" in text
    assert "damping zeta 0.5" in text and "FILTER tau 0.25 x loop delay" in text
    runs = text[text.index("runs ("):text.index("summary by condition")]
    run_lines = [line for line in runs.splitlines()[2:] if line.strip()]
    assert len(run_lines) == 6
    one, two, three, four, aborted, five = run_lines
    assert one.split()[:4] == ["1", "1", "1/2", "0.0"] and "2.00cm" in one and "satisfactory" in one
    assert two.split()[:4] == ["2", "1", "2/2", "*"] and "1.00cm" in two and "'easy'" in two
    assert "*" in three.split()[:4] and "3.00cm" in three and "marginal" in three
    assert "*" not in four.split()[:4] and "5.00cm" in four and "unsatisfactory: 'lost it'" in four
    assert "aborted" in aborted and "(restarted)" in aborted and "cm" not in aborted
    assert five.split()[:4] == ["5", "3", "1/1", "*"] and "predictor" in five and "4.00cm" in five

    summary = text[text.index("summary by condition"):text.index("stability bound")]
    rows = [line for line in summary.splitlines()[2:] if line.strip()]
    assert len(rows) == 3
    assert "0.0 s none" in rows[0] and "1.00cm" in rows[0] and "Sx1" in rows[0]
    assert "2.0 s none" in rows[1] and "3.00cm" in rows[1] and "Mx1" in rows[1] and "0.096" in rows[1]
    assert "4.0 s predictor" in rows[2] and "4.00cm" in rows[2] and "0.048" in rows[2]

    bound = text[text.index("stability bound"):]
    no_delay, = _lines(bound, "0.0 s")
    assert "no delay: no bound" in no_delay
    two_s, = _lines(bound, "2.0 s")
    # T = 2 s: 0.0962 Hz at zeta 0.5, 0.25/T = 0.125, 1/(2 pi T) = 0.0796, FILTER 0.64/T = 0.3183 = 3.3x;
    # the 0.2 Hz cap is 2.08x the bound: outside, stable only up to T = 0.96 s.
    assert two_s.split()[2:10] == ["0.0962", "0.1250", "0.0796", "0.3183", "3.3x", "0.200", "2.08x", "OUTSIDE"]
    assert "T = 1.0 s" in two_s
    four_s, = _lines(bound, "4.0 s")
    # T = 4 s: 0.0481 Hz; the 0.03 Hz cap is 0.62x the bound, inside: stable up to 6.4 s (the seed's task).
    assert four_s.split()[2:10] == ["0.0481", "0.0625", "0.0398", "0.1592", "3.3x", "0.030", "0.62x", "inside"]
    assert "T = 6.4 s" in four_s


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.fixture(scope="module")
def drawn(folder: Path) -> list[Path]:
    """The session's figures, drawn once (at a low resolution: the tests read their layout, not their detail)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report, "DPI", LOW_DPI)
        return report.write_figures(report.load(folder))


def test_write_figures_writes_pngs_summary_first(folder: Path, drawn: list[Path]) -> None:
    names = [p.name for p in drawn]
    # Run 5 is there once: its aborted attempt left no trace.
    assert names == ["summary.png", "tracks.png", "run-01.png", "run-02.png", "run-03.png", "run-04.png",
                     "run-05.png"]
    assert all(p.parent == folder for p in drawn)  # the session's folder unless told otherwise
    width = int(report.WIDTH_IN * LOW_DPI)
    sizes = {p.name: _png_size(p) for p in drawn}
    assert sizes["summary.png"] == (width, int(4.2 * LOW_DPI))
    assert sizes["tracks.png"] == (width, int((1.0 + 1.8 * 3) * LOW_DPI))  # three conditions stacked
    assert all(sizes[f"run-0{n}.png"] == (width, int(3.8 * LOW_DPI)) for n in range(1, 6))
    assert all(p.stat().st_size > 5_000 for p in drawn)  # drawn, not blank


def test_a_missing_trace_is_named_and_not_drawn(folder: Path, tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(report, "DPI", LOW_DPI)
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("session.json", "run-03.csv", "run-04.csv"):
        (copy / name).write_bytes((folder / name).read_bytes())
    # Only the 2 s condition's runs: run 3 (kept) and run 4; then run 3's trace is lost.
    session = files.read_session(copy)
    files.write_session(copy, msgspec.structs.replace(session, runs=session.runs[2:4]))
    (copy / "run-03.csv").unlink()
    rep = report.load(copy)
    assert sorted(rep.traces) == [4]
    line, = [ln for ln in report.format_report(rep).splitlines() if ln.split()[:1] == ["3"]]
    assert "[trace run-03.csv missing or unreadable]" in line
    out = tmp_path / "figures" / "paper"
    written = report.write_figures(rep, out)
    # No tracks.png: the only kept run has no trace left.
    assert written == [out / "summary.png", out / "run-04.png"]
    assert all(_png_size(p)[0] == int(report.WIDTH_IN * LOW_DPI) for p in written)


def test_a_session_with_nothing_kept_still_has_a_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(report, "DPI", LOW_DPI)
    s = small_session(tmp_path)
    s.begin(0.0)
    s.abort(1.0)
    rep = report.load(s.folder or tmp_path)
    text = report.format_report(rep)
    assert "no kept run yet" in text and "aborted" in text
    assert [p.name for p in report.write_figures(rep)] == ["summary.png"]


def test_without_the_filter_or_metrics_the_report_says_so(tmp_path: Path) -> None:
    cond = msg.ExperimentCondition(condition=1, attempt=1, attempts=1, loop_delay_s=4.0, predictor=False,
                                   filter=True, rate_limit=True, max_hz=0.05, duration_s=60.0, input="thc")
    session = files.SessionFile(protocol="p", subject="S", station="ssf", started_wall_time=0.0, zeta=0.9,
                                runs=(msg.ExperimentRun(run=1, condition=cond, metrics=None, rating="marginal",
                                                        bound_hz=0.0341),))
    files.write_session(tmp_path, session)
    text = report.format_report(report.load(tmp_path))
    assert "FILTER tau off" in text and "started 1970-01-01 00:00:00 UTC" in text
    run, = _lines(text, "1    1")
    assert "filter + rate limit" in run and "nothing scored" in run and "marginal" in run
    assert "no kept run yet" in text
    # T = 4 s at zeta 0.9: arccos(0.9) / (4 sqrt(0.19)) / 2 pi = 0.0412 Hz; the 0.05 Hz cap is outside it.
    line, = _lines(text, "4.0 s")
    assert line.split()[2:10] == ["0.0412", "0.0625", "0.0398", "--", "--", "0.050", "1.21x", "OUTSIDE"]


def test_bad_folders_are_refused_clearly(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such directory"):
        report.load(tmp_path / "absent")
    with pytest.raises(ValueError, match="no session.json"):
        report.load(tmp_path)
    (tmp_path / "session.json").write_text("[]", encoding="utf-8")
    with pytest.raises(ValueError, match="session.json"):
        report.load(tmp_path)


@pytest.mark.parametrize(("change", "field"), [
    ({"zeta": 1.5}, "zeta"),
    ({"zeta": float("nan")}, "zeta"),
    ({"filter_tau_per_round_trip": -0.25}, "filter_tau_per_round_trip"),
    ({"loop_delay_s": -2.0}, "runs[0].condition.loop_delay_s"),
    ({"max_hz": 0.0}, "runs[0].condition.max_hz"),
])
def test_a_session_file_the_report_cannot_use_is_refused_naming_the_field(
        tmp_path: Path, change: dict[str, float], field: str) -> None:
    cond = msg.ExperimentCondition(condition=1, attempt=1, attempts=1, loop_delay_s=2.0, predictor=False,
                                   filter=False, rate_limit=False, max_hz=0.03, duration_s=60.0, input="keys")
    cond = msgspec.structs.replace(cond, **{k: v for k, v in change.items() if k in ("loop_delay_s", "max_hz")})
    session = files.SessionFile(protocol="p", subject="S", station="a", started_wall_time=0.0, zeta=0.5,
                                runs=(msg.ExperimentRun(run=1, condition=cond, metrics=None),))
    session = msgspec.structs.replace(session, **{k: v for k, v in change.items() if k in ("zeta",
                                                                                       "filter_tau_per_round_trip")})
    files.write_session(tmp_path, session)
    with pytest.raises(ValueError, match=re.escape(field)) as caught:
        report.load(tmp_path)
    assert "session.json" in str(caught.value)


def test_an_unwritable_figure_folder_is_refused(folder: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("", encoding="utf-8")
    with pytest.raises(ValueError, match="cannot write the figures there"):
        report.write_figures(report.load(folder), blocker / "figs")


def test_the_report_imports_matplotlib_only_to_draw() -> None:
    # fts-client and the station import the report; matplotlib costs a second to import.
    code = "import sys, experiments.report; assert 'matplotlib' not in sys.modules, 'matplotlib imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[2])
