"""The station's force display and controls (issue 17 items 3 to 5): the bar graphs and their limit marks from
``fts/state`` ``wrench`` and ``fts/info`` ``force_sensors``, the wrench arrows, the 10 s history, the reflected
force of ``fts/feedback/<device>``, COMPLY and TARE and the FORCE LIMIT / FORCE OVLD legends; the model on a manual
clock with a memory bus, the views on a real viser server."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import msgspec
import pytest
import viser

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.core import STALE_AFTER_S
from workstation_ui.model.features.force import (
    ARROW_M_PER_N,
    FEEDBACK_STALE_S,
    HISTORY_BUCKET_S,
    HISTORY_S,
    LEVEL_COLORS,
    DeviceLimits,
    Force,
)
from workstation_ui.model.registry import REGISTRY
from workstation_ui.model.station import StationModel
from workstation_ui.views.force import FeedbackView, ForceView, bars_html, feedback_html

DOCS = Path(__file__).resolve().parents[2] / "docs" / "panel.md"

LEFT = m.ForceSensorInfo("fts_left", "fts_left_tool", force_limit_n=67.0, torque_limit_nm=10.0,
                         force_overload_n=89.0, torque_overload_nm=15.0, force_range_n=445.0, torque_range_nm=50.0,
                         filter_hz=10.0)
RMS = m.ForceSensorInfo("rms", "rms_end_effector", force_limit_n=445.0, torque_limit_nm=200.0,
                        force_overload_n=667.0, torque_overload_nm=300.0, force_range_n=1000.0,
                        torque_range_nm=400.0, filter_hz=10.0)
DOWN_QUAT = (0.0, 0.0, 1.0, 0.0)
"""The tool pointing down: 180 deg about world y (tool x = -world x, tool z = -world z)."""


def info() -> m.Info:
    return m.Info(version="t", contract=2, joints=(), cameras=(), lights=(), modes={}, verbs=(),
                  force_sensors={"fts_left": LEFT, "rms": RMS}, feedback_rate_hz=100.0)


def wrench(fz: float = 0.0, *, fx: float = 0.0, tx: float = 0.0, level: str = "clear",
           limiting: bool = False) -> m.Wrench:
    return m.Wrench((fx, 0.0, fz), (tx, 0.0, 0.0), level=level, limiting=limiting)  # type: ignore[arg-type]


def state(seq: int, wrenches: dict[str, m.Wrench] | None = None, **kw: Any) -> m.State:
    fields: dict[str, Any] = {"poses": {"fts_left_tool": (1.0, 2.0, 3.0, *DOWN_QUAT),
                                        "rms_end_effector": (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)}}
    fields.update(kw)
    return m.State(seq=seq, sim_time=0.02 * seq, wall_time=1000.0 + 0.02 * seq, joints={}, mode={}, estop=False,
                   wrench=wrenches or {}, **fields)


def compliance(on: bool) -> m.ComplianceState:
    return m.ComplianceState(on, on, (300.0,) * 3 + (30.0,) * 3, (300.0,) * 3 + (15.0,) * 3)


def feedback(device: str, seq: int, force: tuple[float, float, float] = (0.0, 0.0, 0.0),
             torque: tuple[float, float, float] = (0.0, 0.0, 0.0), sensor: str | None = "fts_left",
             saturated: bool = False) -> m.ForceFeedback:
    return m.ForceFeedback(device, seq, 0.01 * seq, 1000.0 + 0.01 * seq, sensor, force, torque, 0.3, 0.2, saturated)


@pytest.fixture
def sent() -> list[tuple[str, dict[str, Any]]]:
    return []


@pytest.fixture
def model(clock: Clock, sent: list[tuple[str, dict[str, Any]]]) -> StationModel:
    bus = MemoryBus()

    def serve(req: Any) -> None:
        verb = req.key.rsplit("/", 1)[-1]
        body = codec.loads(req.payload)
        body.pop("discretes", None)
        sent.append((verb, body))
        req.reply(codec.dumps({"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus), clock=clock, wall_clock=clock)


def bars(model: StationModel, sensor: str) -> dict[str, Any]:
    row = next(r for r in model.force.rows() if r.sensor == sensor)
    return {b.axis: b for b in row.bars}


# --- the bar graphs -------------------------------------------------------------------------------------------


def test_bars_show_each_axis_against_the_sensors_range_with_its_limit_marks(model: StationModel) -> None:
    model.apply_info(info())
    model.apply_state(state(1, {"fts_left": wrench(-22.0, tx=5.0), "rms": wrench(100.0)}))
    left = bars(model, "fts_left")
    assert left["Fz"].value == -22.0 and left["Fz"].text == "-22.0 N"
    assert left["Fz"].fraction == pytest.approx(-22.0 / 445.0) and left["Fz"].level == "clear"
    assert left["Fz"].limit == pytest.approx(67.0 / 445.0) and left["Fz"].overload == pytest.approx(89.0 / 445.0)
    assert left["Tx"].fraction == pytest.approx(0.1) and left["Tx"].limit == pytest.approx(0.2)
    assert left["Tx"].text == "+5.00 Nm" and left["Fx"].text == "+0.0 N"
    rms = bars(model, "rms")
    assert rms["Fz"].fraction == pytest.approx(0.1) and rms["Fz"].limit == pytest.approx(0.445)
    rows = model.force.rows()
    assert [r.sensor for r in rows] == ["fts_left", "rms"], "the sensors info and telemetry name, in order"
    assert rows[0].text == "FTS L 22.0 N 5.00 Nm" and rows[0].live


def test_a_bar_turns_amber_past_the_limit_and_red_past_the_overload_and_the_row_says_limiting(
        model: StationModel) -> None:
    model.apply_info(info())
    model.apply_state(state(1, {"fts_left": wrench(-70.0, tx=-16.0, level="limit", limiting=True)}))
    left = bars(model, "fts_left")
    assert left["Fz"].level == "limit" and left["Tx"].level == "overload" and left["Fx"].level == "clear"
    row = model.force.rows()[0]
    assert row.level == "limit" and row.limiting
    page = bars_html(model.force.rows())
    assert 'data-sensor="fts_left" data-level="limit"' in page and "LIMITING" in page
    assert re.search(r'data-axis="Fz"[^>]*data-level="limit"', page)
    assert re.search(r'data-axis="Tx"[^>]*data-level="overload"', page)
    model.apply_state(state(2, {"fts_left": wrench(-95.0, level="overload")}))
    assert bars(model, "fts_left")["Fz"].level == "overload" and not model.force.rows()[0].limiting
    assert "LIMITING" not in bars_html(model.force.rows())


def test_a_value_past_the_range_is_pinned_and_without_info_there_are_no_marks(model: StationModel) -> None:
    model.apply_state(state(1, {"fts_left": wrench(-5000.0)}))
    fz = bars(model, "fts_left")["Fz"]
    assert fz.fraction == -1.0 and fz.limit is None and fz.overload is None and fz.level == "clear"
    model.apply_info(info())
    assert bars(model, "fts_left")["Fz"].level == "overload"


def test_stale_or_missing_or_unfinite_telemetry_reads_dashes(model: StationModel, clock: Clock) -> None:
    model.apply_info(info())
    assert {r.text for r in model.force.rows()} == {"FTS L --", "RMS --"}, "info alone: rows without numbers"
    model.apply_state(state(1, {"fts_left": wrench(-12.0), "rms": wrench(float("nan"))}))
    assert bars(model, "fts_left")["Fz"].text == "-12.0 N"
    rms = next(r for r in model.force.rows() if r.sensor == "rms")
    assert rms.text == "RMS --" and not rms.live and bars(model, "rms")["Fz"].text == "--"
    clock.t += STALE_AFTER_S + 0.1
    assert all(not r.live and r.text.endswith("--") for r in model.force.rows())
    assert model.force.arrows() == ()


# --- the arrows --------------------------------------------------------------------------------------------------


def test_an_arrow_points_from_the_tool_along_the_force_in_world_axes_scaled_by_magnitude(model: StationModel) -> None:
    model.apply_info(info())
    # Pressed down onto a surface: the tool's z points down, so the push back (minus tool z) is up in the world.
    model.apply_state(state(1, {"fts_left": wrench(-20.0, level="limit"), "rms": wrench(0.5)}))
    arrows = model.force.arrows()
    assert [a.sensor for a in arrows] == ["fts_left"], "the RMS's 0.5 N is under the arrow threshold"
    a = arrows[0]
    assert a.start == pytest.approx((1.0, 2.0, 3.0))
    assert a.end == pytest.approx((1.0, 2.0, 3.0 + 20.0 * ARROW_M_PER_N))
    assert a.magnitude_n == pytest.approx(20.0) and a.color == LEVEL_COLORS["limit"]
    model.apply_state(state(2, {"fts_left": wrench(0.0, fx=3.0)}))
    (a,) = model.force.arrows()
    assert a.end == pytest.approx((1.0 - 3.0 * ARROW_M_PER_N, 2.0, 3.0)), "tool x is world -x when pointing down"


def test_arrows_are_hidden_when_small_or_without_a_pose(model: StationModel) -> None:
    model.apply_state(state(1, {"fts_left": wrench(-0.9), "fts_right": wrench(-30.0)}))
    assert model.force.arrows() == (), "0.9 N is noise; fts_right has no pose in this state"
    model.apply_state(state(2, {"fts_left": wrench(-1.1)}))
    assert len(model.force.arrows()) == 1


# --- the history ----------------------------------------------------------------------------------------------------


def test_the_history_keeps_10_s_decimated_with_each_buckets_peak(model: StationModel) -> None:
    model.apply_state(state(1, {"fts_left": wrench(-1.0), "rms": wrench(2.0)}))
    spike_at = 300  # one state's spike, 6 s in, must survive decimation
    for seq in range(2, 1001):  # 20 s of states at 50 Hz
        fz = -50.0 if seq == spike_at else -1.0
        model.apply_state(state(seq, {"fts_left": wrench(fz), "rms": wrench(2.0, tx=0.5)}))
    times, force, torque = model.force.history.series()
    assert times[-1] == 0.0 and -HISTORY_S - HISTORY_BUCKET_S <= times[0] <= -HISTORY_S + HISTORY_BUCKET_S
    assert len(times) <= HISTORY_S / HISTORY_BUCKET_S + 2, "about 200 points, not 500 states"
    assert list(times) == sorted(times)
    assert set(force) == {"fts_left", "rms"} and max(force["fts_left"]) == 1.0, "the spike 14 s ago is gone"
    assert torque["rms"][-1] == pytest.approx(0.5)
    model.apply_state(state(1001, {"fts_left": wrench(-50.0), "rms": wrench(2.0)}))
    assert max(model.force.history.series()[1]["fts_left"]) == 50.0


def test_a_spike_inside_the_window_survives_decimation_and_a_reset_sim_starts_afresh(model: StationModel) -> None:
    for seq in range(1, 200):
        model.apply_state(state(seq, {"fts_left": wrench(-80.0 if seq == 101 else -1.0)}))
    assert max(model.force.history.series()[1]["fts_left"]) == 80.0
    # A restarted robot side: sim time starts again (a later wall time and lower seq are taken as a restart).
    model.apply_state(m.State(seq=1, sim_time=0.02, wall_time=5000.0, joints={}, mode={}, estop=False,
                              wrench={"fts_left": wrench(-3.0)}))
    times, force, _ = model.force.history.series()
    assert times == (0.0,) and force["fts_left"] == (3.0,)


# --- force reflection -----------------------------------------------------------------------------------------------


def test_reflected_force_is_a_fraction_of_the_devices_largest_and_stale_reads_dashes(clock: Clock) -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock, wall_clock=clock)
    force = Force(model.core, model.arms, devices={"thc": DeviceLimits(20.0, 0.0), "rhc": DeviceLimits(0.0, 2.0)})
    assert force.feedback_row("thc").text == "THC --", "nothing heard yet"
    force.apply_feedback(feedback("thc", 1, force=(0.0, 3.0, 4.0)))
    force.apply_feedback(feedback("rhc", 1, torque=(0.5, 0.0, 0.0), sensor="rms"))
    thc, rhc = force.feedback_row("thc"), force.feedback_row("rhc")
    assert thc.live and thc.fraction == pytest.approx(0.25) and thc.text == "THC 5.0 N FTS L"
    assert rhc.fraction == pytest.approx(0.25) and rhc.text == "RHC 0.50 Nm RMS", "an RHC renders torque"
    force.apply_feedback(feedback("thc", 2, force=(20.0, 0.0, 0.0), saturated=True))
    assert force.feedback_row("thc").fraction == 1.0 and force.feedback_row("thc").text.endswith("SAT")
    force.apply_feedback(feedback("thc", 1, force=(1.0, 0.0, 0.0)))  # a late, older sample
    assert force.feedback_row("thc").fraction == 1.0
    clock.t += FEEDBACK_STALE_S + 0.01
    stale = force.feedback_row("thc")
    assert stale.text == "THC --" and stale.fraction is None and not stale.live
    assert 'data-device="thc" data-live="0"' in feedback_html(force.feedback_rows())
    force.apply_feedback(feedback("thc", 3, force=(2.0, 0.0, 0.0)), received_at=clock.t)
    assert force.feedback_row("thc").fraction == pytest.approx(0.1)


def test_a_device_whose_largest_is_unknown_shows_the_number_without_a_bar(clock: Clock) -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()), clock=clock, wall_clock=clock)
    force = Force(model.core, model.arms, devices={})
    force.apply_feedback(feedback("minimaster/left", 1, force=(1.5, 0.0, 0.0), sensor=None))
    row = force.feedback_row("minimaster/left")
    assert row.live and row.fraction is None and row.text == "MASTER L 1.5 N"


def test_the_station_reads_the_devices_largest_from_fts_info(model: StationModel) -> None:
    assert model.force.devices == {}, "nothing known before fts/info"
    devices = {"thc": m.FeedbackDeviceInfo(0.3, 0.0, 20.0, 0.0, "hc"),
               "rhc": m.FeedbackDeviceInfo(0.0, 0.2, 0.0, 2.0, "hc")}
    model.apply_info(msgspec.structs.replace(info(), feedback_devices=devices))
    assert model.force.devices == {"thc": DeviceLimits(20.0, 0.0), "rhc": DeviceLimits(0.0, 2.0)}


def test_the_robot_side_tells_every_devices_largest() -> None:
    from server.bridge.mapping import info_message

    info = info_message(SimLoop(), (), 60.0)
    assert set(info.feedback_devices) == {"minimaster/left", "minimaster/right", "thc", "rhc"}
    assert info.feedback_devices["thc"].max_force_n > 0.0 and info.feedback_devices["rhc"].max_torque_nm > 0.0


# --- COMPLY and TARE --------------------------------------------------------------------------------------------------


def find(model: StationModel, *legend: str) -> tuple[int, int]:
    for (row, col), sw in model.config.pages[model.page].switches.items():
        if sw.legend == legend:
            return row, col
    raise AssertionError(f"no switch {legend} on page {model.page}")


def face(model: StationModel, row: int, col: int) -> m.PdpSwitch:
    return model.panel_state().switches[row][col]


def test_comply_on_pos_ctl_flips_the_hand_controllers_arm_and_shows_its_state(
        model: StationModel, sent: list[tuple[str, dict[str, Any]]]) -> None:
    model.page = "POS CTL"
    assert face(model, 2, 3).legend == ("COMPLY", "--") and face(model, 2, 3).state == "disabled"
    hc = m.HcState("fts_left", "tool", None, "coarse")
    model.apply_state(state(1, hc=hc, compliance={"fts_left": compliance(False), "fts_right": compliance(True)}))
    assert face(model, 2, 3).legend == ("COMPLY", "OFF") and face(model, 2, 3).state == "unlit"
    assert model.press(2, 3) is None
    model.poll()
    assert sent[-1] == ("comply", {"arm": "fts_left", "on": True, "station": "afd"})
    model.apply_state(state(2, hc=hc, compliance={"fts_left": compliance(True), "fts_right": compliance(True)}))
    assert face(model, 2, 3).legend == ("COMPLY", "ON") and face(model, 2, 3).state == "latched"
    model.press(2, 3)
    assert sent[-1] == ("comply", {"arm": "fts_left", "on": False, "station": "afd"})


def test_comply_is_disabled_and_refused_while_the_hand_controllers_fly_the_rms(
        model: StationModel, sent: list[tuple[str, dict[str, Any]]]) -> None:
    model.page = "POS CTL"
    model.apply_state(state(1, hc=m.HcState("rms", "body", None, "coarse"),
                            compliance={"fts_left": compliance(True), "fts_right": compliance(False)}))
    assert face(model, 2, 3).state == "disabled" and face(model, 2, 3).legend == ("COMPLY", "--")
    assert "disabled" in (model.press(2, 3) or "")
    assert not sent


def test_the_force_page_tares_each_sensor_or_all_and_complies_each_arm(
        model: StationModel, sent: list[tuple[str, dict[str, Any]]]) -> None:
    model.page = "MAIN"
    model.press(*find(model, "FORCE"))
    assert model.page == "FORCE"
    tares = [find(model, "TARE", s) for s in ("L", "R", "RMS", "ALL")]
    assert all(face(model, *p).state == "disabled" for p in tares), "no sensor known yet"
    assert "disabled" in (model.press(*tares[3]) or "") and not sent
    model.apply_info(info())  # fts_left and rms; fts_right not described
    assert [face(model, *p).state for p in tares] == ["unlit", "disabled", "unlit", "unlit"]
    for p in (tares[0], tares[2], tares[3]):
        assert model.press(*p) is None
    assert sent == [("tare", {"sensor": "fts_left", "station": "afd"}), ("tare", {"sensor": "rms", "station": "afd"}),
                    ("tare", {"station": "afd"})]
    comply_l, comply_r = find(model, "COMPLY", "L"), find(model, "COMPLY", "R")
    assert face(model, *comply_l).state == "disabled", "compliance unknown until telemetry reports it"
    model.apply_state(state(1, compliance={"fts_left": compliance(False), "fts_right": compliance(True)}))
    assert face(model, *comply_l).state == "unlit" and face(model, *comply_r).state == "latched"
    model.press(*comply_r)
    assert sent[-1] == ("comply", {"arm": "fts_right", "on": False, "station": "afd"})
    model.press(*find(model, "MAIN"))
    assert model.page == "MAIN"


def test_the_actions_refuse_wrong_arguments_at_load() -> None:
    from workstation_ui.model.panel_types import ActionRef, PanelFacts

    facts = PanelFacts({}, ())
    assert REGISTRY.check(ActionRef("comply", ("rms",)), facts) == "comply takes hc, fts_left, fts_right, not 'rms'"
    assert "tare takes fts_left, fts_right, rms, all" in (REGISTRY.check(ActionRef("tare", ("wrist",)), facts) or "")
    assert REGISTRY.check(ActionRef("tare", ("all",)), facts) is None


def test_force_limit_and_overload_light_their_legends(model: StationModel) -> None:
    model.apply_state(state(1, cw=(m.Annunciation("force_limit/fts_left", "caution", "FORCE LIMIT L WRIST"),)))
    lit = {a.definition.id: a.definition.level for a in model.cw.annunciators.values() if a.lit}
    assert lit == {"force_limit": "caution"}
    model.apply_state(state(2, cw=(m.Annunciation("force_overload/rms", "warning", "FORCE OVERLOAD RMS"),)))
    assert model.cw.annunciators["force_overload"].lit and model.cw.annunciators["force_overload"].sources


def test_every_action_kind_and_legend_field_is_in_the_panel_doc() -> None:
    doc = DOCS.read_text()
    table = doc[doc.index("## Feature models and PDP actions"):doc.index("## Caution and warning")]
    for kind in REGISTRY.kinds:
        assert f"`{kind}`" in table, f"action kind {kind!r} is missing from docs/panel.md's feature table"
    assert "`{comply}`" in table
    for legend in ("FORCE LIMIT", "FORCE OVLD"):
        assert legend in doc


# --- the views --------------------------------------------------------------------------------------------------------




def test_the_view_draws_the_bars_arrows_and_plot_from_the_model(server: viser.ViserServer, model: StationModel,
                                                                clock: Clock) -> None:
    model.apply_info(info())
    view = ForceView(server, model.force)
    model.apply_state(state(1, {"fts_left": wrench(-20.0), "rms": wrench(0.2)}))
    view.refresh(text=True)
    assert 'data-axis="Fz" data-value="-20.0"' in view.bars.content
    arrow = view.arrows["fts_left"]
    assert arrow.visible and not view.arrows["rms"].visible
    first = view.plot_serial
    model.apply_state(state(5, {"fts_left": wrench(-25.0), "rms": wrench(0.2)}))  # 0.05 s on: a plot point each
    view.refresh(text=False)
    assert 'data-value="-20.0"' in view.bars.content, "numbers wait for the text rate"
    assert view.plot_serial == first
    model.apply_state(state(10, {"fts_left": wrench(-70.0, level="limit", limiting=True), "rms": wrench(0.2)}))
    view.refresh(text=False)
    assert "LIMITING" in view.bars.content, "a level change shows at once"
    view.refresh(text=True)
    assert view.plot_serial != first and len(view.force_plot.data) == 4, "time, then one series per sensor"
    assert list(view.force_plot.data[1]) == [20.0, 25.0, 70.0] and list(view.force_plot.data[3]) == [0.2] * 3
    clock.t += STALE_AFTER_S + 0.1
    view.refresh(text=True)
    assert not view.arrows["fts_left"].visible


def test_the_feedback_view_shows_a_bar_per_device(server: viser.ViserServer, model: StationModel) -> None:
    view = FeedbackView(server, model.force)
    model.apply_info(msgspec.structs.replace(info(), feedback_devices={
        "thc": m.FeedbackDeviceInfo(0.3, 0.0, 20.0, 0.0, "hc"), "rhc": m.FeedbackDeviceInfo(0.0, 0.2, 0.0, 2.0, "hc")}))
    model.force.apply_feedback(feedback("thc", 1, force=(5.0, 0.0, 0.0)))
    view.refresh()
    assert 'data-device="thc" data-live="1"' in view.html.content and "THC 5.0 N" in view.html.content
    assert 'data-device="rhc" data-live="0"' in view.html.content
    assert math.isclose(model.force.feedback_row("thc").fraction or 0.0, 5.0 / model.force.devices["thc"].max_force_n)


# --- the station's wiring: the real sim node on a memory bus ----------------------------------------------------------




def test_the_station_takes_the_robot_sides_feedback_and_wrenches_and_drops_a_malformed_one(rig: Any) -> None:
    bus, node, station = rig
    cycle(node, station, n=3)
    force = station.model.force
    assert [r.live for r in force.feedback_rows()] == [True] * 4, "every device's stream is heard, zeros at rest"
    assert force.feedback_row("thc").text == "THC 0.0 N" and force.feedback_row("thc").fraction == 0.0
    assert {r.sensor for r in force.rows()} == {"fts_left", "fts_right", "rms"} and all(r.live for r in force.rows())
    assert force.sensor_info["fts_left"].force_limit_n > 0.0, "fts/info's limits are taken"
    bus.put(Keys().feedback("thc"), b'{"device": "thc", "seq": "x"}')
    station.refresh_once()
    assert station.bad_feedback == 1 and station._dropped()["Malformed force feedback messages"] == 1


def test_tare_from_the_force_page_zeroes_the_robot_sides_sensor(rig: Any) -> None:
    _, node, station = rig
    cycle(node, station, n=3)
    model = station.model
    before = model.state.wrench["fts_left"].force  # type: ignore[union-attr]
    assert math.dist(before, (0.0, 0.0, 0.0)) > 0.5, "the power-up offset reads until tared"
    model.page = "FORCE"
    assert model.press(*find(model, "TARE", "L")) is None
    cycle(node, station, n=30)
    after = model.state.wrench["fts_left"].force  # type: ignore[union-attr]
    assert math.dist(after, (0.0, 0.0, 0.0)) < 0.1
    assert any(e.text.startswith("TARE: ok") for e in model.log)
