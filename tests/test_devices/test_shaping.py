"""Axis shaping: normalisation from absinfo or a range, deadband, expo, sign and scale."""

from __future__ import annotations

import pytest
from evdev import ecodes

from devices import shaping
from devices.driver import Channel
from devices.mapping import parse_mapping
from tests.test_devices.fakes import STICK, TRIGGER, FakeDevice


def test_an_abs_axis_is_normalised_from_its_absinfo_with_the_flat_read_as_centre() -> None:
    assert shaping.normalise_abs(32767, -32768, 32767) == pytest.approx(1.0, abs=1e-4)
    assert shaping.normalise_abs(-32768, -32768, 32767) == -1.0
    assert shaping.normalise_abs(0, 0, 255) == -1.0 and shaping.normalise_abs(255, 0, 255) == 1.0
    assert shaping.normalise_abs(100, -32768, 32767, flat=128) == 0.0
    assert shaping.normalise_abs(200, -32768, 32767, flat=128) > 0.0
    assert shaping.normalise_abs(99999, -32768, 32767) == 1.0, "the kernel does not clamp: we do"


def test_a_unipolar_axis_rests_at_its_minimum() -> None:
    assert shaping.normalise_abs(0, 0, 255, unipolar=True) == 0.0
    assert shaping.normalise_abs(255, 0, 255, unipolar=True) == 1.0
    assert shaping.normalise_abs(51, 0, 255, unipolar=True) == pytest.approx(0.2)


def test_a_rel_axis_is_normalised_by_its_range() -> None:
    assert shaping.normalise_rel(175, 350) == 0.5
    assert shaping.normalise_rel(-700, 350) == -1.0


def test_the_deadband_zeroes_small_deflections_and_rescales_the_rest_without_a_step() -> None:
    assert shaping.deadband(0.09, 0.1) == 0.0
    assert shaping.deadband(0.1 + 1e-9, 0.1) == pytest.approx(0.0, abs=1e-8)
    assert shaping.deadband(0.55, 0.1) == pytest.approx(0.5)
    assert shaping.deadband(-1.0, 0.1) == -1.0
    assert shaping.deadband(0.3, 0.0) == 0.3


def test_expo_is_the_cubic_blend_and_keeps_full_deflection() -> None:
    assert shaping.expo(0.5, 0.0) == 0.5
    assert shaping.expo(0.5, 1.0) == 0.125
    assert shaping.expo(0.5, 0.4) == pytest.approx(0.6 * 0.5 + 0.4 * 0.125)
    assert shaping.expo(1.0, 0.7) == 1.0 and shaping.expo(-1.0, 0.7) == -1.0


def test_shape_applies_deadband_then_expo_then_sign_and_scale() -> None:
    x = 0.6
    expected = -2.0 * shaping.expo((0.6 - 0.2) / 0.8, 0.5)
    assert shaping.shape(x, 0.2, 0.5, -1.0, 2.0) == pytest.approx(expected)


def test_a_mapped_axis_reads_through_the_devices_absinfo() -> None:
    mapping = parse_mapping('source = "t"\n[axes.ABS_X]\ntarget = "thc.x"\ndeadband = 0.0\n'
                            '[axes.ABS_Z]\ntarget = "thc.z"\nunipolar = true\ndeadband = 0.0\nsign = -1\nscale = 0.5\n')
    device = FakeDevice("/dev/input/event1", "pad", {"ABS_X": STICK._replace(value=16384),
                                                      "ABS_Z": TRIGGER._replace(value=255)})
    channel = Channel.open(device, mapping, "t", 0.0)
    (x,), (z,) = channel.axes[(ecodes.EV_ABS, ecodes.ABS_X)], channel.axes[(ecodes.EV_ABS, ecodes.ABS_Z)]
    assert x.value() == pytest.approx(16384.5 / 32767.5, abs=1e-4), "its value at open is where the stick is"
    assert z.value() == -0.5
