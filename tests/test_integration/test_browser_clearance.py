"""Headless chromium on a station process (``fts-workstation station``) fed clearance telemetry over real Zenoh:
the page shows the clearance readout and PROXIMITY lit, and CLEARANCE INHIBIT clicked in the page rides in the
command block to the robot side and comes back lit (issue 16 items 3, 4 and 6).

The robot side here is this test's own Zenoh session publishing ``fts/state`` with ``clearance`` and the cw
ids the robot side raises (``proximity/<part>/<object>``, ``clearance_inhibit``) and answering ``fts/info``
and the commands: the page, the station and the bus are the real ones, and the robot side's measurement is
tested robot-side (tests/test_server). It echoes the inhibit discrete as the robot side does
(``State.discretes``, ``clearance.inhibit``, the ``clearance_inhibit`` caution).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from server.protocol import Keys, codec
from server.protocol import messages as m
from server.protocol.bus import Request
from server.protocol.zenoh_bus import ZenohBus, ZenohSettings
from tests.conftest import free_port
from tests.test_integration.conftest import CHROMIUM, CHROMIUM_ARGS
from tests.test_integration.procs import running, station_args, wait_for

pytestmark = [pytest.mark.browser, pytest.mark.zenoh]

STATE_HZ = 30.0
BOOMS_BAY = m.ClearancePair("rms_booms", "orbiter", "bay", 1.42, (-6.0, 1.0, 1.5), (-6.0, 1.0, 0.08),
                            level="caution", rule="rms_structure", caution_m=1.524, stop_m=0.61)
HAND_WORKSITE = m.ClearancePair("fts_left_hand", "orbiter", "worksite", 0.55, (-9.0, 0.5, 1.0), (-9.0, 0.5, 0.45))
REGIONS = (m.Region("oms_pod_keep_out", "keep_out", "box", (-10.5, 1.5, 1.0), (1.0, 0.0, 0.0, 0.0), (0.4, 0.4, 0.4)),
           m.Region("antenna_caution", "caution_region", "sphere", (-4.0, -1.5, 1.2), (1.0, 0.0, 0.0, 0.0), (0.5,)))


class FakeRobotSide:
    """Publishes clearance telemetry and answers ``fts/info`` and commands on its own Zenoh session."""

    def __init__(self, endpoint: str) -> None:
        self.keys = Keys()
        self.bus = ZenohBus(ZenohSettings(listen=(endpoint,)))
        self.discretes: dict[str, bool] = {}
        self.blocks: list[tuple[str, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        info = m.Info(version="test", contract=2, joints=(), cameras=(), lights=(), modes={}, verbs=("discretes",),
                      regions=REGIONS)
        self._subs = [self.bus.serve(self.keys.info, lambda req: req.reply(codec.encode(info))),
                      self.bus.serve("fts/station/*/cmd/*", self._on_command)]
        self._thread = threading.Thread(target=self._publish, name="fake-robot-side", daemon=True)
        self._thread.start()

    def _on_command(self, req: Request) -> None:
        body = codec.loads(req.payload)
        with self._lock:
            self.blocks.append((self.keys.verb_of(req.key), body))
            self.discretes.update(body.get("discretes", {}))
            discretes = dict(self.discretes)
        req.reply(codec.dumps({"ok": True, "discretes": discretes}))

    def state(self, seq: int) -> m.State:
        with self._lock:
            discretes = dict(self.discretes)
        inhibit = discretes.get("clearance_inhibit", False)
        cw = [m.Annunciation("proximity/rms_booms/bay", "caution", "PROXIMITY RMS BOOMS - BAY")]
        if inhibit:
            cw.append(m.Annunciation("clearance_inhibit", "caution", "CLEARANCE INHIBIT"))
        clearance = m.ClearanceState(range_m=3.0, pairs=(HAND_WORKSITE, BOOMS_BAY), inhibit=inhibit,
                                     min_m={"rms": 1.42, "fts": 3.0, "fts_left": 0.55, "fts_right": 3.0},
                                     scale={"rms": 1.0 if inhibit else 0.4})
        return m.State(seq=seq, sim_time=seq / STATE_HZ, wall_time=time.time(), joints={}, mode={}, estop=False,
                       cw=tuple(cw), clearance=clearance, discretes=discretes)

    def _publish(self) -> None:
        seq = 0
        while not self._stop.wait(1.0 / STATE_HZ):
            seq += 1
            self.bus.put(self.keys.state, codec.encode(self.state(seq)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        for sub in self._subs:
            sub.close()
        self.bus.close()


@pytest.fixture(scope="module")
def fed_station(tmp_path_factory) -> Iterator[tuple[str, FakeRobotSide]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    robot = FakeRobotSide(endpoint)
    port = free_port()
    log = tmp_path_factory.mktemp("clr") / "station.log"
    try:
        with running(station_args("afd", endpoint, port), log):
            yield f"http://127.0.0.1:{port}", robot
    finally:
        robot.close()


@pytest.fixture(scope="module")
def fed_page(fed_station):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        deadline = time.monotonic() + 60.0
        while True:  # the station process takes a few seconds to serve its page
            try:
                page.goto(fed_station[0], wait_until="load")
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield page
        browser.close()


def legend_state(page, annunciator: str) -> str | None:  # noqa: ANN001 - playwright types
    return page.locator(f'.fts-cw[data-id="{annunciator}"]').get_attribute("data-state")


def test_the_page_shows_the_clearance_readout_and_proximity_lit(fed_page, artifacts) -> None:
    from playwright.sync_api import expect

    page = fed_page
    rms = page.locator('.fts-clearance-row[data-arm="rms"]')
    expect(rms).to_have_text("RMS 1.42 m BOOMS-BAY · SLOW 40%", timeout=60000)
    assert rms.get_attribute("data-level") == "caution"
    expect(page.locator('.fts-clearance-row[data-arm="fts_left"]')).to_have_text("FTS L 0.55 m HAND-WORKSITE")
    expect(page.locator('.fts-clearance-row[data-arm="fts"]')).to_have_text("FTS >3.0 m")
    page.wait_for_function("document.querySelector('.fts-cw[data-id=\"proximity\"]').dataset.state === 'alarm'",
                           timeout=30000)
    assert legend_state(page, "clearance") == "dead", "a caution lights PROXIMITY, not CLEARANCE"
    assert legend_state(page, "clearance_inhibit") == "dead"
    page.wait_for_timeout(1000)  # the lines and regions are drawn by three.js: a frame or two for the artefact
    page.screenshot(path=str(artifacts / "clearance_readout_proximity.png"))


def test_clearance_inhibit_clicked_in_the_page_reaches_the_robot_side_and_lights_clr_inhibit(fed_station, fed_page,
                                                                                             artifacts) -> None:
    from playwright.sync_api import expect

    _, robot = fed_station
    page = fed_page
    page.get_by_text("Backup switches", exact=True).first.click()  # the folder starts closed
    box = page.get_by_label("CLEARANCE INHIBIT")
    box.wait_for(timeout=30000)
    box.click()  # viser's checkbox changes when the station echoes it, so not check()
    wait_for(lambda: robot.discretes.get("clearance_inhibit") is True, 30.0, "the inhibit in a command block")
    verb, body = next((v, b) for v, b in robot.blocks if b.get("discretes", {}).get("clearance_inhibit"))
    assert verb == "discretes" and body["station"] == "afd"
    page.wait_for_function("document.querySelector('.fts-cw[data-id=\"clearance_inhibit\"]').dataset.state "
                           "=== 'alarm'", timeout=30000)
    assert legend_state(page, "clearance") == "dead", "clearance_inhibit must not light CLEARANCE"
    expect(page.locator(".fts-clearance-inhibit")).to_have_text("CLEARANCE INHIBIT", timeout=30000)
    expect(page.locator('.fts-clearance-row[data-arm="rms"]')).to_have_text("RMS 1.42 m BOOMS-BAY")  # not slowed
    page.screenshot(path=str(artifacts / "clearance_inhibit.png"))
    box.click()
    wait_for(lambda: robot.discretes.get("clearance_inhibit") is False, 30.0, "the inhibit off again")
    expect(page.locator(".fts-clearance-inhibit")).to_have_count(0, timeout=30000)

