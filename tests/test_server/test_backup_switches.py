"""The backup switches' effects in the sim (issue 20; seed WH-28, ES-03): RMS BRAKES hold the RMS against any
command, SAFING stops and holds both robots and inhibits the computer path, FTS power off brakes the FTS; each lights
its annunciator. Sim core on a manual clock, and one node-level test that the discretes reach them."""

from __future__ import annotations

import numpy as np
import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from server.sim.exceptions import ModeUnavailableError
from server.sim.loop import STOP_WITHIN_S
from server.sim.modes import RMS_JOINTS
from server.sim.servo import BRAKE_LATCH_RATE
from tests.test_server.conftest import send

DT = 0.01


def _rms(loop: SimLoop) -> np.ndarray:
    return np.array([loop.world.joint_index[j] for j in RMS_JOINTS])


def _fts_left(loop: SimLoop) -> np.ndarray:
    return loop.servos.group_index["fts_left"]


def _run(loop: SimLoop, seconds: float, feed=None) -> None:  # noqa: ANN001
    for _ in range(round(seconds / DT)):
        if feed is not None:
            feed()
        loop.tick(DT)


def _drive_shoulder(loop: SimLoop) -> None:
    loop.hand_input("rms_joint", np.array([0.04]), joint="rms_shoulder_pitch")


def _cw(loop: SimLoop) -> dict[str, str]:
    return {c.id: c.text for c in loop.snapshot().cautions}


def test_rms_brakes_stop_the_rms_and_hold_it_against_every_command(loop: SimLoop) -> None:
    loop.set_mode("rms", "single_joint")
    _run(loop, 1.0, lambda: _drive_shoulder(loop))
    idx = _rms(loop)
    assert np.max(np.abs(loop.world.qd()[idx])) > 0.01  # moving when the switch goes on
    loop.set_rms_brakes(True)
    assert loop.modes["rms"] == "hold" and loop.servos.braked[idx].all()
    _run(loop, STOP_WITHIN_S["rms"], lambda: _drive_shoulder(loop))  # the operator keeps pushing
    assert np.max(np.abs(loop.world.qd()[idx])) < BRAKE_LATCH_RATE
    q = loop.world.q()[idx]
    for mode in ("single_joint", "orbiter_unloaded", "auto_sequence", "direct_drive", "backup_drive"):
        with pytest.raises(ModeUnavailableError, match="RMS BRAKES backup switch is on"):
            loop.set_mode("rms", mode)
    with pytest.raises(ModeUnavailableError, match="RMS BRAKES"):
        loop.set_joint_target("rms_wrist_roll", 0.5)
    loop.set_mode("fts_left", "cartesian")  # the FTS is not braked
    _run(loop, 1.0, lambda: _drive_shoulder(loop))
    assert np.max(np.abs(loop.world.q()[idx] - q)) < 1e-3  # held where it stopped (the booms ring on the brakes)
    assert _cw(loop)["rms_brakes"] == "RMS BRAKES ON: JOINTS HELD"
    loop.set_rms_brakes(False)
    assert "rms_brakes" not in _cw(loop)
    loop.set_mode("rms", "single_joint")
    before = loop.world.q()[loop.world.joint_index["rms_shoulder_pitch"]]
    _run(loop, 1.0, lambda: _drive_shoulder(loop))
    assert loop.world.q()[loop.world.joint_index["rms_shoulder_pitch"]] - before > 0.005  # released: it drives


def test_safing_stops_both_robots_and_leaves_only_the_hardwired_drive(loop: SimLoop) -> None:
    elbow = loop.world.joint_index["fts_left_elbow_pitch"]
    loop.set_joint_target("fts_left_elbow_pitch", float(loop.world.lower[elbow]))
    loop.set_mode("rms", "single_joint")
    _run(loop, 0.5, lambda: _drive_shoulder(loop))
    assert abs(loop.world.qd()[elbow]) > 0.05
    loop.set_safing(True)
    assert set(loop.modes.values()) == {"hold"}
    _run(loop, STOP_WITHIN_S["rms"], lambda: _drive_shoulder(loop))
    assert np.max(np.abs(loop.world.qd()[np.concatenate([_rms(loop), _fts_left(loop)])])) < BRAKE_LATCH_RATE
    for arm, mode in (("fts_left", "cartesian"), ("fts_right", "teleop"), ("rms", "orbiter_loaded"),
                      ("rms", "single_joint"), ("rms", "auto_sequence")):
        with pytest.raises(ModeUnavailableError, match="computer path is inhibited"):
            loop.set_mode(arm, mode)
    with pytest.raises(ModeUnavailableError, match="SAFING"):
        loop.set_joint_target("fts_left_elbow_pitch", 0.0)
    with pytest.raises(ModeUnavailableError, match="SAFING"):
        loop.grasp("fts_left", "oru")
    assert "rms_safing" in _cw(loop)
    # Direct drive bypasses the computer (ES-03): still there (its enable switch is the verb's to check).
    loop.set_mode("rms", "direct_drive")
    before = loop.world.q()[loop.world.joint_index["rms_shoulder_pitch"]]
    _run(loop, 1.0, lambda: _drive_shoulder(loop))
    assert loop.world.q()[loop.world.joint_index["rms_shoulder_pitch"]] - before > 0.005
    loop.set_safing(False)
    loop.set_mode("fts_left", "cartesian")
    assert "rms_safing" not in _cw(loop)


