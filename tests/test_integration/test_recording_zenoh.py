"""The recorder against a real robot side over real Zenoh on loopback (docs/recording.md): an ORU changeout
recorded and read back against what a plain subscriber heard, commands with their log entries, rotation, a
killed recorder, a full disk, the ``--record``/``--foxglove`` wiring and the live Foxglove WebSocket server."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from recording.model import JOINTS_TOPIC, SCENE_TOPIC, TF_TOPIC
from recording.reader import open_recording
from recording.recorder import Recorder, RecordSettings
from server.protocol import codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from server.protocol.keys import Keys
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.test_integration.procs import ROOT, python_env, robot_side, running, wait_for
from tests.test_recording.checks import validate_channels

pytestmark = pytest.mark.zenoh

KEYS = Keys()
STATION = "itest"
def recorder(bus: ZenohBus, **settings: object) -> Recorder:
    return Recorder(bus, KEYS, record=RecordSettings(**settings))  # type: ignore[arg-type]


@contextmanager
def session(endpoint: str) -> Iterator[ZenohBus]:
    bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
    try:
        yield bus
    finally:
        bus.close()


class Tap:
    """A plain subscriber to everything under the prefix, in the order it arrived per key."""

    def __init__(self, bus: ZenohBus) -> None:
        self._lock = threading.Lock()
        self.heard: dict[str, list[bytes]] = {}
        self._sub = bus.subscribe(f"{KEYS.prefix}/**", self._on_sample)

    def _on_sample(self, sample: Sample) -> None:
        with self._lock:
            self.heard.setdefault(sample.key, []).append(sample.payload)

    def close(self) -> dict[str, list[bytes]]:
        self._sub.close()
        with self._lock:
            return {k: list(v) for k, v in self.heard.items()}


def panel(seq: int, cameras: list[str]) -> bytes:
    routing = dict(zip(("primary", "secondary_1", "secondary_2"), cameras, strict=False))
    return codec.encode(m.PanelState(station=STATION, page="MAIN", switches=(), monitors=routing,
                                     master_alarm=False, seq=seq, wall_time=time.time()))


class PanelLoop:
    """The station's panel at 2 Hz, routing three cameras to its monitors (so the robot side renders them)."""

    def __init__(self, bus: ZenohBus, cameras: list[str]) -> None:
        self._bus, self._cameras = bus, cameras
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        seq = 0
        while not self._stop.is_set():
            seq += 1
            self._bus.put(KEYS.station(STATION, "panel"), panel(seq, self._cameras))
            self._stop.wait(0.5)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """The robot side in its own process, video at its default rate."""
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", timeout=10.0) as (endpoint, client, proc):
        yield endpoint, client, proc


def contiguous_in(recorded: list[bytes], heard: list[bytes]) -> tuple[int, int]:
    """Where ``recorded`` sits in ``heard`` as one unbroken run: (how many of ``heard`` before it, after it)."""
    assert recorded, "nothing heard"
    # A payload can repeat (a still camera's frame), so try each place the first one occurs.
    for start in (i for i, p in enumerate(heard) if p == recorded[0]):
        if heard[start:start + len(recorded)] == recorded:
            return start, len(heard) - start - len(recorded)
    kept = set(heard)
    missing = [i for i, p in enumerate(recorded) if p not in kept]
    raise AssertionError(f"{len(recorded)} messages are not an unbroken run of the {len(heard)} that should hold "
                         f"them; absent from the run: indexes {missing[:20]}")


