"""Run metrics (issue 18 item 4): a synthetic stream whose every metric is worked out by hand, bad input that
changes nothing, the CSV and the table; ``fts-client metrics`` on a recording the recorder wrote; and a scripted
run on a real local robot side whose metrics match what the script did."""

from __future__ import annotations

import csv
import io
import json
import re
from pathlib import Path

import pytest

from recording.cli_metrics import METRICS
from recording.metrics import RunMetrics, flat_metadata, format_table, metrics_of, to_csv
from recording.model import BusMessage
from recording.reader import open_recording
from recording.recorder import Recorder, RecordSettings
from server.protocol import MemoryBus, codec
from server.protocol import messages as m
from server.protocol.cli import build_parser

T0 = 1_700_000_000 * 1_000_000_000
EXACT = 1e-9


def at(ms: int) -> int:
    return T0 + ms * 1_000_000


def state(ms: int, cw: tuple[str, ...] = (), clearance: dict[str, float] | None = None,
          wrench: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] | None = None,
          procedure: m.ProcedureStatus | None = None) -> BusMessage:
    s = m.State(seq=ms, sim_time=ms / 1000, wall_time=at(ms) / 1e9, joints={}, mode={}, estop=False,
                cw=tuple(m.Annunciation(id=i, level="warning" if i.startswith("joint_at") else "caution",
                                        text=i.upper()) for i in cw),
                clearance=m.ClearanceState(range_m=3.0, min_m=clearance) if clearance is not None else None,
                wrench={k: m.Wrench(force=f, torque=t) for k, (f, t) in (wrench or {}).items()}, procedure=procedure)
    return BusMessage(at(ms), "fts/state", codec.encode(s))


def proc(state_: str, step: int, emove: str = "", title: str = "") -> m.ProcedureStatus:
    return m.ProcedureStatus(name="swap", title="Swap", state=state_, step=step, steps=3, emove=emove,
                             step_title=title)


def sample(ms: int, key: str, body: m.Message) -> BusMessage:
    return BusMessage(at(ms), key, codec.encode(body))


def synthetic() -> list[BusMessage]:
    """States every 0.5 s over 10 s; a procedure from 2 s to 6 s; two stations' controllers moving and waiting."""
    topic = [(2000, proc("running", 0, "A", "a0")), (3000, proc("running", 1, "A", "a1")),
             (4000, proc("running", 2, "A", "a1")),  # the runner names the new step a tick later
             (4250, proc("running", 2, "B", "b2")), (6000, proc("done", 3, "B", "b2")),
             (7000, proc("done", 3, "B", "b2"))]  # the service re-publishes the last status every second
    out = [BusMessage(at(ms), "fts/procedure/status", codec.encode(p)) for ms, p in topic]
    for ms in range(0, 10_001, 500):
        cw: list[str] = []
        if ms in (1000, 1500, 5000):
            cw.append("rate_limit/shoulder_pitch")
        if ms in (3000, 3500, 4000, 5000):
            cw.append("joint_at_limit/fts_left_j1")
        if ms == 7000:
            cw.append("proximity")
        clearance = {"rms": 0.3 if ms == 4000 else 1.0, "fts_left": 0.12 if ms == 6000 else 0.5}
        wrench = {"fts_left": ((3.0, 4.0, 0.0), (0.0, 0.0, 0.5)) if ms == 2000 else
                  ((1.0, 0.0, 0.0), (0.0, 0.0, 2.0)) if ms == 8000 else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))}
        # The state's copy of the procedure status lags the topic's by 0.75 s here: it starts, steps and ends
        # the same run later, and must neither start a second run nor move the first's times.
        lagging = [p for t, p in topic if t <= ms - 750]
        out.append(state(ms, tuple(cw), clearance, wrench, lagging[-1] if lagging else None))
    thc, rhc, master = "fts/station/afd/input/thc", "fts/station/afd/input/rhc", "fts/station/ssf/input/minimaster/left"
    out += [sample(ms, thc, m.TranslationInput(v=(0.5, 0.0, 0.0))) for ms in range(1000, 2000, 100)]
    out += [sample(ms, thc, m.TranslationInput(v=(0.01, 0.0, 0.0))) for ms in range(2000, 3000, 100)]
    out += [sample(ms, thc, m.TranslationInput(v=(0.0, -0.4, 0.0))) for ms in range(3000, 3501, 100)]
    out.append(sample(3600, rhc, m.RotationInput(w=(0.0, 0.0, 0.3))))
    q0 = (0.0,) * 7
    out += [sample(5000, master, m.MinimasterInput(q=q0)),
            sample(5100, master, m.MinimasterInput(q=(0.01, *q0[1:]))),
            sample(5200, master, m.MinimasterInput(q=(0.0101, *q0[1:])))]
    # The identity-less v1 key reaches no arm (the robot side drops it): not a controller in use.
    out.append(sample(8000, "fts/input/thc", m.TranslationInput(v=(1.0, 0.0, 0.0))))
    out.sort(key=lambda x: x.log_time_ns)  # stable: at equal times the order above
    return out


