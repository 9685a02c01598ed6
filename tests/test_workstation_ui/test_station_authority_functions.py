"""Command authority split by function at the station, pure model (issue 20; seed WH-05, SW-14): the AUTH page's
key per function (request, release, latched while held), the legends and the status line saying what this station
holds, and what the station streams and sends following the function."""

from __future__ import annotations

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from workstation_ui.model.authority import AuthorityView
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel

FUNCTION_KEYS = {"rms": ("AUTH", "RMS"), "fts_left": ("AUTH", "FTS L"), "fts_right": ("AUTH", "FTS R"),
                 "cameras": ("AUTH", "CAM")}


@pytest.fixture
def served():
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:
        sent.append((Keys().verb_of(req.key), codec.loads(req.payload)))
        req.reply(codec.dumps({"ok": True, "outcome": "granted"}))

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def telemetry(model: StationModel, holders: dict[str, str | None],
              pendings: dict[str, m.AuthorityPending] | None = None, hc_arm: str = "rms") -> None:
    seq = model.state.seq + 1 if model.state else 1
    whole = set(holders.values())
    model.apply_state(m.State(
        seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq, joints={},
        mode={"fts_left": "teleop", "fts_right": "hold", "rms": "single_joint"}, estop=False,
        authority=next(iter(whole)) if len(whole) == 1 else None,
        hc=m.HcState(hc_arm, "tool", None, "coarse"),
        authority_functions=holders, authority_pending_functions=pendings or {}))


def faces(model: StationModel) -> dict[tuple[str, ...], str]:
    """Every face on the page by its legend's first two lines, with its state."""
    out = model.panel_state().switches
    return {tuple(out[r][c].legend[:2]): out[r][c].state for r in range(ROWS) for c in range(COLS)
            if out[r][c].legend}


def legend(model: StationModel, first: tuple[str, ...]) -> tuple[str, ...]:
    out = model.panel_state().switches
    return next(out[r][c].legend for r in range(ROWS) for c in range(COLS) if out[r][c].legend[:2] == first)


def press(model: StationModel, first: tuple[str, ...]) -> str | None:
    out = model.panel_state().switches
    r, c = next((r, c) for r in range(ROWS) for c in range(COLS) if out[r][c].legend[:2] == first)
    return model.press(r, c)


def test_the_auth_page_requests_and_releases_each_function_and_shows_who_holds_it(served) -> None:
    model, sent = served
    telemetry(model, {"rms": "afd", "fts_left": "ssf", "fts_right": None, "cameras": "ssf"},
              {"cameras": m.AuthorityPending("gnd", "request", 12.0)})
    model.page = "AUTH"
    state = faces(model)
    assert [state[FUNCTION_KEYS[f]] for f in FUNCTION_KEYS] == ["latched", "unlit", "unlit", "disabled"]
    assert legend(model, FUNCTION_KEYS["fts_left"]) == ("AUTH", "FTS L", "SSF")
    assert legend(model, FUNCTION_KEYS["fts_right"]) == ("AUTH", "FTS R", "--")
    assert press(model, FUNCTION_KEYS["rms"]) is None  # held here: releases it
    assert press(model, FUNCTION_KEYS["fts_left"]) is None  # held by ssf: asks it
    assert "disabled" in (press(model, FUNCTION_KEYS["cameras"]) or ""), "gnd already waits for cameras"
    assert [(v, b["action"], b.get("functions")) for v, b in sent] == \
        [("authority", "release", ["rms"]), ("authority", "request", ["fts_left"])]
    # The whole-station keys still act on all four, sent without functions, as before the split.
    assert state[("RELEASE",)] == "unlit" and state[("TAKE", "OVER")] == "disabled"  # gnd waits for cameras
    press(model, ("RELEASE",))
    assert sent[-1][1]["action"] == "release" and "functions" not in sent[-1][1]
    # A request of this station's waiting on a function: its key is lit; MAIN's AUTH key says SPLIT.
    telemetry(model, {"rms": "afd", "fts_left": "ssf", "fts_right": None, "cameras": "ssf"},
              {"fts_left": m.AuthorityPending("afd", "request", 20.0)})
    assert faces(model)[FUNCTION_KEYS["fts_left"]] == "lit"
    assert model.authority.legend_fields()["holder"] == "SPLIT"
    status = model.authority.view().status()
    assert status.startswith("split: RMS **here**, FTS L `ssf`, FTS R none, CAM `ssf` · this station holds RMS")
    assert "FTS L: request waiting for `ssf` (20 s)" in status


def test_the_status_line_and_auth_req_for_a_function_another_station_asks_for(served) -> None:
    model, _ = served
    telemetry(model, {"rms": "afd", "fts_left": "ssf", "fts_right": "ssf", "cameras": "ssf"},
              {"rms": m.AuthorityPending("ssf", "takeover", 8.0)})
    view = model.authority.view()
    assert view.asked_here and view.asking() == "ssf" and not view.held_elsewhere
    assert "**AUTH REQ**: `ssf` takes over RMS (8 s)" in view.status()
    model.page = "AUTH"
    assert faces(model)[("GRANT", "SSF")] == "lit"
    telemetry(model, dict.fromkeys(FUNCTION_KEYS, "ssf"))
    view = model.authority.view()
    assert view.held_elsewhere and not view.split and "**NO AUTHORITY** here" in view.status()


def test_the_station_streams_and_sends_flags_only_for_what_it_may_command(served) -> None:
    model, sent = served
    telemetry(model, {"rms": "ssf", "fts_left": "afd", "fts_right": None, "cameras": "ssf"}, hc_arm="rms")
    view = model.authority.view()
    assert [d for d in ("minimaster/left", "minimaster/right", "thc", "rhc", "rms_joint")
            if view.may_drive(d, "rms")] == ["minimaster/left", "minimaster/right"]
    assert view.may_drive("thc", "fts_left") and not view.may_drive("thc", None)  # unknown: the robot's rms
    streamed = {device for device, _ in model.stream_samples()}
    assert streamed <= {"minimaster/left", "minimaster/right"} and "minimaster/left" in streamed
    # Holding a function, this station's backup-switch flags go with its commands (the robot side keeps those
    # that concern functions it holds); the SOURCE key needs an arm.
    model.authority.act("request", ("cameras",))
    assert "discretes" in sent[-1][1]
    model.page = "POS CTL"
    telemetry(model, {"rms": "ssf", "fts_left": "ssf", "fts_right": "ssf", "cameras": "afd"})
    assert model.authority.view().may("cameras") and not model.authority.view().may_command_an_arm
    assert model.stream_samples() == ()


def test_a_robot_side_from_before_the_split_is_read_as_one_holder_of_everything() -> None:
    state = m.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False, authority="ssf",
                    authority_pending=m.AuthorityPending("afd", "request", 5.0))
    view = AuthorityView.of("afd", state)
    assert view.holders == dict.fromkeys(FUNCTION_KEYS, "ssf") and not view.split
    assert view.waiting_here == "request" and view.switch_state("request", ("rms",)) == "lit"
