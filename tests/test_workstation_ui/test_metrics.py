"""The station's run metrics (issue 18 item 4): the live figures from what the station hears, NEW RUN, and the
summary of a procedure run put before the operator as it ends; the folder on a real viser server; a real
station on a real robot side hearing another station's inputs."""

from __future__ import annotations

import viser

from server.protocol import MemoryBus, codec
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel
from workstation_ui.views.metrics import TITLE, MetricsView


def state(seq: int, procedure: m.ProcedureStatus | None = None, cw: tuple[str, ...] = ()) -> m.State:
    return m.State(seq=seq, sim_time=seq * 0.02, wall_time=100.0 + seq * 0.02, joints={}, mode={}, estop=False,
                   cw=tuple(m.Annunciation(id=i, level="caution", text=i) for i in cw), procedure=procedure)


def proc(state_: str, step: int, emove: str, title: str, message: str = "") -> m.ProcedureStatus:
    return m.ProcedureStatus(name="fts_unstow", title="Unstow", state=state_, step=step, steps=2, emove=emove,
                             step_title=title, message=message)


def model(clock: Clock) -> StationModel:
    return StationModel("afd", BusCommandSink(MemoryBus()), clock=clock, wall_clock=clock)


def thc(v: float) -> bytes:
    return codec.encode(m.TranslationInput(v=(v, 0.0, 0.0), station="ssf"))


def run(st: StationModel, clock: Clock, end: str = "done") -> None:
    """A procedure of two steps from t=101 to t=104, one controller sample with each status: the hand controller
    deflected at 101 and 103.5 (each sample moves it until it goes stale 0.2 s later), at rest at 102 and 104."""
    script = [(101.0, proc("running", 0, "Unlatch", "Open the latches"), 0.5),
              (102.0, proc("running", 1, "Lift", "Lift clear"), 0.0),
              (103.5, proc("running", 1, "Lift", "Lift clear"), 0.5),
              (104.0, proc(end, 2, "Lift", "Lift clear", "" if end == "done" else "emergency stop"), 0.0)]
    for seq, (t, status, v) in enumerate(script, 1):
        clock.t = t
        st.metrics.queue_input("fts/station/ssf/input/thc", thc(v))
        st.apply_state(state(seq, status))


def test_a_procedure_end_puts_its_summary_before_the_operator(clock: Clock) -> None:
    st = model(clock)
    run(st, clock)
    s = st.metrics.summary
    assert s is not None and s.seq == 1 and s.ok
    assert s.headline == "procedure fts_unstow: completed in 3.0 s, move-and-wait 85 %"
    assert s.lines == ("1  1.0 s  Unlatch: Open the latches", "2  2.0 s  Lift: Lift clear")
    assert st.log[-1].text == s.headline  # in the command log too, stamped when it ended
    rows = dict(st.metrics.live_rows())
    assert rows["Task time"] == "3.0 s"
    assert rows["Move-and-wait"] == "85 % (wait 2.3 s, move 0.4 s)"
    assert rows["Procedure 1"] == "fts_unstow: completed in 3.0 s, move-and-wait 85 %"


def test_a_failed_run_says_why_and_new_run_starts_again(clock: Clock) -> None:
    st = model(clock)
    run(st, clock, end="failed")
    s = st.metrics.summary
    assert s is not None and not s.ok and s.headline.startswith("procedure fts_unstow: failed in 3.0 s")
    assert s.lines[0] == "emergency stop"
    st.post(st.metrics.new_run)
    st.poll()
    assert st.metrics.summary is None
    assert st.metrics.report().states == 0 and dict(st.metrics.live_rows())["Move-and-wait"] == "--"
    clock.t = 110.0
    st.apply_state(state(10, cw=("rate_limit/rms_elbow_pitch",)))
    clock.t = 111.0
    st.apply_state(state(11))
    rows = dict(st.metrics.live_rows())
    assert rows["At rate limit"] == "1.0 s" and rows["C&W onsets"] == "rate_limit/rms_elbow_pitch x1"