def test_the_metrics_of_a_synthetic_stream_are_the_hand_computed_ones() -> None:
    r = metrics_of(synthetic())
    assert r.states == 21
    assert r.start_wall_time == T0 / 1e9 and r.task_time_s == pytest.approx(10.0, abs=EXACT)
    # Moving: thc 1.0-2.0 (its last moving sample holds until the next, at rest); thc 3.0-3.5 then stale at
    # 3.7, rhc's one sample 3.6 stale at 3.8: 3.0-3.8; the master 5.1-5.2 (0.1 rad/s, then 0.001 rad/s).
    # Waiting between: 2.0-3.0 and 3.8-5.1. The rest after the last move is not waiting.
    assert r.move_s == pytest.approx(1.0 + 0.8 + 0.1, abs=EXACT)
    assert r.wait_s == pytest.approx(1.0 + 1.3, abs=EXACT)
    assert r.move_and_wait_fraction == pytest.approx(2.3 / 4.2, abs=EXACT)
    # A state's caution holds until the next state: rate at 1.0, 1.5 and 5.0; joint at 3.0, 3.5, 4.0 and 5.0.
    assert r.limit_time_s == pytest.approx({"rate": 1.5, "joint": 2.0}, abs=EXACT)
    assert r.cw_counts == {"joint_at_limit/fts_left_j1": 2, "proximity": 1, "rate_limit/shoulder_pitch": 2}
    assert r.cw_kinds == {"joint_at_limit": 2, "proximity": 1, "rate_limit": 2}
    assert r.cw_levels == {"caution": 3, "warning": 2}
    assert r.min_clearance_m == {"fts_left": 0.12, "rms": 0.3}
    assert r.peak_wrench == {"fts_left": m.PeakWrench(force_n=5.0, torque_nm=2.0)}
    (p,) = r.procedures
    assert (p.name, p.outcome, p.start_wall_time) == ("swap", "completed", at(2000) / 1e9)
    assert p.seconds == pytest.approx(4.0, abs=EXACT)
    assert [(s.step, s.emove, s.title) for s in p.steps] == [(1, "A", "a0"), (2, "A", "a1"), (3, "B", "b2")]
    assert [s.seconds for s in p.steps] == pytest.approx([1.0, 1.0, 2.0], abs=EXACT)
    # Within 2.0-6.0: move 3.0-3.8 and 5.1-5.2, wait 2.0-3.0 and 3.8-5.1.
    assert p.move_s == pytest.approx(0.9, abs=EXACT) and p.wait_s == pytest.approx(2.3, abs=EXACT)
    assert p.move_and_wait_fraction == pytest.approx(2.3 / 3.2, abs=EXACT)


