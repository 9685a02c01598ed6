"""``fts-client experiment`` without a bus: ``report`` on a session folder written by a real
:class:`experiments.session.Session` on a manual clock (the table, the PNGs, JSON), a bad folder refused; ``run``'s
argument errors refused before any bus is opened. The scripted subject on a real station is
tests/test_integration/test_experiment_zenoh.py. ``report`` needs experiments/report.py (the "report" branch, on
main since its merge)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments import protocol
from experiments.session import Session
from fts_workstation.client import main

T0 = 1_800_000_000.0
PROTOCOL = """
name = "cli-test"
subject = "S07"
seed = 5
practice = 1
duration_s = 4.0
countdown_s = 0.0
scored_from_s = 1.0

[target]
max_hz = 0.2
amplitude_m = [0.04, 0.08]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0

[[trials]]
loop_delay_s = 1.0
"""
RATINGS = ("satisfactory", "marginal", "unsatisfactory", "marginal")


def write_session(root: Path) -> Path:
    """Four runs (two conditions, a practice run each) with a tool that trails the target by 0.2 s more each run;
    every run rated. Returns the session's folder."""
    session = Session(protocol.parse(PROTOCOL), "", "afd", T0, root=root, protocol_text=PROTOCOL)
    now = T0
    for i, rating in enumerate(RATINGS):
        session.begin(now)
        session.start_running(now)
        lag = 0.2 * (i + 1)
        while not session.time_up(now):
            x = session.target_at(now - lag)
            session.tool(now, x)
            session.sample(now, session.target_at(now), x, 0.3)
            now += 1 / 30
        session.end_running(now)
        while not session.settled(now, downlink_s=0.0):
            session.tool(now, session.target_at(now - lag))
            now += 1 / 30
        session.close(now)
        session.rate(rating, f"run {i + 1}")  # type: ignore[arg-type]
    assert session.phase == "done" and session.folder is not None
    return session.folder


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_session(tmp_path_factory.mktemp("sessions"))


@pytest.fixture
def no_bus(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fails the test if the command opens a Zenoh session."""
    from server.protocol import zenoh_bus

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the command opened a bus")

    monkeypatch.setattr(zenoh_bus, "ZenohBus", refuse)


def test_report_prints_the_session_and_writes_its_figures(folder: Path, tmp_path: Path, no_bus: None,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "figures"
    assert main(["experiment", "report", str(folder), "--png", str(out)]) == 0
    printed = capsys.readouterr().out
    assert str(folder) in printed
    for rating in set(RATINGS):
        assert rating in printed or rating[0].upper() in printed
    written = [Path(line.removeprefix("wrote ")) for line in printed.splitlines() if line.startswith("wrote ")]
    assert written and all(p.parent == out and p.suffix == ".png" for p in written)
    assert {p.name for p in written} >= {"summary.png", "run-01.png", "run-04.png"}
    for p in written:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000


def test_report_png_defaults_to_the_sessions_folder(folder: Path, no_bus: None,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "report", str(folder), "--png"]) == 0
    assert (folder / "summary.png").is_file()
    assert f"wrote {folder / 'summary.png'}" in capsys.readouterr().out


def test_report_json_is_the_session_and_its_summary(folder: Path, no_bus: None,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "report", str(folder), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["session"]["protocol"] == "cli-test" and data["session"]["subject"] == "S07"
    assert [r["rating"] for r in data["session"]["runs"]] == list(RATINGS)
    assert sorted(row["loop_delay_s"] for row in data["summary"]) == [0.0, 1.0]
    assert all(row["runs"] == 1 for row in data["summary"])  # one kept run per condition


@pytest.mark.parametrize("what", ["missing", "empty", "broken"])
def test_report_of_a_folder_that_is_not_a_session_exits_2_naming_it(what: str, tmp_path: Path, no_bus: None,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "not-a-session"
    if what != "missing":
        bad.mkdir()
    if what == "broken":
        (bad / "session.json").write_text('{"protocol": 3}')
    assert main(["experiment", "report", str(bad)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("fts-client experiment report: ") and str(bad) in captured.err


@pytest.mark.parametrize(("args", "message"), [
    (["--protocol", "no-such"], "--protocol 'no-such' is not in the library (ms05, quick"),
    (["--file", "/nonexistent/p.toml"], "cannot read it"),
    (["--protocol", "quick", "--subject-id", "a b"], "--subject-id 'a b': letters, digits"),
    (["--protocol", "quick", "--reaction", "nan"], "--reaction must be within 0..5 s"),
])
def test_run_argument_errors_exit_2_before_any_bus(args: list[str], message: str, no_bus: None,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["experiment", "run", *args]) == 2
    assert message in capsys.readouterr().err


def test_run_refuses_a_bad_protocol_file_naming_the_field(tmp_path: Path, no_bus: None,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PROTOCOL.replace("loop_delay_s = 1.0", "loop_delay_s = 99.0"))
    assert main(["experiment", "run", "--file", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "trials[1].loop_delay_s" in err and str(bad) in err


@pytest.mark.parametrize("args", [[], ["--protocol", "quick", "--file", "x.toml"],
                                  ["--protocol", "quick", "--operator", "chase"]])
def test_run_usage_errors_exit_2(args: list[str], no_bus: None) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["experiment", "run", *args])
    assert exc.value.code == 2
