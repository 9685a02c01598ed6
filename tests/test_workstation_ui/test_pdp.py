"""The PDP matrix as data and logic: pages, legends, derived states, presses, disabled switches."""

from __future__ import annotations

import copy
import tomllib

import msgspec
import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config, parse_panel_config
from workstation_ui.model.panel_types import COLS, ROWS, PanelConfigError
from workstation_ui.model.station import StationModel

REQUIRED_PAGES = {"MAIN", "CAMERA", "MODE", "POS CTL", "RMS JNT", "LIGHTS", "AUTH"}


@pytest.fixture
def served():
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        assert isinstance(body.pop("discretes"), dict)  # backup discretes ride in every block (WH-28)
        sent.append((Keys().verb_of(req.key), body))
        req.reply(b'{"ok": true}')

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def telemetry(seq: int = 1, **extra) -> m.State:
    base = dict(seq=seq, sim_time=float(seq), wall_time=1000.0 + seq, joints={},
                mode={"fts_left": "hold", "fts_right": "teleop", "rms": "hold"}, estop=False)
    state = m.State(**base)
    for key, value in extra.items():  # cameras / lights arrive with the robot-side video work
        state = msgspec.structs.replace(state, **{key: value})
    return state


def find(model: StationModel, *legend: str) -> tuple[int, int]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend == legend:
                return r, c
    raise AssertionError(f"no switch {legend} on page {model.page}")


def test_the_shipped_panel_has_the_required_pages_on_a_4_by_5_matrix() -> None:
    config = load_panel_config()
    assert REQUIRED_PAGES <= set(config.pages)
    for page in config.pages.values():
        assert all(0 <= r < ROWS and 0 <= c < COLS for r, c in page.switches)
    assert len(config.camera_labels) == 11  # the ten cameras and the synthetic view (issue 20)


def test_every_page_can_get_back_to_main(served) -> None:
    model, _ = served
    for name in REQUIRED_PAGES - {"MAIN"}:
        model.page = name
        assert model.press(*find(model, "MAIN")) is None
        assert model.page == "MAIN"


def test_paging_and_the_panel_state_message(served) -> None:
    model, _ = served
    state = model.panel_state(seq=3, wall_time=5.0)
    assert state.page == "MAIN" and len(state.switches) == 4 and all(len(row) == 5 for row in state.switches)
    assert codec.decode(m.PanelState, codec.encode(state)) == state
    assert model.press(*find(model, "CAMERA")) is None
    assert model.page == "CAMERA" and model.panel_state().page == "CAMERA"


def test_camera_selection_latches_and_routing_changes_legends(served) -> None:
    model, _ = served
    model.press(*find(model, "CAMERA"))
    route = find(model, "TO SEC2", "--")
    assert model.panel_state().switches[route[0]][route[1]].state == "disabled"
    assert model.press(*route) is not None  # nothing selected yet: pressing does nothing
    assert model.cameras.monitors["secondary_2"] == "fts_right_wrist"

    model.press(*find(model, "BAY", "AFT P"))
    faces = model.panel_state().switches
    assert faces[1][3].state == "latched" and model.cameras.selected_camera == "bay_aft_port"
    assert model.press(*find(model, "TO SEC2", "AFT P")) is None
    assert model.cameras.monitors["secondary_2"] == "bay_aft_port"
    assert model.panel_state().switches[route[0]][route[1]].state == "latched"
    model.press(*find(model, "MAIN"))
    assert find(model, "SEC 2", "AFT P")  # the MAIN page shows what each monitor carries


def test_a_disabled_switch_does_nothing_even_when_pressed_directly(served) -> None:
    model, sent = served
    model.press(*find(model, "CAMERA"))
    model.press(*find(model, "L WRST"))  # a wrist camera has no pan/tilt/zoom
    model.press(*find(model, "PTZ", "L WRST"))
    zoom = find(model, "ZOOM", "IN")
    assert model.panel_state().switches[zoom[0]][zoom[1]].state == "disabled"

    def shown() -> tuple:
        return (model.page, dict(model.cameras.monitors), model.cameras.selected_camera, model.arms.frame,
                model.arms.rate_scale)

    before = shown()
    assert "disabled" in (model.press(*zoom) or "")
    assert shown() == before
    assert sent == []
    assert not model.log[-1].ok and "ZOOM IN" in model.log[-1].text  # the operator can see why


def test_pan_tilt_zoom_steps_the_selected_camera_from_its_reported_pose(served) -> None:
    model, sent = served
    model.apply_state(telemetry(cameras={"bay_fwd_port": {"pan": 10.0, "tilt": -20.0, "fovy": 40.0}}))
    model.press(*find(model, "CAMERA"))
    model.press(*find(model, "BAY", "FWD P"))
    assert model.press(*find(model, "PAN", "LEFT")) is None
    model.press(*find(model, "PTZ", "FWD P"))  # zoom is on the PTZ page (issue 20)
    assert model.press(*find(model, "ZOOM", "IN")) is None
    assert sent == [("camera_ptz", {"camera": "bay_fwd_port", "pan": 15.0, "station": "afd"}),
                    ("camera_ptz", {"camera": "bay_fwd_port", "fovy": 35.0, "station": "afd"})]


