"""The delay at the station, pure model on manual clocks (seed MS-05..07): round trip and downlink measured,
commands in flight, the adaptive reply timeout, FILTER, RATE LIM and the LINK page."""

from __future__ import annotations

import math
import statistics
import tomllib
from concurrent.futures import Future
from typing import Any

import msgspec
import pytest

from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.commands import NO_REPLY
from workstation_ui.model.delay import (
    DelayMonitor,
    LowPass,
    filter_tau_s,
    rate_limit_scale,
    reply_timeout_s,
)
from workstation_ui.model.panel_config import DEFAULT_PATH, parse_panel_config
from workstation_ui.model.panel_types import COLS, ROWS, PanelConfigError
from workstation_ui.model.station import StationModel
from workstation_ui.views.delay import delay_markdown, in_flight_html
from workstation_ui.views.panel import delay_status, estop_status, joint_table, sent_status

LINK_2S = m.LinkState(delay_up_s=1.0, delay_down_s=1.0)
INFO = m.Info(version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(),
              joints=(m.JointInfo("rms_elbow_pitch", "rms", "hinge", -3.0, 3.0, 0.03),),
              cartesian={"rms": m.CartesianInfo(0.6, 0.04, 0.1, 0.02, 0.2)})


class HeldSink:
    """A robot side that answers only when the test says so: every send waits in ``pending``."""

    def __init__(self) -> None:
        self.pending: list[tuple[str, dict[str, Any], float | None, Future[m.Reply]]] = []

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[m.Reply]:
        future: Future[m.Reply] = Future()
        self.pending.append((verb, body, timeout, future))
        return future

    def answer(self, i: int = 0, reply: m.Reply | None = None) -> tuple[str, dict[str, Any], float | None]:
        verb, body, timeout, future = self.pending.pop(i)
        future.set_result(reply or m.Reply(ok=True))
        return verb, body, timeout


@pytest.fixture
def rig():
    mono, wall = Clock(50.0), Clock(2000.0)
    sink = HeldSink()
    model = StationModel("afd", sink, clock=mono, wall_clock=wall)
    return model, sink, mono, wall


def state(model: StationModel, wall_time: float, link: m.LinkState | None = LINK_2S, q: float = 0.0,
          **extra: Any) -> m.State:
    seq = model.state.seq + 1 if model.state else 1
    fields: dict[str, Any] = dict(seq=seq, sim_time=seq * 0.02, wall_time=wall_time,
                                  joints={"rms_elbow_pitch": m.JointSample(q, 0.0)},
                                  mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=False, link=link)
    s = m.State(**{**fields, **extra})
    model.apply_state(s)
    return s


def find(model: StationModel, *legend: str) -> tuple[int, int]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend == legend:
                return r, c
    raise AssertionError(f"no switch {legend} on page {model.page}")


def face_state(model: StationModel, *legend: str) -> str:
    r, c = find(model, *legend)
    return model.panel_state().switches[r][c].state


# --- measurements -----------------------------------------------------------------------------------------------


def test_the_downlink_delay_is_the_age_of_time_tagged_telemetry(rig) -> None:
    model, _, _, wall = rig
    for i in range(40):
        wall.t = 2000.0 + 0.02 * i
        state(model, wall_time=wall.t - 1.0 - (0.1 if i % 2 else 0.0))  # 1 s down, every other one 0.1 s more
    assert model.link.delay.downlink_s() == pytest.approx(1.05, abs=0.051)
    assert model.link.delay.downlink_range_s() == pytest.approx((1.0, 1.1))
    state(model, wall_time=wall.t - 3600.0)  # another machine's clock, an hour off: not a delay
    assert model.link.delay.implausible_ages == 1 and model.link.delay.downlink_s() < 1.2


