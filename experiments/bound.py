"""The delay-induced bandwidth bound of McLaughlin and Staunton (seed MS-04, DIGEST 2.2; seed L1663, appendix
L1784-L1890), and where the station's FILTER sits against it.

A unit-mass double integrator under constant-gain full-state feedback through a total loop delay ``T`` has the
characteristic equation ``e^{sT} s^2 + k_d s + k_p = 0``; its smallest root ``r e^{i theta}`` with
``cos(theta) = -zeta`` is stable only while

    r < arccos(zeta) / (T sqrt(1 - zeta^2))      (rad/s; seed eq. 7 and A22)

which runs from pi / (2T) as zeta -> 0 down to 1 / T as zeta -> 1: in Hz, from 0.25 / T down to 0.16 / T.
The FILTER rule (``workstation_ui/model/delay.py``) low-passes the displayed telemetry with a time constant of
0.25 T, a corner of 1 / (2 pi 0.25 T) = 0.64 / T Hz: 2.5 to 4 times above the bound, so it removes what nobody
could act on stably and leaves the band the operator can still close the loop in.
"""

from __future__ import annotations

import math

ZETA_FAMILY = (0.1, 0.5, 0.9)
"""The damping values the summary plot draws the boundary for (the seed's Fig. 3 draws a family)."""
DEFAULT_ZETA = 0.5
"""The damping the session reports its bound at unless the protocol says otherwise (the digest's worked
example: T = 2 s gives 0.096 Hz)."""


def bound_rad_s(loop_delay_s: float, zeta: float = DEFAULT_ZETA) -> float:
    """The largest stable bandwidth (rad/s) at loop delay ``loop_delay_s`` and damping ``zeta``; inf at no delay.

    Raises:
        ValueError: For a negative or non-finite delay, or ``zeta`` outside [0, 1].
    """
    if not (math.isfinite(loop_delay_s) and loop_delay_s >= 0.0):
        raise ValueError(f"loop delay must be a finite number >= 0, got {loop_delay_s!r}")
    if not 0.0 <= zeta <= 1.0:
        raise ValueError(f"damping zeta must be within 0..1, got {zeta!r}")
    if loop_delay_s == 0.0:
        return math.inf
    if zeta >= 1.0:
        return 1.0 / loop_delay_s  # the limit of arccos(z) / sqrt(1 - z^2) as z -> 1
    return math.acos(zeta) / (loop_delay_s * math.sqrt(1.0 - zeta * zeta))


def bound_hz(loop_delay_s: float, zeta: float = DEFAULT_ZETA) -> float:
    """:func:`bound_rad_s` in Hz (the unit of the seed's Fig. 3 and of a target's frequency)."""
    return bound_rad_s(loop_delay_s, zeta) / (2.0 * math.pi)


def delay_bound_s(frequency_hz: float, zeta: float = DEFAULT_ZETA) -> float:
    """The longest loop delay at which a loop of bandwidth ``frequency_hz`` is still stable: the boundary of the
    seed's Fig. 5 read the other way (delay against target frequency); inf at zero frequency."""
    if not (math.isfinite(frequency_hz) and frequency_hz >= 0.0):
        raise ValueError(f"frequency must be a finite number >= 0, got {frequency_hz!r}")
    if frequency_hz == 0.0:
        return math.inf
    return bound_rad_s(1.0, zeta) / (2.0 * math.pi * frequency_hz)


def filter_delay_s(frequency_hz: float, tau_per_round_trip: float) -> float:
    """The loop delay at which ``frequency_hz`` is the FILTER's corner (:func:`filter_corner_hz` read the other
    way, as the summary plot draws it beside :func:`delay_bound_s`)."""
    return 1.0 / (2.0 * math.pi * tau_per_round_trip * frequency_hz)


def filter_corner_hz(loop_delay_s: float, tau_per_round_trip: float) -> float | None:
    """The corner of a first-order FILTER whose time constant is ``tau_per_round_trip`` x the loop delay; None
    at no delay (no filtering)."""
    if loop_delay_s <= 0.0 or tau_per_round_trip <= 0.0:
        return None
    return 1.0 / (2.0 * math.pi * tau_per_round_trip * loop_delay_s)
