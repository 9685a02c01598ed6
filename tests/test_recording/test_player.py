"""The player (recording/player.py): a real run recorded with the Recorder, played into a headless station model,
the station's state compared with the recorded one; seek, speed, pause and fast; the replay verb and its
refusals; ``fts-client play`` over real Zenoh on loopback."""

from __future__ import annotations

import json
from bisect import bisect_right
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from recording.model import BusMessage
from recording.player import Player, timeline_events
from recording.reader import Recording, open_recording
from recording.recorder import Recorder, RecordSettings
from server.bridge.local import LocalRobot
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import MemoryBus, Sample
from server.protocol.errors import BusTimeout
from server.protocol.keys import Keys
from workstation_ui.model.commands import BusCommandSink
from workstation_ui.model.station import StationModel

T0_NS = 1_700_000_000_000_000_000
KEYS = Keys()
DT = 0.02
PROCEDURE = "oru_changeout"
STEPS = ("approach the ORU", "grasp the ORU", "withdraw")
MONITORS = {"primary": "fts_left_wrist", "secondary_1": "payload_bay_aft", "secondary_2": None}


class NoMetrics:
    """The recorder's metrics sink for a recording without run metrics (recording/metrics.py is another helper's):
    the metrics message is put on the bus by the run itself."""

    def feed(self, m: object) -> None:
        return None

    def report(self) -> object:
        raise LookupError("this run's metrics are put on the bus by the test")


@dataclass
class RecordedRun:
    path: Path
    recording: Recording
    estop_s: float
    """When the e-stop went in (seconds from the recording's start, about)."""


def _procedure(state: str, step: int) -> bytes:
    return codec.encode(msg.ProcedureStatus(
        name=PROCEDURE, title="ORU changeout", state=state, step=step, steps=len(STEPS), emove="E1",
        step_title=STEPS[step] if step < len(STEPS) else "", progress=step / len(STEPS)))


