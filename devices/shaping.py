"""Axis shaping, pure: a raw evdev value to a normalised deflection, then deadband, expo, sign and scale.

Normalisation comes from the device's absinfo for ABS axes (min, max and the driver's own ``flat``) and from
the mapping's ``range`` for REL axes, which have no absinfo (6-DOF mice report their deflection on REL axes
with some drivers, on ABS axes with others).
"""

from __future__ import annotations


def clip(x: float, lo: float = -1.0, hi: float = 1.0) -> float:
    return lo if x < lo else hi if x > hi else x


def normalise_abs(value: float, lo: float, hi: float, flat: float = 0.0, unipolar: bool = False) -> float:
    """An ABS axis value in [-1, 1] (``unipolar``: [0, 1], at rest at ``lo``, as an analogue trigger).

    Within ``flat`` of the centre (of ``lo`` for a unipolar axis) reads 0: the hardware's own deadband.
    """
    if hi <= lo:
        return 0.0
    if unipolar:
        offset = value - lo
        return 0.0 if offset <= flat else clip(offset / (hi - lo), 0.0, 1.0)
    centre = (lo + hi) / 2.0
    offset = value - centre
    if abs(offset) <= flat:
        return 0.0
    return clip(offset / ((hi - lo) / 2.0))


def normalise_rel(value: float, full: float) -> float:
    """A REL axis value in [-1, 1]: ``full`` raw units is full deflection."""
    return clip(value / full) if full > 0 else 0.0


def deadband(x: float, band: float) -> float:
    """Zero inside ``band``; outside, rescaled so the output still reaches 1 at full deflection (no step at
    the edge of the band)."""
    if band <= 0.0:
        return x
    a = abs(x)
    if a <= band:
        return 0.0
    out = (a - band) / (1.0 - band)
    return out if x > 0 else -out


def expo(x: float, e: float) -> float:
    """``(1 - e) x + e x^3``: fine control near the centre, full rate still at full deflection."""
    return (1.0 - e) * x + e * x * x * x


def shape(x: float, band: float, e: float, sign: float, scale: float) -> float:
    """A normalised deflection through the deadband, the expo curve, the sign and the scale."""
    return sign * scale * expo(deadband(x, band), e)
