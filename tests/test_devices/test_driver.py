"""The drive loop fed with synthetic evdev events: samples and commands, held sticks, unplug and replug, the
stale rule, and the commands on a MemoryBus served by a fake robot side."""

from __future__ import annotations

import threading
from typing import Any

import pytest

from devices.driver import ClientOutputs, Driver
from devices.mapping import load_mapping, parse_mapping
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import MemoryBus, Request, Sample
from server.protocol.client import Client
from server.protocol.keys import Keys
from tests.test_devices.fakes import (
    STICK,
    Clock,
    FakeDevice,
    FakeSource,
    Recorder,
    abs_event,
    gamepad,
    key_event,
    rel_event,
    spacemouse,
)

FULL = 32767


def drive(*devices: FakeDevice, mapping: str = "gamepad", **kw: Any) -> tuple[Driver, FakeSource, Recorder, Clock]:
    source, out, clock = FakeSource(*devices), Recorder(), Clock()
    lines: list[str] = kw.pop("lines", [])
    mappings = [load_mapping(mapping) if "\n" not in mapping else parse_mapping(mapping, "test.toml")]
    driver = Driver(mappings, source, out, clock=clock, say=lines.append, **kw)
    return driver, source, out, clock


def test_an_untouched_gamepad_claims_nothing_and_a_used_device_streams_its_zeros_too() -> None:
    pad = gamepad()
    driver, _, out, clock = drive(pad)
    for _ in range(5):
        driver.step()
        clock.t += 0.02
    assert out.take() == {}, "plugged in and left alone, it must not take a device from the screen"
    pad.push(abs_event("ABS_Y", -FULL))
    driver.step()
    assert set(out.take()) == {"thc"}, "only the device whose axis moved"
    pad.push(abs_event("ABS_Y", 0))
    for _ in range(3):
        clock.t += 0.02
        driver.step()
        sent = out.take()
        assert set(sent) == {"thc"} and sent["thc"].v == (0.0, 0.0, 0.0) and sent["thc"].source == "gamepad"


def test_a_held_stick_keeps_flying_though_evdev_reports_only_the_change() -> None:
    pad = gamepad()
    driver, _, out, clock = drive(pad)
    pad.push(abs_event("ABS_Y", -FULL), abs_event("ABS_RX", FULL))  # left stick full up, right stick full right
    for _ in range(5):
        driver.step()
        clock.t += 0.02
        sent = out.take()
        assert sent["thc"].v[0] == pytest.approx(1.0, abs=1e-3), "up is forward (+x)"
        assert sent["rhc"].w[2] == pytest.approx(-1.0, abs=1e-3), "right yaws right (-z)"
    clock.t += 30.0  # no stale rule on a gamepad: a stick held still is silent, not let go
    driver.step()
    assert out.take()["thc"].v[0] == pytest.approx(1.0, abs=1e-3)
    pad.push(abs_event("ABS_Y", 0))
    driver.step()
    assert out.take()["thc"].v == (0.0, 0.0, 0.0)


def test_triggers_rest_at_zero_and_the_two_add_on_one_axis() -> None:
    pad = gamepad()
    driver, _, out, _ = drive(pad)
    pad.push(abs_event("ABS_RZ", 255))
    driver.step()
    assert out.take()["thc"].v[2] == pytest.approx(1.0)
    pad.push(abs_event("ABS_Z", 255))
    driver.step()
    assert out.take()["thc"].v[2] == pytest.approx(0.0)


def test_half_deflection_goes_through_deadband_and_expo() -> None:
    pad = gamepad()
    driver, _, out, _ = drive(pad)
    pad.push(abs_event("ABS_X", 16384))  # about half right: thc.y, sign -1, deadband 0.1, expo 0.3
    driver.step()
    x = (16384 - (-0.5)) / 32767.5
    d = (x - 0.1) / 0.9
    assert out.take()["thc"].v[1] == pytest.approx(-(0.7 * d + 0.3 * d**3), abs=1e-6)


RMS = '''source = "rms"
[axes.ABS_X]
target = "rms_joint.rms_shoulder_yaw"
scale = 0.04
deadband = 0.0
[axes.ABS_Y]
target = "rms_joint.rms_elbow_pitch"
scale = 0.068
deadband = 0.0
'''