def test_feed_reports_when_a_run_ends_and_only_then() -> None:
    metrics = RunMetrics()
    reports = [(x.log_time_ns, rep) for x in synthetic() if (rep := metrics.feed(x)) is not None]
    assert len(reports) == 1
    t, rep = reports[0]
    assert t == at(6000)
    assert [p.outcome for p in rep.procedures] == ["completed"]
    assert rep.task_time_s == pytest.approx(5.5, abs=EXACT)  # the run so far: the state of 6.0 comes after


def test_a_run_under_way_is_reported_in_its_state_and_new_run_forgets() -> None:
    metrics = RunMetrics()
    for x in synthetic():
        if x.log_time_ns <= at(4500):
            metrics.feed(x)
    (p,) = metrics.report().procedures
    assert p.outcome == "running" and p.seconds == pytest.approx(2.5, abs=EXACT)
    assert p.steps[-1].seconds == pytest.approx(0.5, abs=EXACT)
    metrics.reset()
    empty = metrics.report()
    assert (empty.states, empty.procedures, empty.cw_counts, empty.move_and_wait_fraction) == (0, (), {}, None)


def test_without_the_status_topic_the_states_copy_drives_the_run() -> None:
    stream = [state(0), state(500, procedure=proc("running", 0, "A", "a0")),
              state(1000, procedure=proc("confirm", 1, "A", "a1")),
              state(2500, procedure=proc("aborted", 1, "A", "a1")),
              state(3000, procedure=proc("aborted", 1, "A", "a1"))]
    (p,) = metrics_of(stream).procedures
    assert p.outcome == "aborted" and p.seconds == pytest.approx(2.0, abs=EXACT)
    assert [s.seconds for s in p.steps] == pytest.approx([0.5, 1.5], abs=EXACT)


def test_bad_messages_are_counted_and_change_nothing() -> None:
    good = synthetic()
    metrics = RunMetrics()
    for x in good:
        metrics.feed(x)
        if x.log_time_ns == at(5000) and x.topic == "fts/state":
            metrics.feed(BusMessage(x.log_time_ns, "fts/state", b'{"cw": 3}'))
            metrics.feed(BusMessage(x.log_time_ns, "fts/station/afd/input/thc", b'{"v": [1, 2]}'))
            metrics.feed(BusMessage(x.log_time_ns, "fts/procedure/status", b"not json"))
    assert metrics.bad == {"fts/state": 1, "fts/station/afd/input/thc": 1, "fts/procedure/status": 1}
    assert metrics.report() == metrics_of(good)


def test_the_csv_has_one_metric_per_row_and_the_table_reads() -> None:
    r = metrics_of(synthetic())
    rows = list(csv.DictReader(io.StringIO(to_csv(r))))
    assert list(rows[0]) == ["metric", "key", "value", "unit"]
    by = {(row["metric"], row["key"]): row for row in rows}
    assert float(by[("task_time", "")]["value"]) == pytest.approx(10.0)
    assert by[("cw_count", "proximity")]["value"] == "1"
    assert by[("peak_force", "fts_left")]["unit"] == "N"
    assert by[("procedure_outcome", "1:swap")]["value"] == "completed"
    assert float(by[("step_time", "1:swap:3:b2")]["value"]) == pytest.approx(2.0)
    assert flat_metadata(r)["limit_time/rate"] == by[("limit_time", "rate")]["value"]
    table = format_table(r)
    assert "move-and-wait        54.8 %" in table and "procedure swap: completed in 4.0 s" in table
    assert re.search(r"^  rate_limit/shoulder_pitch +2$", table, re.M)


# --- fts-client metrics --------------------------------------------------------------------------------------


class Forged:
    """A recorder's metrics sink that records a report the stream does not support."""

    def feed(self, message: BusMessage) -> None:
        return None

    def report(self) -> m.RunMetrics:
        return m.RunMetrics(start_wall_time=0.0, end_wall_time=0.0, task_time_s=99.0, move_and_wait_fraction=None)