def test_the_round_trip_is_measured_from_replies_and_commands_in_flight_are_shown(rig) -> None:
    model, sink, mono, wall = rig
    state(model, wall_time=wall.t - 1.0)
    model.arms.set_joint_target("rms_elbow_pitch", -0.5)
    mono.t += 0.5
    model.press_estop()
    mono.t += 0.3
    flying = model.link.delay.in_flight()
    assert [(c.verb, round(c.age_s, 3), round(c.progress, 3)) for c in flying] == [
        ("joint_target", 0.8, 0.4), ("estop", 0.3, 0.15)]
    html = in_flight_html(flying)
    assert 'data-count="2"' in html and "JOINT_TARGET" in html and "width:40%" in html
    mono.t += 1.2  # the joint target's reply comes back 2.0 s after it went
    sink.answer(0)
    assert [c.verb for c in model.link.delay.in_flight()] == ["joint_target", "estop"], "applied at the next poll"
    model.poll()
    assert [c.verb for c in model.link.delay.in_flight()] == ["estop"]
    assert model.link.delay.round_trip_s(any_setting=True) == pytest.approx(2.0)
    mono.t += 0.5
    sink.answer(0, m.Reply(ok=False, error="no reply on 'fts/cmd/estop' within 4 s", data={NO_REPLY: True}))
    model.poll()
    assert model.link.delay.in_flight() == [] and model.link.delay.lost == 1
    assert model.link.delay.round_trip_s(any_setting=True) == pytest.approx(2.0), "a timeout is not a round trip"
    assert in_flight_html([]).count('data-count="0"') == 1


def test_a_refused_command_still_measures_the_round_trip(rig) -> None:
    model, sink, mono, wall = rig
    state(model, wall_time=wall.t - 1.0)
    model.arms.set_joint_target("rms_elbow_pitch", 9.0)
    mono.t += 2.1
    sink.answer(0, m.Reply(ok=False, error="outside its limits"))
    model.poll()
    assert model.link.delay.round_trip_s(any_setting=True) == pytest.approx(2.1)
    assert "REFUSED" in model.log[-1].text


def test_the_loop_delay_used_is_measured_under_the_setting_in_force(rig) -> None:
    model, sink, mono, wall = rig
    assert model.link.loop_delay() == (None, "no link reported")
    state(model, wall_time=wall.t - 1.02)
    assert model.link.loop_delay() == (pytest.approx(2.02), "measured downlink + configured uplink")
    for rtt in (2.1, 2.0, 2.2):
        model.arms.set_joint_target("rms_elbow_pitch", -0.1)
        mono.t += rtt
        sink.answer(0)
        model.poll()
    assert model.link.loop_delay() == (pytest.approx(2.1), "measured round trip")
    # The link changes: round trips taken under the old setting no longer count.
    state(model, wall_time=wall.t - 2.0, link=m.LinkState(delay_up_s=2.0, delay_down_s=2.0))
    value, source = model.link.loop_delay()
    assert source == "measured downlink + configured uplink"
    assert value == pytest.approx(statistics.median([1.02, 2.0]) + 2.0), "the downlink median catches up in ~1 s"
    assert model.link.delay.round_trip_s(any_setting=True) == pytest.approx(2.1)


def test_the_reply_timeout_adapts_to_the_link(rig) -> None:
    model, sink, _, wall = rig
    model.press_reset()
    assert sink.answer(0)[2] is None, "no link known yet: the sink's own default"
    state(model, wall_time=wall.t - 1.0, link=m.LinkState(delay_up_s=1.0, delay_down_s=1.5, jitter_s=0.2))
    model.press_reset()
    assert sink.answer(0)[2] == pytest.approx(1.0 + 1.5 + 2 * 0.2 + 2.0)
    # A link command's reply comes down the link it sets: it waits for the longer of the two.
    model.link.set_link(delay_up_s=4.0, delay_down_s=4.0)
    verb, body, timeout = sink.answer(0)
    assert verb == "link" and body["delay_up_s"] == 4.0 and timeout == pytest.approx(8.0 + 0.4 + 2.0)
    # Until telemetry shows the new setting, every command waits for it too.
    model.press_reset()
    assert sink.answer(0)[2] == pytest.approx(10.4)
    state(model, wall_time=wall.t - 4.0, link=m.LinkState(delay_up_s=4.0, delay_down_s=4.0, jitter_s=0.2))
    assert model.link.link_request is None
    assert reply_timeout_s(None) is None and reply_timeout_s(m.LinkState()) == 2.0


