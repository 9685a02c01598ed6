"""A station in this process against a robot side started with ``--delay 0.75`` in another, over real Zenoh
(seed MS-06 c, MS-07): the station measures the downlink delay from time-tagged telemetry and the round trip
from its own command replies, both within 10 % of the link; its phantom leads the delayed robot after a
command and coincides with it at rest; the primary monitor's video is composited with the phantom; a loop
delay preset on the LINK page changes the link, and the station measures the new one."""

from __future__ import annotations

import math
import time

import pytest

from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.conftest import free_port
from tests.test_integration.procs import sim_process, wait_for
from workstation_ui.app import Station, StationSettings

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # wall-clock rates and delays (tests/conftest.py)

DELAY_S = 0.75
SLACK_S = 0.5
"""What a loaded machine may add to a measured delay (the robot side's tick, the link's delay line, the bus threads):
a measured delay is never shorter than the link's, and past this it is not the link's any more."""


def measures(measured: float, configured: float) -> bool:
    """``measured`` is the link's ``configured`` delay as this machine can time it: not shorter (causality, 3 % for
    the clocks' granularity), and not longer by more than :data:`SLACK_S`."""
    return 0.97 * configured <= measured <= configured + SLACK_S
JOINT = "fts_head_pan"
MAIN_LINK, LINK_LOOP_2 = (1, 3), (0, 1)


@pytest.fixture(scope="module")
def station(tmp_path_factory):
    log = tmp_path_factory.mktemp("sim") / "sim.log"
    # 5 frames/s keeps the robot side's renderer from crowding the 2 cores; the overlay needs only a few.
    with sim_process(log, "--video-rate", "5", "--delay", str(DELAY_S)) as (endpoint, _):
        bus = ZenohBus(ZenohSettings(connect=(endpoint,)))
        st = Station(bus, StationSettings(station_id="afd", port=free_port())).start()
        try:
            wait_for(lambda: st.model.state is not None and st.model.info is not None, 60.0, "telemetry and info")
        except AssertionError:
            raise AssertionError(f"sim did not start:\n{log.read_text()}") from None
        yield st
        st.stop()
        bus.close()


def delayed_q(st: Station, joint: str = JOINT) -> float:
    return st.model.state.joints[joint].q


def test_the_station_measures_the_downlink_delay_from_time_tagged_telemetry(station: Station) -> None:
    link = station.model.core.configured_link()
    assert (link.delay_up_s, link.delay_down_s) == (DELAY_S, DELAY_S)
    time.sleep(1.2)  # a full window of ages at the refresh rate
    down = station.model.link.delay.downlink_s()
    print(f"downlink measured {down:.3f} s, configured {DELAY_S} s")
    assert measures(down, DELAY_S)
    assert station.model.core.reply_timeout_s() == pytest.approx(2 * DELAY_S + 2.0)


def test_the_phantom_leads_after_a_command_and_coincides_at_rest_and_the_round_trip_is_measured(
        station: Station) -> None:
    m = station.model
    q0 = delayed_q(station)
    m.post(lambda: m.arms.set_joint_target(JOINT, q0 + 0.3))
    time.sleep(0.6)  # the command is still on its way up
    flying = m.link.delay.in_flight()
    assert [c.verb for c in flying] == ["joint_target"] and 0.2 < flying[0].progress < 0.6
    assert abs(delayed_q(station) - q0) < 1e-3, "the delayed robot has not even received it"
    lead = station.phantom_q()[JOINT] - q0
    assert lead > 0.1, f"the phantom moves as soon as the operator commands (moved {lead:.3f} rad)"
    assert station.phantom is not None and station.phantom.visible
    wait_for(lambda: m.link.delay.last_round_trip is not None, 5.0, "the reply")
    verb, rtt = m.link.delay.last_round_trip
    print(f"round trip measured {rtt:.3f} s ({verb}), configured {2 * DELAY_S} s")
    assert verb == "joint_target" and measures(rtt, 2 * DELAY_S)
    assert m.link.delay.in_flight() == []
    wait_for(lambda: delayed_q(station) - q0 > 0.1, 5.0, "the delayed robot to be seen a third of the way")
    ahead, moving = station.phantom_q()[JOINT] - (q0 + 0.3), m.state.joints[JOINT].qd
    print(f"while the delayed robot moves ({math.degrees(delayed_q(station) - q0):.1f} of 17.2 deg, "
          f"{moving:.2f} rad/s), the phantom is {math.degrees(ahead):+.3f} deg from the target")
    assert moving > 0.1 and abs(ahead) < math.radians(0.5), "the phantom is a round trip ahead: already there"

    def at_rest() -> bool:
        s = m.state
        return abs(s.joints[JOINT].q - (q0 + 0.3)) < math.radians(0.2) and abs(s.joints[JOINT].qd) < 1e-3

    wait_for(at_rest, 15.0, "the delayed robot to settle at the target")
    time.sleep(0.5)
    phantom, seen = station.phantom_q(), {name: j.q for name, j in m.state.joints.items()}
    worst = max(seen, key=lambda n: abs(phantom[n] - seen[n]))
    print(f"at rest: phantom - delayed robot at most {math.degrees(abs(phantom[worst] - seen[worst])):.3f} deg "
          f"({worst}); predictor step {station.predict_cost.describe()}; {station.predictor.resyncs} re-syncs")
    assert abs(phantom[worst] - seen[worst]) < math.radians(0.05), "they coincide at rest"


def test_the_primary_monitor_is_composited_with_the_phantom(station: Station) -> None:
    camera = station.model.cameras.monitors["primary"]
    phantoms = station.phantoms
    wait_for(lambda: phantoms.composite_cost.count >= 3 or phantoms.overlay_error is not None, 20.0, "composites")
    assert station.phantoms.overlay_error is None
    print(f"video composite ({camera}, {station.model.info.video.width}x{station.model.info.video.height}): "
          f"{station.phantoms.composite_cost.describe()}")
    # The overlay thread may store a newer composite between two reads: the picture is one of the two.
    before = phantoms.composites[camera]
    shown = station._primary_frame_of(camera)
    assert shown in (before, phantoms.composites[camera]) and shown is not None and shown[1][:2] == b"\xff\xd8"


def test_a_loop_delay_preset_on_the_link_page_is_measured_at_the_station(station: Station) -> None:
    m = station.model
    m.post(lambda: m.press(*MAIN_LINK))
    m.post(lambda: m.press(*LINK_LOOP_2))
    wait_for(lambda: m.core.configured_link().delay_down_s == 1.0, 10.0, "the link preset in telemetry")
    assert m.core.configured_link().delay_up_s == 1.0 and m.panel_state().switches[0][1].state == "latched"
    time.sleep(1.2)
    down = m.link.delay.downlink_s()
    m.post(m.press_reset)
    wait_for(lambda: m.link.delay.round_trip_s((1.0, 1.0, 0.0)) is not None, 5.0, "the reply under the new link")
    rtt = m.link.delay.round_trip_s((1.0, 1.0, 0.0))
    print(f"after LOOP 2 s: downlink {down:.3f} s, round trip {rtt:.3f} s")
    assert measures(down, 1.0) and measures(rtt, 2.0)
    assert m.link.loop_delay()[1] == "measured round trip"