def test_of_several_deflected_rms_axes_the_largest_rate_is_sent_and_the_joint_is_kept_at_rest() -> None:
    stick = FakeDevice("/dev/input/event3", "stick", {"ABS_X": STICK, "ABS_Y": STICK})
    driver, _, out, _ = drive(stick, mapping=RMS, forced=["/dev/input/event3"])
    stick.push(abs_event("ABS_X", FULL), abs_event("ABS_Y", -FULL // 4))
    driver.step()
    sample = out.take()["rms_joint"]
    assert sample.joint == "rms_shoulder_yaw" and sample.rate == pytest.approx(0.04, abs=1e-5)
    stick.push(abs_event("ABS_Y", -FULL))
    driver.step()
    sample = out.take()["rms_joint"]
    assert sample.joint == "rms_elbow_pitch" and sample.rate == pytest.approx(-0.068, abs=1e-5)
    stick.push(abs_event("ABS_X", 0), abs_event("ABS_Y", 0))
    driver.step()
    assert out.take()["rms_joint"] == msg.RmsJointInput("rms_elbow_pitch", 0.0, source="rms")


def test_buttons_ask_for_their_commands_once_per_press() -> None:
    pad = gamepad()
    driver, _, out, _ = drive(pad)
    pad.push(key_event("BTN_SOUTH", 1), key_event("BTN_SOUTH", 2), key_event("BTN_SOUTH", 0))  # 2: autorepeat
    pad.push(key_event("BTN_MODE", 1), key_event("BTN_SELECT", 1), key_event("BTN_WEST", 1))
    driver.step()
    assert [a.text for a in out.actions] == ["vernier", "estop", "pdp.3.0", "grip.left.open"]
    pad.push(key_event("BTN_MODE", 0), key_event("BTN_SELECT", 0), key_event("BTN_WEST", 0))
    driver.step()
    assert len(out.actions) == 4, "a release asks for nothing"


MASTER = '''source = "master"
[axes.ABS_X]
target = "minimaster.left.3"
scale = 0.5
offset = -1.2
deadband = 0.0
[buttons]
BTN_TRIGGER = "freeze.left"
BTN_THUMB = "grip.left.close"
BTN_THUMB2 = "grip.right.open"
'''


def test_a_minimaster_mapping_sends_freeze_and_grip_in_its_samples() -> None:
    stick = FakeDevice("/dev/input/event4", "stick", {"ABS_X": STICK},
                       keys=("BTN_TRIGGER", "BTN_THUMB", "BTN_THUMB2"))
    driver, _, out, _ = drive(stick, mapping=MASTER, forced=["/dev/input/event4"])
    stick.push(abs_event("ABS_X", FULL), key_event("BTN_TRIGGER", 1), key_event("BTN_THUMB", 1))
    driver.step()
    sample = out.take()["minimaster/left"]
    assert sample.q == pytest.approx((0, 0, 0, -1.2 + 0.5, 0, 0, 0), abs=1e-4)
    assert sample.freeze is True and sample.grip == "close"
    driver.step()
    sample = out.take()["minimaster/left"]
    assert sample.freeze is True and sample.grip is None, "a grip is an edge: sent once"
    stick.push(key_event("BTN_TRIGGER", 0), key_event("BTN_THUMB2", 1))
    driver.step()
    assert out.take()["minimaster/left"].freeze is False
    assert [a.text for a in out.actions] == ["grip.right.open"], "the right arm has no master here: a command"


def test_an_unplugged_device_stops_its_streams_at_once_and_resumes_when_it_comes_back() -> None:
    pad = gamepad()
    lines: list[str] = []
    driver, source, out, clock = drive(pad, lines=lines)
    pad.push(abs_event("ABS_Y", -FULL))
    driver.step()
    assert out.take()["thc"].v[0] > 0.99
    source.remove(pad.path)
    driver.step()
    assert out.take() == {} and pad.closed and driver.lost == 1
    assert "lost" in lines[-1] and pad.path in lines[-1]
    for _ in range(10):
        clock.t += 0.1
        driver.step()
    assert out.take() == {}, "nothing streams while it is gone, so the robot side holds the arm"
    back = gamepad(pad.path)
    source.plug(back)
    clock.t += 0.1
    driver.step()  # the rescan is due once a second
    assert pad.path in driver.channels and out.take() == {}, "reopened; it claims the device again once used"
    back.push(abs_event("ABS_Y", -FULL))
    driver.step()
    assert out.take()["thc"].v[0] > 0.99


def test_the_stale_rule_centres_a_silent_deflected_device() -> None:
    mouse = spacemouse()
    driver, _, out, clock = drive(mouse, mapping="spacemouse")
    mouse.push(rel_event("REL_X", 350), rel_event("REL_RZ", -175))
    driver.step()
    sent = out.take()
    assert sent["thc"].v[1] == pytest.approx(-1.0) and sent["rhc"].w[2] > 0.3
    clock.t += 0.15
    driver.step()
    assert out.take()["thc"].v[1] == pytest.approx(-1.0), "within stale_after_s it still holds"
    clock.t += 0.1
    driver.step()
    sent = out.take()
    assert sent["thc"].v == (0.0, 0.0, 0.0) and sent["rhc"].w == (0.0, 0.0, 0.0)
    mouse.push(rel_event("REL_X", 350))
    driver.step()
    assert out.take()["thc"].v[1] == pytest.approx(-1.0), "a new report deflects it again"


def test_devices_are_matched_by_name_and_several_run_at_once_each_its_own_source() -> None:
    keyboard = FakeDevice("/dev/input/event0", "AT Translated Set 2 keyboard", keys=("KEY_A",))
    pads = [gamepad("/dev/input/event7"), gamepad("/dev/input/event8")]
    mouse = spacemouse()
    source, out, clock = FakeSource(keyboard, *pads, mouse), Recorder(), Clock()
    driver = Driver([load_mapping("spacemouse"), load_mapping("gamepad")], source, out, clock=clock,
                    say=lambda _: None)
    for device in (*pads, mouse):
        device.push(rel_event("REL_X", 350) if device is mouse else abs_event("ABS_Y", -FULL))
    pads[0].push(abs_event("ABS_HAT0X", 1))
    driver.step()
    assert "/dev/input/event0" not in source.opened, "a device no mapping names is not even opened"
    assert {p: c.source for p, c in driver.channels.items()} == {
        "/dev/input/event7": "gamepad", "/dev/input/event8": "gamepad-2", "/dev/input/event9": "spacemouse"}
    assert {(d, s.source) for d, s in out.samples} >= {("thc", "gamepad"), ("thc", "gamepad-2"),
                                                       ("thc", "spacemouse"), ("rms_joint", "gamepad")}


def test_an_unreadable_device_is_reported_once_and_opened_when_it_becomes_readable() -> None:
    pad = gamepad()
    lines: list[str] = []
    driver, source, out, clock = drive(lines=lines)
    source.plug(pad)
    source.unreadable.add(pad.path)
    for _ in range(3):
        driver.step()
        clock.t += 1.0
    assert [line for line in lines if "permission denied" in line] == [f"drive: {pad.path}: permission denied; "
                                                                       "add your user to the 'input' group"]
    source.unreadable.clear()
    pad.push(abs_event("ABS_Y", -FULL))
    driver.step()
    assert pad.path in driver.channels and out.take()


# --- on a bus: the samples' keys and the commands, served by a fake robot side ----------------------------------


class FakeRobot:
    """Serves every station's commands and fts/info on a MemoryBus, and keeps the inputs heard."""

    def __init__(self, bus: MemoryBus) -> None:
        self.keys = Keys()
        self.inputs: list[tuple[str, dict[str, Any]]] = []
        self.commands: list[tuple[str, str, dict[str, Any]]] = []
        self.done = threading.Condition()
        bus.subscribe(self.keys.station_input_any, self._input)
        bus.serve(self.keys.station_cmd_any, self._command)
        bus.serve(self.keys.info, lambda r: r.reply(codec.encode(INFO)))

    def _input(self, sample: Sample) -> None:
        self.inputs.append((sample.key, codec.loads(sample.payload)))

    def _command(self, request: Request) -> None:
        route = self.keys.command_of(request.key)
        assert route is not None and route.station is not None
        body = codec.loads(request.payload)
        with self.done:
            self.commands.append((route.station, route.name, body))
            self.done.notify_all()
        if route.name == "joint_target" and body["joint"] == "fts_right_gripper":
            request.reply(codec.dumps({"ok": False, "error": "arm fts_right is in stow"}))
            return
        request.reply(codec.dumps({"ok": True}))

    def wait_commands(self, n: int) -> list[tuple[str, str, dict[str, Any]]]:
        with self.done:
            assert self.done.wait_for(lambda: len(self.commands) >= n, 5.0), self.commands
            return list(self.commands)


INFO = msg.Info(version="test", contract=2, cameras=(), lights=(), modes={}, verbs=(), joints=(
    msg.JointInfo("fts_left_gripper", "fts_left", "slide", 0.0, 0.04, 0.1),
    msg.JointInfo("fts_right_gripper", "fts_right", "slide", 0.0, 0.04, 0.1)))


def test_on_a_bus_samples_go_on_the_stations_input_keys_and_buttons_send_their_commands() -> None:
    bus = MemoryBus()
    robot = FakeRobot(bus)
    lines: list[str] = []
    with Client(bus=bus, station="afd") as client:
        outputs = ClientOutputs(client, lines.append)
        pad = gamepad()
        driver = Driver([load_mapping("gamepad")], FakeSource(pad), outputs, clock=Clock(), say=lines.append)
        try:
            pad.push(abs_event("ABS_HAT0X", 1), abs_event("ABS_Y", -FULL))  # D-pad right: shoulder yaw -0.04
            driver.step()
            heard = dict(robot.inputs)
            assert heard["fts/station/afd/input/rms_joint"] == {
                "joint": "rms_shoulder_yaw", "rate": -0.04, "station": "afd", "source": "gamepad"}
            assert heard["fts/station/afd/input/thc"]["v"][0] == pytest.approx(1.0, abs=1e-3)
            assert "fts/station/afd/input/rhc" not in heard, "the right stick was not touched: rhc not claimed"
            for button in ("BTN_SOUTH", "BTN_WEST", "BTN_TR", "BTN_SELECT", "BTN_MODE"):
                pad.push(key_event(button, 1), key_event(button, 0))
                driver.step()
            commands = robot.wait_commands(5)
            outputs.flush()
        finally:
            outputs.close()
    assert all(station == "afd" for station, _, _ in commands)
    by_verb = {verb: body for _, verb, body in commands}
    assert by_verb["hand_controller"] == {"scale": "vernier", "station": "afd"}
    assert by_verb["pdp_press"] == {"row": 3, "col": 0, "station": "afd"}
    assert by_verb["estop"] == {"station": "afd"}
    grips = [body for _, verb, body in commands if verb == "joint_target"]
    assert grips == [{"joint": "fts_left_gripper", "q": 0.04, "station": "afd"},
                     {"joint": "fts_right_gripper", "q": 0.0, "station": "afd"}], "open: upper limit, close: lower"
    assert any("refused: arm fts_right is in stow" in line for line in lines), lines


def test_vernier_toggles_from_the_scale_the_robot_side_reports() -> None:
    bus = MemoryBus()
    robot = FakeRobot(bus)
    with Client(bus=bus, station="afd") as client:
        state = msg.State(seq=1, sim_time=0.0, wall_time=0.0, joints={}, mode={}, estop=False,
                          hc=msg.HcState(arm="rms", frame="body", camera=None, scale="vernier"))
        bus.put(client.keys.state, codec.encode(state))
        outputs = ClientOutputs(client, lambda _: None)
        try:
            outputs.perform(load_mapping("gamepad").buttons[0].action)
            robot.wait_commands(1)
            outputs.flush()
        finally:
            outputs.close()
    assert robot.commands[0][1:] == ("hand_controller", {"scale": "coarse", "station": "afd"})


def test_without_sysfs_a_device_is_opened_once_for_its_name() -> None:
    class NoSysfs(FakeSource):
        def name(self, path: str) -> str | None:
            return None

    keyboard = FakeDevice("/dev/input/event0", "AT Translated Set 2 keyboard", keys=("KEY_A",))
    pad = gamepad()
    source, clock = NoSysfs(keyboard, pad), Clock()
    driver = Driver([load_mapping("gamepad")], source, Recorder(), clock=clock, say=lambda _: None)
    for _ in range(3):
        driver.step()
        clock.t += 1.0
    assert list(driver.channels) == [pad.path]
    assert source.opened.count(keyboard.path) == 1 and keyboard.closed