def test_delay_monitor_keeps_the_last_few_round_trips_per_setting() -> None:
    clock = Clock(0.0)
    d = DelayMonitor(clock)
    a, b = m.LinkState(delay_up_s=1.0, delay_down_s=1.0), m.LinkState(delay_up_s=2.0, delay_down_s=2.0)
    for i in range(8):
        token = d.sent("mode", a)
        d.replied(token, clock.t + 2.0 + 0.01 * i)
    token = d.sent("link", a, measure=False)
    assert d.replied(token, clock.t + 3.0) == 3.0
    token = d.sent("mode", b)
    d.replied(token, clock.t + 4.0)
    assert d.round_trip_s((1.0, 1.0, 0.0)) == pytest.approx(2.05), "median of the last 5 under that setting"
    assert d.round_trip_s((2.0, 2.0, 0.0)) == pytest.approx(4.0)
    assert d.round_trip_s(any_setting=True) == pytest.approx(2.06)
    assert d.replied(999, 1.0) is None


# --- FILTER (MS-06 a, d) -----------------------------------------------------------------------------------------


def test_low_pass_is_first_order_for_any_sample_spacing() -> None:
    f = LowPass()
    assert f.update({"j": 0.0}, 0.0, tau=0.5) == {"j": 0.0}
    assert f.update({"j": 1.0}, 0.5, tau=0.5)["j"] == pytest.approx(1.0 - math.exp(-1.0))
    g = LowPass()
    g.update({"j": 0.0}, 0.0, tau=0.5)
    for i in range(1, 51):  # the same half second in 50 steps gives the same answer
        y = g.update({"j": 1.0}, 0.01 * i, tau=0.5)["j"]
    assert y == pytest.approx(1.0 - math.exp(-1.0))
    assert f.update({"j": float("nan")}, 0.6, tau=0.5)["j"] == pytest.approx(1.0 - math.exp(-1.0))
    assert f.update({"j": 3.0}, 0.7, tau=0.0) == {"j": 3.0}, "no delay: pass-through"
    assert filter_tau_s(2.0) == 0.5 and filter_tau_s(None) == 0.0 and filter_tau_s(0.0) == 0.0


def test_filter_smooths_the_displayed_joints_with_a_time_constant_of_a_quarter_round_trip(rig) -> None:
    model, _, mono, wall = rig
    model.apply_info(INFO)
    state(model, wall_time=wall.t - 1.0, q=0.0)
    assert not model.link.toggles["filter"] and model.link.filter_tau_s() == 0.0, "off by default"
    model.link.set_toggle("filter", True)
    assert model.link.filter_tau_s() == pytest.approx(0.25 * 2.0)  # 1.0 s measured down + 1.0 s configured up
    mono.t += 0.5
    state(model, wall_time=wall.t - 1.0, q=-1.0)  # a step in telemetry
    shown = model.link.displayed_q()["rms_elbow_pitch"]
    assert shown == pytest.approx(-(1.0 - math.exp(-1.0)))
    assert model.state.joints["rms_elbow_pitch"].q == -1.0, "the telemetry itself is untouched"
    assert f"{math.degrees(shown):+.1f} deg" in joint_table(model)
    model.link.set_toggle("filter", False)
    assert model.link.displayed_q()["rms_elbow_pitch"] == -1.0 and "FILTER: OFF" in model.log[-1].text


