"""The link over real Zenoh: a robot side started with --delay in another process; a client measures the
one-way telemetry delay from time-tagged state and the command round trip, both within 10 %."""

from __future__ import annotations

import statistics
import time

import pytest

from server.protocol.client import Client
from tests.test_integration.procs import robot_side

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # wall-clock rates and delays (tests/conftest.py)

DELAY_S = 0.5


@pytest.fixture(scope="module")
def delayed(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "0", "--delay", str(DELAY_S),
                    timeout=4 * DELAY_S + 2.0) as (_, client, _):
        yield client

def test_telemetry_arrives_one_downlink_delay_late(delayed: Client) -> None:
    ages: list[float] = []
    sub = delayed.on_state(lambda s: ages.append(time.time() - s.wall_time))
    time.sleep(2.0)
    sub.close()
    assert len(ages) > 60
    assert statistics.median(ages) == pytest.approx(DELAY_S, rel=0.10)
    state = delayed.latest_state
    assert state.link is not None and state.link.delay_down_s == DELAY_S and state.link.in_flight > 10


def test_a_command_round_trip_is_both_delays(delayed: Client) -> None:
    rtts = []
    for _ in range(3):
        t0 = time.monotonic()
        delayed.cmd("hand_controller", scale="coarse")
        rtts.append(time.monotonic() - t0)
    assert statistics.median(rtts) == pytest.approx(2 * DELAY_S, rel=0.10)


def test_changing_the_link_at_run_time(delayed: Client) -> None:
    reply = delayed.cmd("link", delay_down_s=0.2)
    assert reply["delay_down_s"] == 0.2 and reply["delay_up_s"] == DELAY_S
    state = delayed.wait_until(lambda s: s.link is not None and s.link.delay_down_s == 0.2, timeout=5.0)
    time.sleep(0.5)
    ages: list[float] = []
    sub = delayed.on_state(lambda s: ages.append(time.time() - s.wall_time))
    time.sleep(1.0)
    sub.close()
    assert statistics.median(ages) == pytest.approx(0.2, rel=0.10)
    delayed.cmd("link", delay_down_s=DELAY_S)
    assert state.seq > 0
