"""Replica mini-master teleop (seed WH-25, WH-26): tracking, freeze and re-index, the alignment guard,
stale input, grip switches, and the input path over the bus."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop

ARM = "fts_left"
ELBOW = 3  # fts_left_elbow_pitch in a master sample


@pytest.fixture
def loop(world):
    world.reset()
    lp = SimLoop(world)
    lp.set_mode(ARM, "teleop")
    return lp


def slave(loop: SimLoop) -> np.ndarray:
    return loop.world.q()[loop._arm_joints[ARM]]


def drive(loop: SimLoop, master, seconds: float, freeze: bool = False, grip: str | None = None,
          dt: float = 0.01) -> list[tuple[np.ndarray, np.ndarray]]:
    """Sends master(t) every dt and ticks; returns (commanded, slave) pairs."""
    out = []
    t0 = loop.sim_time
    for _ in range(int(round(seconds / dt))):
        q = np.asarray(master(loop.sim_time - t0), float)
        loop.teleop_input(ARM, q, freeze, grip)
        loop.tick(dt)
        out.append((q, slave(loop)))
    return out


def test_the_slave_tracks_a_scripted_master_joint_to_joint(loop: SimLoop) -> None:
    home = slave(loop).copy()
    wave = np.zeros(7)
    wave[ELBOW], wave[1] = 0.2, 0.1

    def master(t: float) -> np.ndarray:
        return home + wave * math.sin(2 * math.pi * 0.2 * t)

    trace = drive(loop, master, 6.0)
    errors = np.array([c - s for c, s in trace[300:]])  # after the first 3 s
    rms_deg = np.degrees(np.sqrt(np.mean(errors**2, axis=0)))
    assert rms_deg.max() < 2.5, rms_deg
    moved = np.ptp(np.array([s for _, s in trace]), axis=0)
    assert moved[ELBOW] > 0.35  # it really followed the 0.4 rad peak-to-peak motion


def test_freeze_holds_the_slave_and_unfreeze_reindexes_without_a_jump(loop: SimLoop) -> None:
    home = slave(loop).copy()
    drive(loop, lambda t: home, 0.5)
    held = slave(loop).copy()

    def moved_master(t: float) -> np.ndarray:
        q = home.copy()
        q[ELBOW] += min(0.3, 0.3 * t)
        return q

    drive(loop, moved_master, 1.5, freeze=True)
    assert np.degrees(np.max(np.abs(slave(loop) - held))) < 0.1  # frozen while the master moved 0.3 rad
    offset_master = moved_master(10.0)
    after = drive(loop, lambda t: offset_master, 1.0)  # unfreeze with the master 0.3 rad away
    jump = max(np.max(np.abs(s - held)) for _, s in after)
    assert math.degrees(jump) < 0.5
    nudged = offset_master.copy()
    nudged[ELBOW] += 0.1
    drive(loop, lambda t: nudged, 1.5)
    assert slave(loop)[ELBOW] - held[ELBOW] == pytest.approx(0.1, abs=math.radians(0.3))  # relative from here


def test_a_misaligned_master_does_not_move_the_slave_until_aligned(loop: SimLoop) -> None:
    home = slave(loop).copy()
    away = home.copy()
    away[ELBOW] += math.radians(20)
    drive(loop, lambda t: away, 1.0)
    assert np.degrees(np.max(np.abs(slave(loop) - home))) < 0.1
    assert any(c.id == f"teleop_misaligned/{ARM}" for c in loop.snapshot().cautions)
    near = home.copy()
    near[ELBOW] += math.radians(5)  # within the 10 deg guard: engages and follows
    drive(loop, lambda t: near, 1.5)
    assert slave(loop)[ELBOW] == pytest.approx(near[ELBOW], abs=math.radians(0.3))
    assert not any(c.id.startswith("teleop_misaligned/") for c in loop.snapshot().cautions)


def test_a_stale_master_stream_holds_the_arm_and_raises_a_caution(loop: SimLoop) -> None:
    home = slave(loop).copy()

    def ramp(t: float) -> np.ndarray:
        q = home.copy()
        q[ELBOW] += 0.25 * t
        return q

    drive(loop, ramp, 1.0)
    assert not any(c.id.startswith("input_stale/") for c in loop.snapshot().cautions)
    last_sent = ramp(1.0)[ELBOW]
    loop.tick(1.5)  # no samples: stale after 0.2 s
    assert any(c.id == "input_stale/minimaster_left" for c in loop.snapshot().cautions)
    stopped = slave(loop)[ELBOW]
    loop.tick(1.0)
    assert abs(slave(loop)[ELBOW] - stopped) < math.radians(0.05)  # holding
    assert stopped <= last_sent + math.radians(0.5)  # and it never ran past the last command


def test_grip_switches_open_and_close_the_gripper(loop: SimLoop) -> None:
    home = slave(loop).copy()
    g = loop.world.joint(f"{ARM}_gripper")
    drive(loop, lambda t: home, 1.5, grip="close")
    assert loop.world.q()[loop.world.joint_index[g.name]] == pytest.approx(g.lower, abs=0.002)
    drive(loop, lambda t: home, 1.5, grip="open")
    assert loop.world.q()[loop.world.joint_index[g.name]] == pytest.approx(g.upper, abs=0.002)


def test_bad_samples_are_refused_and_change_nothing(loop: SimLoop) -> None:
    before = loop.teleop[ARM].sample
    for q, grip in (([0.0] * 6, None), ([math.nan] * 7, None), ([0.0] * 7, "squeeze")):
        with pytest.raises(ValueError):
            loop.teleop_input(ARM, np.asarray(q), False, grip)
    assert loop.teleop[ARM].sample is before


def test_mini_master_samples_arrive_over_the_bus_and_garbage_is_counted(world) -> None:
    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    future = bus.request_async("fts/station/afd/cmd/mode", b'{"arm": "fts_left", "mode": "teleop"}')
    node.step(0.01)
    assert json.loads(future.result(1.0))["ok"]
    home = node.loop.world.q()[node.loop._arm_joints[ARM]]
    target = home.copy()
    target[ELBOW] += math.radians(5)
    sample = codec.encode(m.MinimasterInput(q=tuple(float(v) for v in target)))
    for _ in range(150):
        bus.put("fts/station/afd/input/minimaster/left", sample)
        bus.put("fts/station/afd/input/minimaster/right", b"{not json")
        bus.put("fts/station/afd/input/gamepad", b"{}")
        node.step(0.01)
    q = node.loop.world.q()[node.loop._arm_joints[ARM]]
    assert q[ELBOW] == pytest.approx(target[ELBOW], abs=math.radians(0.3))
    assert node.rejected["input"] >= 100 and node.rejected["input_unknown_device"] >= 100
    node.close()


def test_a_replayed_recording_drives_the_arm(world) -> None:
    from server.protocol.replay import parse_recording, replay

    world.reset()
    bus = MemoryBus()
    node = SimNode(SimLoop(world), bus, Keys())
    node.loop.set_mode(ARM, "teleop")
    home = node.loop.world.q()[node.loop._arm_joints[ARM]]
    lines = []
    for k in range(200):  # 2 s at 100 Hz: the elbow ramps 5 deg and stays
        q = home.copy()
        q[ELBOW] += math.radians(5) * min(1.0, k / 100)
        lines.append(json.dumps({"t": k * 0.01, "device": "minimaster/left",
                                 "payload": {"q": q.tolist(), "freeze": False, "grip": None}}))
    clock = {"t": 0.0}

    def sleep(dt: float) -> None:  # the sim advances by exactly the recorded gaps
        node.step(dt)
        clock["t"] += dt

    assert replay(bus, parse_recording(lines), sleep=sleep, clock=lambda: clock["t"]) == 200
    for _ in range(50):
        node.step(0.01)
    q = node.loop.world.q()[node.loop._arm_joints[ARM]]
    assert q[ELBOW] - home[ELBOW] == pytest.approx(math.radians(5), abs=math.radians(0.3))
    node.close()