def test_mode_switches_latch_on_the_reported_mode_and_command_it(served) -> None:
    model, sent = served
    model.apply_state(telemetry())
    model.press(*find(model, "MODE"))
    faces = model.panel_state().switches
    assert faces[0][0].state == "latched" and faces[1][1].state == "latched"  # L HOLD, R TELE
    assert faces[1][0].state == "unlit"
    model.press(*find(model, "L CART"))
    assert sent[-1] == ("mode", {"arm": "fts_left", "mode": "cartesian", "station": "afd"})
    model.page = "MAIN"
    model.press(*find(model, "HOLD", "ALL"))
    assert [b["arm"] for v, b in sent[-3:]] == ["fts_left", "fts_right", "rms"]


def test_light_switches_cycle_off_on_dim_and_show_the_level(served) -> None:
    model, sent = served
    model.page = "LIGHTS"
    pos = find(model, "WORK", "LEFT")
    for level, shown, following in ((0.0, "unlit", 1.0), (1.0, "latched", 0.3), (0.3, "lit", 0.0)):
        model.apply_state(telemetry(seq=model.state.seq + 1 if model.state else 1,
                                    lights={"fts_worklight_left": level}))
        assert model.panel_state().switches[pos[0]][pos[1]].state == shown
        model.press(*pos)
        assert sent[-1] == ("light", {"light": "fts_worklight_left", "level": following, "station": "afd"})


def test_position_control_frame_and_rate_are_sent_to_the_robot_side(served) -> None:
    model, sent = served
    model.page = "POS CTL"
    model.press(*find(model, "FRAME", "TOOL"))
    model.press(*find(model, "VERNIER"))
    assert (model.arms.frame, model.arms.rate_scale) == ("tool", "vernier")
    faces = model.panel_state().switches
    # No telemetry yet, so the local settings show (test_rate_inputs.py: robot truth once it reports).
    assert faces[0][1].state == "latched" and faces[0][0].state == "unlit" and faces[1][1].state == "latched"
    assert sent == [("hand_controller", {"frame": "tool", "station": "afd"}),
                    ("hand_controller", {"scale": "vernier", "station": "afd"})]


def test_presses_off_the_matrix_or_on_blanks_are_refused(served) -> None:
    model, _ = served
    assert "4 x 5" in (model.press(4, 0) or "")
    assert "4 x 5" in (model.press(0, -1) or "")
    assert "blank" in (model.press(3, 4) or "")  # MAIN page, bottom right


def test_adding_a_function_is_a_data_change(tmp_path) -> None:
    with open(DEFAULT_PATH, "rb") as f:
        data = tomllib.load(f)
    data = copy.deepcopy(data)
    data["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["AFT P"], "action": "camera:bay_aft_port"})
    config = parse_panel_config(data)
    model = StationModel("afd", BusCommandSink(MemoryBus()), config=config)
    assert model.press(3, 4) is None and model.cameras.selected_camera == "bay_aft_port"


@pytest.mark.parametrize(
    ("mutate", "fragment"),
    [
        (lambda d: d["pages"][0]["switches"].append({"row": 4, "col": 0, "legend": ["X"], "action": "ack"}),
         "outside the 4 x 5 matrix"),
        (lambda d: d["pages"][0]["switches"].append({"row": 0, "col": 0, "legend": ["X"], "action": "ack"}),
         "position used twice"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "warp:9"}),
         "unknown action 'warp'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "page:NOPE"}),
         "no page 'NOPE'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"],
                                                      "action": "mode:rms:teleop"}), "unknown mode 'teleop'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["TOO LONG X"], "action": "ack"}),
         "longer than"),
        (lambda d: d.update(start_page="NOPE"), "start_page"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "hc:fts"}),
         "unknown arm 'fts'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"],
                                                      "action": "grip:rms:open"}), "unknown gripper arm 'rms'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"],
                                                      "action": "grip:fts_left:squeeze"}), "open or close"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"],
                                                      "action": "joint:rms_knee"}), "unknown RMS joint 'rms_knee'"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "drive:++"}),
         "must be \\+, - or 0"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "flyto:now"}),
         "takes 0 argument"),
        (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "ack",
                                                      "goto": "NOPE"}), "goto: no page 'NOPE'"),
        (lambda d: d["monitors"].update(primary="nope"), "unknown camera 'nope'"),
    ],
)
def test_a_bad_panel_definition_is_refused_with_a_reason(mutate, fragment: str) -> None:
    with open(DEFAULT_PATH, "rb") as f:
        data = tomllib.load(f)
    mutate(data)
    with pytest.raises(PanelConfigError, match=fragment):
        parse_panel_config(data)


def test_modes_the_robot_side_does_not_run_yet_are_disabled(served) -> None:
    model, sent = served
    model.apply_info(m.Info(version="t", contract=1, joints=(), cameras=(), lights=(), modes={}, verbs=(),
                            modes_available={"fts_left": ("hold",), "fts_right": ("hold",),
                                             "rms": ("hold", "orbiter_unloaded", "orbiter_loaded")}))
    model.apply_state(telemetry())
    model.press(*find(model, "MODE"))
    faces = model.panel_state().switches
    assert faces[0][1].state == "disabled"  # L TELE
    assert faces[2][2].state == "unlit"  # ORB LOAD
    assert "disabled" in (model.press(0, 1) or "") and sent == []
    assert model.press(2, 2) is None
    assert sent[-1] == ("mode", {"arm": "rms", "mode": "orbiter_loaded", "station": "afd"})
