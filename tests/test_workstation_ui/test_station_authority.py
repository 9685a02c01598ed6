"""Command authority at the station, pure model (seed WH-31): the AUTH page and its switch states, AUTH REQ
and AUTH LOST, the status line, other stations' commands in the command log, no inputs or discretes sent
while another station holds authority."""

from __future__ import annotations

import copy
import tomllib

import pytest

from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.protocol.vocabulary import AUTHORITY_ACTIONS
from workstation_ui.model.authority import ROBOT, AuthorityView, describe
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config, parse_panel_config
from workstation_ui.model.panel_types import COLS, ROWS, PanelConfigError
from workstation_ui.model.station import StationModel
from workstation_ui.views.panel import command_log

SWITCHES = {"REQUEST": ("REQUEST",), "TAKEOVER": ("TAKE", "OVER"), "RELEASE": ("RELEASE",)}


@pytest.fixture
def served():
    """A model for station afd whose robot side answers every command and records (verb, body)."""
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        verb = Keys().verb_of(req.key)
        sent.append((verb, body))
        reply = {"ok": True, "outcome": "granted"} if verb == "authority" else {"ok": True}
        req.reply(codec.dumps(reply))

    bus.serve("fts/station/*/cmd/*", serve)
    return StationModel("afd", BusCommandSink(bus)), sent


