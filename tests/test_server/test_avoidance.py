"""Collision avoidance by clearance (issue 16 item 6; server/sim/avoidance.py): the RMS carrying the FTS slows
from 5 ft and stops before 2 ft of a keep-out region and motion away is free; CLEARANCE INHIBIT lets it through
with the warning lit; direct drive bypasses the rules; the FTS arms driven at each other stop at their margin; the
rules refuse bad tables."""

from __future__ import annotations

import numpy as np
import pytest

from server.sim import SimLoop
from server.sim.avoidance import RobotRules
from server.sim.clearance import REPORTED_PAIRS

KEEP_OUT = "overhead_stay_out"  # robots/orbiter_payload_bay/regions.toml: reached by raising the shoulder pitch
CAUTION_M, STOP_M = 1.524, 0.6096  # spar_srms control.toml rule payload_orbiter (ES-04)


def _keep_out_m(loop: SimLoop) -> float:
    return min((x.distance_m for x in loop.clearance.approaches if x.object == KEEP_OUT),
               default=loop.clearance.range_m)


def _raise_shoulder(loop: SimLoop, seconds: float, sign: float = 1.0) -> list[tuple[float, float]]:
    """Streams the shoulder pitch at its full rate; (distance to the keep-out box, rate / limit) every 0.1 s."""
    i = loop.world.joint_index["rms_shoulder_pitch"]
    limit = float(loop.servos.rate_limit[i])
    seen = []
    for k in range(round(seconds / 0.02)):
        loop.hand_input("rms_joint", [sign * limit], joint="rms_shoulder_pitch")
        loop.tick(0.02)
        if k % 5 == 4:
            seen.append((_keep_out_m(loop), float(loop.servos.setpoint_rate[i]) / limit))
    return seen


def test_the_rms_slows_from_5_ft_stops_before_2_ft_and_backs_away_at_full_rate(loop: SimLoop) -> None:
    loop.set_mode("rms", "single_joint")
    seen = _raise_shoulder(loop, 24.0)
    far = [r for d, r in seen if d > CAUTION_M + 0.05]
    assert far and max(far) == pytest.approx(1.0, abs=1e-6), "beyond 5 ft the joint runs at its full rate"
    near = [(d, r) for d, r in seen if d < CAUTION_M - 0.1]
    assert near, "it came inside 5 ft"
    assert max(r for _, r in near) < 0.95, "inside 5 ft it is slowed"
    deep = [r for d, r in near if d < 1.0]
    assert deep and max(deep) < 0.5 and max(deep) < max(r for d, r in near if d > 1.1), "the nearer, the slower"
    closest = min(d for d, _ in seen)
    assert closest > STOP_M, f"never inside 2 ft: {closest:.3f} m"
    assert seen[-1][1] < 0.1, "all but stopped short of it"
    cw = {c.id: c for c in loop.snapshot().cautions}
    assert cw["proximity/fts_body/overhead_stay_out"].level == "caution"
    assert "FTS BODY - OVERHEAD STAY OUT" in cw["proximity/fts_body/overhead_stay_out"].text
    state = loop.snapshot().clearance
    assert state["scale"]["rms"] < 0.5 and not state["inhibit"]
    # Away from the box (and from nothing else near): the rules leave it free, so it ramps to full rate.
    back = _raise_shoulder(loop, 3.0, sign=-1.0)
    assert back[-1][1] == pytest.approx(-1.0, abs=1e-6)
    assert back[-1][0] > closest


def test_the_rms_swinging_the_fts_at_the_bay_sill_is_slowed_and_never_comes_inside_2_ft(loop: SimLoop) -> None:
    # The shoulder yaw swings the FTS toward the starboard sill longeron, already inside 5 ft of it at home: the
    # rules hold the approach to a crawl that slows further as it closes (ES-04, against Orbiter structure itself).
    loop.set_mode("rms", "single_joint")
    i = loop.world.joint_index["rms_shoulder_yaw"]
    limit = float(loop.servos.rate_limit[i])

    def sill_m() -> float:
        return min(x.distance_m for x in loop.clearance.approaches
                   if x.part_b == "orbiter" and x.part_a.startswith("fts") and x.object == "bay_longeron_stbd")

    loop.tick(0.02)  # the first measurement
    start = sill_m()
    assert STOP_M < start < CAUTION_M
    seen = []
    for k in range(round(30.0 / 0.02)):
        loop.hand_input("rms_joint", [limit], joint="rms_shoulder_yaw")
        loop.tick(0.02)
        if k % 25 == 24:
            seen.append((sill_m(), float(loop.servos.setpoint_rate[i]) / limit))
    assert seen[-1][0] < start - 0.2, "it did close on the sill"
    assert min(d for d, _ in seen) > STOP_M, "never inside 2 ft"
    assert max(r for _, r in seen) < 0.5 and seen[-1][1] < 0.1, "slowed, and slower as it closes"
    assert any(c.id.startswith("proximity/fts") and c.id.endswith("/bay_longeron_stbd")
               for c in loop.snapshot().cautions)


