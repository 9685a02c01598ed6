"""``fts-client feedback`` (issue 17 item 5) without a robot side: every bad option is one line naming it with exit
code 2 before a bus opens, and what it prints of a stream (rate over the last second, age against ``wall_time``,
force and torque, saturation). tests/test_integration/test_feedback_zenoh.py runs it against a live robot side."""

from __future__ import annotations

import pytest

from fts_workstation.client import SUBCOMMANDS, main
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.cli import FEEDBACK, FeedbackMonitor


def feedback(device: str = "thc", seq: int = 1, wall: float = 1000.0, sensor: str | None = "fts_left",
             force: tuple[float, float, float] = (3.6, -1.5, -9.0), saturated: bool = False) -> bytes:
    return codec.encode(msg.ForceFeedback(device, seq, 0.01 * seq, wall, sensor, force, (0.0, 0.0, 0.0), 0.3, 0.0,
                                          saturated))


def test_it_is_an_fts_client_subcommand() -> None:
    assert FEEDBACK in SUBCOMMANDS


@pytest.mark.parametrize(("args", "fragment"), [
    (["--device", "joystick"], "--device 'joystick': not a force-reflecting device; devices: minimaster/left"),
    (["--device", "rms_joint"], "--device 'rms_joint'"),
    (["--seconds", "0"], "--seconds 0: must be a positive number"),
    (["--seconds", "nan"], "--seconds nan"),
    (["--interval", "0.001"], "--interval 0.001: must be 0.05 to 60 s"),
])
def test_a_bad_option_is_one_line_naming_it_and_exit_2(args: list[str], fragment: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    # An unreachable endpoint: an exit code of 2 says nothing got as far as the bus (that would be 3).
    assert main(["--connect", "tcp/127.0.0.1:9", "--timeout", "0.2", "feedback", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("fts-client feedback: ") and fragment in err


def test_the_monitor_shows_rate_age_and_the_newest_wrench() -> None:
    mon = FeedbackMonitor("fts")
    for k in range(50):  # 50 messages over the last half second, the newest stamped 0.25 s ago
        mon.offer("thc", feedback(seq=k + 1, wall=1000.0 + 0.01 * k), wall=0.0, mono=99.5 + 0.01 * k)
    mon.offer("rhc", feedback("rhc", sensor=None, force=(0.0, 0.0, 0.0)), wall=0.0, mono=98.0)  # gone quiet
    mon.offer("thc", b'{"device": "thc"}', wall=0.0, mono=100.0)
    lines = {line.split()[0]: line for line in mon.lines(wall=1000.74, mono=100.0)}
    assert list(lines) == ["minimaster/left", "minimaster/right", "thc", "rhc"]
    assert lines["minimaster/left"].endswith("no feedback heard")
    thc = lines["thc"].split()
    assert thc[1:3] == ["50.0", "Hz"] and thc[4] == "0.250" and thc[6] == "fts_left"
    assert "F [ +3.600  -1.500  -9.000] N" in lines["thc"] and "SATURATED" not in lines["thc"]
    # The quiet device keeps its last message, its rate falls to zero: stale, as a driver must see it.
    assert lines["rhc"].split()[1] == "0.0" and lines["rhc"].split()[6] == "-"
    assert mon.undecodable == 1  # a message that is no ForceFeedback is counted, not shown


def test_a_clipped_reflection_says_so() -> None:
    mon = FeedbackMonitor("fts", devices=("thc",))
    mon.offer("thc", feedback(force=(20.0, 0.0, 0.0), saturated=True), wall=0.0, mono=10.0)
    [line] = mon.lines(wall=1000.0, mono=10.0)
    assert line.endswith("SATURATED")