# --- RATE LIM (MS-06 b, d) ----------------------------------------------------------------------------------------


def test_rate_limit_scales_hand_controller_and_joint_drive_commands_by_the_delay(rig) -> None:
    model, sink, mono, wall = rig
    model.apply_info(INFO)
    hc = m.HcState("rms", "body", None, "coarse")
    state(model, wall_time=wall.t - 1.0, hc=hc, mode={"fts_left": "hold", "fts_right": "hold",
                                                       "rms": "orbiter_unloaded"})
    model.arms.gizmo.v, model.arms.gizmo.w = (0.5, 0.0, 0.0), (0.0, 0.0, 1.0)  # as a drag leaves them
    assert dict(model.input_samples())["thc"].v == (0.5, 0.0, 0.0), "off by default"
    model.link.set_toggle("rate_limit", True)
    k = rate_limit_scale(2.0)
    assert k == pytest.approx(1.0 / 3.0) and model.link.rate_limit_factor() == pytest.approx(k)
    samples = dict(model.input_samples())
    assert samples["thc"].v == pytest.approx((0.5 * k, 0.0, 0.0)) and samples["rhc"].w == pytest.approx((0, 0, k))
    assert "RATE LIM x0.33" in delay_status(model)
    # Single-joint drive is impeded the same way.
    state(model, wall_time=wall.t - 1.0, mode={"fts_left": "hold", "fts_right": "hold", "rms": "single_joint"},
          hc=hc)
    model.rms.select_rms_joint("rms_elbow_pitch")
    model.rms.drive_rms_joint(1)
    assert dict(model.input_samples())["rms_joint"].rate == pytest.approx(0.03 * k)
    assert rate_limit_scale(0.0) == 1.0 and rate_limit_scale(4.0) == pytest.approx(0.2)


# --- the LINK page -----------------------------------------------------------------------------------------------


def test_main_leads_to_the_link_page_which_shows_the_loop_delay(rig) -> None:
    model, sink, mono, wall = rig
    assert find(model, "LINK", "--") == (1, 3)
    assert model.press(3, 4) is not None, "MAIN's bottom right stays blank"
    state(model, wall_time=wall.t - 1.0)
    assert model.press(*find(model, "LINK", "2 s")) is None and model.page == "LINK"
    assert face_state(model, "LOOP", "2 s") == "latched" and face_state(model, "LOOP", "8 s") == "unlit"
    assert face_state(model, "JITTER", "0 s") == "latched"
    assert model.press(*find(model, "MAIN")) is None and model.page == "MAIN"


def test_a_loop_delay_preset_sends_half_each_way_and_latches_once_telemetry_shows_it(rig) -> None:
    model, sink, mono, wall = rig
    model.page = "LINK"
    assert face_state(model, "LOOP", "4 s") == "disabled", "no link known: the robot side would refuse"
    state(model, wall_time=wall.t - 1.0)
    assert model.press(*find(model, "LOOP", "4 s")) is None
    verb, body, _ = sink.answer(0)
    assert verb == "link" and (body["delay_up_s"], body["delay_down_s"]) == (2.0, 2.0) and body["station"] == "afd"
    assert face_state(model, "LOOP", "4 s") == "lit", "asked for, not yet in force"
    assert face_state(model, "LOOP", "2 s") == "latched"
    state(model, wall_time=wall.t - 2.0, link=m.LinkState(delay_up_s=2.0, delay_down_s=2.0))
    assert face_state(model, "LOOP", "4 s") == "latched" and face_state(model, "LOOP", "2 s") == "unlit"
    state(model, wall_time=wall.t - 2.0, link=m.LinkState(delay_up_s=3.0, delay_down_s=1.0))
    assert face_state(model, "LOOP", "4 s") == "lit", "the same round trip, split otherwise"
    model.press(*find(model, "JITTER", "0.2 s"))
    assert sink.answer(0)[1]["jitter_s"] == 0.2 and face_state(model, "JITTER", "0.2 s") == "lit"
    model.press(*find(model, "LOOP", "8 s"))
    sink.answer(0, m.Reply(ok=False, error="station afd does not hold command authority; ssf does"))
    model.poll()
    assert model.link.link_request is None and face_state(model, "LOOP", "8 s") == "unlit"
    assert "REFUSED" in model.log[-1].text