def test_fts_power_off_brakes_the_fts_arms_and_refuses_their_commands(loop: SimLoop) -> None:
    idx = _fts_left(loop)
    elbow = loop.world.joint_index["fts_left_elbow_pitch"]
    loop.set_joint_target("fts_left_elbow_pitch", float(loop.world.lower[elbow]))
    _run(loop, 0.3)
    assert abs(loop.world.qd()[elbow]) > 0.05
    loop.set_fts_power(False)
    _run(loop, STOP_WITHIN_S["fts_left"])
    assert np.max(np.abs(loop.world.qd()[idx])) < BRAKE_LATCH_RATE
    q = loop.world.q()[idx]
    for mode in ("teleop", "cartesian", "auto", "stow"):
        with pytest.raises(ModeUnavailableError, match="FTS PWR SAFE backup switch is on"):
            loop.set_mode("fts_right", mode)
    for joint in ("fts_left_elbow_pitch", "fts_head_pan"):
        with pytest.raises(ModeUnavailableError, match="FTS PWR SAFE"):
            loop.set_joint_target(joint, 0.0)
    with pytest.raises(ModeUnavailableError, match="FTS PWR SAFE"):
        loop.release("fts_left")
    loop.set_mode("rms", "single_joint")  # the RMS has its own power
    _run(loop, 1.0)
    assert np.max(np.abs(loop.world.q()[idx] - q)) < 1e-3  # braked where it stopped, the target long abandoned
    assert _cw(loop)["fts_power_off"] == "FTS POWER OFF: ARMS BRAKED"
    loop.set_fts_power(True)
    loop.set_joint_target("fts_left_elbow_pitch", float(loop.world.q()[elbow]) - 0.2)
    _run(loop, 0.5)
    assert loop.world.q()[elbow] < q[list(idx).index(elbow)] - 0.05
    assert "fts_power_off" not in _cw(loop)


def test_the_discretes_of_a_command_block_reach_the_sim(world) -> None:  # noqa: ANN001
    world.reset()
    bus = MemoryBus()
    states: list[m.State] = []
    bus.subscribe("fts/state", lambda s: states.append(codec.decode(m.State, s.payload)))
    log: list[dict] = []
    bus.subscribe("fts/log/cmd", lambda s: log.append(codec.loads(s.payload)))
    node = SimNode(SimLoop(world), bus, Keys(), state_rate_hz=60.0, clock=lambda: 1.7e9)
    try:
        assert send(node, "discretes", {"station": "afd", "discretes": {"rms_brakes": True}})["ok"]
        assert node.loop.rms_brakes and not node.loop.safing and node.loop.fts_power
        node.step(0.02)
        assert "rms_brakes" in {a.id for a in states[-1].cw}
        reply = send(node, "mode", {"station": "afd", "arm": "rms", "mode": "single_joint"})
        assert not reply["ok"] and "RMS BRAKES" in reply["error"]
        flags = {"rms_brakes": False, "rms_safing": True, "fts_power_safe": True}
        assert send(node, "discretes", {"station": "afd", "discretes": flags})["ok"]
        assert not node.loop.rms_brakes and node.loop.safing and not node.loop.fts_power
        assert [(e["verb"], e["args"]) for e in log if e["verb"] in flags] == [
            ("rms_brakes", {"on": True}), ("rms_brakes", {"on": False}), ("rms_safing", {"on": True}),
            ("fts_power_safe", {"on": True})]
    finally:
        node.close()
