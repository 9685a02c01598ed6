"""The force-reflection stream on a MemoryBus (issue 17 item 5; server/bridge/feedback.py): which sensor each device
reflects, in which axes, scaled and clipped to the device, and zeros for a device that drives nothing.

The sensors' reading is pinned to a known wrench so that what each device must render can be worked out here, from
the frames the physics has (the tool site, the FTS body site), independently of the stream's own path."""

from __future__ import annotations

import numpy as np
import pytest

from server.bridge import SimNode
from server.protocol import Keys, MemoryBus, codec
from server.protocol import messages as m
from server.sim import SimLoop
from server.sim.world import World

DEVICES = ("minimaster/left", "minimaster/right", "thc", "rhc")
WRENCH = {  # tool frame: force N, torque N m; under every load limit, so nothing trips
    "fts_left": (12.0, -5.0, -30.0, 1.5, -0.8, 2.5),
    "fts_right": (-7.0, 20.0, 4.0, -3.0, 0.5, 1.0),
    "rms": (40.0, -25.0, 60.0, 30.0, 10.0, -20.0),
}


@pytest.fixture
def node(world: World, monkeypatch: pytest.MonkeyPatch) -> SimNode:
    world.reset()
    loop = SimLoop(world)
    pinned = np.array([WRENCH[name] for name in loop.force.sensing.names])
    monkeypatch.setattr(loop.force.sensing, "wrenches", pinned.copy)
    bus = MemoryBus()
    n = SimNode(loop, bus, Keys(), state_rate_hz=60.0, clock=lambda: 1.7e9)
    heard: dict[str, list[m.ForceFeedback]] = {d: [] for d in DEVICES}
    bus.subscribe("fts/feedback/**", lambda s: heard[s.key.removeprefix("fts/feedback/")].append(
        codec.decode(m.ForceFeedback, s.payload)))
    n.heard = heard  # type: ignore[attr-defined]
    yield n
    n.close()


def latest(node: SimNode) -> dict[str, m.ForceFeedback]:
    """Steps one tick (one round at the 100 Hz default) and returns each device's newest message."""
    node.step(0.01)
    return {d: msgs[-1] for d, msgs in node.heard.items()}  # type: ignore[attr-defined]


def site_axes(loop: SimLoop, site: str) -> np.ndarray:
    return loop.world.data.site_xmat[loop.world.model.site(site).id].reshape(3, 3).copy()


def expected(loop: SimLoop, sensor: str, axes_world: np.ndarray, scale: float, torque_scale: float
             ) -> tuple[np.ndarray, np.ndarray]:
    w = np.array(WRENCH[sensor])
    r_tool = site_axes(loop, loop.force.sensing.config.sensors[loop.force.sensing.names.index(sensor)].frame)
    return (axes_world.T @ r_tool @ w[:3] * scale, axes_world.T @ r_tool @ w[3:] * torque_scale)


def assert_zero(fb: m.ForceFeedback) -> None:
    assert fb.sensor is None and fb.force == (0.0, 0.0, 0.0) and fb.torque == (0.0, 0.0, 0.0)
    assert not fb.saturated


def test_every_device_gets_zeros_while_it_drives_nothing(node: SimNode) -> None:
    out = latest(node)
    assert set(out) == set(DEVICES)
    for fb in out.values():
        assert_zero(fb)
    # One round, one seq and one instant for all devices: a driver can line them up.
    assert len({fb.seq for fb in out.values()}) == 1 and len({fb.sim_time for fb in out.values()}) == 1
    assert out["thc"].wall_time == 1.7e9


def test_a_round_every_tick_at_the_default_rate(node: SimNode) -> None:
    node.loop.set_mode("fts_left", "cartesian")  # the hand controllers fly the left arm: the THC reflects it
    for _ in range(50):
        node.step(0.01)
    thc = node.heard["thc"]  # type: ignore[attr-defined]
    assert len(thc) == 50 and [fb.seq for fb in thc] == list(range(1, 51))
    assert np.diff([fb.sim_time for fb in thc]) == pytest.approx(np.full(49, 0.01))


def test_pacing_jitter_loses_no_round(node: SimNode) -> None:
    """The robot side paces its ticks on the wall clock, so they come a little early or late; the stream runs at the
    tick rate and must take a round on every tick, not skip the one that came early."""
    node.loop.set_mode("fts_left", "cartesian")
    for _ in range(33):
        for dt in (0.012, 0.006, 0.012):  # 100 Hz on average; the middle tick lands 2 ms before its round
            node.step(dt)
    assert len(node.heard["thc"]) == 99  # type: ignore[attr-defined]
    # Ticks twice as fast as the rate: a round every other tick, the rate kept.
    node.heard["thc"].clear()  # type: ignore[attr-defined]
    for _ in range(100):
        node.step(0.005)
    assert len(node.heard["thc"]) == 50  # type: ignore[attr-defined]


