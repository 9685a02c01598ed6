"""The recorder's own rules on an in-memory bus (its logic; tests/test_integration/test_recording_zenoh.py runs it
on Zenoh against a real robot side): refusals that name the cause, what a file holds, the options that wire it."""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import pytest

import recording.metrics
from fts_workstation.cli import build_parser, build_sim_parser, check_recording_args, record_settings_from_args
from recording.cli_record import RECORD
from recording.reader import open_recording
from recording.recorder import MIB, Recorder, RecorderError, RecordSettings
from server.protocol.bus import MemoryBus, Request
from server.protocol.keys import Keys

KEYS = Keys()


class NoMetrics:
    def feed(self, message: object) -> None:
        return None

    def report(self) -> None:
        return None


def make(bus: MemoryBus, **settings: object) -> Recorder:
    return Recorder(bus, KEYS, record=RecordSettings(derived=False, **settings),  # type: ignore[arg-type]
                    metrics=NoMetrics())


def test_a_directory_under_a_regular_file_is_a_recorder_error_naming_it(tmp_path) -> None:
    blocker = tmp_path / "plain-file"
    blocker.write_text("")
    bus = MemoryBus()
    with pytest.raises(RecorderError, match=r"cannot record to .*plain-file/sub.*Not a directory"):
        make(bus, directory=blocker / "sub").start()
    bus.put(KEYS.state, b"{}")  # nothing was subscribed: the bus carries on as before


def test_a_taken_foxglove_port_is_a_recorder_error_and_leaves_no_file_open(tmp_path) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rec = Recorder(MemoryBus(), KEYS, record=RecordSettings(path=tmp_path / "x.mcap", derived=False),
                       foxglove_port=port, metrics=NoMetrics())
        with pytest.raises(RecorderError, match=f"cannot serve Foxglove on 127.0.0.1:{port}"):
            rec.start()
    assert open_recording(tmp_path / "x.mcap").truncated == []  # closed properly, summary and all


def test_settings_refuse_what_cannot_work() -> None:
    with pytest.raises(ValueError, match="one of the two"):
        RecordSettings()
    with pytest.raises(ValueError, match="max_bytes"):
        RecordSettings(path=Path("x.mcap"), max_bytes=1000)
    with pytest.raises(ValueError, match="max_seconds"):
        RecordSettings(path=Path("x.mcap"), max_seconds=0.5)


def test_what_the_bus_carries_is_in_the_file_commands_included_and_declined(tmp_path) -> None:
    bus = MemoryBus()
    path = tmp_path / "mem.mcap"
    answered: list[bytes] = []

    def robot(request: Request) -> None:
        answered.append(request.payload)
        request.reply(b'{"ok": true}')

    bus.serve(KEYS.station_cmd_any, robot)
    with make(bus, path=path):
        bus.put(KEYS.state, b'{"seq": 1}')
        bus.put(KEYS.station("afd", "panel"), b'{"page": "MAIN"}')
        bus.put("fts/somebody/else", b"[1, 2]")
        reply = bus.request(KEYS.station_cmd("afd", "estop"), b'{"station": "afd"}')
        bus.put(KEYS.video("fts_head"), b"\xff\xd8jpeg", attachment=b'{"camera": "fts_head"}')
    assert reply == b'{"ok": true}' and answered == [b'{"station": "afd"}']  # the recorder only listened
    back = open_recording(path)
    got = {(x.topic, x.payload, x.attachment) for x in back.messages}
    assert {(KEYS.state, b'{"seq": 1}', None), (KEYS.station("afd", "panel"), b'{"page": "MAIN"}', None),
            ("fts/somebody/else", b"[1, 2]", None), (KEYS.station_cmd("afd", "estop"), b'{"station": "afd"}', None),
            (KEYS.video("fts_head"), b"\xff\xd8jpeg", b'{"camera": "fts_head"}')} <= got
    names = {t: c.schema_name for t, c in back.channels.items()}
    assert names[KEYS.state] == "fts.State" and names[KEYS.station_cmd("afd", "estop")] == "fts.Estop"
    assert names["fts/somebody/else"] == "fts.Unspecified"  # kept, though the contract does not type it
    assert names[KEYS.video("fts_head")] == "foxglove.CompressedImage"


def test_without_video_neither_the_images_nor_their_frames_are_written(tmp_path) -> None:
    bus = MemoryBus()
    path = tmp_path / "novideo.mcap"
    with make(bus, path=path, video=False):
        bus.put(KEYS.state, b'{"seq": 1}')
        bus.put(KEYS.video("fts_head"), b"\xff\xd8jpeg", attachment=b'{"camera": "fts_head"}')
    assert set(open_recording(path).channels) == {KEYS.state}


def parse(role: str, *argv: str) -> argparse.Namespace:
    return (build_sim_parser() if role == "sim" else build_parser(role)).parse_args(list(argv))


