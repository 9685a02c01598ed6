"""``fts-client drive`` in its own process against the embedded default over Zenoh: a replayed gamepad file
drives an RMS joint while the station runs, as source ``afd/gamepad``, and its PDP button reaches the station.

The device driven is ``rms_joint`` with the RMS in ``single_joint``: the station streams ``rms_joint`` only
while its RMS JNT page has a joint selected (none here), so the driver is the only source on it, whatever the
station's on-screen controls do on ``thc``/``rhc`` meanwhile.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from server.protocol import messages as m
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import EMBEDDED, ROOT, python_env, running

pytestmark = pytest.mark.zenoh

JOINT = "rms_shoulder_yaw"
HOLD_S = 3.0


def test_a_replayed_gamepad_drives_an_rms_joint_as_afd_gamepad(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "workstation.log"
    events = tmp_path / "gamepad.jsonl"
    # D-pad left (HAT0X -1) is +0.04 rad/s of shoulder yaw in the shipped gamepad mapping, held for 3 s.
    lines = [{"t": 0.0, "type": "EV_ABS", "code": "ABS_HAT0X", "value": 0, "min": -1, "max": 1},
             {"t": 0.3, "type": "EV_ABS", "code": "ABS_HAT0X", "value": -1},
             {"t": 0.4, "type": "EV_KEY", "code": "BTN_SELECT", "value": 1},
             {"t": 0.5, "type": "EV_KEY", "code": "BTN_SELECT", "value": 0},
             {"t": 0.3 + HOLD_S, "type": "EV_ABS", "code": "ABS_HAT0X", "value": 0},
             {"t": 0.6 + HOLD_S, "type": "EV_SYN", "code": "SYN_REPORT", "value": 0}]
    events.write_text("".join(json.dumps(line) + "\n" for line in lines))
    with running([*EMBEDDED, "--port", str(free_port()), "--zenoh-listen", endpoint], log):
        with Client(connect=[endpoint], timeout=5.0) as client:
            try:
                client.wait_for_state(timeout=60.0)
            except Exception:
                raise AssertionError(f"workstation did not start:\n{log.read_text()}") from None
            # The robot side answers first; the station (whose PDP the driver presses) comes up after it, and a
            # press before its first panel is refused as a press to a station not on the bus.
            panels = threading.Event()
            client.bus.subscribe("fts/station/afd/panel", lambda _: panels.set())
            assert panels.wait(30.0), f"station afd published no panel:\n{log.read_text()}"
            client.cmd("mode", arm="rms", mode="single_joint")
            start = client.wait_until(lambda s: s.mode.get("rms") == "single_joint", timeout=10.0)
            q0 = start.joints[JOINT].q
            owners: set[str | None] = set()
            lock = threading.Lock()

            def on_state(state: m.State) -> None:
                status = state.inputs.get("rms_joint")
                with lock:
                    owners.add(status.source if status is not None else None)

            client.on_state(on_state)
            out = subprocess.run([sys.executable, "-m", "fts_workstation.client", "--connect", endpoint,
                                  "--station", "afd", "--timeout", "10", "drive", "--mapping", "gamepad",
                                  "--events", str(events)], cwd=ROOT, env=python_env(), capture_output=True,
                                 text=True, timeout=60, check=False)
            assert out.returncode == 0, out.stdout + out.stderr
            after = client.wait_for_state(timeout=5.0)
            moved = after.joints[JOINT].q - q0
            with lock:
                seen = set(owners)
    assert "drive: pdp.3.0: ok" in out.stdout, out.stdout
    assert "afd/gamepad" in seen, f"owners seen on rms_joint: {seen}"
    # The joint ramps at 0.02 rad/s^2 to 0.04 rad/s: about 0.08 rad of setpoint in 3 s; the servo lags by 1 s.
    assert moved > 0.01, f"{JOINT} moved {moved:+.4f} rad\n{out.stdout}"