def test_the_compensation_switches_are_local_and_show_whether_they_act(rig) -> None:
    model, sink, mono, wall = rig
    model.page = "LINK"
    state(model, wall_time=wall.t, link=m.LinkState())  # no delay
    assert model.link.toggles == {"predict": True, "filter": False, "rate_limit": False}
    assert face_state(model, "PREDICT") == "lit" and not model.link.phantom_wanted(), "on, nothing to predict"
    assert face_state(model, "FILTER") == "unlit" and face_state(model, "RATE", "LIM") == "unlit"
    model.press(*find(model, "FILTER"))
    model.press(*find(model, "RATE", "LIM"))
    assert face_state(model, "FILTER") == "lit" and face_state(model, "RATE", "LIM") == "lit"
    for _ in range(3):  # the measured downlink (a median) moves to the new delay
        state(model, wall_time=wall.t - 1.0)
    assert model.link.phantom_wanted()
    assert [face_state(model, *legend) for legend in (("PREDICT",), ("FILTER",), ("RATE", "LIM"))] == ["latched"] * 3
    model.press(*find(model, "PREDICT"))
    assert not model.link.phantom_wanted() and face_state(model, "PREDICT") == "unlit"
    assert sink.pending == [], "local switches send nothing"
    text = delay_markdown(model.link)
    assert "PREDICT off" in text and "FILTER on, tau 0.50 s" in text and "RATE LIM on, x0.33" in text
    assert "set 2.00 s (up 1.00 s · down 1.00 s · jitter 0.00 s)" in text
    with pytest.raises(KeyError, match="unknown switch"):
        model.link.set_toggle("warp", True)


@pytest.mark.parametrize(("action", "fragment"), [
    ("link_delay:21", r"in \[0, 20\]"), ("link_delay:soon", "number of seconds"), ("link_jitter:3", r"in \[0, 2\]"),
    ("link_delay:nan", "number of seconds"), ("toggle:warp", "unknown switch"), ("toggle", "takes 1 argument"),
])
def test_the_panel_file_refuses_link_switches_the_robot_side_would_refuse(action: str, fragment: str) -> None:
    with open(DEFAULT_PATH, "rb") as f:
        data = tomllib.load(f)
    link = next(p for p in data["pages"] if p["name"] == "LINK")
    link["switches"].append({"row": 3, "col": 0, "legend": ["X"], "action": action})
    with pytest.raises(PanelConfigError, match=fragment):
        parse_panel_config(data)


def test_the_status_line_names_the_delay_only_when_there_is_one(rig) -> None:
    model, _, _, wall = rig
    state(model, wall_time=wall.t, link=m.LinkState())
    assert delay_status(model) == ""
    state(model, wall_time=wall.t - 1.0, link=msgspec.structs.replace(LINK_2S, jitter_s=0.0))
    assert delay_status(model) == "**Delay:** loop 2.0 s · PREDICT"


def test_a_link_command_is_expected_back_up_the_old_link_and_down_the_new_one(rig) -> None:
    model, sink, mono, wall = rig
    state(model, wall_time=wall.t - 1.0)
    model.link.set_link(delay_up_s=4.0, delay_down_s=4.0)
    mono.t += 2.5
    (flying,) = model.link.delay.in_flight()
    assert flying.verb == "link" and flying.expected_s == pytest.approx(1.0 + 4.0) and flying.progress == 0.5


