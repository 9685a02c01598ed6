"""The EXPERIMENT feature (workstation_ui/model/features/experiment.py; docs/experiments.md): a whole short session
driven from the refresh against a synthetic robot (states built here, the tool moved by the THC the station
streams), the condition each run sets, the aborts, the PDP page, and the ``experiment`` verb's refusals; then the
verb over a real station on a memory bus, and the view drawn from the model."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import viser

from experiments import files
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.poses import quat_to_matrix
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.features.experiment import AXES, body_frame_tool, bound_lines
from workstation_ui.model.station import StationModel
from workstation_ui.views.experiment import ExperimentView, bound_svg, summary_html, track_html

DT = 1.0 / 30.0
SPEED = 0.1
"""The synthetic robot's tool speed at full THC deflection (m/s)."""
BODY_P = (1.0, 2.0, 3.0)
BODY_Q = (math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4))  # 90 deg about z: body y is world -x

PROTOCOL = """
name = "unit"
seed = 3
randomise = false
practice = 1
input = "keys"
key_step = 0.5
arm = "fts_left"
axis = "y"
duration_s = 3.0
countdown_s = 0.5
scored_from_s = 1.0

[target]
max_hz = 0.2
amplitude_m = [0.02, 0.04]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0
"""


class Robot:
    """A robot side that answers every command at once and moves the left tool along the body axes at the THC's
    deflection: what a state needs for the experiment, nothing more."""

    def __init__(self, bus: MemoryBus, clock: Clock) -> None:
        self.clock = clock
        self.received: list[tuple[str, dict]] = []
        self.mode = {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}
        self.hc = m.HcState("rms", "body", None, "coarse")
        self.link = m.LinkState()
        self.link_lag = 0  # states before a link change shows in telemetry
        self._pending_link: tuple[int, m.LinkState] | None = None
        self.tool = np.array([0.3, 0.1, -0.2])  # body frame
        self.estop = False
        self.authority: str | None = None
        self.seq = 0
        bus.serve("fts/station/*/cmd/*", self._serve)

    def _serve(self, req) -> None:  # noqa: ANN001
        verb, body = Keys().verb_of(req.key), codec.loads(req.payload)
        self.received.append((verb, body))
        if verb == "mode":
            self.mode[body["arm"]] = body["mode"]
            if body["mode"] == "cartesian":
                self.hc = m.HcState(body["arm"], self.hc.frame, None, self.hc.scale)
        elif verb == "hand_controller":
            self.hc = m.HcState(body.get("arm", self.hc.arm), body.get("frame", self.hc.frame), None,
                                body.get("scale", self.hc.scale))
        elif verb == "link":
            new = m.LinkState(body.get("delay_up_s", self.link.delay_up_s), body.get("delay_down_s",
                                                                                      self.link.delay_down_s))
            self._pending_link = (self.link_lag, new)
        req.reply(codec.dumps({"ok": True}))

    def state(self) -> m.State:
        self.seq += 1
        if self._pending_link is not None:
            left, new = self._pending_link
            self._pending_link = (left - 1, new) if left > 0 else None
            if left <= 0:
                self.link = new
        r = quat_to_matrix(BODY_Q)
        tool_world = np.asarray(BODY_P) + r @ self.tool
        return m.State(seq=self.seq, sim_time=self.seq * DT, wall_time=self.clock.t, joints={}, mode=dict(self.mode),
                       estop=self.estop, authority=self.authority, link=self.link, hc=self.hc,
                       poses={"fts_body": [*BODY_P, *BODY_Q], "fts_left_tool": [*tool_world.tolist(), *BODY_Q]})

    def take(self, samples) -> None:  # noqa: ANN001
        """The station's streamed samples for one period: the THC moves the tool (hand controllers on fts_left)."""
        for device, sample in samples:
            if device == "thc" and self.mode.get("fts_left") == "cartesian" and self.hc.arm == "fts_left" \
                    and not self.estop:
                self.tool = self.tool + SPEED * DT * np.asarray(sample.v)


@pytest.fixture
def rig(tmp_path: Path):
    clock = Clock(1_000_000.0)
    bus = MemoryBus()
    robot = Robot(bus, clock)
    model = StationModel("afd", BusCommandSink(bus), clock=clock, wall_clock=clock, experiment_root=tmp_path)
    model.apply_state(robot.state())
    return model, robot, clock, tmp_path


