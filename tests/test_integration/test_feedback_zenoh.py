"""The force-reflection stream over real Zenoh (issue 17 item 5): an ``fts-workstation sim`` in another process on a
free loopback port, a client on its own session. The stream runs at its rate, carries the wrench of the arm the hand
controllers fly (zeros while they fly nothing), crosses the simulated link like all telemetry (under a downlink
delay it arrives that much later, with the state of the same instant), and ``fts-client feedback`` shows it."""

from __future__ import annotations

import statistics
import threading
import time
from collections.abc import Iterator

import pytest

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.client import Client
from tests.test_integration.procs import robot_side, run_cli

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # wall-clock rates and delays (tests/conftest.py)

DELAY_S = 0.5
THC_FORCE_SCALE = 0.3  # robots/nasa_fts/control.toml [force.feedback.thc]


class Listener:
    """Every message of one device's stream with its arrival time (unix s), from the bus thread."""

    def __init__(self, client: Client, device: str) -> None:
        self._lock = threading.Lock()
        self._heard: list[tuple[float, msg.ForceFeedback]] = []
        self._sub = client.bus.subscribe(client.keys.feedback(device), self._on)

    def _on(self, sample) -> None:  # noqa: ANN001 - a bus Sample
        arrived = time.time()
        fb = codec.decode(msg.ForceFeedback, sample.payload)
        with self._lock:
            self._heard.append((arrived, fb))

    def take(self) -> list[tuple[float, msg.ForceFeedback]]:
        with self._lock:
            out, self._heard = self._heard, []
        return out

    def close(self) -> None:
        self._sub.close()


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Client]]:
    # Replies cross the link too: a command's reply comes a downlink delay late.
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "0",
                    timeout=2 * DELAY_S + 3.0) as (endpoint, client, _):
        yield endpoint, client


@pytest.fixture
def thc(sim: tuple[str, Client]) -> Iterator[Listener]:
    listener = Listener(sim[1], "thc")
    yield listener
    listener.close()


