"""Clearance at run time (issue 16 item 1, server/sim/clearance.py): the broad phase never changes an answer, a
held ORU moves with its arm, and the distances follow the arms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.sim.clearance import (
    PART_PAIRS,
    PARTS,
    PAYLOADS,
    RELATIVE_TOLERANCE,
    STRUCTURE_CLASSES,
    TOLERANCE_M,
    ClearanceMonitor,
)
from server.sim.world import World


@pytest.fixture(scope="module")
def world() -> World:
    return World()


def _brute(monitor: ClearanceMonitor, data: mujoco.MjData) -> dict[tuple[str, str], float]:
    """Every geom pair of every checked pair of parts through mj_geomDistance: what the broad phase must match."""
    names, ga, gb, group = monitor._pairs
    fromto = np.zeros(6)
    out: dict[tuple[str, str], float] = {}
    for a, b, g in zip(ga.tolist(), gb.tolist(), group.tolist(), strict=True):
        d = mujoco.mj_geomDistance(monitor._model, data, a, b, monitor.range_m, fromto)
        if d < monitor.range_m:
            out[names[g]] = min(out.get(names[g], np.inf), d)
    return out


def _pose(world: World, rng: np.random.Generator) -> None:
    world.reset()
    q = world.data.qpos
    for j in world.joints:
        span = j.upper - j.lower
        q[j.qpos_adr] = j.lower + span * (0.35 + 0.3 * rng.random())
    mujoco.mj_forward(world.model, world.data)


def test_the_broad_phase_finds_what_every_query_would(world: World) -> None:
    rng = np.random.default_rng(7)
    for trial in range(6):
        _pose(world, rng) if trial else world.reset()
        mujoco.mj_forward(world.model, world.data)
        monitor = ClearanceMonitor(world)
        monitor.update(world.data)
        found = {(x.part_a, x.part_b): x.distance_m for x in monitor.approaches}
        expected = _brute(monitor, world.data)
        assert found.keys() == expected.keys(), trial
        for pair, d in expected.items():
            assert found[pair] == pytest.approx(d, abs=1e-9), (trial, pair)
    assert {p for p, _ in found} <= set(PARTS) and {b for _, b in found} <= set(PARTS) | set(STRUCTURE_CLASSES)
    assert len(PART_PAIRS) + len(PARTS) * len(STRUCTURE_CLASSES) >= len(found)


def test_each_closest_pair_has_its_points_on_its_parts_and_is_sorted(world: World) -> None:
    world.reset()
    monitor = ClearanceMonitor(world)
    monitor.update(world.data)
    distances = [x.distance_m for x in monitor.approaches]
    assert distances == sorted(distances) and distances[0] > 0.0, "at home nothing touches"
    for x in monitor.approaches:
        gap = np.linalg.norm(np.subtract(x.point_a_world, x.point_b_world))
        assert gap == pytest.approx(x.distance_m, abs=1e-6), x
    state = monitor.state()
    assert len(state["pairs"]) <= 4 and state["pairs"][0]["distance_m"] == distances[0]
    assert set(state["min_m"]) == {"rms", "fts", "fts_left", "fts_right"}
    assert state["min_m"]["rms"] == min(x.distance_m for x in monitor.approaches
                                        if "rms_booms" in (x.part_a, x.part_b) or "rms_wrist" in (x.part_a, x.part_b))


def test_a_held_oru_is_part_of_its_arm_not_structure(world: World) -> None:
    world.reset()
    monitor = ClearanceMonitor(world)
    monitor.update(world.data)
    names, ga, gb, _ = monitor._pairs
    m = world.model
    oru = {g for g in range(m.ngeom) if m.body(int(m.geom_bodyid[g])).name == "oru"
           and (m.geom_contype[g] or m.geom_conaffinity[g])}  # its collision geoms
    assert oru and oru & set(gb.tolist()), "a free ORU is structure"
    monitor.update(world.data, {"fts_left": "oru", "fts_right": None})
    names, ga, gb, group = monitor._pairs
    hand_vs_payloads = names.index(("fts_left_hand", PAYLOADS))
    assert oru <= set(ga[group == hand_vs_payloads].tolist()), "it moves with the left hand"
    structure_rows = np.isin(group, [k for k, (_, b) in enumerate(names) if b in STRUCTURE_CLASSES])
    assert not oru & set(gb[structure_rows].tolist()), "and is no longer structure"
    near = [x for x in monitor.approaches if x.part_a == "fts_left_hand" and x.part_b == PAYLOADS]
    assert near and near[0].distance_m < 0.05, "the held ORU still sits in its receptacle: the arm is that close"


def test_the_rms_distance_to_the_bay_falls_as_the_arm_swings_down(world: World) -> None:
    world.reset()
    monitor = ClearanceMonitor(world)
    i = world.joint_index["rms_shoulder_pitch"]
    seen = []
    for dq in (0.0, -0.1, -0.2):
        world.reset()
        world.data.qpos[world.qpos_adr[i]] += dq
        mujoco.mj_forward(world.model, world.data)
        monitor.update(world.data)
        seen.append(next(x.distance_m for x in monitor.approaches if x.part_a == "rms_booms"))
    assert seen[0] > seen[1] > seen[2], seen


def test_the_coherent_updates_give_the_exact_answer_while_the_arms_move() -> None:
    # Every 25 ms along real motion (every joint slewing to random targets): the monitor's temporally coherent update
    # (most of them without a broad phase, most exact queries skipped) against the exact answer of every query.
    from server.sim import SimLoop  # noqa: PLC0415  (the loop's own world: a moving, servoed one)

    loop = SimLoop()
    w = loop.world
    rng = np.random.default_rng(11)
    monitor = ClearanceMonitor(w)
    for k in range(240):
        if k % 80 == 0:
            for j in w.joints:
                loop.set_joint_target(j.name, j.lower + (j.upper - j.lower) * (0.3 + 0.4 * rng.random()))
        loop.tick(0.025)
        monitor.update(w.data)
        found = {(x.part_a, x.part_b): x.distance_m for x in monitor.approaches}
        expected = _brute(monitor, w.data)
        # A pair within range by less than the tolerance may be reported either way.
        edge = {p for p, d in (*expected.items(), *found.items())
                if d > (1.0 - RELATIVE_TOLERANCE) * monitor.range_m - TOLERANCE_M}
        assert found.keys() - edge == expected.keys() - edge, k
        for pair, d in expected.items():
            if pair in found:
                tolerance = max(TOLERANCE_M, RELATIVE_TOLERANCE * found[pair])
                assert found[pair] == pytest.approx(d, abs=tolerance + 1e-9), (k, pair)
    assert monitor.full_updates < 240, "the broad phase did not run every time"