def step(model: StationModel, robot: Robot, clock: Clock, n: int = 1, telemetry: bool = True) -> list:
    """``n`` refreshes: the clock, a state, the model's tick, the samples it streams (to the robot)."""
    streamed = []
    for _ in range(n):
        clock.t += DT
        model.poll()
        if telemetry:
            model.apply_state(robot.state())
        model.tick()
        samples = model.stream_samples()
        robot.take(samples)
        streamed.append(samples)
    return streamed


def run_until(model: StationModel, robot: Robot, clock: Clock, phase: str, limit_s: float = 20.0) -> None:
    for _ in range(int(limit_s / DT)):
        if model.experiment.phase == phase:
            return
        step(model, robot, clock)
    raise AssertionError(f"still {model.experiment.phase}, never {phase}")


def thc(samples) -> tuple[float, float, float] | None:  # noqa: ANN001
    return next((s.v for d, s in samples if d == "thc"), None)


def test_the_body_frame_tool_is_the_tool_in_the_fts_bodys_axes() -> None:
    r = quat_to_matrix(BODY_Q)
    world = np.asarray(BODY_P) + r @ np.array([0.1, 0.2, 0.3])
    got = body_frame_tool({"fts_body": [*BODY_P, *BODY_Q], "fts_left_tool": [*world, 1, 0, 0, 0]}, "fts_left")
    assert got == pytest.approx((0.1, 0.2, 0.3))
    assert body_frame_tool({"fts_body": [*BODY_P, *BODY_Q]}, "fts_left") is None


def test_a_whole_session_runs_from_the_refresh_and_leaves_its_files(rig) -> None:
    model, robot, clock, root = rig
    e = model.experiment
    e.load(toml=PROTOCOL, subject="s01")
    assert e.phase == "ready" and e.status().runs == 2 and e.status().session_dir is not None
    folder = Path(e.status().session_dir)
    assert folder.parent == root and (folder / files.PROTOCOL_FILE).read_text() == PROTOCOL

    for run in (1, 2):
        e.start()
        assert e.phase == "countdown"
        step(model, robot, clock)
        # The condition is set: the arm in cartesian, the hand controllers on it in the body frame, no aids.
        assert robot.mode["fts_left"] == "cartesian" and (robot.hc.arm, robot.hc.frame) == ("fts_left", "body")
        assert model.link.toggles == {"predict": False, "filter": False, "rate_limit": False}
        assert thc(step(model, robot, clock)[-1]) == (0.0, 0.0, 0.0)  # the countdown streams zero
        run_until(model, robot, clock, "running")
        assert e.status().run == run and e.status().condition.attempt == run
        start_tool = robot.tool.copy()
        e.key("+")
        e.key("+")  # two steps of 0.5: full deflection
        with pytest.raises(ValueError, match="key"):
            e.key("*")  # type: ignore[arg-type]
        streamed = step(model, robot, clock, n=15)
        assert thc(streamed[-1]) == (0.0, 1.0, 0.0)  # along the body y axis, RHC zero
        assert next(s.w for d, s in streamed[-1] if d == "rhc") == (0.0, 0.0, 0.0)
        sample = e.last_sample
        assert sample is not None and sample.command == 1.0 and sample.run == run
        # What the display shows is the newest state's tool from the run's origin, and the target at its stamp.
        assert sample.tool_seen_m == pytest.approx(robot.tool[AXES["y"]] - start_tool[1] - SPEED * DT, abs=1e-9)
        assert sample.target_seen_m == pytest.approx(e.session.target_at(clock.t))
        e.key("-")
        e.key("0")  # STOP
        assert e.level == 0.0
        run_until(model, robot, clock, "rating")
        assert thc(step(model, robot, clock)[-1]) == (0.0, 0.0, 0.0)  # zero between runs
        if run == 1:  # the hand controllers turned to the RMS between runs: the experiment leaves them alone
            robot.hc, robot.mode["rms"] = m.HcState("rms", "body", None, "coarse"), "orbiter_unloaded"
            step(model, robot, clock)
            model.arms.gizmo.v = (0.3, 0.0, 0.0)
            assert thc(model.stream_samples()) == (0.3, 0.0, 0.0)
            model.arms.gizmo.release()
        closed, trace = e.closed
        assert closed.run == run and closed.metrics is not None and len(trace) > 60
        # The true tool rose 0.5 s x 0.1 m/s x full deflection, then held.
        assert max(trace.tool) == pytest.approx(15 * DT * SPEED, abs=2 * DT * SPEED)
        assert max(trace.command) == 1.0
        centres, counts = e.histogram()
        assert len(centres) == 21 and sum(counts) > 0
        e.comment = "felt slow" if run == 1 else ""
        e.rate("marginal" if run == 1 else "satisfactory")

    assert e.phase == "done"
    results = e.status().results
    assert [r.rating for r in results] == ["marginal", "satisfactory"]
    assert results[0].comment == "felt slow" and sum(r.kept for r in results) == 1
    saved = files.read_session(folder)
    assert [r.run for r in saved.runs] == [1, 2] and saved.subject == "s01"
    traces = files.read_traces(folder, saved)
    assert sorted(traces) == [1, 2] and max(traces[1].tool) > 0.04
    rows = e.summary()
    assert len(rows) == 1 and rows[0].loop_delay_s == 0.0 and rows[0].ratings