def test_a_new_route_waits_a_loop_delay_more_for_its_first_frame(rig) -> None:
    model, _, mono, wall = rig
    state(model, wall_time=wall.t - 1.0)
    model.cameras.route("primary", "bay_aft_port")
    model.update_conditions()
    mono.t += 3.5  # 2 s + the 2 s round trip has not passed
    model.update_conditions()
    assert "camera_feed_lost" not in model.station_conditions()
    mono.t += 1.0
    assert "camera_feed_lost" in model.station_conditions()
    for camera in model.cameras.routed_cameras():
        model.apply_frame(camera, 1, 0.0)
    mono.t += 2.1  # once it streams, a gap is a gap whatever the delay
    assert "camera_feed_lost" in model.station_conditions()


def test_a_delayed_estop_counts_down_on_the_status_line_until_telemetry_shows_it(rig) -> None:
    """Issue 20's walk-through: under a 4 s loop the status line said "E-stop: clear" 3 s after E-STOP."""
    model, sink, mono, wall = rig
    link = m.LinkState(delay_up_s=2.0, delay_down_s=2.0)
    state(model, wall_time=wall.t - 2.0, link=link)
    assert estop_status(model) == "clear"
    model.press_estop()
    mono.t += 0.9
    assert estop_status(model) == "**E-STOP sent, arriving in 1.1 s**"
    mono.t += 2.0  # 2.9 s: at the robot side, not yet in telemetry
    assert estop_status(model) == "**E-STOP arrived, shown in 1.1 s**"
    state(model, wall_time=wall.t - 2.0, link=link, estop=True)
    assert estop_status(model) == "**EMERGENCY STOP**"
    sink.answer(0)
    model.poll()
    # Any other command shows on the status line with the control that sent it; none under no delay.
    model.page = "LINK"
    r, c = find(model, "FILTER")
    model.press(r, c)  # local: sends nothing
    assert sent_status(model) == ""
    model.page = "MAIN"
    model.press_reset()
    mono.t += 0.5
    assert sent_status(model) == "**Sent:** RESET sent, arriving in 1.5 s"
    model.arms.set_mode("rms", "single")  # sent by no control: no origin named
    with model.core.control("PDP MODE 1,2"):
        model.arms.set_mode("fts_left", "teleop")
    assert sent_status(model).endswith("MODE sent, arriving in 2.0 s · MODE (PDP MODE 1,2) sent, arriving in 2.0 s")
    state(model, wall_time=wall.t, link=m.LinkState(), estop=True)
    while sink.pending:
        sink.answer(0)
    model.poll()
    model.arms.set_mode("rms", "hold")
    assert sent_status(model) == "" and estop_status(model) == "**EMERGENCY STOP**"


def test_the_measured_round_trip_is_the_setting_in_force_and_never_contradicts_the_last_reply(rig) -> None:
    """Issue 20: "Measured round trip 0.01 s (last MODE 4.02 s)"."""
    model, sink, mono, wall = rig
    state(model, wall_time=wall.t, link=m.LinkState())
    for _ in range(4):  # quick replies with no delay
        model.arms.set_mode("rms", "hold")
        mono.t += 0.01
        sink.answer(0)
        model.poll()
    assert "round trip **0.01 s** (median of the last 4 replies, last MODE 0.01 s)" in delay_markdown(model.link)
    link = m.LinkState(delay_up_s=2.0, delay_down_s=2.0)
    state(model, wall_time=wall.t - 2.0, link=link)
    text = delay_markdown(model.link)
    assert ("round trip **--** (no reply yet under this setting; the last, MODE 0.01 s, was under an earlier "
            "one)") in text
    model.arms.set_mode("rms", "hold")
    mono.t += 4.02
    sink.answer(0)
    model.poll()
    text = delay_markdown(model.link)
    assert "round trip **4.02 s** (1 reply)" in text and "0.01" not in text
    assert model.link.legend_fields()["rtt"] == "4.0 s"
