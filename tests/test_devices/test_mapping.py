"""Mapping files: the shipped ones load, and every mistake is one line naming the file and the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from devices.mapping import SHIPPED, MappingError, load_mapping, parse_mapping


@pytest.mark.parametrize("name", SHIPPED)
def test_the_shipped_mappings_load_by_name(name: str) -> None:
    mapping = load_mapping(name)
    assert mapping.source == name and mapping.axes and mapping.match


def test_the_gamepad_streams_the_hand_controllers_and_rms_joint_drive() -> None:
    mapping = load_mapping("gamepad")
    assert mapping.devices == ("thc", "rhc", "rms_joint")
    assert mapping.stale_after_s is None, "a gamepad reports only changes: silence is not release"
    assert {b.action.text for b in mapping.buttons} >= {"estop", "vernier", "grip.left.open", "pdp.3.0"}
    assert mapping.matches("Microsoft X-Box 360 pad") and not mapping.matches("SynPS/2 Synaptics TouchPad")


def test_the_spacemouse_maps_both_its_rel_and_its_abs_axes_and_goes_stale() -> None:
    mapping = load_mapping("spacemouse")
    names = {a.name for a in mapping.axes}
    assert {"REL_X", "REL_RZ", "ABS_X", "ABS_RZ"} <= names
    assert mapping.stale_after_s == 0.2 and mapping.matches("3Dconnexion SpaceNavigator")


def test_a_file_path_loads(tmp_path: Path) -> None:
    path = tmp_path / "m.toml"
    path.write_text('source = "stick"\n[axes.ABS_X]\ntarget = "rms_joint.rms_wrist_roll"\nscale = 0.1\n')
    mapping = load_mapping(str(path))
    assert mapping.name == str(path) and mapping.axes[0].target.joint == "rms_wrist_roll"


AXIS = 'source = "s"\n[axes.ABS_X]\ntarget = "thc.x"\n'
BAD = {
    "syntax": ('source = "s"\n[axes.ABS_X\n', "TOML syntax error", "line 2"),
    "top key": ('colour = "red"\n' + AXIS, "unknown key 'colour'", "keys: source"),
    "source": ('source = "a b"\n[axes.ABS_X]\ntarget = "thc.x"\n', "source must be a source id", "'a b'"),
    "axis code": ('source = "s"\n[axes.ABS_Q]\ntarget = "thc.x"\n', "[axes.ABS_Q]", "unknown axis code 'ABS_Q'"),
    "axis is a button": ('source = "s"\n[axes.BTN_SOUTH]\ntarget = "thc.x"\n', "unknown axis code 'BTN_SOUTH'", ""),
    "axis key": (AXIS + "gain = 2\n", "[axes.ABS_X] unknown key 'gain'", "keys: target"),
    "target": ('source = "s"\n[axes.ABS_X]\ntarget = "thc.w"\n', "unknown target 'thc.w'", "rms_joint.<joint>"),
    "rms joint": ('source = "s"\n[axes.ABS_X]\ntarget = "rms_joint.rms_knee"\n', "unknown target", "rms_knee"),
    "master joint": ('source = "s"\n[axes.ABS_X]\ntarget = "minimaster.left.7"\n', "unknown target", "0..6"),
    "no target": ('source = "s"\n[axes.ABS_X]\nscale = 1\n', "target missing", "[axes.ABS_X]"),
    "deadband": (AXIS + "deadband = 1.0\n", "[axes.ABS_X] deadband must be in [0, 1)", "1.0"),
    "negative deadband": (AXIS + "deadband = -0.1\n", "deadband must be in [0, 1)", ""),
    "expo": (AXIS + "expo = 1.5\n", "[axes.ABS_X] expo must be in [0, 1]", "1.5"),
    "scale inf": (AXIS + "scale = inf\n", "[axes.ABS_X] scale must be finite", "inf"),
    "scale nan": (AXIS + "scale = nan\n", "scale must be finite", ""),
    "scale text": (AXIS + 'scale = "big"\n', "[axes.ABS_X] scale must be a number", "'big'"),
    "sign": (AXIS + "sign = 2\n", "sign must be 1 or -1", ""),
    "rel range": ('source = "s"\n[axes.REL_RX]\ntarget = "rhc.x"\n', "[axes.REL_RX] a REL axis needs range", ""),
    "abs range": (AXIS + "range = 300\n", "range is for REL axes", ""),
    "offset": (AXIS + "offset = 0.1\n", "offset is only for minimaster targets", ""),
    "button name": (AXIS + '[buttons]\nBTN_NOPE = "estop"\n', "[buttons] unknown button 'BTN_NOPE'", ""),
    "button action": (AXIS + '[buttons]\nBTN_SOUTH = "launch"\n', "BTN_SOUTH = 'launch': unknown action",
                      "freeze.left|right"),
    "pdp range": (AXIS + '[buttons]\nBTN_SOUTH = "pdp.4.0"\n', "the PDP is 4 x 5", "row 0..3"),
    "freeze without master": (AXIS + '[buttons]\nBTN_SOUTH = "freeze.left"\n', "freeze needs a minimaster.left axis",
                              ""),
    "stale": ("stale_after_s = 0\n" + AXIS, "stale_after_s must be in (0, 60]", ""),
    "empty": ('source = "s"\n', "maps no axis and no button", ""),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_each_mistake_is_one_line_naming_the_file_and_the_key(case: str) -> None:
    text, first, second = BAD[case]
    with pytest.raises(MappingError) as err:
        parse_mapping(text, "my.toml")
    message = str(err.value)
    assert message.startswith("my.toml: ") and "\n" not in message
    assert first in message and second in message


def test_a_missing_file_names_it_and_the_shipped_ones(tmp_path: Path) -> None:
    with pytest.raises(MappingError, match=r"mapping '.*nope.toml': no such file.*shipped: gamepad, spacemouse"):
        load_mapping(str(tmp_path / "nope.toml"))


def test_grip_names_an_arm_by_side_or_by_name() -> None:
    mapping = parse_mapping(AXIS + '[buttons]\nBTN_SOUTH = "grip.fts_right.close"\nBTN_EAST = "grip.left.open"\n')
    assert [b.action.text for b in mapping.buttons] == ["grip.right.close", "grip.left.open"]


def test_the_mapping_examples_in_docs_devices_md_load() -> None:
    import re

    text = (Path(__file__).resolve().parents[2] / "docs" / "devices.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, re.DOTALL)
    assert blocks
    for block in blocks:
        assert parse_mapping(block, "docs/devices.md").axes
