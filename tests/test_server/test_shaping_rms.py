"""Command shaping on the RMS (issue 15, seed SS-01..SS-10) through the sim loop: single-joint rates and
resolved Cartesian commands are shaped (both SS-10 options), a shaped move goes as far as the unshaped one and
ends the sequence's duration later, direct and backup drive are never shaped, shaping OFF is the rigid-arm
behaviour, and the ``shaping`` setting is validated and refused while the RMS moves."""

from __future__ import annotations

import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.exceptions import OutOfRangeError
from server.sim.flex import tip_deflection

JOINT = "rms_wrist_roll"
DT = 0.02


def drive_joint(loop: SimLoop, rate: float, seconds: float, then_rest: float) -> list[float]:
    """Streams ``rate`` on one RMS joint for ``seconds``, then zero for ``then_rest``; the setpoint rate each tick."""
    i = loop.world.joint_index[JOINT]
    out = []
    for k in range(int(round((seconds + then_rest) / DT))):
        loop.hand_input("rms_joint", [rate if k * DT < seconds else 0.0], joint=JOINT)
        loop.tick(DT)
        out.append(float(loop.servos.setpoint_rate[i]))
    return out


def test_a_shaped_single_joint_step_goes_as_far_and_ends_the_sequences_duration_later(world) -> None:
    world.reset()
    plain = SimLoop(world)
    plain.set_mode("rms", "single_joint")
    q0 = plain.world.q()[plain.world.joint_index[JOINT]]
    rates_plain = drive_joint(plain, 0.05, 2.0, 4.0)
    moved_plain = plain.world.q()[plain.world.joint_index[JOINT]] - q0
    world.reset()
    shaped = SimLoop(world)
    state = shaped.set_shaping(shaper="zvd", freq_hz=0.57)
    assert state["shaper"] == "zvd" and state["freq_hz"] == 0.57 and state["impulses"] == 3
    shaped.set_mode("rms", "single_joint")
    rates_shaped = drive_joint(shaped, 0.05, 2.0, 4.0)
    moved_shaped = shaped.world.q()[shaped.world.joint_index[JOINT]] - q0
    assert moved_shaped == pytest.approx(moved_plain, rel=0.02), "the same distance"
    # The first 80 ms sample carries only the first impulse's share of the step (ZVD: about a quarter).
    first = next(r for r in rates_shaped if r > 0)
    assert first < 0.5 * max(rates_plain)

    def stopped_at(rates: list[float]) -> float:
        return max(k for k, r in enumerate(rates) if abs(r) > 1e-9) * DT

    # It stops later, by up to the sequence's duration (less: the unshaped stop's own deceleration ramp
    # overlaps the shaped one's).
    assert 0.5 * state["duration_s"] < stopped_at(rates_shaped) - stopped_at(rates_plain) <= state["duration_s"] + 0.1
    assert max(rates_shaped) <= max(rates_plain) + 1e-9, "a convex mix of the commanded rates: never faster"


@pytest.mark.parametrize("mode", ["direct_drive", "backup_drive"])
def test_direct_and_backup_drive_are_never_shaped(world, mode: str) -> None:
    world.reset()
    loop = SimLoop(world)
    loop.set_shaping(shaper="digital", freq_hz=0.57)
    loop.set_mode("rms", mode)
    i = loop.world.joint_index["rms_shoulder_yaw"]
    loop.hand_input("rms_joint", [-1e-3], joint="rms_shoulder_yaw")
    loop.tick(0.1)
    fraction = getattr(loop.rate_modes, f"{mode}_fraction")
    assert loop.servos.setpoint_rate[i] == pytest.approx(-fraction * loop.servos.rate_limit_unloaded[i])


