"""The station's clearance display (issue 16 items 3 and 4): the readout, the 3-D lines and regions from
``fts/state`` ``clearance`` and ``fts/info`` ``regions``, the PROXIMITY / CLEARANCE / CLR INHIBIT legends, and
the CLEARANCE INHIBIT backup switch; the model on a manual clock, the view on a real viser server, the switch
through the real sim node."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import viser
from viser._gui_handles import GuiEvent

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.core import STALE_AFTER_S
from workstation_ui.model.features.clearance import LEVEL_COLORS, REGION_COLORS
from workstation_ui.model.station import StationModel
from workstation_ui.views.annunciators import history_markdown
from workstation_ui.views.clearance import MAX_LINES, ClearanceView, readout_html

BOOMS_BAY = m.ClearancePair("rms_booms", "orbiter", "bay", 1.4213, (1.0, 2.0, 3.0), (1.0, 2.0, 1.5787),
                            level="caution", rule="rms_structure", caution_m=1.524, stop_m=0.61)
HAND_RECEPTACLE = m.ClearancePair("fts_left_hand", "payloads", "receptacle", 0.0612, (0.5, 0.1, 0.2),
                                  (0.5, 0.1612, 0.2), level="warning", rule="fts_worksite")
HANDS = m.ClearancePair("fts_left_hand", "fts_right", "fts_right_hand", 0.3, (0.0, 0.0, 0.0), (0.0, 0.3, 0.0))
BODY_PALLET = m.ClearancePair("fts_body", "orbiter", "pallet", 2.5, (0.0, 0.0, 0.0), (2.5, 0.0, 0.0))


def clearance(*pairs: m.ClearancePair, inhibit: bool = False, **kw: Any) -> m.ClearanceState:
    fields: dict[str, Any] = {"range_m": 3.0, "pairs": pairs,
                              "min_m": {"rms": 1.4213, "fts": 2.5, "fts_left": 0.0612, "fts_right": 0.3},
                              "scale": {"rms": 0.4, "fts": 1.0, "fts_left": 0.0, "fts_right": 1.0}, "inhibit": inhibit}
    fields.update(kw)
    return m.ClearanceState(**fields)


def state(seq: int, clr: m.ClearanceState | None, cw: tuple[m.Annunciation, ...] = (),
          discretes: dict[str, bool] | None = None) -> m.State:
    return m.State(seq=seq, sim_time=0.02 * seq, wall_time=1000.0 + seq, joints={}, mode={}, estop=False, cw=cw,
                   clearance=clr, discretes=discretes or {})


def region(name: str, kind: str, shape: str, size: tuple[float, ...],
           quat: tuple[float, float, float, float] = (2.0, 0.0, 0.0, 0.0)) -> m.Region:
    return m.Region(name, kind, shape, (1.0, -2.0, 0.5), quat, size)  # type: ignore[arg-type]


def info(*regions: m.Region) -> m.Info:
    return m.Info(version="t", contract=2, joints=(), cameras=(), lights=(), modes={}, verbs=(), regions=regions)


@pytest.fixture
def model(clock: Clock) -> StationModel:
    return StationModel("afd", BusCommandSink(MemoryBus()), clock=clock, wall_clock=clock)


def rows(model: StationModel) -> dict[str, tuple[str, str, str]]:
    return {r.arm: (r.text, r.level, r.motion) for r in model.clearance.readout().rows}


# --- the readout --------------------------------------------------------------------------------------------


def test_the_readout_names_each_arms_closest_pair_with_its_level_and_what_the_rules_do(model: StationModel) -> None:
    model.apply_state(state(1, clearance(HAND_RECEPTACLE, BOOMS_BAY, HANDS, BODY_PALLET)))
    assert rows(model) == {
        "rms": ("RMS 1.42 m BOOMS-BAY", "caution", "SLOW 40%"),
        "fts": ("FTS 2.50 m BODY-PALLET", "clear", ""),
        "fts_left": ("FTS L 0.06 m HAND-RECEPTACLE", "warning", "STOPPED"),
        # The right arm is the pair's other side: named from its own part.
        "fts_right": ("FTS R 0.30 m HAND-FTS L HAND", "clear", ""),
    }
    readout = model.clearance.readout()
    assert readout.live and not readout.inhibit
    assert [r.arm for r in readout.rows] == ["fts_left", "rms", "fts", "fts_right"], "warning, caution, clear"
    page = readout_html(readout)
    assert 'data-arm="fts_left" data-level="warning"' in page and "FTS L 0.06 m HAND-RECEPTACLE · STOPPED" in page


def test_two_arms_name_each_other_by_part_whatever_body_the_point_is_on(model: StationModel) -> None:
    arms = m.ClearancePair("fts_left", "fts_right", "fts_right_wrist_roll_link", 0.21, (0.0, 0.0, 0.0),
                           (0.0, 0.21, 0.0), level="caution")
    model.apply_state(state(1, clearance(arms, min_m={"fts_left": 0.21, "fts_right": 0.21}, scale={})))
    r = rows(model)
    assert r["fts_left"][0] == "FTS L 0.21 m ARM-FTS R ARM" and r["fts_right"][0] == "FTS R 0.21 m ARM-FTS L ARM"
    assert r["fts_left"][1] == r["fts_right"][1] == "caution"


def test_no_clearance_data_reads_dashes_and_draws_nothing(model: StationModel, clock: Clock) -> None:
    assert {text for text, _, _ in rows(model).values()} == {"RMS --", "FTS --", "FTS L --", "FTS R --"}
    model.apply_state(state(1, None))  # a robot side that does not measure clearance
    assert not model.clearance.readout().live and rows(model)["rms"][0] == "RMS --"
    assert model.clearance.lines() == ()


def test_stale_telemetry_clears_the_lines_and_the_numbers(model: StationModel, clock: Clock) -> None:
    model.apply_state(state(1, clearance(BOOMS_BAY)))
    assert len(model.clearance.lines()) == 1 and rows(model)["rms"][0] == "RMS 1.42 m BOOMS-BAY"
    clock.t += STALE_AFTER_S + 0.1
    assert model.clearance.lines() == ()
    assert rows(model)["rms"] == ("RMS --", "clear", "")
    model.apply_state(state(2, clearance(BOOMS_BAY)))  # telemetry back: so are they
    assert len(model.clearance.lines()) == 1


def test_beyond_the_range_no_pair_is_named_and_an_unreported_pair_is_not_guessed(model: StationModel) -> None:
    far = clearance(BOOMS_BAY, min_m={"rms": 1.4213, "fts": 3.0, "fts_left": 0.9, "fts_right": 0.1},
                    scale={"fts_right": 0.5})
    model.apply_state(state(1, far))
    r = rows(model)
    assert r["fts"] == ("FTS >3.0 m", "clear", "")
    # fts_left's own closest pair is not among those reported: its distance, without another arm's pair; its
    # level from what the rules do to it.
    assert r["fts_left"] == ("FTS L 0.90 m", "clear", "")
    assert r["fts_right"] == ("FTS R 0.10 m", "caution", "SLOW 50%")
    model.apply_state(state(2, clearance(BOOMS_BAY, min_m={"rms": 1.42}, scale={})))  # min_m rounded
    assert rows(model)["rms"][0] == "RMS 1.42 m BOOMS-BAY"


def test_inhibit_shows_from_the_clearance_state_or_the_echoed_discrete(model: StationModel) -> None:
    model.apply_state(state(1, clearance(BOOMS_BAY, inhibit=True)))
    readout = model.clearance.readout()
    assert readout.inhibit and "CLEARANCE INHIBIT" in readout_html(readout)
    assert rows(model)["rms"][2] == "", "inhibited: the rules do not slow it, so SLOW would be false"
    model.apply_state(state(2, None, discretes={"clearance_inhibit": True}))
    assert model.clearance.readout().inhibit
    model.apply_state(state(3, clearance(BOOMS_BAY)))
    assert not model.clearance.readout().inhibit and "CLEARANCE INHIBIT" not in readout_html(model.clearance.readout())


# --- the 3-D lines and the regions ----------------------------------------------------------------------------


def test_a_line_per_pair_from_point_a_to_point_b_coloured_by_level_closest_first(model: StationModel) -> None:
    model.apply_state(state(1, clearance(BOOMS_BAY, HAND_RECEPTACLE, HANDS)))
    lines = model.clearance.lines()
    assert [(ln.key, ln.level, ln.color, ln.text) for ln in lines] == [
        ("fts_left_hand/receptacle", "warning", LEVEL_COLORS["warning"], "0.06 m"),
        ("fts_left_hand/fts_right_hand", "clear", LEVEL_COLORS["clear"], "0.30 m"),
        ("rms_booms/bay", "caution", LEVEL_COLORS["caution"], "1.42 m"),
    ]
    booms = lines[2]
    assert booms.start == pytest.approx((1.0, 2.0, 3.0)) and booms.end == pytest.approx((1.0, 2.0, 1.579))
    assert booms.mid == pytest.approx((1.0, 2.0, 2.289))
    assert len({LEVEL_COLORS[level] for level in ("clear", "caution", "warning")}) == 3


def test_a_pair_that_cannot_be_drawn_is_dropped_and_the_rest_still_show(model: StationModel) -> None:
    bad = m.ClearancePair("rms_wrist", "orbiter", "sill", 0.8, (float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0))
    model.apply_state(state(1, clearance(bad, BOOMS_BAY, min_m={"rms": 0.8})))
    assert [ln.key for ln in model.clearance.lines()] == ["rms_booms/bay"]
    assert rows(model)["rms"][0] == "RMS 0.80 m", "the minimum holds; the bad pair names nothing"


def test_regions_become_translucent_shapes_by_kind(model: StationModel) -> None:
    model.apply_info(info(region("oms_pod", "keep_out", "box", (0.5, 1.0, 0.25)),
                          region("antenna", "caution_region", "sphere", (0.4,)),
                          region("duct", "keep_out", "capsule", (0.2, 1.5), quat=(0.0, 0.0, 0.0, 3.0))))
    shapes = {r.name: r for r in model.clearance.regions}
    assert shapes["oms_pod"].size == (1.0, 2.0, 0.5)  # half extents to the box's full dimensions
    assert shapes["oms_pod"].wxyz == (1.0, 0.0, 0.0, 0.0)
    assert shapes["antenna"].size == (0.4,) and shapes["antenna"].color == REGION_COLORS["caution_region"]
    assert shapes["duct"].size == (0.2, 1.5) and shapes["duct"].wxyz == (0.0, 0.0, 0.0, 1.0)
    assert shapes["oms_pod"].color == REGION_COLORS["keep_out"] != REGION_COLORS["caution_region"]
    assert all(0.0 < r.opacity < 1.0 for r in shapes.values())
    serial = model.clearance.region_serial
    model.apply_info(info(*(region(r.name, r.kind, r.shape, r.size if r.shape != "box" else (0.5, 1.0, 0.25),
                                   quat=(2.0, 0, 0, 0) if r.name != "duct" else (0, 0, 0, 3.0))
                            for r in model.clearance.regions)))
    assert model.clearance.region_serial == serial, "the same regions again: nothing to redraw"


def test_a_region_that_cannot_be_drawn_is_refused_by_name_and_field_and_the_others_stay(model: StationModel) -> None:
    model.apply_info(info(region("pod", "keep_out", "box", (0.5, 1.0)),
                          region("ball", "keep_out", "sphere", (-1.0,)),
                          region("spin", "caution_region", "sphere", (1.0,), quat=(0.0, 0.0, 0.0, 0.0)),
                          region("ok", "caution_region", "sphere", (1.0,)),
                          region("ok", "keep_out", "sphere", (2.0,))))
    assert [(r.name, r.kind) for r in model.clearance.regions] == [("ok", "caution_region")]
    notes = [e.text for e in model.log]
    assert any("region 'pod': size of a box is 3 positive number(s), got [0.5, 1.0]" in n for n in notes)
    assert any("region 'ball': size" in n for n in notes) and any("region 'spin': quat" in n for n in notes)
    assert any("region 'ok': name used twice" in n for n in notes)


# --- caution and warning ----------------------------------------------------------------------------------------


def ann(id_: str, level: str, text: str) -> m.Annunciation:
    return m.Annunciation(id_, level, text)  # type: ignore[arg-type]


def test_clearance_inhibit_lights_clr_inhibit_and_not_clearance(model: StationModel) -> None:
    model.apply_state(state(1, None, cw=(ann("clearance_inhibit", "caution", "CLEARANCE INHIBIT"),)))
    lit = {k: a.state for k, a in model.cw.annunciators.items() if a.lit}
    assert lit == {"clearance_inhibit": "alarm"}
    model.apply_state(state(2, None, cw=(ann("clearance/rms_booms/bay", "warning", "CLEARANCE RMS BOOMS - BAY"),
                                         ann("proximity/fts_left_hand/worksite", "caution",
                                             "PROXIMITY FTS LEFT HAND - WORKSITE"))))
    lit = {k for k, a in model.cw.annunciators.items() if a.active}
    assert lit == {"clearance", "proximity"}
    assert model.cw.annunciators["clearance"].definition.level == "warning" and model.cw.audible
    assert model.cw.annunciators["proximity"].definition.legend == "PROXIMITY"


def test_the_cw_history_names_the_parts_and_a_second_pair_joining(model: StationModel, clock: Clock) -> None:
    left = ann("proximity/fts_left_hand/worksite", "caution", "PROXIMITY FTS LEFT HAND - WORKSITE")
    rms = ann("proximity/rms_booms/bay", "caution", "PROXIMITY RMS BOOMS - BAY")
    model.apply_state(state(1, None, cw=(left,)))
    clock.t += 0.1
    model.apply_state(state(2, None, cw=(left, rms)))
    entries = [(h.annunciator, h.event, h.detail) for h in model.cw.history]
    assert entries == [("proximity", "on", "PROXIMITY FTS LEFT HAND - WORKSITE"),
                       ("proximity", "on", "PROXIMITY RMS BOOMS - BAY")]
    assert "PROXIMITY RMS BOOMS - BAY" in history_markdown(model.cw)
    model.apply_state(state(3, None, cw=(rms,)))  # one leaves: no entry; the legend stays on
    assert len(model.cw.history) == 2


# --- the view on a real viser server --------------------------------------------------------------------------




def test_the_view_reuses_its_nodes_and_draws_what_the_model_says(server: viser.ViserServer, model: StationModel,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    view = ClearanceView(server, model.clearance)
    added: list[str] = []
    for method in ("add_line_segments", "add_label", "add_box", "add_icosphere", "add_mesh_simple"):
        original = getattr(server.scene, method)

        def record(name: str, *args: Any, _original: Any = original, **kwargs: Any) -> Any:
            added.append(name)
            return _original(name, *args, **kwargs)

        monkeypatch.setattr(server.scene, method, record)
    view.refresh()
    assert not any(h.visible for h in (*view.lines, *view.labels))
    assert "RMS --" in view.readout.content

    model.apply_state(state(1, clearance(BOOMS_BAY, HAND_RECEPTACLE)))
    view.refresh()
    shown = [(h.visible, lb.visible, lb.text) for h, lb in zip(view.lines, view.labels, strict=True)]
    assert shown == [(True, True, "0.06 m"), (True, True, "1.42 m")] + [(False, False, "")] * (MAX_LINES - 2)
    np.testing.assert_allclose(view.lines[1].points, [[[1.0, 2.0, 3.0], [1.0, 2.0, 1.579]]], atol=1e-6)
    assert tuple(view.lines[0].colors[0, 0]) == LEVEL_COLORS["warning"]
    np.testing.assert_allclose(view.labels[1].position, (1.0, 2.0, 2.2895), atol=1e-3)
    assert 'data-level="caution"' in view.readout.content and "RMS 1.42 m BOOMS-BAY" in view.readout.content

    for seq in range(2, 20):  # the arm moves: lines move in place, no node comes or goes
        moved = m.ClearancePair("rms_booms", "orbiter", "bay", 1.4 - 0.01 * seq, (1.0, 2.0, 3.0 - 0.01 * seq),
                                (1.0, 2.0, 1.5), level="caution")
        model.apply_state(state(seq, clearance(moved)))
        view.refresh(text=False)
    assert added == []
    assert [h.visible for h in view.lines] == [True] + [False] * (MAX_LINES - 1)
    np.testing.assert_allclose(view.lines[0].points[0, 0], (1.0, 2.0, 2.81), atol=1e-6)

    model.apply_state(state(30, clearance(HAND_RECEPTACLE, scale={})))
    view.refresh(text=False)  # between text refreshes, a level change still shows at once
    assert 'data-arm="rms" data-level="clear"' in view.readout.content

    model.apply_info(info(region("pod", "keep_out", "box", (0.5, 1.0, 0.25)),
                          region("ball", "caution_region", "sphere", (0.4,)),
                          region("duct", "keep_out", "capsule", (0.2, 1.5))))
    view.refresh()
    assert added == ["/clearance/regions/pod", "/clearance/regions/ball", "/clearance/regions/duct"]
    assert isinstance(view.regions["pod"], viser.BoxHandle) and isinstance(view.regions["ball"], viser.IcosphereHandle)
    assert view.regions["pod"].opacity == pytest.approx(0.25)
    view.refresh()
    assert len(added) == 3, "regions are drawn once per fts/info change"


# --- the CLEARANCE INHIBIT switch through the real sim node ---------------------------------------------------




def test_the_inhibit_switch_rides_in_every_command_block() -> None:
    bus = MemoryBus()
    blocks: list[tuple[str, dict]] = []

    def serve(req: Any) -> None:
        blocks.append((Keys().verb_of(req.key), codec.loads(req.payload)))
        req.reply(codec.dumps({"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)
    model = StationModel("afd", BusCommandSink(bus))
    assert model.backup.flags["clearance_inhibit"] is False
    assert {b.name: b.legend for b in model.backup.switches}["clearance_inhibit"] == "CLEARANCE INHIBIT"
    model.backup.set("clearance_inhibit", True)
    model.press_estop().result(1.0)
    assert [(verb, body["discretes"]["clearance_inhibit"]) for verb, body in blocks] == [("discretes", True),
                                                                                        ("estop", True)]


def test_the_robot_side_echoes_the_inhibit_and_the_readout_shows_it(rig) -> None:
    _, node, station = rig
    box = station.backup.boxes["clearance_inhibit"]
    assert box.label == "CLEARANCE INHIBIT"
    station.model.post(lambda: station.model.backup.set("clearance_inhibit", True))
    cycle(node, station, n=3)
    assert station.model.state is not None and station.model.state.discretes["clearance_inhibit"] is True
    assert box.value is True
    assert station.model.clearance.readout().inhibit
    assert "CLEARANCE INHIBIT" in station.clearance.readout.content


def test_a_click_on_the_switch_is_not_undone_by_a_refresh_before_its_post_runs(rig) -> None:
    _, node, station = rig
    box = station.backup.boxes["clearance_inhibit"]
    for value in (True, False, True):
        box.value = value  # as viser sets it when the operator clicks, then calls back
        for cb in box._impl.update_cb:
            cb(GuiEvent(client=None, client_id=None, target=box))
        station.backup.refresh()  # a refresh of the view in between: it must not put the old flag back
        assert box.value is value
        cycle(node, station, n=2)
        assert station.model.backup.flags["clearance_inhibit"] is value and box.value is value
    assert station.model.state is not None and station.model.state.discretes["clearance_inhibit"] is True