def record_run(path: Path) -> RecordedRun:
    """A short real run: the sim node on a MemoryBus (LocalRobot, a manual clock that is also the recorder's),
    a joint driven so the pose changes, a procedure's steps, a station's panel, an e-stop (a C&W onset) and a
    metrics message, recorded by the lead's Recorder without the derived messages."""
    robot = LocalRobot(state_rate_hz=30.0)
    bus = robot.bus

    def at() -> int:
        return T0_NS + round(robot.t * 1e9)

    recorder = Recorder(bus, KEYS, record=RecordSettings(path=path, derived=False, video=False),
                        metrics=NoMetrics(), clock_ns=at).start()

    def run(seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            robot.step(DT)

    def command(verb: str, body: dict[str, object]) -> None:
        future = bus.request_async(KEYS.station_cmd("afd", verb), codec.dumps(body), timeout=5.0)
        robot.step(DT)
        reply = json.loads(future.result(5.0))
        assert reply["ok"], reply

    try:
        bus.put(KEYS.station("afd", "panel"), codec.encode(msg.PanelState(
            station="afd", page="MAIN", switches=(), monitors=MONITORS, master_alarm=False, seq=1)))
        run(0.2)
        command("joint_target", {"joint": "fts_head_pan", "q": 0.6})
        for step in range(len(STEPS)):
            bus.put(KEYS.procedure_status, _procedure("running", step))
            run(0.4)
        bus.put(KEYS.procedure_status, _procedure("done", len(STEPS)))
        bus.put(KEYS.metrics, codec.encode(msg.RunMetrics(
            start_wall_time=0.0, end_wall_time=1.2, task_time_s=1.2, move_and_wait_fraction=None)))
        run(0.2)
        estop_s = robot.t
        command("estop", {})
        run(0.4)
    finally:
        recorder.stop()
        robot.close()
    return RecordedRun(path, open_recording(path), estop_s)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    return record_run(tmp_path_factory.mktemp("replay") / "run.mcap")


class ManualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class Replayed:
    """A player on a MemoryBus stepped by hand, and a headless station model fed from the bus as the Station
    app feeds it (states, the replay status, the panels)."""

    bus: MemoryBus
    player: Player
    model: StationModel
    clock: ManualClock
    heard: list[Sample]

    def step(self) -> None:
        self.player.step()
        self.model.poll()
        self.model.poll()  # replies posted by the first poll's sends


@pytest.fixture
def replayed(recorded: RecordedRun) -> Iterator[Replayed]:
    bus = MemoryBus()
    clock = ManualClock()
    model = StationModel("replay", BusCommandSink(bus, KEYS), clock=clock)
    heard: list[Sample] = []
    bus.subscribe(KEYS.state, lambda s: model.post(lambda: model.apply_state(codec.decode(msg.State, s.payload))))
    bus.subscribe(KEYS.replay_status, lambda s: model.post(lambda: model.replay.apply_status(s.payload)))
    bus.subscribe(KEYS.station_any("panel"),
                  lambda s: model.post(lambda: model.replay.apply_panel(KEYS.station_of(s.key), s.payload)))
    bus.subscribe(f"{KEYS.prefix}/**", heard.append)
    player = Player(bus, recorded.recording, KEYS, clock=clock, playing=False, start_s=0.0).start(thread=False)
    try:
        yield Replayed(bus, player, model, clock, heard)
    finally:
        player.stop()


def recorded_state_at(recording: Recording, t: float) -> msg.State:
    states = recording.topic(KEYS.state)
    i = bisect_right([m.log_time_ns for m in states], recording.start_ns + round(t * 1e9))
    assert i, f"no state at or before {t} s"
    return codec.decode(msg.State, states[i - 1].payload)


def bus_messages(recording: Recording) -> list:
    return [m for m in recording.messages if not m.derived]


# --- the station shows the recording as it was ------------------------------------------------------------


def test_station_state_matches_the_recording_at_three_times(recorded: RecordedRun, replayed: Replayed) -> None:
    shown = {}
    # Late first, then back: a seek back must let the earlier state in (the core drops an older state otherwise).
    for t in (recorded.estop_s + 0.2, 0.5, 1.2):
        replayed.player.seek(t)
        replayed.step()
        want = recorded_state_at(recorded.recording, t)
        state = replayed.model.state
        assert state is not None, t
        assert state.seq == want.seq, t
        assert {n: s.q for n, s in state.joints.items()} == {n: s.q for n, s in want.joints.items()}
        assert [a.id for a in state.cw] == [a.id for a in want.cw]
        assert state.procedure == want.procedure
        shown[t] = state
    late, early, middle = shown.values()
    assert "estop" in {a.id for a in late.cw} and "estop" not in {a.id for a in early.cw}
    # The pose changed over the run, so equal joints above are not a coincidence of a still robot.
    assert early.joints["fts_head_pan"].q != pytest.approx(late.joints["fts_head_pan"].q, abs=1e-3)
    assert early.procedure is not None and middle.procedure is not None
    assert (early.procedure.step, middle.procedure.step) == (0, 2)
    # The C&W the operator sees is the recorded one, also long into a pause: the paused replay's last state is
    # the recording's moment, not telemetry that stopped coming (TLM STALE, the annunciator "link").
    replayed.player.seek(recorded.estop_s + 0.2)
    replayed.step()
    for _ in range(10):
        replayed.clock.t += 0.5
        replayed.step()
        replayed.model.update_conditions()
    active = {a.definition.id for a in replayed.model.cw.annunciators.values() if a.active}
    assert "estop" in active and "link" not in active


def test_monitors_follow_the_recorded_station(replayed: Replayed) -> None:
    assert replayed.model.cameras.monitors != MONITORS
    replayed.step()
    assert replayed.model.replay.active and replayed.model.replay.follow == "afd"
    for monitor, camera in MONITORS.items():
        assert replayed.model.cameras.monitors[monitor] == camera


def test_a_live_station_has_no_timeline_and_follows_no_panel() -> None:
    bus = MemoryBus()
    model = StationModel("afd", BusCommandSink(bus, KEYS))
    before = dict(model.cameras.monitors)
    model.replay.apply_panel("ssf", codec.encode(msg.PanelState(
        station="ssf", page="MAIN", switches=(), monitors={"primary": "payload_bay_aft"}, master_alarm=False)))
    assert not model.replay.active and model.replay.status is None
    assert model.cameras.monitors == before


def test_first_step_puts_the_sticky_messages(recorded: RecordedRun, replayed: Replayed) -> None:
    replayed.player.step()
    topics = [s.key for s in replayed.heard]
    assert topics[0] == KEYS.replay_status
    # At the start only what was recorded at the first instant: the panel and the info, nothing later.
    assert KEYS.station("afd", "panel") in topics
    assert KEYS.procedure_status not in topics


# --- timing: play, speed, pause, seek, fast -----------------------------------------------------------------


def test_playing_follows_the_clock_at_its_speed(recorded: RecordedRun, replayed: Replayed) -> None:
    player, clock = replayed.player, replayed.clock
    player.step()
    player.set_speed(2.0)
    player.play()
    clock.t += 0.25
    replayed.step()
    assert player.position_s == pytest.approx(0.5)
    latest = replayed.model.state
    assert latest is not None and latest.seq == recorded_state_at(recorded.recording, 0.5).seq
    player.pause()
    replayed.heard.clear()
    clock.t += 1.0
    replayed.step()
    assert player.position_s == pytest.approx(0.5)
    assert [s.key for s in replayed.heard if s.key != KEYS.replay_status] == []
    status = player.status()
    assert (status.playing, status.speed) == (False, 2.0)


def test_a_late_step_puts_every_message_once(recorded: RecordedRun) -> None:
    """The thread's first step (or the one after a seek) comes a little after the player started: what fell due
    in between is put, each message once, not only the latest of each sticky topic."""
    bus, clock = MemoryBus(), ManualClock()
    heard: list[tuple[str, bytes]] = []
    bus.subscribe(f"{KEYS.prefix}/**", lambda s: heard.append((s.key, s.payload)) if s.key != KEYS.replay_status
                  else None)
    player = Player(bus, recorded.recording, KEYS, clock=clock, start_s=0.0)
    clock.t += 0.5
    player.step()
    end = recorded.recording.start_ns + round(0.5 * 1e9)
    assert heard == [(m.topic, m.payload) for m in bus_messages(recorded.recording) if m.log_time_ns <= end]
    heard.clear()
    player.seek(1.0)
    clock.t += 0.25
    player.step()
    states = [codec.decode(msg.State, p).seq for k, p in heard if k == KEYS.state]
    start = recorded.recording.start_ns
    after = [codec.decode(msg.State, m.payload).seq for m in recorded.recording.topic(KEYS.state)
             if start + 1e9 < m.log_time_ns <= start + 1.25e9]
    assert after and states == [recorded_state_at(recorded.recording, 1.0).seq, *after]


def test_play_to_the_end_stops_there(recorded: RecordedRun, replayed: Replayed) -> None:
    player, clock = replayed.player, replayed.clock
    player.play()
    clock.t += recorded.recording.duration_s + 1.0
    replayed.step()
    assert player.finished
    assert player.position_s == pytest.approx(recorded.recording.duration_s)
    assert not player.status().playing


def test_fast_puts_every_bus_message_in_order(recorded: RecordedRun) -> None:
    bus = MemoryBus()
    heard: list[Sample] = []
    bus.subscribe(f"{KEYS.prefix}/**", lambda s: heard.append(s) if s.key != KEYS.replay_status else None)
    with Player(bus, recorded.recording, KEYS, fast=True, start_s=0.0) as player:
        assert player.wait(timeout=30.0)
    want = bus_messages(recorded.recording)
    assert [(s.key, s.payload) for s in heard] == [(m.topic, m.payload) for m in want]
    assert player.stats().sent == len(want)


def test_from_and_to_play_a_window(recorded: RecordedRun) -> None:
    bus = MemoryBus()
    states: list[msg.State] = []
    bus.subscribe(KEYS.state, lambda s: states.append(codec.decode(msg.State, s.payload)))
    with Player(bus, recorded.recording, KEYS, fast=True, start_s=0.5, end_s=1.0) as player:
        assert player.wait(timeout=30.0)
    assert states[0].seq == recorded_state_at(recorded.recording, 0.5).seq  # the sticky state at --from first
    assert states[-1].seq == recorded_state_at(recorded.recording, 1.0).seq


# --- the replay verb and the refusals ------------------------------------------------------------------------


def _cmd(bus: MemoryBus, verb: str, body: object, station: str = "replay") -> dict:
    raw = body if isinstance(body, bytes) else codec.dumps(body)
    return json.loads(bus.request(KEYS.station_cmd(station, verb), raw, timeout=1.0))


def test_replay_verb_drives_the_timeline(recorded: RecordedRun, replayed: Replayed) -> None:
    bus = replayed.bus
    reply = _cmd(bus, "replay", {"action": "seek", "t": 1.1, "discretes": {}, "station": "replay"})
    assert reply["ok"] and reply["position_s"] == pytest.approx(1.1) and reply["playing"] is False
    assert reply["duration_s"] == pytest.approx(recorded.recording.duration_s)
    reply = _cmd(bus, "replay", {"action": "play", "speed": 4})
    assert reply["playing"] is True and reply["speed"] == 4.0
    assert _cmd(bus, "replay", {"action": "seek", "t": 1e6})["position_s"] == pytest.approx(
        recorded.recording.duration_s)  # clamped to the recording
    assert _cmd(bus, "replay", {"action": "status"})["file"] == "run.mcap"


@pytest.mark.parametrize(("body", "field"), [
    ({"action": "speed", "speed": 3}, "speed"),
    ({"action": "speed"}, "speed"),
    ({"action": "seek"}, "t"),
    ({"action": "rewind"}, "action"),
    ({"action": "seek", "t": 1.0, "velocity": 2}, "velocity"),
    (b"not json", "JSON"),
])
def test_bad_replay_commands_are_refused_naming_the_field(replayed: Replayed, body: object, field: str) -> None:
    before = replayed.player.status()
    reply = _cmd(replayed.bus, "replay", body)
    assert reply["ok"] is False and field in reply["error"], reply
    after = replayed.player.status()
    assert (after.position_s, after.playing, after.speed) == (before.position_s, before.playing, before.speed)


def test_robot_verbs_are_refused_read_only(replayed: Replayed) -> None:
    for verb, body in (("joint_target", {"joint": "fts_head_pan", "q": 0.0}), ("estop", {}),
                       ("video_request", {"cameras": ["fts_left_wrist"]}), ("authority", {"action": "request"})):
        reply = _cmd(replayed.bus, verb, body, station="afd")
        assert reply == {"ok": False, "error": "replay of run.mcap: read-only, the robot is not live"}
    assert replayed.player.refused["estop"] == 1


def test_pdp_press_is_left_to_the_station(replayed: Replayed) -> None:
    with pytest.raises(BusTimeout, match="declined"):
        replayed.bus.request(KEYS.station_cmd("replay", "pdp_press"), b'{"row": 0, "col": 0}', timeout=1.0)


def test_info_and_the_procedure_listing_are_served(recorded: RecordedRun, replayed: Replayed) -> None:
    info = codec.decode(msg.Info, replayed.bus.request(KEYS.info, b"", timeout=1.0))
    assert info.joints
    reply = _cmd(replayed.bus, "procedure", {"action": "list"})
    assert reply["ok"]
    [listing] = reply["procedures"]
    assert listing["name"] == PROCEDURE and [s["title"] for s in listing["steps"]] == list(STEPS)


def test_station_timeline_actions_go_through_the_send_path(replayed: Replayed) -> None:
    model, player = replayed.model, replayed.player
    replayed.step()
    model.replay.set_speed(0.5)
    model.replay.play()
    replayed.step()
    assert player.status().playing and player.status().speed == 0.5
    model.replay.toggle()
    replayed.step()
    assert not player.status().playing
    events = model.replay.status.events if model.replay.status else ()
    estop = next(i for i, e in enumerate(events) if e.kind == "cw" and "EMERGENCY STOP" in e.label)
    model.replay.jump(estop)
    replayed.step()
    assert player.position_s == pytest.approx(events[estop].t)
    assert model.state is not None and "estop" in {a.id for a in model.state.cw}
    with pytest.raises(ValueError, match="speed"):
        model.replay.set_speed(3.0)
    assert any("REPLAY" in entry.text for entry in model.log)


def test_scrubbing_sends_a_few_seeks_not_one_per_move(replayed: Replayed) -> None:
    model, clock = replayed.model, replayed.clock
    replayed.step()
    seeks: list[float] = []
    replayed.bus.serve(KEYS.station_cmd("replay", "replay"),
                       lambda r: (seeks.append(json.loads(r.payload).get("t")), r.decline()))
    for i in range(20):  # one drag: 20 slider updates within 0.2 s
        model.replay.scrub(0.05 * i)
        clock.t += 0.01
        replayed.step()
    assert len(seeks) == 1
    clock.t += 0.3
    model.replay.tick()
    replayed.step()
    assert seeks == [0.0, pytest.approx(0.95)]  # the first, then where the drag ended
    assert replayed.player.position_s == pytest.approx(0.95)


# --- the timeline's events ---------------------------------------------------------------------------------


def test_events_are_the_cw_onsets_the_procedure_steps_and_the_metrics(recorded: RecordedRun) -> None:
    recording = recorded.recording
    events = timeline_events(bus_messages(recording), KEYS, recording.start_ns)
    kinds = [(e.kind, e.label) for e in events]
    assert ("cw", "WARNING: EMERGENCY STOP") in kinds
    steps = [label for kind, label in kinds if kind == "procedure"]
    assert steps == [f"{PROCEDURE} {i + 1}/3: {title}" for i, title in enumerate(STEPS)] + [f"{PROCEDURE} completed"]
    assert [kind for kind, _ in kinds].count("metrics") == 1
    estop = next(e for e in events if e.label == "WARNING: EMERGENCY STOP")
    assert estop.t == pytest.approx(recorded.estop_s, abs=0.1)
    assert [e.t for e in events] == sorted(e.t for e in events)


# --- fts-client play over Zenoh ------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", [["--fast"], ["--speed", "8"]])
def test_fts_client_play_delivers_the_recording_over_zenoh(recorded: RecordedRun, mode: list[str]) -> None:
    import threading

    from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
    from tests.conftest import free_port
    from tests.test_integration.procs import run_cli

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    heard: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(s: Sample) -> None:
        if s.key != KEYS.replay_status:
            with lock:
                heard.append((s.key, s.payload))

    with ZenohBus(ZenohSettings(listen=(endpoint,))) as bus:
        bus.subscribe(f"{KEYS.prefix}/**", on_sample)
        done = run_cli(["fts_workstation.client", "--connect", endpoint, "play", str(recorded.path), *mode],
                       timeout=60.0)
    assert done.returncode == 0, done.stderr
    want = [(m.topic, m.payload) for m in bus_messages(recorded.recording)]
    assert f"played {len(want)} messages" in done.stdout
    lost = [(i, k) for i, (k, p) in enumerate(want) if (k, p) not in heard]
    assert heard == want, f"{len(heard)} of {len(want)} heard; lost {lost[:6]}"


def test_fts_client_play_refuses_a_bad_file(tmp_path: Path) -> None:
    from tests.test_integration.procs import run_cli

    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    done = run_cli(["fts_workstation.client", "play", str(bad)])
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"fts-client play: {bad}: not an MCAP file"]