def test_a_device_that_drives_nothing_gets_its_zeros_at_once_then_every_tenth_of_a_second(node: SimNode) -> None:
    """Zeros every round for every idle device would be four puts a tick for nothing: they go out when a device
    stops driving, then as a keep-alive every 0.1 s (inside a driver's 0.2 s staleness, docs/devices.md)."""
    node.loop.set_mode("fts_left", "cartesian")
    for _ in range(20):
        node.step(0.01)
    thc, master = node.heard["thc"], node.heard["minimaster/left"]  # type: ignore[attr-defined]
    assert len(thc) == 20 and all(fb.sensor == "fts_left" for fb in thc)
    assert len(master) == 2, "the idle master: its first round and one keep-alive 0.1 s on"
    node.loop.set_mode("fts_left", "hold")
    thc.clear()
    for _ in range(30):
        node.step(0.01)
    assert thc[0].sensor is None and thc[0].sim_time == pytest.approx(node.loop.sim_time - 0.29), \
        "zeros in the first round after it stopped driving"
    assert len(thc) == 3 and np.diff([fb.sim_time for fb in thc]) == pytest.approx([0.1, 0.1])


def test_the_hand_controllers_reflect_the_arm_they_fly_in_their_own_axes(node: SimNode) -> None:
    loop = node.loop
    loop.set_mode("fts_left", "cartesian")  # entering it selects the arm for the hand controllers
    loop.set_hand_controller(frame="body")
    out = latest(node)
    body = site_axes(loop, "fts_body")
    f, _ = expected(loop, "fts_left", body, 0.3, 0.0)
    _, t = expected(loop, "fts_left", body, 0.0, 0.2)
    assert out["thc"].sensor == "fts_left" and out["rhc"].sensor == "fts_left"
    # control.toml [force.feedback]: the THC renders force only, the RHC torque only.
    assert out["thc"].force == pytest.approx(tuple(f), abs=1e-9) and out["thc"].torque == (0.0, 0.0, 0.0)
    assert out["rhc"].torque == pytest.approx(tuple(t), abs=1e-9) and out["rhc"].force == (0.0, 0.0, 0.0)
    assert (out["thc"].scale, out["rhc"].torque_scale) == (0.3, 0.2)
    assert not out["thc"].saturated and not out["rhc"].saturated
    # The masters drive nothing (the arm is not in teleop).
    assert_zero(out["minimaster/left"])
    assert_zero(out["minimaster/right"])
    # In the tool frame the hand controllers' axes are the sensor's own: the scaled wrench itself.
    loop.set_hand_controller(frame="tool")
    out = latest(node)
    assert out["thc"].force == pytest.approx(tuple(0.3 * np.array(WRENCH["fts_left"][:3])), abs=1e-9)
    assert out["rhc"].torque == pytest.approx(tuple(0.2 * np.array(WRENCH["fts_left"][3:])), abs=1e-9)


def test_the_hand_controllers_follow_the_arm_and_let_go_when_it_leaves_their_modes(node: SimNode) -> None:
    loop = node.loop
    loop.set_mode("fts_left", "cartesian")
    assert latest(node)["thc"].sensor == "fts_left"
    loop.set_mode("rms", "orbiter_unloaded")  # now they fly the RMS: its end-effector sensor
    out = latest(node)
    assert out["thc"].sensor == "rms" and out["rhc"].sensor == "rms"
    f, _ = expected(loop, "rms", loop.rate_modes.hc_frame_pose_world(loop.modes)[0], 0.3, 0.0)
    # 60 N along z and more across: 0.3 N/N of it is past the THC's 20 N, so it is clipped along its direction.
    assert np.linalg.norm(f) > 20.0
    got = np.array(out["thc"].force)
    assert out["thc"].saturated and np.linalg.norm(got) == pytest.approx(20.0)
    assert got / np.linalg.norm(got) == pytest.approx(tuple(f / np.linalg.norm(f)), abs=1e-9)
    # The RMS's 37 N m of torque at 0.2 is past the RHC's 2 N m too.
    assert out["rhc"].saturated and np.linalg.norm(out["rhc"].torque) == pytest.approx(2.0)
    loop.set_mode("rms", "hold")
    out = latest(node)
    assert_zero(out["thc"])
    assert_zero(out["rhc"])


def test_a_master_reflects_its_own_arm_in_teleop_in_the_body_frame(node: SimNode) -> None:
    loop = node.loop
    loop.set_mode("fts_right", "teleop")
    out = latest(node)
    assert out["minimaster/right"].sensor == "fts_right"
    assert_zero(out["minimaster/left"])
    f, t = expected(loop, "fts_right", site_axes(loop, "fts_body"), 0.2, 0.2)
    assert out["minimaster/right"].force == pytest.approx(tuple(f), abs=1e-9)
    assert out["minimaster/right"].torque == pytest.approx(tuple(t), abs=1e-9)
    assert not out["minimaster/right"].saturated
    # The hand controllers fly nothing of it.
    assert_zero(out["thc"])
    loop.set_mode("fts_right", "hold")
    assert_zero(latest(node)["minimaster/right"])


def test_feedback_rate_zero_publishes_nothing_and_info_says_so(world: World) -> None:
    world.reset()
    bus = MemoryBus()
    heard: list[str] = []
    bus.subscribe("fts/feedback/**", lambda s: heard.append(s.key))
    n = SimNode(SimLoop(world), bus, Keys(), feedback_rate_hz=0.0)
    try:
        for _ in range(10):
            n.step(0.01)
        info = codec.decode(m.Info, bus.request("fts/info", b"", 1.0))
    finally:
        n.close()
    assert heard == [] and info.feedback_rate_hz == 0.0