def test_a_run_starts_only_once_telemetry_shows_its_link_and_gives_up_if_it_never_does(rig) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    e.load(toml=PROTOCOL.replace("loop_delay_s = 0.0", "loop_delay_s = 2.0\npredictor = true\nfilter = true"))
    robot.link_lag = 30  # a second of states still report the old link
    e.start()
    step(model, robot, clock, n=25)
    assert e.phase == "countdown" and ("link", {"delay_up_s": 1.0, "delay_down_s": 1.0, "station": "afd",
                                                "discretes": model.core.discretes}) in robot.received
    assert model.link.toggles == {"predict": True, "filter": True, "rate_limit": False}
    run_until(model, robot, clock, "running")
    assert robot.link.delay_up_s == 1.0
    e.abort()
    assert e.phase == "ready" and e.status().results[-1].aborted

    robot._serve = lambda req: req.reply(codec.dumps({"ok": False, "error": "refused"}))  # never changes now
    robot.link = m.LinkState()
    e.start()
    step(model, robot, clock, n=int((0.5 + 2.0 + 10.0) / DT) + 5)
    assert e.phase == "ready"
    assert "the link delay" in e.status().results[-1].comment


@pytest.mark.parametrize(("fault", "why"), [("estop", "E-STOP"), ("authority", "command authority lost"),
                                            ("stale", "telemetry stale")])
def test_a_fault_during_a_run_aborts_it_and_the_experiment_stops_driving(rig, fault: str, why: str) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    e.load(toml=PROTOCOL)
    e.start()
    run_until(model, robot, clock, "running")
    e.key("+")
    assert thc(step(model, robot, clock)[-1]) == (0.0, 0.5, 0.0)
    if fault == "estop":
        robot.estop = True
    elif fault == "authority":
        robot.authority = "ssf"
    streamed = step(model, robot, clock, n=20, telemetry=fault != "stale")
    assert e.phase == "ready" and e.level == 0.0
    assert e.status().results[-1].aborted and why in e.status().results[-1].comment
    assert thc(streamed[-1]) in (None, (0.0, 0.0, 0.0))  # nothing streamed, or zero


def test_the_pdp_page_starts_keys_and_rates(rig) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    model.page = "MAIN"
    assert model.press(2, 4) is None and model.page == "EXPERIMENT"
    faces = model.panel_state().switches
    assert faces[0][0].state == "disabled" and faces[0][4].legend == ("PHASE", "--")
    e.load(protocol="quick")
    faces = model.panel_state().switches
    assert faces[0][0].state == "unlit" and faces[0][3].legend == ("RUN", "1/4")
    assert model.press(2, 2) is not None  # VEL + is disabled before a run
    assert model.press(0, 0) is None and e.phase == "countdown"
    run_until(model, robot, clock, "running")
    assert model.press(2, 2) is None and e.level == 0.5
    assert model.panel_state().switches[2][2].state == "latched"
    assert model.press(2, 1) is None and e.level == 0.0  # STOP
    assert model.press(1, 0) is not None  # SATISF only once the run has ended
    assert model.press(3, 0) is None and e.phase == "ready"  # ABORT: set out again
    assert model.press(3, 0) is None and e.phase == "done"  # between runs: the session ends


def reply(model: StationModel, body: dict | bytes) -> dict:
    payload = body if isinstance(body, bytes) else json.dumps(body).encode()
    return model.experiment.reply("fts/station/afd/cmd/experiment", payload)


