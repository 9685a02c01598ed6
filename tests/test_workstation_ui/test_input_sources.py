"""The station's side of input ownership (docs/bus.md, "Input ownership"; docs/panel.md, "Input sources"):
which devices its on-screen controls stream, the controls following the arm while another source drives,
the SOURCE key on POS CTL and the verb it sends, the per-device readout; then a station on the real robot
side yielding a device to a driver."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from tests.conftest import free_port
from tests.test_workstation_ui.conftest import Clock, cycle
from workstation_ui.app import Station, StationSettings
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.panel_types import COLS, ROWS
from workstation_ui.model.station import StationModel

OWN = "afd/onscreen"
DEVICES = ("minimaster/left", "minimaster/right", "thc", "rhc", "rms_joint")
HC_FRAME = (0.5, 1.0, 2.0, 1.0, 0.0, 0.0, 0.0)
TELEOP_LEFT = {"fts_left": "teleop", "fts_right": "hold", "rms": "orbiter_unloaded"}
SLAVE_Q = 0.3


@pytest.fixture
def served():
    """A model for station afd whose robot side answers every command and records (verb, body)."""
    bus = MemoryBus()
    sent: list[tuple[str, dict]] = []
    replies: list[dict] = []

    def serve(req) -> None:
        body = codec.loads(req.payload)
        body.pop("discretes", None)
        sent.append((Keys().verb_of(req.key), body))
        req.reply(codec.dumps(replies.pop(0) if replies else {"ok": True}))

    bus.serve("fts/station/*/cmd/*", serve)
    clock = Clock()
    model = StationModel("afd", BusCommandSink(bus), clock=clock)
    return model, sent, replies, clock


def status(source: str | None = None, selected: str | None = None, heard: tuple[str, ...] = (),
           refused: dict[str, int] | None = None) -> m.InputStatus:
    rates = {s: 50.0 for s in heard}
    if source is not None:
        rates.setdefault(source, 50.0)
    return m.InputStatus(source=source, rate_hz=50.0 if source else 0.0, age_s=0.01 if source else None,
                         selected=selected, heard=rates, refused=refused or {})


def telemetry(model: StationModel, inputs: dict[str, m.InputStatus] | None = None, holder: str | None = None,
              mode: dict[str, str] | None = None, q: float = SLAVE_Q) -> m.State:
    """The next state: the left arm in teleop and the hand controllers flying the RMS, unless ``mode`` says
    otherwise; every FTS joint at ``q``; ``inputs`` for the devices named, the rest idle."""
    seq = model.state.seq + 1 if model.state else 1
    joints = {f"{arm}_{j}": m.JointSample(q, 0.0) for arm in ("fts_left", "fts_right") for j in m.MINIMASTER_JOINTS}
    s = m.State(seq=seq, sim_time=seq * 0.02, wall_time=1000.0 + seq, joints=joints, mode=mode or TELEOP_LEFT,
                estop=False, authority=holder, hc=m.HcState("rms", "body", None, "coarse"),
                poses={"hc_frame": HC_FRAME}, inputs={d: status() for d in DEVICES} | (inputs or {}))
    model.apply_state(s)
    return s


def streamed(model: StationModel) -> set[str]:
    return {device for device, _ in model.stream_samples()}


# --- the streaming rule ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(("inputs_thc", "holder", "streams"), [
    (status(), None, True),  # first come, idle
    (status(OWN), None, True),  # owned by this screen
    (status(OWN, selected=OWN), "afd", True),  # selected: this screen
    (status("afd/spacemouse", selected="afd/spacemouse"), "afd", False),  # selected: another source
    (status(None, selected="afd/spacemouse"), "afd", False),  # selected and not streaming yet: still not ours
    (status(OWN, selected="afd/spacemouse"), "afd", False),  # selected away from the owner: stop at once
    (status(OWN, heard=("ssf/onscreen",)), None, True),  # another screen heard: screens never yield
    (status("ssf/onscreen"), None, False),  # another screen got it first: wait, no fight
    (status(OWN, heard=("afd/spacemouse",)), None, False),  # a driver heard: yield to it
    (status(OWN, heard=("ops/replay",)), None, False),  # a replay of any station, nobody holding: yield
    (status("afd/spacemouse"), None, False),  # the driver took it over
    (status(OWN, heard=("ssf/spacemouse",)), "afd", True),  # a non-holder's driver: it cannot own it
    (status("ssf/spacemouse"), "afd", True),  # an owner that lost authority: the device is ours to take
    (status(OWN, heard=("afd/spacemouse",)), "afd", False),  # the holder's own driver: yield
])
def test_the_screen_streams_a_device_only_when_it_may_be_its_owner(served, inputs_thc: m.InputStatus,
                                                                   holder: str | None, streams: bool) -> None:
    model, *_ = served
    mode = {"fts_left": "hold", "fts_right": "hold", "rms": "orbiter_unloaded"}
    telemetry(model, {"thc": inputs_thc}, holder=holder, mode=mode)
    assert model.sources.streams("thc") is streams
    assert ("thc" in streamed(model)) is streams
    assert "rhc" in streamed(model)  # the decision is per device: rhc is idle and streams


def test_the_authority_gate_still_holds_whatever_the_device_says(served) -> None:
    model, *_ = served
    telemetry(model, {"minimaster/left": status(OWN, selected=OWN)}, holder="ssf")
    assert model.sources.streams("minimaster/left")  # ours by selection, but ssf holds authority:
    assert model.stream_samples() == ()


def test_without_inputs_in_telemetry_every_device_streams(served) -> None:
    model, *_ = served
    s = telemetry(model)
    model.apply_state(msgspec.structs.replace(s, seq=s.seq + 1, wall_time=s.wall_time + 1, inputs={}))
    assert streamed(model) == {"minimaster/left", "thc", "rhc"}
    assert all(sample.source == "onscreen" for _, sample in model.stream_samples())


# --- the controls follow the arm while another source drives ------------------------------------------


def test_a_master_another_source_drives_follows_the_slave_and_is_taken_back_from_there(served) -> None:
    model, *_ = served
    telemetry(model)
    model.arms.set_master_joint("fts_left", 0, 1.2)  # the operator moves the slider in teleop
    telemetry(model, q=SLAVE_Q)
    assert model.arms.masters["fts_left"].q[0] == 1.2 and model.arms.master_live("fts_left")
    driver = {"minimaster/left": status("afd/mm_hw")}
    telemetry(model, driver, q=0.7)  # a hardware master took the arm and moved it
    assert not model.arms.master_live("fts_left") and "minimaster/left" not in streamed(model)
    assert model.arms.masters["fts_left"].q == [0.7] * 7  # follows the slave, as outside teleop
    telemetry(model, q=0.7)  # the driver went quiet and the device is idle: the screen takes it back
    left = dict(model.stream_samples())["minimaster/left"]
    assert left.q == (0.7,) * 7 and left.source == "onscreen"  # from where the arm is, not 1.2: no jump


def test_the_gizmo_lets_go_and_ignores_drags_while_another_source_flies_the_arm(served) -> None:
    model, *_ = served
    rms_hc = {"fts_left": "hold", "fts_right": "hold", "rms": "orbiter_unloaded"}
    telemetry(model, mode=rms_hc)
    arms = model.arms
    arms.gizmo_drag(np.asarray(HC_FRAME[:3]) + (0.75, 0.0, 0.0), HC_FRAME[3:])
    assert arms.gizmo.dragging and arms.gizmo.v[0] == pytest.approx(0.5)
    telemetry(model, {"thc": status("afd/spacemouse"), "rhc": status("afd/spacemouse")}, mode=rms_hc)
    assert not arms.gizmo_live() and not arms.gizmo.dragging and arms.gizmo.v == (0.0, 0.0, 0.0)
    assert arms.gizmo.anchor == HC_FRAME  # sits at the hand-controller frame
    arms.gizmo_drag(np.asarray(HC_FRAME[:3]) + (0.75, 0.0, 0.0), HC_FRAME[3:])
    assert not arms.gizmo.dragging and not {"thc", "rhc"} & streamed(model)
    telemetry(model, mode=rms_hc)  # idle again: the gizmo is the operator's
    arms.gizmo_drag(np.asarray(HC_FRAME[:3]) + (0.75, 0.0, 0.0), HC_FRAME[3:])
    assert dict(model.stream_samples())["thc"].v[0] == pytest.approx(0.5)


def test_the_joint_drive_stops_and_is_disabled_while_another_source_drives_rms_joint(served) -> None:
    model, *_ = served
    model.apply_info(m.Info(version="t", contract=1, cameras=(), lights=(), modes={}, verbs=(),
                            joints=(m.JointInfo("rms_elbow_pitch", "rms", "hinge", -3.0, 3.0, 0.03),)))
    single = {"fts_left": "hold", "fts_right": "hold", "rms": "single_joint"}
    telemetry(model, mode=single)
    model.rms.select_rms_joint("rms_elbow_pitch")
    model.rms.drive_rms_joint(1)
    assert dict(model.stream_samples())["rms_joint"].rate == pytest.approx(0.03)
    telemetry(model, {"rms_joint": status("ops/replay")}, mode=single)
    assert model.rms.rms_drive == 0 and not model.rms.joint_drive_ready()
    assert "rms_joint" not in streamed(model)
    telemetry(model, mode=single)
    assert dict(model.stream_samples())["rms_joint"].rate == 0.0  # taken back at rest, not resuming the drive


# --- SOURCE on POS CTL --------------------------------------------------------------------------------------


def find(model: StationModel, first: str) -> tuple[tuple[int, int], m.PdpFace]:
    faces = model.panel_state().switches
    for r in range(ROWS):
        for c in range(COLS):
            if faces[r][c].legend[:1] == (first,):
                return (r, c), faces[r][c]
    raise AssertionError(f"no switch {first} on page {model.page}")


def test_source_cycles_auto_onscreen_and_each_heard_source_and_sends_input_source(served) -> None:
    model, sent, _, _ = served
    model.page = "POS CTL"
    heard = {"thc": status(OWN, heard=("ssf/onscreen", "afd/spacemouse")), "rhc": status(heard=("afd/spacemouse",)),
             "minimaster/left": status(heard=("ops/replay",))}
    telemetry(model, heard)
    at, face = find(model, "SOURCE")
    assert at == (2, 4) and face.legend == ("SOURCE", "AUTO") and face.state == "unlit"
    assert model.sources.options() == [None, OWN, "afd/spacemouse", "ops/replay", "ssf/onscreen"]

    def press_and_report(selected: dict[str, str | None]) -> tuple[str, ...]:
        assert model.press(*at) is None
        model.poll()
        telemetry(model, {d: msgspec.structs.replace(heard.get(d, status()), selected=selected.get(d))
                          for d in {*heard, *selected}})
        return find(model, "SOURCE")[1].legend

    assert press_and_report(dict.fromkeys(DEVICES, OWN)) == ("SOURCE", "ONSCRN")
    assert sent[-1] == ("input_source", {"source": OWN, "station": "afd"})
    assert find(model, "SOURCE")[1].state == "latched"
    assert press_and_report({"thc": "afd/spacemouse", "rhc": "afd/spacemouse"}) == ("SOURCE", "spacemo")
    assert sent[-1] == ("input_source", {"source": "afd/spacemouse", "devices": ["rhc", "thc"], "station": "afd"})
    assert press_and_report({"minimaster/left": "ops/replay"}) == ("SOURCE", "ops/rep")
    assert sent[-1] == ("input_source", {"source": "ops/replay", "devices": ["minimaster/left"], "station": "afd"})
    assert press_and_report({"thc": "ssf/onscreen"}) == ("SOURCE", "ssf/ons")
    assert press_and_report({}) == ("SOURCE", "AUTO")
    assert sent[-1] == ("input_source", {"source": None, "station": "afd"})
    assert find(model, "SOURCE")[1].state == "unlit"


def test_source_shows_the_press_until_telemetry_reports_it_and_a_refusal_at_once(served) -> None:
    model, sent, replies, clock = served
    model.page = "POS CTL"
    telemetry(model)
    at, _ = find(model, "SOURCE")
    model.press(*at)
    model.press(*at)  # a second press before telemetry caught up goes on from the first
    assert [b["source"] for _, b in sent[-2:]] == [OWN, None]
    model.press(*at)
    model.poll()
    telemetry(model)  # not reported yet, the reply just in
    assert find(model, "SOURCE")[1].legend == ("SOURCE", "ONSCRN") and find(model, "SOURCE")[1].state == "lit"
    clock.t += 2.0
    telemetry(model)
    telemetry(model)  # accepted, then cleared (a new holder): telemetry is the truth again
    assert find(model, "SOURCE")[1].legend == ("SOURCE", "AUTO")
    replies.append({"ok": False, "error": "afd does not hold command authority"})
    model.press(*at)
    model.poll()
    telemetry(model)
    assert find(model, "SOURCE")[1].legend == ("SOURCE", "AUTO")
    assert "REFUSED" in model.log[-1].text


def test_source_is_disabled_while_this_station_may_not_command(served) -> None:
    model, sent, _, _ = served
    model.page = "POS CTL"
    telemetry(model, holder="ssf")
    at, face = find(model, "SOURCE")
    assert face.state == "disabled" and model.press(*at) is not None
    assert not [v for v, _ in sent if v == "input_source"]


# --- the readout ----------------------------------------------------------------------------------------


def test_the_readout_has_one_row_per_device_with_owner_rate_age_refusals_and_selection(served) -> None:
    model, *_ = served
    assert model.sources.readout() == "waiting for telemetry"
    telemetry(model, {"thc": status("afd/testdrv", selected="afd/testdrv", heard=(OWN,),
                                    refused={OWN: 12, "ssf/onscreen": 3}),
                      "minimaster/left": status(OWN)}, holder="afd")
    text = model.sources.readout()
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ")}
    assert set(rows) >= set(DEVICES)
    assert rows["thc"] == "| thc | afd/testdrv | 50 | 0.01 s | 15 | SEL | follows |"
    assert rows["minimaster/left"] == "| minimaster/left | afd/onscreen | 50 | 0.01 s | 0 |  | streams |"
    assert rows["rms_joint"] == "| rms_joint | idle | 0 | -- | 0 |  | streams |"
    assert text.startswith("**SOURCE** testdrv (afd/testdrv)")


# --- on the real robot side -----------------------------------------------------------------------------


def test_the_station_yields_a_master_to_a_driver_and_the_driver_flies_the_arm(world) -> None:
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    station = Station(bus, StationSettings(station_id="afd", port=free_port(), video_overlay=False))
    model = station.model
    try:
        cycle(node, station, n=3)
        model.arms.set_mode("fts_left", "teleop")
        cycle(node, station, n=10)
        assert model.state.mode["fts_left"] == "teleop" and node.inputs.owner("minimaster/left") == OWN
        names = model.arms.masters["fts_left"].joint_names()
        q = [model.state.joints[n].q for n in names]

        def drive(n: int) -> None:
            sample = m.MinimasterInput(tuple(q), station="afd", source="mm_hw")  # type: ignore[arg-type]
            for _ in range(n):
                bus.put("fts/station/afd/input/minimaster/left", codec.encode(sample))
                cycle(node, station, n=1)

        drive(30)  # heard, the screen stops; quiet for the stale time, the device goes to the driver
        assert node.inputs.owner("minimaster/left") == "afd/mm_hw"
        assert not model.sources.streams("minimaster/left")
        assert "minimaster/left" not in {d for d, _ in model.stream_samples()}
        start = model.state.joints["fts_left_elbow_pitch"].q
        q[3] += 0.1
        drive(60)
        elbow = model.state.joints["fts_left_elbow_pitch"].q
        assert elbow - start > 0.05  # the driver flies the arm, from where it was (re-indexed)
        assert model.arms.masters["fts_left"].q[3] == pytest.approx(elbow)  # the slider follows the arm
        assert "| minimaster/left | afd/mm_hw |" in model.sources.readout()
    finally:
        station.stop()
        node.close()