def newest_after(listener: Listener, sim_time: float, timeout: float = 5.0) -> msg.ForceFeedback:
    """The newest message of a round after ``sim_time`` (a command applied by then shows in it)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        later = [fb for _, fb in listener.take() if fb.sim_time > sim_time]
        if later:
            return later[-1]
        time.sleep(0.05)
    raise AssertionError(f"no feedback after sim_time {sim_time}")


def test_the_stream_runs_at_its_rate(sim: tuple[str, Client], thc: Listener) -> None:
    """>= 95 Hz over 2 s. A round a robot-side tick is the most the stream can give (a second round of the same tick
    would carry the same wrench), so on a machine too loaded to tick the robot side at 100 Hz it cannot: up to three
    windows are measured and the best counts. If none reaches the rate, the ticks the state was published on tell
    the stream's fault from the machine's: a tick with a state but no round is the stream's (fail); a round on every
    such tick means the robot side ticked too seldom, and the test says so and skips."""
    _, client = sim
    rate = client.info().feedback_rate_hz
    assert rate == 100.0
    # The THC reflects while the hand controllers fly an arm (idle, it gets zeros every 0.1 s only).
    client.cmd("mode", arm="fts_left", mode="cartesian")
    client.wait_until(lambda s: s.mode["fts_left"] == "cartesian")
    state_ticks: list[float] = []
    sub = client.on_state(lambda st: state_ticks.append(st.sim_time))
    time.sleep(0.5)
    rates: list[float] = []
    missed: list[float] = []
    try:
        for _ in range(3):
            thc.take()
            state_ticks.clear()
            time.sleep(2.0)
            heard = thc.take()
            rates.append(len(heard) / 2.0)
            seqs = [fb.seq for _, fb in heard]
            times = [fb.sim_time for _, fb in heard]
            assert seqs == sorted(set(seqs)) and times == sorted(set(times)), "one message a round, in order"
            assert all(fb.device == "thc" for _, fb in heard)
            if rates[-1] >= 95.0:
                break
            rounds = set(times)
            missed += [t for t in list(state_ticks) if times and times[0] <= t <= times[-1] and t not in rounds]
    finally:
        sub.close()
        client.cmd("mode", arm="fts_left", mode="hold")
    if max(rates) < 95.0 and not missed:
        pytest.skip(f"the robot side ticked under 100 Hz on this machine, a round on every tick: rounds per second "
                    f"in each 2 s window {rates}")
    assert max(rates) >= 95.0, f"rounds per second in each 2 s window: {rates}; ticks with a state and no round: " \
                               f"{len(missed)}"


def test_it_carries_the_flown_arms_wrench_and_zeros_when_the_hand_controllers_fly_nothing(
        sim: tuple[str, Client], thc: Listener) -> None:
    _, client = sim
    try:
        client.cmd("mode", arm="fts_left", mode="cartesian")  # selects the arm for the hand controllers
        # In the tool frame the THC's axes are the sensor's own: its force is the scaled wrench itself.
        client.cmd("hand_controller", frame="tool")
        state = client.wait_until(lambda s: s.mode["fts_left"] == "cartesian" and s.hc.frame == "tool")
        fb = newest_after(thc, state.sim_time)
        # The sensor is untared: it reads its power-up offset (control.toml), a wrench a driver must render.
        wrench = client.wait_for_state(newer_than=state.seq).wrench["fts_left"]
        assert fb.sensor == "fts_left" and max(abs(f) for f in wrench.force) > 0.5
        assert fb.force == pytest.approx(tuple(THC_FORCE_SCALE * f for f in wrench.force), abs=0.02)
        assert fb.torque == (0.0, 0.0, 0.0) and not fb.saturated  # a THC renders force only
        client.cmd("mode", arm="fts_left", mode="hold")
        state = client.wait_until(lambda s: s.mode["fts_left"] == "hold")
        fb = newest_after(thc, state.sim_time)
        assert fb.sensor is None and fb.force == (0.0, 0.0, 0.0) and fb.torque == (0.0, 0.0, 0.0)
    finally:
        client.cmd("mode", arm="fts_left", mode="hold")
        client.cmd("hand_controller", frame="body")


def lags(listener: Listener, client: Client, seconds: float = 1.5) -> tuple[list[float], list[float]]:
    """Over ``seconds``: each feedback message's arrival minus its ``wall_time`` stamp, and its arrival minus that
    of the state of the same ``sim_time`` (both streams are sampled on the same ticks)."""
    states: dict[float, float] = {}
    sub = client.on_state(lambda s: states.setdefault(s.sim_time, time.time()))
    listener.take()
    time.sleep(seconds)
    heard = listener.take()
    sub.close()
    stamped = [arrived - fb.wall_time for arrived, fb in heard]
    paired = [arrived - states[fb.sim_time] for arrived, fb in heard if fb.sim_time in states]
    return stamped, paired


def test_it_arrives_a_downlink_delay_late_with_the_state_of_its_instant(
        sim: tuple[str, Client], thc: Listener) -> None:
    _, client = sim
    client.cmd("mode", arm="fts_left", mode="cartesian")  # the THC reflects the left arm: every round
    client.wait_until(lambda s: s.mode["fts_left"] == "cartesian")
    undelayed, _ = lags(thc, client)
    try:
        client.cmd("link", delay_down_s=DELAY_S)
        client.wait_until(lambda s: s.link is not None and s.link.delay_down_s == DELAY_S)
        time.sleep(DELAY_S + 0.2)  # what was on the line before the change has landed
        delayed, paired = lags(thc, client)
    finally:
        client.cmd("link", delay_down_s=0.0)
        client.cmd("mode", arm="fts_left", mode="hold")
    assert len(undelayed) > 50 and len(delayed) > 50
    # The delay line's property, not the machine's speed: the difference of the two medians.
    extra = statistics.median(delayed) - statistics.median(undelayed)
    assert extra == pytest.approx(DELAY_S, abs=0.15)
    # Not a stream of its own pace: the feedback of an instant lands with that instant's state.
    assert len(paired) > 20 and abs(statistics.median(paired)) < 0.1


def test_fts_client_feedback_shows_each_devices_stream(sim: tuple[str, Client]) -> None:
    endpoint, _ = sim
    out = run_cli(["fts_workstation.client", "--connect", endpoint, "feedback", "--seconds", "1.5"])
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("feedback: fts/feedback/** at 100 Hz")
    last = {line.split()[0]: line for line in lines if line.startswith("  ")}
    assert set(last) == {"minimaster/left", "minimaster/right", "thc", "rhc"}
    for line in last.values():
        rate = float(line.split()[1])
        assert rate > 0.0 and " age " in line and " F [" in line and " T [" in line, line


def test_fts_client_feedback_without_a_robot_side_is_exit_3() -> None:
    from tests.conftest import free_port

    out = run_cli(["fts_workstation.client", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "1",
                   "feedback", "--seconds", "1"])
    assert out.returncode == 3 and "is the workstation running" in out.stderr


def test_the_driver_loop_of_devices_md_renders_the_stream_then_zero_when_it_stops(sim: tuple[str, Client]) -> None:
    """docs/devices.md's example, run as written against the live robot side (bounded, its device a list)."""
    from pathlib import Path

    endpoint, client = sim
    doc = (Path(__file__).resolve().parents[2] / "docs" / "devices.md").read_text(encoding="utf-8")
    source = doc.split("## Force reflection", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    assert "device.render_force(force)" in source and "while True:" in source
    source = (source.replace('connect=["tcp/127.0.0.1:7447"]', f"connect=[{endpoint!r}]")
              .replace("while True:", "for _ in range(200):")
              .replace("device.render_force(force)", "rendered.append((force, fb))"))
    try:
        client.cmd("mode", arm="fts_left", mode="cartesian")
        client.cmd("hand_controller", frame="tool")
        client.wait_until(lambda s: s.mode["fts_left"] == "cartesian" and s.hc.frame == "tool")
        scope: dict[str, object] = {"rendered": []}
        exec(compile(source, "docs/devices.md", "exec"), scope)  # noqa: S102 - the documented example itself
        rendered = scope["rendered"]
        assert isinstance(rendered, list) and len(rendered) == 200
        force, fb = rendered[-1]
        assert fb is not None and fb.sensor == "fts_left" and force == fb.force and any(force)
        # Stale: the same loop, its stream never arriving (an unused key), renders zero throughout.
        scope = {"rendered": []}
        exec(compile(source.replace('feedback("thc")', 'feedback("nobody")'), "docs/devices.md", "exec"), scope)
        assert all(force == (0.0, 0.0, 0.0) for force, _ in scope["rendered"])  # type: ignore[union-attr]
    finally:
        client.cmd("mode", arm="fts_left", mode="hold")
        client.cmd("hand_controller", frame="body")