def record(path: Path, stream: list[BusMessage], metrics: object = None) -> None:
    """Puts ``stream`` on a memory bus through the lead's recorder, stamped with the stream's own log times."""
    bus = MemoryBus()
    now = [stream[0].log_time_ns]
    rec = Recorder(bus, record=RecordSettings(path=path, derived=False, max_bytes=None, max_seconds=None),
                   metrics=metrics, clock_ns=lambda: now[0]).start()
    try:
        for x in stream:
            now[0] = x.log_time_ns
            bus.put(x.topic, x.payload)
    finally:
        rec.stop()
    bus.close()


def run_cli(argv: list[str]) -> int:
    args = build_parser([METRICS]).parse_args(["metrics", *argv])
    return METRICS.start(args)  # type: ignore[return-value]


def test_fts_client_metrics_recomputes_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    stream = synthetic()
    path = tmp_path / "run.mcap"
    record(path, stream)
    out_csv = tmp_path / "run.csv"
    assert run_cli([str(path), "--csv", str(out_csv)]) == 0
    printed = capsys.readouterr().out
    assert "procedure swap: completed in 4.0 s" in printed and "task time            10.0 s" in printed
    assert "differ" not in printed
    assert out_csv.read_text() == to_csv(metrics_of(stream))
    # The recorder wrote the report as the run ended, and again as the file closed.
    written = open_recording(path).topic("fts/metrics")
    assert [x.log_time_ns for x in written] == [at(6000), at(10_000)]
    assert [p.outcome for p in codec.decode(m.RunMetrics, written[0].payload).procedures] == ["completed"]
    assert run_cli([str(path), "--json"]) == 0
    assert codec.decode(m.RunMetrics, capsys.readouterr().out.encode()) == metrics_of(stream)