@pytest.mark.parametrize(("body", "fragment"), [
    (b"{not json", "JSON"),
    ({"action": "jump"}, "action"),
    ({"action": "load"}, "give protocol"),
    ({"action": "load", "protocol": "quick", "toml": PROTOCOL}, "one of them"),
    ({"action": "load", "protocol": "nope"}, "protocol: no protocol 'nope'"),
    ({"action": "load", "toml": PROTOCOL.replace("loop_delay_s = 0.0", "loop_delay_s = -1.0")},
     "trials[0].loop_delay_s"),
    ({"action": "load", "protocol": "quick", "subject": "a b"}, "subject"),
    ({"action": "rate", "rating": "great"}, "rating"),
    ({"action": "rate"}, "rating"),
    ({"action": "rate", "rating": "marginal"}, "no run waits"),
    ({"action": "start", "rating": "marginal"}, "rating: not an argument of start"),
    ({"action": "key"}, "key"),
    ({"action": "key", "key": "+"}, "only while a run is on"),
    ({"action": "input", "value": 2.0}, "value"),
    ({"action": "input", "value": 0.5}, "not onscreen"),
    ({"action": "abort", "station": "ssf"}, "'ssf' in the payload"),
    ({"action": "status", "extra": 1}, "extra"),
])
def test_the_verb_refuses_bad_payloads_and_misplaced_actions_and_changes_nothing(rig, body, fragment: str) -> None:
    model, *_ = rig
    e = model.experiment
    e.load(protocol="quick")
    before = (e.serial, e.phase, e.status().results, e.session)
    out = reply(model, body)
    assert out["ok"] is False and fragment in out["error"]
    assert (e.serial, e.phase, e.status().results, e.session) == before


def test_the_verb_answers_with_the_status(rig) -> None:
    model, robot, clock, _ = rig
    out = reply(model, {"action": "status"})
    assert out["ok"] is True and out["phase"] == "idle" and out["station"] == "afd"
    out = reply(model, {"action": "load", "toml": PROTOCOL, "subject": "s02"})
    assert out["ok"] and out["phase"] == "ready" and out["subject"] == "s02" and out["runs"] == 2
    assert reply(model, {"action": "start"})["phase"] == "countdown"
    assert reply(model, {"action": "load", "protocol": "quick"})["ok"] is False  # not while a run is under way
    run_until(model, robot, clock, "running")
    assert reply(model, {"action": "key", "key": "+"})["command"] == 0.5
    assert reply(model, {"action": "abort"})["phase"] == "ready"


def test_start_needs_command_authority(rig) -> None:
    model, robot, clock, _ = rig
    robot.authority = "ssf"
    step(model, robot, clock)
    model.experiment.load(toml=PROTOCOL)
    out = reply(model, {"action": "start"})
    assert out["ok"] is False and "held by ssf" in out["error"] and model.experiment.phase == "ready"
    model.page = "EXPERIMENT"
    assert model.panel_state().switches[0][0].state == "disabled"
    robot.authority = "afd"
    step(model, robot, clock)
    assert model.panel_state().switches[0][0].state == "unlit"


def test_the_station_serves_the_verb_on_its_own_key_with_one_reply_and_publishes_its_status(rig_station) -> None:
    bus, node, station = rig_station
    heard: list[m.ExperimentStatus] = []
    bus.subscribe(Keys().experiment_status("afd"), lambda s: heard.append(codec.decode(m.ExperimentStatus,
                                                                                         s.payload)))
    future = bus.request_async(Keys().station_cmd("afd", "experiment"), codec.dumps({"action": "load",
                                                                                    "protocol": "quick"}), 5.0)
    cycle(node, station, n=3)
    replies = future.result()
    out = codec.loads(replies)
    assert out["ok"] and out["phase"] == "ready" and out["protocol"] == "quick"
    assert heard and heard[-1].phase == "ready"


@pytest.fixture
def rig_station(world):  # noqa: ANN001
    from server.bridge import SimNode
    from server.sim import SimLoop
    from tests.conftest import free_port
    from workstation_ui.app import Station, StationSettings

    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    station = Station(bus, StationSettings(station_id="afd", port=free_port(), video_overlay=False))
    cycle(node, station, n=1)
    yield bus, node, station
    station.stop()
    node.close()