def telemetry(model: StationModel, holder: str | None = None, pending: m.AuthorityPending | None = None,
              cw: tuple[m.Annunciation, ...] = (), mode: dict[str, str] | None = None, **extra) -> m.State:
    seq = model.state.seq + 1 if model.state else 1
    fields: dict = dict(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq, joints={},
                        mode=mode or {"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=False, cw=cw,
                        authority=holder, authority_pending=pending)
    s = m.State(**{**fields, **extra})
    model.apply_state(s)
    return s


def face(model: StationModel, *legend: str) -> tuple[tuple[int, int], str]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend == legend:
                return (r, c), faces[r][c].state
    raise AssertionError(f"no switch {legend} on page {model.page}: {faces}")


def auth_faces(model: StationModel) -> dict[str, str]:
    """State of every AUTH switch (GRANT and DENY show the asking station on their second line)."""
    model.page = "AUTH"
    out = {name: face(model, *legend)[1] for name, legend in SWITCHES.items()}
    pending = model.authority.view().pending
    who = pending.station.upper() if pending else "--"
    out["GRANT"] = face(model, "GRANT", who)[1]
    out["DENY"] = face(model, "DENY", who)[1]
    return out


def test_main_reaches_the_auth_page_which_shows_the_holder_and_leads_back() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    telemetry(model, holder="ssf")
    (r, c), _ = face(model, "AUTH", "SSF")  # MAIN shows who holds authority
    assert model.press(r, c) is None and model.page == "AUTH"
    assert model.press(*face(model, "MAIN")[0]) is None and model.page == "MAIN"
    assert load_panel_config().pages["AUTH"].switches[(3, 4)].legend == ("MAIN",)


@pytest.mark.parametrize(
    ("holder", "pending", "expected"),
    [
        (None, None, {"REQUEST": "unlit", "TAKEOVER": "disabled", "RELEASE": "disabled", "GRANT": "disabled",
                      "DENY": "disabled"}),
        ("afd", None, {"REQUEST": "latched", "TAKEOVER": "disabled", "RELEASE": "unlit", "GRANT": "disabled",
                       "DENY": "disabled"}),
        ("afd", m.AuthorityPending("ssf", "request", 20.0),
         {"REQUEST": "latched", "TAKEOVER": "disabled", "RELEASE": "unlit", "GRANT": "lit", "DENY": "lit"}),
        ("ssf", None, {"REQUEST": "unlit", "TAKEOVER": "unlit", "RELEASE": "disabled", "GRANT": "disabled",
                       "DENY": "disabled"}),
        ("ssf", m.AuthorityPending("afd", "request", 20.0),
         {"REQUEST": "lit", "TAKEOVER": "unlit", "RELEASE": "disabled", "GRANT": "disabled", "DENY": "disabled"}),
        ("ssf", m.AuthorityPending("afd", "takeover", 5.0),
         {"REQUEST": "disabled", "TAKEOVER": "lit", "RELEASE": "disabled", "GRANT": "disabled",
          "DENY": "disabled"}),
        # A third station already waits: the robot side would refuse a second request or takeover.
        ("ssf", m.AuthorityPending("gnd", "request", 20.0),
         {"REQUEST": "disabled", "TAKEOVER": "disabled", "RELEASE": "disabled", "GRANT": "disabled",
          "DENY": "disabled"}),
    ],
)
def test_auth_switch_states_follow_the_holder_and_the_pending_request(
        holder: str | None, pending: m.AuthorityPending | None, expected: dict[str, str]) -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    telemetry(model, holder=holder, pending=pending)
    assert auth_faces(model) == expected


def test_auth_switches_send_the_authority_verb_without_discretes_while_another_holds(served) -> None:
    model, sent = served
    telemetry(model, holder=None)
    model.page = "AUTH"
    assert model.press(*face(model, "REQUEST")[0]) is None
    assert sent[-1] == ("authority", {"action": "request", "station": "afd",
                                      "discretes": {b: False for b in model.backup.flags}})
    telemetry(model, holder="ssf")
    assert model.press(*face(model, "TAKE", "OVER")[0]) is None
    # The robot side merges the flags of any command it accepts: a non-holder's must not reach it.
    assert sent[-1] == ("authority", {"action": "takeover", "station": "afd"})
    model.poll()
    assert [e.text for e in model.log] == ["AUTHORITY REQUEST: granted", "AUTHORITY TAKEOVER: granted"]


def test_a_waiting_takeover_is_not_sent_again_so_its_timer_does_not_restart(served) -> None:
    model, sent = served
    telemetry(model, holder="ssf", pending=m.AuthorityPending("afd", "takeover", 6.2))
    assert model.authority.act("takeover") is None
    assert sent == [] and model.log[-1].text == "AUTHORITY TAKEOVER: already waiting (7 s left)"
    assert model.authority.act("request") is not None  # the robot side says what it makes of that


def test_a_disabled_auth_switch_sends_nothing_and_says_why(served) -> None:
    model, sent = served
    telemetry(model, holder="afd")
    model.page = "AUTH"
    (r, c), state = face(model, "GRANT", "--")
    assert state == "disabled"
    assert "disabled" in (model.press(r, c) or "") and sent == []


def test_auth_req_lights_when_another_station_asks_this_holder_and_clears_after(served) -> None:
    model, _ = served
    telemetry(model, holder="afd")
    assert model.cw.annunciators["auth_request"].state == "dead"
    telemetry(model, holder="afd", pending=m.AuthorityPending("ssf", "takeover", 9.0))
    req = model.cw.annunciators["auth_request"]
    assert req.state == "alarm" and model.cw.master_alarm and not model.cw.audible  # a caution
    assert req.sources == ("authority_requested",)
    model.cw.acknowledge()
    telemetry(model, holder="afd")  # denied or lapsed
    assert req.state == "dead"
    # The station that asks does not see AUTH REQ: it is the holder who must answer.
    other = StationModel("ssf", BusCommandSink(MemoryBus()))
    telemetry(other, holder="afd", pending=m.AuthorityPending("ssf", "takeover", 9.0))
    assert other.cw.annunciators["auth_request"].state == "dead"


def test_auth_lost_lights_from_the_robot_sides_caution() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    telemetry(model, cw=(m.Annunciation("authority_lost/afd", "caution", "AUTHORITY LOST: AFD"),))
    assert model.cw.annunciators["auth_lost"].state == "alarm"


@pytest.mark.parametrize(
    ("holder", "pending", "required", "fragments"),
    [
        (None, None, False, ["none", "any station may command"]),
        (None, None, True, ["none", "refused until a station holds it"]),
        ("afd", None, False, ["`afd` (this station)"]),
        ("afd", m.AuthorityPending("ssf", "request", 12.3), False, ["**AUTH REQ**", "`ssf` asks (13 s)"]),
        ("afd", m.AuthorityPending("ssf", "takeover", 4.0), False, ["`ssf` takes over in 4 s unless denied"]),
        ("ssf", None, False, ["`ssf`", "**NO AUTHORITY** here", "from `afd` are refused"]),
        ("ssf", m.AuthorityPending("afd", "request", 0.2), False, ["requested, waiting for `ssf` (1 s)"]),
        ("ssf", m.AuthorityPending("afd", "takeover", 3.5), False, ["takeover in 4 s unless `ssf` denies"]),
    ],
)
def test_the_status_line_names_the_holder_and_the_waiting_station_with_seconds_left(
        holder: str | None, pending: m.AuthorityPending | None, required: bool, fragments: list[str]) -> None:
    view = AuthorityView("afd", holder, pending, known=True, required=required)
    status = view.status()
    assert all(f in status for f in fragments), status
    if holder != "afd":
        assert "AUTH REQ" not in status


def test_no_inputs_stream_while_another_station_holds_authority_and_pressed_grips_are_dropped() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    joints = {f"fts_left_{j}": m.JointSample(0.1, 0.0) for j in m.MINIMASTER_JOINTS}
    teleop = {"fts_left": "teleop", "fts_right": "hold", "rms": "orbiter_unloaded"}
    hc = m.HcState("rms", "body", None, "coarse")
    poses = {"hc_frame": (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)}
    telemetry(model, holder="afd", mode=teleop, hc=hc, poses=poses, joints=joints)
    samples = dict(model.stream_samples())
    assert set(samples) == {"minimaster/left", "thc", "rhc"}
    assert all(s.station == "afd" for s in samples.values())  # the robot side checks it against the holder
    model.arms.master_grip("fts_left", "open")
    telemetry(model, holder="ssf", mode=teleop, hc=hc, poses=poses, joints=joints)
    assert model.stream_samples() == ()
    telemetry(model, holder=None, mode=teleop, hc=hc, poses=poses, joints=joints)
    left = dict(model.stream_samples())["minimaster/left"]
    assert left.grip is None  # pressed while ssf held authority: not fired now


def entry(seq: int, verb: str, station: str | None, args: dict | None, ok: bool = True,
          error: str | None = None) -> m.CommandLogEntry:
    return m.CommandLogEntry(seq=seq, wall_time=2000.0 + seq, sim_time=seq * 0.1, verb=verb, station=station,
                             args=args, ok=ok, error=error)


def test_other_stations_commands_and_authority_events_join_the_command_log_marked() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_command_log(entry(1, "mode", "ssf", {"arm": "rms", "mode": "single_joint", "station": "ssf"}))
    model.apply_command_log(entry(2, "mode", "afd", {"arm": "rms", "mode": "hold", "station": "afd"}))  # own
    model.apply_command_log(entry(3, "authority", None, {"event": "request by ssf lapsed"}))
    model.apply_command_log(entry(4, "estop", None, {}))
    model.apply_command_log(entry(5, "joint_target", "ssf", {"joint": "rms_wrist_roll", "q": 9.0}, ok=False,
                                  error="q 9.0 is outside its limits"))
    assert [(e.origin, e.text, e.ok) for e in model.log] == [
        ("ssf", 'MODE {"arm": "rms", "mode": "single_joint"}: ok', True),
        (ROBOT, "AUTHORITY: request by ssf lapsed", True),
        ("no station", "ESTOP: ok", True),
        ("ssf", 'JOINT_TARGET {"joint": "rms_wrist_roll", "q": 9.0}: REFUSED: q 9.0 is outside its limits', False),
    ]
    shown = command_log(model)
    assert shown.index("**[ssf]** JOINT_TARGET") < shown.index("**[robot]** AUTHORITY: request by ssf lapsed")


def test_describe_names_the_authority_action_and_cuts_long_arguments() -> None:
    assert describe(entry(1, "authority", "ssf", {"station": "ssf", "action": "takeover"}, ok=False,
                          error="ssf does not hold authority")) == \
        "AUTHORITY TAKEOVER: REFUSED: ssf does not hold authority"
    text = describe(entry(2, "fly_to", "ssf", {"position": [1.123456789] * 30}))
    assert text.endswith("…: ok") and len(text) < 100


def test_panel_files_with_a_bad_authority_action_or_station_condition_are_refused() -> None:
    base = tomllib.loads(DEFAULT_PATH.read_text())
    bad_action = copy.deepcopy(base)
    bad_action["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "authority:steal"})
    with pytest.raises(PanelConfigError, match="unknown authority action 'steal'"):
        parse_panel_config(bad_action)
    bad_condition = copy.deepcopy(base)
    bad_condition["annunciators"].append({"id": "x", "legend": "X", "level": "caution", "station": "authority_req"})
    with pytest.raises(PanelConfigError, match="unknown station condition 'authority_req'"):
        parse_panel_config(bad_condition)


def test_the_authority_actions_are_the_contracts() -> None:
    import typing

    assert AUTHORITY_ACTIONS == typing.get_args(typing.get_type_hints(m.AuthorityCommand)["action"])


def test_no_inputs_stream_under_require_authority_until_this_station_holds_it() -> None:
    model = StationModel("afd", BusCommandSink(MemoryBus()))
    model.apply_info(m.Info(version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(), joints=(),
                            authority=m.AuthorityInfo(True, 10.0, 30.0, 5.0, ("estop", "authority"))))
    hc = m.HcState("rms", "body", None, "coarse")
    poses = {"hc_frame": (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)}
    rate = {"fts_left": "hold", "fts_right": "hold", "rms": "orbiter_unloaded"}
    telemetry(model, holder=None, mode=rate, hc=hc, poses=poses)
    assert model.stream_samples() == ()
    assert "refused until a station holds it" in model.authority.view().status()
    telemetry(model, holder="afd", mode=rate, hc=hc, poses=poses)
    assert [d for d, _ in model.stream_samples()] == ["thc", "rhc"]