def test_a_procedure_run_over_zenoh_is_recorded_whole_and_every_channel_validates(sim, tmp_path) -> None:
    """The camera survey (lights, camera pointing, an operator confirmation) run by a station over real Zenoh
    against the robot side's process, with three cameras routed: every key a plain subscriber heard is in the
    file. The whole ORU changeout is recorded on a local robot side in tests/test_recording/test_changeout.py (it
    takes 200 s of real time here)."""
    endpoint, client, _ = sim
    cameras = list(client.info().video.cameras)[:3]
    path = tmp_path / "survey.mcap"
    # One session for the station and its recorder, as ``fts-workstation station --record`` has: peers connected
    # only to the robot side do not hear each other, so a recorder elsewhere would miss this station's panel.
    with session(endpoint) as rec_bus:
        from server.protocol.client import Client

        station_bus = rec_bus
        rec = recorder(rec_bus, path=path).start()
        wait_for(lambda: rec.status().counts.get(KEYS.state, 0) > 0, 30.0, "the recorder's first state")
        # On the recorder's own session, so it hears exactly what the recorder hears (a link that drops a sample
        # under load drops it for both), and within the recorder's time: all it hears must be in the file.
        tap = Tap(rec_bus)
        panels = PanelLoop(station_bus, cameras)
        sent: list[tuple[str, bytes, m.Reply]] = []
        with Client(bus=station_bus, station=STATION, timeout=15.0) as station:

            def send(verb: str, **args: object) -> m.Reply:
                payload = codec.dumps({"station": STATION, **args})
                reply = station.request(verb, payload)
                sent.append((verb, payload, reply))
                return reply

            assert not send("mode", arm="no_such_arm", mode="hold").ok  # a refusal is recorded too
            assert send("procedure", action="start", name="camera_survey").ok, sent[-1][2].error
            deadline = time.monotonic() + 120.0
            while time.monotonic() < deadline:
                p = station.wait_for_state(timeout=5.0).procedure
                if p is not None and p.name == "camera_survey" and p.state in ("done", "failed", "aborted"):
                    break
                if p is not None and p.state == "confirm":
                    send("procedure", action="confirm")
                    station.wait_until(lambda s: s.procedure is None or s.procedure.state != "confirm", 10.0)
                time.sleep(0.05)
            assert p is not None and p.state == "done", p
        panels.stop()
        heard = tap.close()
        # A fence before the recorder closes: the tap and the recorder hear each sample in turn on the session's
        # one receiving task, so the recorder can still be owed the tap's last sample when the tap has closed.
        # The robot side's link delivers in order, so two more states written mean that sample is written too.
        states = rec.status().counts.get(KEYS.state, 0)
        wait_for(lambda: rec.status().counts.get(KEYS.state, 0) >= states + 2, 10.0, "two states after the tap")
        status = rec.stop()

    assert status.error is None and status.dropped == 0 and status.files == [path]
    rec_file = open_recording(path)
    assert not rec_file.truncated
    recorded: dict[str, list[bytes]] = {}
    for msg_ in rec_file.messages:
        recorded.setdefault(msg_.topic, []).append(msg_.payload)

    # Everything the plain subscriber heard is in the file, as an unbroken run, for every key; the file has
    # more only at its ends, before the subscriber's subscription took effect and after it closed.
    for key, payloads in heard.items():
        before, after = contiguous_in(payloads, recorded.get(key, []))
        assert before + after <= 3 + len(payloads) // 50, (key, before, after, len(payloads))
    for key in (KEYS.state, KEYS.command_log, KEYS.procedure_status, KEYS.station(STATION, "panel")):
        assert key in heard
    assert {KEYS.video(c) for c in cameras} <= set(heard), "three routed cameras"
    # The commands and their outcomes: each request on its channel, each answer in the command log.
    for verb, payload, _ in sent:
        assert payload in recorded[KEYS.station_cmd(STATION, verb)]
    log = [codec.decode(m.CommandLogEntry, p) for p in recorded[KEYS.command_log]]
    refused = [e for e in log if e.verb == "mode" and e.station == STATION and not e.ok]
    assert refused and "no_such_arm" in (refused[0].error or "")
    assert sum(1 for verb, payload, _ in sent if b'"confirm"' in payload) >= 1
    assert {"light", "camera_ptz"} <= {e.verb for e in log if e.ok}  # what the procedure commanded, and the node did
    info = codec.decode(m.Info, recorded[KEYS.info][0])
    assert info == client.info()
    last = codec.decode(m.State, recorded[KEYS.state][-1])
    assert abs(last.cameras["bay_aft_port"].pan - -20.0) < 0.5 and last.lights["bay_flood_mid_port"] == 1.0

    decoded = validate_channels(path, KEYS)
    assert {KEYS.video(c) for c in cameras} <= set(decoded)
    assert all(n > 0 for n in decoded.values())
    assert {TF_TOPIC, SCENE_TOPIC, JOINTS_TOPIC} <= set(decoded)
    assert decoded[TF_TOPIC] == len(recorded[KEYS.state])


def rotated(sim, tmp_path: Path, seconds: float, **settings: object) -> list[Path]:
    endpoint, client, _ = sim
    with session(endpoint) as bus:
        rec = recorder(bus, directory=tmp_path, stem="fts-rot", **settings).start()
        wait_for(lambda: len(rec.status().files) >= 3, seconds, "three files")
        status = rec.stop()
    assert status.error is None
    return status.files