def test_fts_client_metrics_says_when_the_recorded_metrics_differ(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    record(path, synthetic(), metrics=Forged())
    assert run_cli([str(path), "--csv", "-"]) == 0
    out = capsys.readouterr().out
    assert "differ from" in out and "task_time" in out
    assert "metric,key,value,unit" in out


def test_fts_client_metrics_names_a_bad_file_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    assert run_cli([str(bad)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and len(err.strip().splitlines()) == 1
    assert run_cli([str(tmp_path / "missing.mcap")]) == 2
    assert "missing.mcap" in capsys.readouterr().err


def test_json_output_is_the_contract_message(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    record(path, synthetic()[:10])
    assert run_cli([str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["states"] >= 1


# --- a scripted run on a real local robot side -------------------------------------------------------------

PROC = """[procedure]
name = "pause_and_look"
title = "Pause and look"
purpose = "Three timed waits in two E-moves: a procedure whose step times the script knows."
[[emoves]]
name = "Settle"
steps = [{verb = "wait", seconds = 0.5, title = "Settle the arm"}, {verb = "wait", seconds = 1.0, title = "Look"}]
[[emoves]]
name = "Finish"
steps = [{verb = "wait", seconds = 0.3, title = "Hold"}]
"""


def test_a_scripted_run_on_the_real_robot_side_gives_the_metrics_the_script_implies(tmp_path: Path) -> None:
    from procedures import Runner, load
    from procedures.service import bus_sender
    from server.bridge.local import LocalRobot

    robot = LocalRobot(state_rate_hz=50.0)
    heard: list[BusMessage] = []
    sub = robot.bus.subscribe("fts/**", lambda s: heard.append(BusMessage(round(robot.t * 1e9), s.key, s.payload)))
    try:
        send = bus_sender(robot.bus, robot.keys, "afd")
        mode = send("mode", {"arm": "rms", "mode": "single_joint"})
        robot.step(0.02)  # the node serves commands as it steps
        assert mode.result(1.0).ok
        heard.clear()
        path = tmp_path / "pause_and_look.toml"
        path.write_text(PROC)
        r = Runner(load(path), send, robot.sites, clock=lambda: robot.t)
        r.start(robot.state)
        key = robot.keys.station_input("afd", "rms_joint")
        published: dict[str, object] | None = None
        # Every 20 ms: the RMS elbow driven from 0.5 s to 1.5 s, at rest (zero samples) to 2.5 s, silent
        # (stale) to 3.5 s, driven to 4.0 s, then silent; the procedure ticked and its status put as the
        # service puts it.
        for i in range(300):
            rate = 0.02 if 25 <= i < 75 or 175 <= i < 200 else 0.0
            if 25 <= i < 125 or 175 <= i < 200:
                robot.bus.put(key, codec.encode(m.RmsJointInput(joint="rms_elbow_pitch", rate=rate, station="afd")))
            state = robot.step(0.02)
            if not r.finished:
                r.tick(state)
            status = r.status.as_dict()
            if status != published:
                robot.bus.put(robot.keys.procedure_status, codec.dumps(status))
                published = status
        assert r.status.state == "done", r.status.message
    finally:
        sub.close()
        robot.close()
    report = metrics_of(heard)
    states = [(x.log_time_ns, codec.decode(m.State, x.payload)) for x in heard if x.topic == "fts/state"]
    assert report.states == len(states)
    assert report.task_time_s == pytest.approx((states[-1][0] - states[0][0]) / 1e9, abs=1e-9)
    # The samples are stamped with the robot's clock as they are put, every 20 ms: moving from the first
    # (i = 25) to the first zero sample (i = 75), and from i = 175 to the last (i = 199) and 0.2 s on, when it
    # goes stale; waiting between, i = 75 to 175 (zero samples, then silence).
    assert report.move_s == pytest.approx(1.0 + 0.48 + 0.2, abs=1e-6)
    assert report.wait_s == pytest.approx(2.0, abs=1e-6)
    # C&W onsets, clearance and wrench peaks counted the plain way over the same states.
    onsets: dict[str, int] = {}
    before: set[str] = set()
    for _, s in states:
        ids = {a.id for a in s.cw}
        for cw in ids - before:
            onsets[cw] = onsets.get(cw, 0) + 1
        before = ids
    assert report.cw_counts == onsets
    arms = {arm for _, s in states if s.clearance is not None for arm in s.clearance.min_m}
    assert arms and report.min_clearance_m == {a: min(s.clearance.min_m[a] for _, s in states
                                                      if s.clearance is not None and a in s.clearance.min_m)
                                               for a in arms}
    sensors = {k for _, s in states for k in s.wrench}
    assert set(report.peak_wrench) == sensors
    # The procedure: one run, its steps as long as the statuses that named them say.
    statuses = [(x.log_time_ns, codec.decode(m.ProcedureStatus, x.payload)) for x in heard
                if x.topic == "fts/procedure/status"]
    starts = {}
    for t, st in statuses:
        if st.state == "running" and st.step not in starts:
            starts[st.step] = t
    end = next(t for t, st in statuses if st.state == "done")
    (p,) = report.procedures
    assert (p.name, p.outcome) == ("pause_and_look", "completed")
    assert [(s.step, s.emove, s.title) for s in p.steps] == [(1, "Settle", "Settle the arm"), (2, "Settle", "Look"),
                                                              (3, "Finish", "Hold")]
    bounds = [starts[0], starts[1], starts[2], end]
    assert [s.seconds for s in p.steps] == pytest.approx([(b - a) / 1e9 for a, b in zip(bounds, bounds[1:])],
                                                          abs=1e-9)
    # Each wait lasts its seconds, to the runner's tick.
    assert all(w <= s.seconds <= w + 0.061 for s, w in zip(p.steps, (0.5, 1.0, 0.3), strict=True)), p.steps