def test_the_view_draws_the_track_plots_summary_and_bound(server: viser.ViserServer, rig) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    view = ExperimentView(server, e, model.post)
    e.load(toml=PROTOCOL)
    e.start()
    run_until(model, robot, clock, "running")
    e.key("+")
    step(model, robot, clock, n=10)
    view.refresh()
    assert 'data-offset="' in view.track.content and view.keys.visible and not view.slider.visible
    run_until(model, robot, clock, "rating")
    view.refresh()
    assert view.trace_plot.visible and view.hist_plot.visible and view.rating.visible
    assert len(view.trace_plot.data) == 3 and len(view.trace_plot.data[0]) > 60
    e.rate("unsatisfactory")
    view.refresh()
    assert 'class="fts-expt-row"' in view.summary.content and "Ux1" in view.summary.content
    assert 'data-rating="unsatisfactory"' in view.bound.content and "fts-expt-current" in view.bound.content


def test_the_bound_lines_follow_ms04_and_the_filter_corner_sits_above_them() -> None:
    lines = bound_lines([0.03, 0.1], 0.5)
    bounds = [line for line in lines if line.kind == "bound"]
    assert [b.label for b in bounds] == ["zeta 0.1", "zeta 0.5", "zeta 0.9"] and bounds[1].bold
    # T = arccos(zeta) / (2 pi f sqrt(1 - zeta^2)): at 0.1 Hz and zeta 0.5, (pi/3) / (2 pi 0.1 0.866) = 1.92 s.
    assert bounds[1].delays_s[1] == pytest.approx((math.pi / 3) / (2 * math.pi * 0.1 * math.sqrt(0.75)))
    corner = lines[-1]
    assert corner.kind == "filter" and corner.delays_s[1] == pytest.approx(1 / (2 * math.pi * 0.25 * 0.1))
    assert all(corner.delays_s[i] > b.delays_s[i] for b in bounds for i in range(2))
    assert [line.label for line in bound_lines([0.1], 0.7) if line.bold] == ["zeta 0.7"]


def test_the_page_html_helpers() -> None:
    assert 'data-offset="0.0500"' in track_html(0.05, 0.1, "")
    assert "fts-expt-target" not in track_html(None, 0.1, "get ready")
    assert "no runs kept yet" in summary_html([])
    assert bound_svg([], 0.5, None).count("<polyline") == 4


def test_with_the_thc_input_the_command_is_the_owners_newest_sample_and_the_station_streams_nothing_of_its_own(
        rig) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    e.load(toml=PROTOCOL.replace('input = "keys"', 'input = "thc"'))
    e.start()
    run_until(model, robot, clock, "running")
    gizmo = model.arms.hc_samples()
    assert e.stream(gizmo) == gizmo  # the subject's own THC drives the arm: the station's stream is the gizmo's

    def heard(station: str, source: str, v: tuple[float, float, float]) -> None:
        e.queue_input(f"fts/station/{station}/input/thc", codec.dumps(
            codec.to_data(m.TranslationInput(v, station=station, source=source))))

    heard("ssf", "drv", (0.9, -0.4, 0.0))
    heard("afd", "onscreen", (0.0, 0.7, 0.0))
    e.queue_input("fts/station/ssf/input/rhc", b"{}")  # not the THC: not kept
    e.queue_input("fts/station/ssf/input/thc", b"{bad")  # dropped when decoded
    robot_inputs = {"thc": m.InputStatus(source="ssf/drv")}
    state = robot.state()
    model.apply_state(m.State(**{**{f: getattr(state, f) for f in state.__struct_fields__}, "inputs": robot_inputs}))
    e.tick()
    assert e.command() == -0.4  # along y, of the source the robot side lets drive the THC
    assert e.last_sample is not None and e.last_sample.command == -0.4


def test_with_the_onscreen_input_the_slider_drives_the_tool_only_during_a_run(rig) -> None:
    model, robot, clock, _ = rig
    e = model.experiment
    e.load(toml=PROTOCOL.replace('input = "keys"', 'input = "onscreen"'))
    with pytest.raises(ValueError, match="only while a run is on"):
        e.set_onscreen(0.5)
    e.start()
    run_until(model, robot, clock, "running")
    e.set_onscreen(-0.25)
    assert thc(step(model, robot, clock)[-1]) == (0.0, -0.25, 0.0)
    with pytest.raises(ValueError, match="not keys"):
        e.key("+")
    model.link.set_toggle("rate_limit", True)  # RATE LIM applies to the experiment's stream as to the gizmo's
    robot.link = m.LinkState(0.5, 0.5)  # a 1 s loop (the run is not aborted: only telemetry's age matters)
    step(model, robot, clock)
    assert thc(step(model, robot, clock)[-1])[1] == pytest.approx(-0.25 * model.link.rate_limit_factor())
    assert model.link.rate_limit_factor() < 1.0