@pytest.mark.parametrize("how", ["size", "time"])
def test_a_rotated_recording_is_files_each_of_which_replays_alone(sim, tmp_path, how) -> None:
    settings = ({"max_bytes": 64 * 1024, "chunk_bytes": 16 * 1024, "max_seconds": None} if how == "size"
                else {"max_bytes": None, "max_seconds": 1.0})
    files = rotated(sim, tmp_path, 60.0, **settings)
    assert len(files) >= 3 and sorted(tmp_path.glob("fts-rot-*.mcap")) == files
    for n, path in enumerate(files):
        alone = open_recording(path)
        assert not alone.truncated
        topics = {msg_.topic for msg_ in alone.messages}
        assert {KEYS.info, KEYS.state} <= topics, path
        if n > 0:  # the file starts with the latest info and state, re-logged at its first instant
            first = {msg_.topic for msg_ in alone.messages if msg_.log_time_ns == alone.start_ns}
            assert {KEYS.info, KEYS.state} <= first, (path, first)
        if how == "size" and n < len(files) - 1:
            assert path.stat().st_size >= 64 * 1024
    together = open_recording(tmp_path)
    seqs = [codec.decode(m.State, p.payload).seq for p in together.messages if p.topic == KEYS.state]
    assert seqs == sorted(seqs)


_CRASHING = """
import sys, time
from recording.recorder import Recorder, RecordSettings
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings

bus = ZenohBus(ZenohSettings(connect=(sys.argv[1],)))
rec = Recorder(bus, record=RecordSettings(path=sys.argv[2], chunk_bytes=32 * 1024, derived=False)).start()
while True:
    time.sleep(0.1)
    print("logged", rec.status().messages, flush=True)
"""


def test_a_killed_recorder_loses_at_most_the_chunk_it_was_filling(sim, tmp_path) -> None:
    endpoint, _, _ = sim
    path = tmp_path / "crash.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CRASHING, endpoint, str(path)], cwd=ROOT, env=python_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        logged = 0
        assert proc.stdout is not None
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("logged "):
                logged = int(line.split()[1])
                if logged >= 600:
                    break
        proc.send_signal(signal.SIGKILL)  # as in a crash: no stop(), no summary
    finally:
        proc.kill()
        proc.wait(timeout=10)
    assert logged >= 600, "the recorder never got going:\n" + "".join(lines[-30:])
    back = open_recording(path)
    assert back.truncated == [path]
    per_chunk = []
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    per_chunk.append(record.uncompressed_size)
        except Exception:
            pass  # the chunk being written
    assert len(per_chunk) >= 3
    # A chunk holds chunk_bytes of messages; what the file lost is at most that much: the messages of one chunk.
    sizes = sorted(len(x.payload) for x in back.messages)
    one_chunk = sum(1 for _ in iter_until(sizes, 32 * 1024))
    assert len(back.messages) >= logged - one_chunk, (len(back.messages), logged, one_chunk)


def iter_until(sizes: list[int], budget: int) -> Iterator[int]:
    """The most messages (the smallest first) that fit in ``budget`` bytes: a chunk's worth, at most."""
    for s in sizes:
        budget -= s
        if budget < 0:
            return
        yield s


def test_a_full_disk_stops_the_file_with_a_clear_error_and_nothing_else(sim, tmp_path, caplog) -> None:
    endpoint, client, _ = sim
    full = tmp_path / "full.mcap"
    os.symlink("/dev/full", full)
    caplog.set_level(logging.ERROR)
    heard: list[m.RecordingStatus] = []
    with session(endpoint) as bus:
        # As a station in the recorder's process (fts-workstation --record) hears it say why it stopped.
        bus.subscribe("fts/recorder/*/status", lambda s: heard.append(codec.decode(m.RecordingStatus, s.payload)))
        rec = recorder(bus, path=full, chunk_bytes=16 * 1024).start()
        wait_for(lambda: rec.status().error is not None, 30.0, "the recorder to notice the full disk")
        status = rec.status()
        assert "No space left on device" in status.error and str(full) in status.error
        assert not status.recording
        wait_for(lambda: any(h.error for h in heard), 5.0, "the recorder's status with the error on the bus")
        said = next(h for h in heard if h.error)
        assert said.recorder == "full" and said.error == status.error and not said.recording
        seq = client.wait_for_state(timeout=5.0).seq
        later = client.wait_for_state(timeout=5.0, newer_than=seq + 60)  # the sim carries on
        assert later.seq > seq + 60
        assert client.info().procedures  # and so does the bus
        before = rec.status().messages
        wait_for(lambda: rec.status().messages > before, 5.0, "the recorder to keep taking messages")
        rec.stop()
    failed = [r for r in caplog.records if "callback" in r.getMessage() and "failed" in r.getMessage()]
    assert not failed, [r.getMessage() for r in failed]