@pytest.mark.parametrize("option", ["joint", "cartesian"])
def test_a_shaped_cartesian_move_ends_where_the_unshaped_one_does(world, option: str) -> None:
    def run(shaper: str) -> tuple[np.ndarray, float]:
        world.reset()
        loop = SimLoop(world)
        # Both moves as commanded: the clearance rules would slow them differently near structure.
        loop.set_clearance_inhibit(True)
        loop.set_shaping(shaper=shaper, freq_hz=0.57, option=option)
        loop.set_mode("rms", "orbiter_unloaded")
        site = loop.world.model.site("rms_end_effector").id

        def rigid_tip() -> np.ndarray:
            # Where the joints put the tip: the command's end point. The unshaped move leaves the booms ringing
            # (their vibration is the point of shaping, measured apart: test_tip_vibration.py), and the two
            # tips themselves were 1.8 cm apart 9 s in.
            d = loop.world.data
            return d.site_xpos[site] - tip_deflection(d, loop.tip.joint_ids, loop.world.flex_qpos_adr, site)

        p0 = rigid_tip()
        last_motion = 0.0
        # A 30 % deflection: its edges stay inside the acceleration limit, shaped or not, so the resolver's
        # (nonlinear) limiter clips neither and both commands integrate to the same move.
        for k in range(int(9.0 / DT)):
            loop.hand_input("thc", np.array([0.0, 0.0, 0.3 if k * DT < 4.0 else 0.0]))
            loop.hand_input("rhc", np.zeros(3))
            loop.tick(DT)
            if np.max(np.abs(loop.servos.setpoint_rate[loop.rate_modes.rms_index])) > 1e-6:
                last_motion = k * DT
        return rigid_tip() - p0, last_motion

    moved_plain, end_plain = run("off")
    moved_shaped, end_shaped = run("zvd")
    assert moved_plain[2] > 0.2, moved_plain
    assert np.linalg.norm(moved_shaped - moved_plain) < 0.02 * np.linalg.norm(moved_plain), (moved_shaped, moved_plain)
    assert end_shaped > end_plain + 1.0, "the shaped command runs on for about the sequence's 1.75 s"


def test_shaping_is_validated_and_refused_while_the_rms_moves(loop: SimLoop) -> None:
    with pytest.raises(OutOfRangeError, match="unknown shaper"):
        loop.set_shaping(shaper="notch")
    with pytest.raises(OutOfRangeError, match="freq_hz must be in"):
        loop.set_shaping(shaper="zv", freq_hz=50.0)
    with pytest.raises(OutOfRangeError, match="not both"):
        loop.set_shaping(freq_hz=0.5, auto=True)
    assert loop.rate_modes.shaping.state()["shaper"] == "off", "a refused setting changes nothing"
    auto = loop.set_shaping(shaper="digital", auto=True)
    estimate = loop.rate_modes.rms_shaping.first_mode_estimate_hz()
    assert auto["auto"] and auto["freq_hz"] == pytest.approx(estimate, abs=0.006) and auto["impulses"] == 5
    loop.set_mode("rms", "single_joint")
    loop.hand_input("rms_joint", [0.05], joint=JOINT)
    loop.tick(0.2)
    with pytest.raises(OutOfRangeError, match="RMS is moving"):
        loop.set_shaping(shaper="off")
    assert loop.snapshot().shaping["shaper"] == "digital"


def test_auto_follows_the_first_mode_table_at_the_arms_configuration(loop: SimLoop) -> None:
    from server.sim import resonance

    tables = resonance.load_tables()
    assert set(tables) == {"none", "fts"}, "robots/spar_srms/first_modes.json is committed"
    table = tables["fts"]
    q = loop.world.q()
    sp, ep = (q[loop.world.joint_index[j]] for j in ("rms_shoulder_pitch", "rms_elbow_pitch"))
    assert loop.rate_modes.rms_shaping.first_mode_estimate_hz() == pytest.approx(table.lookup(sp, ep))
    # Telemetry reports it live, whatever the sequence is designed for.
    loop.set_shaping(shaper="zv", freq_hz=1.0)
    assert loop.snapshot().shaping["mode_hz"] == pytest.approx(table.lookup(sp, ep))
    assert loop.snapshot().shaping["freq_hz"] == 1.0
    # Bilinear between grid points, clamped outside: the grid's own values come back at its points.
    i, k = 1, 2
    assert table.lookup(table.shoulder_pitch[i], table.elbow_pitch[k]) == pytest.approx(table.freq_hz[i, k])
    mid = table.lookup(table.shoulder_pitch[i], 0.5 * (table.elbow_pitch[k] + table.elbow_pitch[k + 1]))
    assert mid == pytest.approx(0.5 * (table.freq_hz[i, k] + table.freq_hz[i, k + 1]))
    assert table.lookup(10.0, -10.0) == pytest.approx(table.freq_hz[-1, 0])


def test_the_committed_table_is_the_models() -> None:
    """One grid point recomputed: a change of the booms or servos without ``python -m server.sim.resonance
    --write`` fails here."""
    from server.sim import resonance

    table = resonance.load_tables()["none"]
    fresh = resonance.mode_table(table.shoulder_pitch[:1], table.elbow_pitch[2:3], "none")
    assert fresh.freq_hz[0, 0] == pytest.approx(table.freq_hz[0, 2], rel=1e-6)
