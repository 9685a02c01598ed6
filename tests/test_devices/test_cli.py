"""``fts-client drive`` in-process: ``--list``, every user error as one line with exit code 2, and a replayed
events file driving through the real runner on a MemoryBus."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import evdev
import pytest

from devices import cli as drive_cli
from devices.evdev_io import EvdevSource
from fts_workstation.client import main
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import MemoryBus
from server.protocol.client import Client
from tests.test_devices.test_driver import FakeRobot


@pytest.fixture
def no_devices(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty /dev/input, whatever the machine has."""
    root = tmp_path / "input"
    root.mkdir()
    monkeypatch.setattr(drive_cli, "EvdevSource", lambda paths=(): EvdevSource(root=str(root), paths=paths))
    return root


def events_file(tmp_path: Path, lines: list[dict]) -> str:
    path = tmp_path / "events.jsonl"
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))
    return str(path)


def test_list_with_no_devices_says_so_and_exits_0(no_devices: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["drive", "--list"]) == 0
    assert capsys.readouterr().out == "no input devices found\n"


def test_list_prints_each_device_its_axes_with_ranges_and_its_buttons(tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    path = events_file(tmp_path, [
        {"t": 0, "type": "EV_ABS", "code": "ABS_X", "value": 0, "min": -512, "max": 511, "flat": 8, "device": "pad"},
        {"t": 0, "type": "EV_KEY", "code": "BTN_SOUTH", "value": 1, "device": "pad"},
        {"t": 0, "type": "EV_REL", "code": "REL_RX", "value": 3, "device": "mouse"}])
    assert main(["drive", "--list", "--events", path]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [f"{path}#pad  pad", "  axes: ABS_X -512..511 flat 8", "  buttons: BTN_A/BTN_GAMEPAD/BTN_SOUTH",
                   f"{path}#mouse  mouse", "  axes: REL_RX (relative)", "  buttons: -"]


def test_an_unreadable_node_in_the_listing_says_what_to_do(no_devices: Path, monkeypatch: pytest.MonkeyPatch,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    (no_devices / "event3").touch()

    def refuse(path: str) -> None:
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(evdev, "InputDevice", refuse)
    assert main(["drive", "--list"]) == 0
    out = capsys.readouterr().out
    assert f"{no_devices}/event3  ?" in out and "not readable" in out and "'input' group" in out


def run_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err and captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fts-client drive: "), captured.err
    return lines[0]


def test_a_missing_mapping_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = run_error(["drive", "--mapping", str(tmp_path / "mine.toml")], capsys)
    assert "mine.toml" in line and "no such file" in line and "shipped: gamepad, spacemouse" in line


def test_a_toml_syntax_error_names_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('source = "x"\n\n[axes.ABS_X\ntarget = "thc.x"\n')
    line = run_error(["drive", "--mapping", str(path)], capsys)
    assert str(path) in line and "TOML syntax error" in line and "line 3" in line


def test_a_bad_key_in_a_mapping(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('source = "x"\n[axes.ABS_X]\ntarget = "thc.x"\nexpo = 2\n')
    assert "[axes.ABS_X] expo must be in [0, 1]" in run_error(["drive", "--mapping", str(path)], capsys)


def test_no_mapping(capsys: pytest.CaptureFixture[str]) -> None:
    assert "--mapping FILE|NAME is required" in run_error(["drive"], capsys)


def test_a_device_path_that_does_not_exist(capsys: pytest.CaptureFixture[str]) -> None:
    line = run_error(["drive", "--mapping", "gamepad", "--device", "/dev/input/event99"], capsys)
    assert line == "fts-client drive: --device /dev/input/event99: no such device node"


def test_a_device_path_that_is_no_input_device(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "event0"
    path.write_bytes(b"")
    assert "not an input device" in run_error(["drive", "--mapping", "gamepad", "--device", str(path)], capsys)


def test_an_unreadable_device_node_says_to_join_the_input_group(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "event5"
    path.touch()

    def refuse(p: str) -> None:
        raise PermissionError(13, "Permission denied", p)

    monkeypatch.setattr(evdev, "InputDevice", refuse)
    line = run_error(["drive", "--mapping", "gamepad", "--device", str(path)], capsys)
    assert f"{path}: permission denied" in line and "'input' group" in line


@pytest.mark.parametrize(("args", "expected"), [
    (["--rate", "0"], "--rate 0: must be 10 to 500 Hz"),
    (["--rate", "nan"], "--rate nan"),
    (["--source", "my pad"], "--source 'my pad'"),
    (["--events", "/nonexistent/e.jsonl"], "events file '/nonexistent/e.jsonl' not found"),
])
def test_bad_options(args: list[str], expected: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert expected in run_error(["drive", "--mapping", "gamepad", *args], capsys)


@pytest.mark.parametrize(("line", "expected"), [
    ({"t": 0, "type": "EV_ABS", "code": "ABS_NOPE", "value": 1}, "e.jsonl:2: unknown EV_ABS code 'ABS_NOPE'"),
    ({"t": 0, "type": "EV_FOO", "code": "ABS_X", "value": 1}, "e.jsonl:2: unknown type 'EV_FOO'"),
    ({"t": 0, "type": "EV_ABS", "code": "ABS_X", "value": 0.5}, "e.jsonl:2: value must be an integer"),
    ({"t": -1, "type": "EV_ABS", "code": "ABS_X", "value": 1}, "e.jsonl:2: t must be a number of seconds >= 0"),
    ({"t": 0, "type": "EV_ABS", "code": "ABS_X", "value": 1, "colour": 1}, "e.jsonl:2: unknown key 'colour'"),
    ({"t": 0, "type": "EV_KEY", "code": "BTN_SOUTH", "value": 1, "min": 0}, "min/max/flat are for EV_ABS lines"),
])
def test_a_bad_events_line_names_its_line(tmp_path: Path, line: dict, expected: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "e.jsonl"
    first = {"t": 0, "type": "EV_ABS", "code": "ABS_Y", "value": 0}
    path.write_text(json.dumps(first) + "\n" + json.dumps(line) + "\n")
    assert expected in run_error(["drive", "--mapping", "gamepad", "--events", str(path)], capsys)


def test_events_and_device_exclude_each_other(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = events_file(tmp_path, [{"t": 0, "type": "EV_ABS", "code": "ABS_X", "value": 0}])
    assert "leave out --device" in run_error(["drive", "--mapping", "gamepad", "--events", path, "--device", path],
                                             capsys)


def test_a_replayed_file_drives_through_the_runner_and_ends_when_it_does(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = events_file(tmp_path, [
        {"t": 0.0, "type": "EV_ABS", "code": "ABS_HAT0X", "value": 0, "min": -1, "max": 1},
        {"t": 0.05, "type": "EV_ABS", "code": "ABS_HAT0X", "value": -1},
        {"t": 0.05, "type": "EV_KEY", "code": "BTN_SELECT", "value": 1},
        {"t": 0.06, "type": "EV_KEY", "code": "BTN_SELECT", "value": 0},
        {"t": 0.3, "type": "EV_ABS", "code": "ABS_HAT0X", "value": 0}])
    parser = drive_cli_parser()
    args = parser.parse_args(["--station", "afd", "drive", "--mapping", "gamepad", "--events", path, "--source",
                              "pad1"])
    runner = drive_cli.start(args)
    assert callable(runner)
    bus = MemoryBus()
    robot = FakeRobot(bus)
    with Client(bus=bus, station="afd") as client:
        bus.put(client.keys.state, codec.encode(msg.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={},
                                                          estop=False)))
        assert runner(client) == 0
    rates = [p["rate"] for k, p in robot.inputs if k == "fts/station/afd/input/rms_joint"]
    assert {p["source"] for _, p in robot.inputs} == {"pad1"}
    assert 0.04 in rates and rates[0] == 0.04 and rates[-1] == 0.0, "from the first deflection: D-pad left " \
        "(+0.04 rad/s), then zeros"
    assert len(rates) >= 10, "it streams at 50 Hz while the device is present, not only on changes"
    assert [(verb, body) for _, verb, body in robot.commands] == [("pdp_press", {"row": 3, "col": 0,
                                                                                "station": "afd"})]
    out = capsys.readouterr().out
    assert "mapping gamepad, source pad1" in out and "replayed to its end" in out


def drive_cli_parser() -> argparse.ArgumentParser:
    from server.protocol.cli import build_parser

    return build_parser((drive_cli.DRIVE,))


def test_drive_is_added_from_outside_the_contracts_cli_which_keeps_its_own(capsys: pytest.CaptureFixture[str]) -> None:
    from server.protocol import cli

    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["drive", "--list"])
    assert "invalid choice: 'drive'" in capsys.readouterr().err
    args = drive_cli_parser().parse_args(["--station", "afd", "drive", "--list"])
    assert args.command == "drive" and args.station == "afd" and args.list