def test_record_and_foxglove_wiring_and_an_unwritable_directory(sim, tmp_path) -> None:
    """``fts-workstation sim --record DIR --foxglove 0`` prints where it records and serves; a DIR under a regular
    file is one clear line and the robot side runs without recording."""
    from tests.conftest import free_port

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for args, expect in ((["--record", str(tmp_path / "rec"), "--foxglove", "0"], "recording to"),
                         (["--record", str(blocker / "sub")], "not recording")):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        log = tmp_path / f"{expect.replace(' ', '-')}.log"
        with running(["fts_workstation", "sim", "--video-rate", "0", "--zenoh-listen", endpoint, *args], log) as p:
            wait_for(lambda: "robot side running" in log.read_text() or p.poll() is not None, 90.0, "the sim")
            from server.protocol.client import Client

            statuses: list[m.RecordingStatus] = []
            with Client(connect=[endpoint], timeout=5.0) as c:
                # A station connected to the robot side hears its recorder say what it records (REC in the page).
                c.bus.subscribe(KEYS.recorder_status_any,
                                lambda s: statuses.append(codec.decode(m.RecordingStatus, s.payload)))
                c.wait_for_state(timeout=30.0)
                time.sleep(1.5)
            p.send_signal(signal.SIGTERM)
            if expect == "recording to":
                assert statuses and statuses[-1].recorder == "fts-sim" and statuses[-1].recording
                assert statuses[-1].live_port is not None and statuses[-1].path.endswith(".mcap")
            else:
                assert not statuses  # no recorder runs
            p.wait(timeout=30)
        text = log.read_text()
        assert expect in text, text
        if expect == "not recording":
            assert "Not a directory" in text and str(blocker / "sub") in text
        else:
            assert "Foxglove: ws://127.0.0.1:" in text
            files = sorted((tmp_path / "rec").glob("fts-sim-*.mcap"))
            assert len(files) == 1
            back = open_recording(files[0])
            assert not back.truncated and back.topic(KEYS.state)


def test_the_live_foxglove_server_advertises_the_channels_and_streams_one(sim) -> None:
    websockets = pytest.importorskip("websockets")
    endpoint, _, _ = sim

    async def talk(port: int) -> tuple[dict, dict, bytes]:
        async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
            info = json.loads(await asyncio.wait_for(ws.recv(), 10))
            channels: dict[str, dict] = {}
            while KEYS.state not in channels or "foxglove/tf" not in channels:
                msg_ = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if msg_["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg_["channels"]})
            state = channels[KEYS.state]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": state["id"]}]}))
            while True:
                data = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(data, bytes):
                    return info, channels, data

    with session(endpoint) as bus:
        rec = Recorder(bus, KEYS, foxglove_port=0).start()
        try:
            info, channels, data = asyncio.run(talk(rec.live_port))
        finally:
            rec.stop()
    assert info["op"] == "serverInfo" and info["name"] == "FTS Orbiter Workstation"
    state = channels[KEYS.state]
    assert state["encoding"] == "json" and state["schemaName"] == "fts.State"
    assert json.loads(state["schema"])["title"] == "State"
    assert channels["foxglove/tf"]["schemaName"] == "foxglove.FrameTransforms"
    # messageData: opcode 1, subscription id (u32 LE), log time (u64 LE), then the message as logged.
    assert data[0] == 1 and int.from_bytes(data[1:5], "little") == 7
    assert codec.decode(m.State, data[13:]).seq >= 0


def test_fts_client_record_writes_mcap_and_still_records_inputs(sim, tmp_path) -> None:
    from tests.test_integration.procs import run_cli

    endpoint, _, _ = sim
    path = tmp_path / "client.mcap"
    out = run_cli(["fts_workstation.client", "--connect", endpoint, "record", "--mcap", str(path), "--seconds", "2",
                   "--no-video"], timeout=90)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "recorded" in out.stdout and str(path) in out.stdout
    back = open_recording(path)
    assert not back.truncated and len(back.topic(KEYS.state)) >= 30 and back.topic(KEYS.info)
    assert not [t for t in back.channels if t.startswith(f"{KEYS.prefix}/video/")]
    inputs = tmp_path / "inputs.jsonl"
    out = run_cli(["fts_workstation.client", "--connect", endpoint, "record", str(inputs), "--seconds", "0.5"])
    assert out.returncode == 0 and "recorded 0 samples" in out.stdout, out.stdout + out.stderr
    assert inputs.read_text() == ""