def test_a_captured_clearance_report_is_that_of_its_capture_however_late_it_is_finished(loop: SimLoop) -> None:
    # The state publisher finishes the report after the loop has moved on (SimLoop.capture takes it with
    # ClearanceGovernor.report_later): it is the report of the capture's instant, not of the finishing one.
    loop.set_mode("rms", "single_joint")
    _raise_shoulder(loop, 16.0)
    capture = loop.capture()
    then = (loop.avoidance.cautions(loop.sim_time), loop.avoidance.state(loop.sim_time, REPORTED_PAIRS))
    assert any(c.id == f"proximity/fts_body/{KEEP_OUT}" for c in then[0]) and then[1]["scale"]["rms"] < 1.0
    _raise_shoulder(loop, 3.0, sign=-1.0)  # away: new distances, the slow-down over
    assert loop.snapshot().clearance["pairs"] != then[1]["pairs"] and loop.snapshot().clearance["scale"]["rms"] == 1.0
    late = capture.state()
    assert late.clearance == then[1]
    assert [c for c in late.cautions if c.id.startswith(("proximity/", "clearance"))] == then[0]


def test_clearance_inhibit_lets_the_rms_through_with_the_warning_lit(loop: SimLoop) -> None:
    loop.set_clearance_inhibit(True)
    loop.set_mode("rms", "single_joint")
    seen = _raise_shoulder(loop, 12.0)
    assert min(d for d, _ in seen) < STOP_M, "the rules no longer stop it"
    cw = {c.id: c.level for c in loop.snapshot().cautions}
    inside = [i for i in cw if i.startswith("clearance/") and i.endswith(f"/{KEEP_OUT}")]
    assert inside and all(cw[i] == "warning" for i in inside), cw
    assert cw.get("clearance_inhibit") == "caution"
    assert loop.snapshot().clearance["inhibit"]


def test_direct_drive_bypasses_the_rules_and_only_annunciates(loop: SimLoop) -> None:
    loop.set_mode("rms", "direct_drive")
    i = loop.world.joint_index["rms_shoulder_pitch"]
    for _ in range(round(40.0 / 0.02)):
        loop.hand_input("rms_joint", [1.0], joint="rms_shoulder_pitch")
        loop.tick(0.02)
        if _keep_out_m(loop) < STOP_M - 0.05:
            break
    assert _keep_out_m(loop) < STOP_M, "nothing slowed the hardwired drive"
    assert float(loop.servos.setpoint_rate[i]) > 0.0
    assert "clearance/fts_body/overhead_stay_out" in {c.id for c in loop.snapshot().cautions}


def _arms_apart_m(loop: SimLoop) -> float:
    return min((x.distance_m for x in loop.clearance.approaches
                if {x.part_a, x.part_b} <= {"fts_left", "fts_left_hand", "fts_right", "fts_right_hand"}
                and x.part_a.split("_")[1] != x.part_b.split("_")[1]), default=loop.clearance.range_m)


def test_the_fts_arms_driven_at_each_other_stop_at_their_margin(loop: SimLoop) -> None:
    # Both shoulders swung inward at their full rate (joint targets: a position profile, judged by the rules too).
    w = loop.world
    start = _arms_apart_m(loop)
    for arm, sign in (("fts_left", -1.0), ("fts_right", 1.0)):
        j = w.joint_index[f"{arm}_shoulder_yaw"]
        loop.set_joint_target(f"{arm}_shoulder_yaw", float(w.lower[j] if sign < 0 else w.upper[j]))
    closest = start
    for _ in range(round(6.0 / 0.02)):
        loop.tick(0.02)
        closest = min(closest, _arms_apart_m(loop))
    assert closest < start - 0.2, "they did swing toward each other"
    assert 0.02 - 0.005 < closest, f"stopped at the 2 cm margin, not in contact: {closest:.4f} m"
    assert closest < 0.03, f"and came to rest there, from {start:.2f} m: {closest:.4f} m"
    assert any(c.id.startswith(("clearance/fts_left", "clearance/fts_right", "proximity/fts_left",
                                "proximity/fts_right")) for c in loop.snapshot().cautions)


@pytest.mark.parametrize(("table", "fragment"), [
    ({"rules": []}, "decel_m_s2 must be a positive number"),
    ({"decel_m_s2": 0.1, "rules": [{"name": "x", "parts": ["tail"], "against": ["orbiter"], "caution_m": 1.0,
                                    "stop_m": 0.1}]}, "unknown parts ['tail']"),
    ({"decel_m_s2": 0.1, "rules": [{"name": "x", "parts": ["fts_body"], "against": ["orbiter"], "caution_m": 1.0,
                                    "stop_m": 1.5}]}, "stop_m must be >= 0 and under caution_m"),
    ({"decel_m_s2": 0.1, "rules": [{"name": "x", "parts": ["orbiter"], "against": ["fts_body"], "caution_m": 1.0,
                                    "stop_m": 0.1}]}, "parts must be moving parts"),
    ({"decel_m_s2": 0.1, "rules": [{"name": "x", "parts": ["fts_body"], "against": ["orbiter"], "caution_m": 1.0,
                                    "stop_m": 0.1, "colour": "red"}]}, "unknown keys ['colour']"),
])
def test_a_bad_rule_table_is_refused_naming_the_field(table: dict, fragment: str) -> None:
    with pytest.raises(ValueError, match="spar_srms") as exc:
        RobotRules.from_dict("spar_srms", table)
    assert fragment in str(exc.value)


def test_an_arm_in_hold_is_measured_but_not_slowed(loop: SimLoop) -> None:
    loop.tick(1.0)
    state = loop.snapshot().clearance
    assert state["pairs"] and state["min_m"]["rms"] == pytest.approx(
        min(x.distance_m for x in loop.clearance.approaches if "rms" in x.part_a))
    assert all(s == 1.0 for s in state["scale"].values())
    assert not [c for c in loop.snapshot().cautions if c.id.startswith(("proximity/", "clearance/"))]
    assert np.all(np.isfinite([p["distance_m"] for p in state["pairs"]]))