def test_a_flapping_caution_is_one_event_per_holdoff_and_the_steps_stay_listed() -> None:
    from recording.player import CW_EVENT_HOLDOFF_S


    def state(i: int, on: bool) -> BusMessage:
        cw = (msg.Annunciation(id="rate_limit/rms_shoulder_pitch", level="caution", text="RATE LIMIT"),) if on else ()
        body = msg.State(seq=i, sim_time=0.25 * i, wall_time=0.0, joints={}, mode={}, estop=False, cw=cw,
                       procedure=msg.ProcedureStatus(name="p", state="running", step=i // 40, steps=3,
                                                   step_title=f"s{i // 40}"))
        return BusMessage(int(0.25 * i * 1e9), KEYS.state, codec.encode(body))

    # On and off every other state (0.5 s period) for 30 s, over three procedure steps of 10 s each.
    messages = [state(i, i % 2 == 0) for i in range(120)]
    events = timeline_events(messages, KEYS, 0)
    cw_times = [e.t for e in events if e.kind == "cw"]
    assert cw_times == [0.0, CW_EVENT_HOLDOFF_S, 2 * CW_EVENT_HOLDOFF_S]
    assert [e.label for e in events if e.kind == "procedure"] == ["p 1/3: s0", "p 2/3: s1", "p 3/3: s2"]
