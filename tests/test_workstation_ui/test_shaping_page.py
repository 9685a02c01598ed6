"""The SHAPING page (issue 15; seed SS-01..SS-10): each key sends the ``shaping`` verb with what it means, the
keys and legends show telemetry's ``shaping``, and FREQ +/- step from the frequency designed for now."""

from __future__ import annotations

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel


@pytest.fixture
def served():
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:  # noqa: ANN001
        body = codec.loads(req.payload)
        body.pop("discretes", None)
        body.pop("station", None)
        sent.append((Keys().verb_of(req.key), body))
        req.reply(codec.dumps({"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def telemetry(model: StationModel, shaping: m.ShapingState | None, tip: m.RmsTip | None = None) -> None:
    seq = model.state.seq + 1 if model.state else 1
    model.apply_state(m.State(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq, joints={},
                              mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=False,
                              shaping=shaping, rms_tip=tip))


def face(model: StationModel, *legend: str) -> tuple[tuple[int, int], m.Switch]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend[:len(legend)] == legend:
                return (r, c), faces[r][c]
    raise AssertionError(f"no switch {legend} on page {model.page}: {[f.legend for row in faces for f in row]}")


def test_main_leads_to_the_shaping_page_and_shows_the_shaper(served) -> None:
    model, _ = served
    assert face(model, "SHAPING")[1].legend == ("SHAPING", "--")
    telemetry(model, m.ShapingState("digital", True, 0.57, 0.02, "joint", 1.76, 5))
    pos, sw = face(model, "SHAPING")
    assert sw.legend == ("SHAPING", "DIGITAL")
    model.press(*pos)
    assert model.page == "SHAPING"


def test_the_keys_send_the_shaping_verb_and_show_what_telemetry_reports(served) -> None:
    model, sent = served
    model.page = "SHAPING"
    telemetry(model, m.ShapingState("off", True, 0.57, 0.02, "joint"))
    assert face(model, "OFF")[1].state == "latched" and face(model, "FREQ", "AUTO")[1].state == "latched"
    assert face(model, "FREQ", "0.57HZ")[1] and face(model, "LENGTH", "--")[1]
    for legend, expected in ((("ZVD",), {"shaper": "zvd"}), (("DIGITAL",), {"shaper": "digital"}),
                             (("FREQ", "+"), {"freq_hz": 0.62}), (("FREQ", "-"), {"freq_hz": 0.52}),
                             (("FREQ", "AUTO"), {"auto": True}), (("CART", "CMD"), {"option": "cartesian"}),
                             (("JOINT", "RATES"), {"option": "joint"})):
        model.press(*face(model, *legend)[0])
        assert sent[-1] == ("shaping", expected), legend
    telemetry(model, m.ShapingState("zvd", False, 0.62, 0.02, "cartesian", 1.61, 3))
    assert face(model, "ZVD")[1].state == "latched" and face(model, "OFF")[1].state == "unlit"
    assert face(model, "FREQ", "AUTO")[1].state == "unlit" and face(model, "CART", "CMD")[1].state == "latched"
    assert face(model, "LENGTH", "1.61S")[1] and face(model, "FREQ", "0.62HZ")[1]


def test_freq_steps_stay_inside_the_accepted_range(served) -> None:
    model, sent = served
    model.page = "SHAPING"
    telemetry(model, m.ShapingState("zv", False, 0.05, 0.0, "joint", 10.0, 2))
    model.press(*face(model, "FREQ", "-")[0])
    assert sent[-1] == ("shaping", {"freq_hz": 0.05})


def test_rms_oscillation_has_its_annunciator() -> None:
    from workstation_ui.model.cw import CautionWarning
    from workstation_ui.model.panel_config import load_panel_config

    cw = CautionWarning(load_panel_config().annunciators)
    cw.update(["rms_oscillation"], [], 1.0)
    lit = {a.definition.legend: a.definition.level for a in cw.annunciators.values() if a.lit}
    assert lit == {"RMS OSC": "caution"}


def test_the_page_shows_the_first_mode_estimate_and_the_tip_vibration_live(served) -> None:
    model, _ = served
    model.page = "SHAPING"
    assert face(model, "MODE")[1].legend == ("MODE", "--") and face(model, "TIP VIB")[1].legend == ("TIP VIB", "--")
    telemetry(model, m.ShapingState("digital", False, 0.40, 0.02, "joint", 3.5, 5, mode_hz=0.29),
              m.RmsTip((0.0, 0.012, 0.0), 0.012, 0.0234))
    assert face(model, "MODE")[1].legend == ("MODE", "0.29HZ"), "the estimate, not the set design frequency"
    assert face(model, "FREQ", "0.40HZ")[1]
    assert face(model, "TIP VIB")[1].legend == ("TIP VIB", "23MM")
    telemetry(model, m.ShapingState("digital", False, 0.40, 0.02, "joint", 3.5, 5, mode_hz=0.31),
              m.RmsTip((0.0, 0.0, 0.0), 0.0, 0.0004))
    assert face(model, "MODE")[1].legend == ("MODE", "0.31HZ")
    assert face(model, "TIP VIB")[1].legend == ("TIP VIB", "0MM")