@pytest.mark.parametrize("role", ["embedded", "sim", "station"])
def test_every_role_takes_the_recording_options(role, tmp_path) -> None:
    args = parse(role, "--record", str(tmp_path), "--record-max-mb", "8", "--record-max-minutes", "2",
                 "--record-no-video", "--foxglove")
    assert args.foxglove == 8765
    s = record_settings_from_args(args, "fts-afd")
    assert s == RecordSettings(directory=tmp_path, stem="fts-afd", max_bytes=8 * MIB, max_seconds=120.0, video=False)
    args = parse(role, "--record", str(tmp_path), "--record-max-mb", "0", "--record-max-minutes", "0",
                 "--foxglove", "9000")
    assert args.foxglove == 9000
    s = record_settings_from_args(args, "fts-sim")
    assert s is not None and s.max_bytes is None and s.max_seconds is None and s.video
    assert record_settings_from_args(parse(role), "x") is None and parse(role).foxglove is None


@pytest.mark.parametrize("argv, fragment", [
    (["--record", "d", "--record-max-mb", "0.01"], "--record-max-mb 0.01"),
    (["--record", "d", "--record-max-minutes", "0.001"], "--record-max-minutes 0.001"),
    (["--foxglove", "70000"], "--foxglove 70000"),
])
def test_recording_options_out_of_range_are_refused_naming_the_option(argv, fragment, capsys) -> None:
    parser = build_sim_parser()
    with pytest.raises(SystemExit):
        check_recording_args(parser, parser.parse_args(argv))
    assert fragment in capsys.readouterr().err


def record_args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    RECORD.configure(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("argv, fragment", [
    ([], "one of the two"),
    (["in.jsonl", "--mcap", "x.mcap"], "one of the two"),
    (["in.jsonl", "--no-video"], "--mcap only"),
    (["--mcap", "x.mcap", "--seconds", "0"], "--seconds 0"),
    (["--mcap", "x.mcap", "--max-mb", "0.01"], "--max-mb 0.01"),
])
def test_fts_client_record_refuses_bad_arguments_before_any_bus(argv, fragment, capsys) -> None:
    assert RECORD.start(record_args(*argv)) == 2
    assert fragment in capsys.readouterr().err


@pytest.mark.skipif(
    importlib.util.find_spec("recording.foxglove") is None or not hasattr(recording.metrics, "RunMetrics"),
    reason="the command line builds the default deriver and metrics (helpers fox and metrics)")
def test_fts_client_record_mcap_records_the_clients_bus(tmp_path, capsys) -> None:
    from server.protocol.client import Client

    bus = MemoryBus()
    path = tmp_path / "client.mcap"
    runner = RECORD.start(record_args("--mcap", str(path), "--seconds", "0.3", "--max-mb", "1"))
    assert callable(runner)
    import threading

    done = threading.Event()

    def robot() -> None:  # the state keeps coming, whenever the recorder is ready for it
        while not done.wait(0.05):
            bus.put(KEYS.state, json.dumps({"seq": 7}).encode())

    threading.Thread(target=robot, daemon=True).start()
    with Client(bus=bus) as client:
        try:
            assert runner(client) == 0
        finally:
            done.set()
    out = capsys.readouterr().out
    assert f"recording to {path}" in out and "recorded" in out
    states = [x.payload for x in open_recording(path).topic(KEYS.state)]
    assert states and set(states) == {b'{"seq": 7}'}


def test_the_recorder_says_on_the_bus_what_it_records_and_when_it_stops(tmp_path) -> None:
    from server.protocol import codec
    from server.protocol import messages as m

    bus = MemoryBus()
    heard: list[m.RecordingStatus] = []
    bus.subscribe(KEYS.recorder_status_any, lambda s: heard.append(codec.decode(m.RecordingStatus, s.payload)))
    rec = Recorder(bus, KEYS, record=RecordSettings(directory=tmp_path, stem="fts-afd", derived=False),
                   metrics=NoMetrics()).start()
    for i in range(50):
        bus.put(KEYS.state, b'{"seq": %d}' % i)
    import time

    deadline = time.monotonic() + 5.0
    while not heard and time.monotonic() < deadline:
        time.sleep(0.05)
    first = heard[0]
    assert first.recorder == "fts-afd" and first.recording and first.path == str(rec.status().path)
    rec.stop()
    last = heard[-1]
    assert not last.recording and last.error is None and last.messages >= 50 and last.files == 1
    assert last.bytes == rec.status().path.stat().st_size
    # A file named by the user names the recorder; a live server alone is "foxglove".
    assert Recorder(bus, KEYS, record=RecordSettings(path=tmp_path / "my run.mcap")).recorder_id == "my_run"
    assert Recorder(bus, KEYS, foxglove_port=0).recorder_id == "foxglove"