def test_the_folder_shows_the_summary_when_a_run_ends(server: viser.ViserServer, clock: Clock) -> None:
    st = model(clock)
    view = MetricsView(server, st)
    view.refresh()
    assert not view.summary.visible and view.folder.label == TITLE
    assert "Task time" in view.live.content
    run(st, clock)
    view.refresh()
    assert view.summary.visible and "fts_unstow: completed in 3.0 s" in view.summary.content
    assert view.folder.label == f"{TITLE}: fts_unstow: completed in 3.0 s, move-and-wait 85 %"
    assert view.folder.expand_by_default
    assert "85 % (wait 2.3 s, move 0.4 s)" in view.live.content


def test_a_station_hears_another_stations_inputs(rig, clock: Clock) -> None:  # noqa: ANN001
    bus, node, station = rig
    station.model.core.wall_clock = clock
    station.model.metrics.new_run()  # from the test's clock on
    key = "fts/station/ssf/input/thc"
    for i in range(10):
        clock.t = 200.0 + 0.1 * i
        bus.put(key, thc(0.5 if i < 5 else 0.0))
        cycle(node, station, n=1)
    clock.t = 202.0
    bus.put(key, thc(0.5))
    cycle(node, station, n=1)
    clock.t = 202.1
    cycle(node, station, n=1)
    report = station.model.metrics.report()
    # Moving 200.0-200.5, at rest 200.5-202.0, moving again from 202.0.
    assert report.wait_s == 1.5 and round(report.move_s, 9) == 0.6


# --- the recorders on the bus --------------------------------------------------------------------------------


def recording_status(**fields: object) -> bytes:
    base = dict(recorder="fts-sim", recording=True, path="/runs/fts-sim-20261218-050000-001.mcap", files=1,
                bytes=3 * 1024 * 1024, messages=9000)
    return codec.encode(m.RecordingStatus(**{**base, **fields}))  # type: ignore[arg-type]


def test_a_recorder_that_stops_on_an_error_lights_rec_fail_and_says_why(clock: Clock) -> None:
    st = model(clock)
    st.recordings.apply_status(recording_status())
    st.recordings.apply_status(recording_status(recorder="fts-afd", live_port=8765))
    st.update_conditions()
    assert st.cw.annunciators["rec_fail"].state == "dead"
    rows = dict(st.recordings.rows())
    assert rows["REC fts-sim"] == "3.0 MiB in 1 file, fts-sim-20261218-050000-001.mcap"
    assert rows["REC fts-afd"].endswith("Foxglove ws://127.0.0.1:8765")

    error = "recording stopped: /runs/x.mcap: No space left on device"
    st.recordings.apply_status(recording_status(recording=False, error=error))
    st.update_conditions()
    assert st.cw.annunciators["rec_fail"].state == "alarm" and st.cw.master_alarm
    assert dict(st.recordings.rows())["REC fts-sim"] == f"STOPPED: {error}"
    assert [e.text for e in st.log if "REC FAIL" in e.text] == [f"REC FAIL fts-sim: {error}"]
    st.recordings.apply_status(recording_status(recording=False, error=error))  # said once, not every second
    assert len([e for e in st.log if "REC FAIL" in e.text]) == 1

    clock.t += 6.0  # the failed recorder's process is gone: silent, and no longer a caution
    st.update_conditions()
    assert st.cw.annunciators["rec_fail"].state != "alarm" and "recording_failed" not in st.station_conditions()
    assert dict(st.recordings.rows())["REC fts-sim"] == "silent for 6 s"


def test_a_malformed_recorder_status_is_counted_and_changes_nothing(clock: Clock) -> None:
    st = model(clock)
    st.recordings.apply_status(recording_status())
    before = dict(st.recordings.recorders)
    for bad in (b"{", b'{"recorder": "x"}', codec.encode({"recorder": "x", "recording": "yes"})):
        st.recordings.apply_status(bad)
    assert st.recordings.bad_status == 3 and st.recordings.recorders == before
