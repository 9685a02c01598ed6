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
def delayed_side(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "0", "--delay", str(DELAY_S),
                    timeout=4 * DELAY_S + 2.0) as (endpoint, client, _):
        yield endpoint, client


@pytest.fixture(scope="module")
def delayed(delayed_side):
    return delayed_side[1]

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


def test_fts_client_waits_as_long_as_the_link_needs(delayed_side, capsys) -> None:  # noqa: ANN001
    """Issue 20: under a 4 s loop ``info`` and ``cmd`` timed out at the default 3 s, asking whether the workstation
    ran. The same failure at a tenth of the cost: this module's 1 s loop against a 0.5 s --timeout (a 4 s loop
    would add some 15 s to the suite); the client reads the loop from fts/state and waits it out."""
    from server.protocol.cli import main

    endpoint, _ = delayed_side
    t0 = time.monotonic()
    assert main(["--connect", endpoint, "--timeout", "0.5", "info"]) == 0
    out = capsys.readouterr()
    assert '"delay_up_s": 0.5' in out.out and out.err == ""
    assert main(["--connect", endpoint, "--timeout", "0.5", "cmd", "hand_controller", '{"scale": "coarse"}']) == 0
    assert '"ok": true' in capsys.readouterr().out
    print(f"info + cmd under a {2 * DELAY_S} s loop: {time.monotonic() - t0:.1f} s")
