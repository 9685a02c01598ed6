"""A whole session on a manual clock: its phases, the kept attempt, ABORT, wrong-phase actions, its folder."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from experiments import files
from experiments.session import Session, SessionError
from tests.test_experiments.scripted import T0, Clock, run_once, small_session


def _state(s: Session) -> tuple[object, ...]:
    return (s.phase, s.index, len(s.results), s.message, s.run_start, s.current)


def test_a_whole_session_walks_its_phases_and_keeps_the_least_rms(tmp_path: Path) -> None:
    s, clock = small_session(tmp_path), Clock()
    assert s.phase == "ready" and len(s.plan) == 4 and s.subject == "S01"
    first = s.current
    assert first is not None and first.run == 1 and first.condition.attempt == 1

    s.begin(clock.t)
    assert s.phase == "countdown" and s.countdown_left(clock.t) == pytest.approx(1.0)
    clock.advance(1.0)
    s.start_running(clock.t)
    assert s.phase == "running" and s.run_start == clock.t and s.motion is not None
    # The target is the run's motion from the run's start.
    assert s.target_at(clock.t + 3.0) == s.motion.position(3.0)
    assert not s.time_up(clock.t + 5.9) and s.time_up(clock.t + 6.0)
    s.abort(clock.t)  # one trip through ABORT before the real runs

    rated = []
    for offset, rating in ((0.02, "marginal"), (0.01, "satisfactory"), (0.015, "marginal"), (0.03, "unsatisfactory")):
        closed = run_once(s, clock, offset)
        assert s.phase == "rating"
        m = closed.metrics
        assert m is not None
        assert m.rms_error_m == pytest.approx(offset, rel=1e-6)
        # The command held at 0.5 all run: moving throughout, never waiting, never at the limit.
        assert (m.move_and_wait_fraction, m.limit_fraction) == (0.0, 0.0)
        assert m.scored_s == pytest.approx(5.0, abs=2 / 30)  # whole samples of the 30 Hz refresh
        rated.append(s.rate(rating, f"  offset {offset}  "))
    assert s.phase == "done" and s.current is None
    assert [r.comment for r in rated] == ["offset 0.02", "offset 0.01", "offset 0.015", "offset 0.03"]

    # Run 1 aborted once, then the four runs; the kept attempt of each condition is its least RMS.
    results = s.results
    assert [(r.run, r.aborted) for r in results] == [(1, True), (1, False), (2, False), (3, False), (4, False)]
    kept = {(r.condition.condition, r.condition.attempt) for r in s.kept()}
    by_run = {r.run: r for r in results if not r.aborted}
    assert kept == {(by_run[2].condition.condition, 2), (by_run[3].condition.condition, 1)}
    assert by_run[2].condition.condition == by_run[1].condition.condition != by_run[3].condition.condition
    # The bound and the FILTER's corner for the delayed condition, none for the undelayed one.
    for r in by_run.values():
        if r.condition.loop_delay_s == 2.0:
            assert r.bound_hz == pytest.approx(0.096225, rel=1e-4)
            assert r.filter_corner_hz == pytest.approx(1 / (2 * math.pi * 0.5))
        else:
            assert r.bound_hz is None and r.filter_corner_hz is None


def test_the_kept_attempt_moves_to_a_better_practice_run() -> None:
    s, clock = small_session(), Clock()
    run_once(s, clock, 0.01)
    s.rate("satisfactory")
    assert [r.kept for r in s.results] == [True]
    run_once(s, clock, 0.02)
    s.rate("marginal")
    assert [r.kept for r in s.results] == [True, False]


def test_abort_during_a_run_records_it_and_sets_out_the_same_run() -> None:
    s, clock = small_session(), Clock()
    for phase in ("countdown", "running", "settling"):
        s.begin(clock.t)
        if phase != "countdown":
            clock.advance(1.0)
            s.start_running(clock.t)
        if phase == "settling":
            clock.advance(6.0)
            s.end_running(clock.t)
        assert s.phase == phase
        dropped = s.abort(clock.advance(0.5), "subject sneezed")
        assert dropped is not None and dropped.aborted and dropped.metrics is None
        assert dropped.comment == "subject sneezed" and not dropped.kept
        assert s.phase == "ready" and s.index == 0 and s.current is not None and s.current.run == 1
    assert [r.run for r in s.results] == [1, 1, 1]
    # The run still goes on to be scored.
    closed = run_once(s, clock, 0.01)
    assert closed.run == 1 and closed.metrics is not None


@pytest.mark.parametrize("when", ["ready", "rating"])
def test_abort_between_runs_ends_the_session(when: str) -> None:
    s, clock = small_session(), Clock()
    if when == "rating":
        run_once(s, clock, 0.01)
    assert s.abort(clock.t) is None
    done = 1 if when == "rating" else 0
    assert s.phase == "done" and f"ended: {done} of 4 runs done" in s.message
    # A run waiting for its rating was whole: it stays in the book, unrated (its trace is written).
    assert [(r.run, r.rating, r.kept, r.aborted) for r in s.results] == ([(1, None, True, False)] if done else [])
    with pytest.raises(SessionError):
        s.begin(clock.t)


def test_wrong_phase_actions_raise_and_change_nothing() -> None:
    s, clock = small_session(), Clock()
    checks = {
        "ready": [lambda: s.start_running(clock.t), lambda: s.close(clock.t), lambda: s.rate("marginal")],
        "countdown": [lambda: s.begin(clock.t), lambda: s.close(clock.t), lambda: s.rate("marginal")],
        "running": [lambda: s.begin(clock.t), lambda: s.start_running(clock.t), lambda: s.rate("marginal")],
        "rating": [lambda: s.begin(clock.t), lambda: s.start_running(clock.t), lambda: s.close(clock.t)],
    }

    def refused(phase: str) -> None:
        assert s.phase == phase
        before = _state(s)
        for action in checks[phase]:
            with pytest.raises(SessionError, match=phase):
                action()
            assert _state(s) == before

    refused("ready")
    s.begin(clock.t)
    refused("countdown")
    s.start_running(clock.advance(1.0))
    s.sample(clock.advance(0.1), 0.0, 0.0, 0.0)
    refused("running")
    # Samples outside a run, or out of order, are ignored.
    s.sample(clock.t - 0.05, 0.0, 0.0, 0.0)
    s.tool(clock.t, math.nan)
    s.abort(clock.t)
    s.sample(clock.advance(0.1), 0.0, 0.0, 0.0)
    run_once(s, clock, 0.01)
    refused("rating")
    # A settling run that never gets its last telemetry closes when it is overdue.
    s.rate("satisfactory")
    s.begin(clock.t)
    s.start_running(clock.advance(1.0))
    s.end_running(clock.advance(6.0))
    assert not s.settled(clock.t, downlink_s=1.0)
    assert s.settled(clock.advance(4.1), downlink_s=1.0)
    assert s.close(clock.t).metrics is None  # no telemetry at all: nothing scored


def test_the_folder_is_written_and_reads_back(tmp_path: Path) -> None:
    s, clock = small_session(tmp_path), Clock()
    assert s.folder == tmp_path / "S01-20270115T080000"
    assert files.read_session(s.folder).runs == ()  # written before the first run
    assert (s.folder / files.PROTOCOL_FILE).read_text(encoding="utf-8").startswith("\nname = \"small\"")
    for offset in (0.02, 0.01):
        run_once(s, clock, offset)
        s.rate("marginal")
    s.begin(clock.t)
    s.abort(clock.t)
    back = files.read_session(s.folder)
    assert back == s.file()
    assert (back.subject, back.station, back.started_wall_time, back.zeta, back.filter_tau_per_round_trip) == (
        "S01", "afd", T0, 0.5, 0.25)
    assert [r.csv for r in back.runs] == ["run-01.csv", "run-02.csv", None]
    traces = files.read_traces(s.folder, back)
    assert set(traces) == {1, 2}
    assert traces[2].tool == pytest.approx(s.trace().tool, abs=1e-6)
    assert len(traces[2]) == len(s.trace()) > 150
    # A second session with the same subject and start gets a folder of its own.
    again = small_session(tmp_path)
    assert again.folder == tmp_path / "S01-20270115T080000-1"
