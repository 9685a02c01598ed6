"""The first paragraph of issue 14, over Zenoh: the embedded default runs (robot side and station afd in one
process), ``fts_left`` goes to teleop, so the station's on-screen master streams; a mini-master driver in this
process streams the same device as another source. Before input ownership the arm jumped between the two
(0.93 rad tracking error); now the robot side lets one source drive the device, the station yields its
on-screen master to a device heard on the bus, the hand-over is bumpless, and the arm tracks the driver."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from server.protocol import codec
from server.protocol import messages as m
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import EMBEDDED, running, wait_for

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # tracks an external master in real time (tests/conftest.py)

ARM, DEVICE = "fts_left", "minimaster/left"
JOINTS = [f"{ARM}_{j}" for j in m.MINIMASTER_JOINTS]
ELBOW = 3
AMPLITUDE, FREQUENCY = 0.15, 0.2  # rad, Hz: the elbow command


def test_an_external_mini_master_tracks_against_the_embedded_default(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    log = tmp_path / "workstation.log"
    with running([*EMBEDDED, "--port", str(free_port()), "--zenoh-listen", endpoint], log), \
            Client(connect=[endpoint], timeout=5.0, station="ops") as client:
        try:
            client.wait_for_state(timeout=60.0)
        except Exception:
            raise AssertionError(f"workstation did not start:\n{log.read_text()}") from None
        entries: list[m.CommandLogEntry] = []
        client.on_command_log(entries.append)
        client.cmd("mode", arm=ARM, mode="teleop")

        def owner() -> str | None:
            status = client.wait_for_state(timeout=5.0).inputs.get(DEVICE)
            return status.source if status else None

        wait_for(lambda: owner() == "afd/onscreen", 20.0, "the station's on-screen master to drive the arm")
        start = client.wait_for_state(timeout=5.0)
        home = np.array([start.joints[j].q for j in JOINTS])
        wave_from: list[float] = []
        stop = threading.Event()

        def commanded(t: float) -> np.ndarray:
            q = home.copy()
            if wave_from and t >= wave_from[0]:
                q[ELBOW] += AMPLITUDE * math.sin(2 * math.pi * FREQUENCY * (t - wave_from[0]))
            return q

        def stream() -> None:  # a hardware mini-master driver at 50 Hz
            while not stop.is_set():
                q = commanded(time.time())
                client.bus.put(client.keys.station_input("ops", DEVICE),
                               codec.encode(m.MinimasterInput(q=tuple(q.tolist()), source="minimaster")))
                time.sleep(0.02)

        driver = threading.Thread(target=stream, daemon=True)
        driver.start()
        try:
            wait_for(lambda: owner() == "ops/minimaster", 10.0, "the driver to take the device from the screen")
            wave_from.append(time.time() + 0.5)
            errors: list[float] = []
            seq = -1
            deadline = wave_from[0] + 8.0
            while time.time() < deadline:
                state = client.wait_for_state(timeout=5.0, newer_than=seq)
                seq = state.seq
                assert state.inputs[DEVICE].source == "ops/minimaster", state.inputs[DEVICE]
                if state.wall_time > wave_from[0] + 1.0:
                    errors.append(abs(state.joints[JOINTS[ELBOW]].q - commanded(state.wall_time)[ELBOW]))
        finally:
            stop.set()
            driver.join(timeout=2.0)
        worst = max(errors)
        print(f"tracking error over {len(errors)} states: max {worst:.4f} rad, "
              f"rms {math.sqrt(np.mean(np.square(errors))):.4f} rad")
        assert worst < 0.05, worst
        # The driver was refused while the screen still owned the device, and the hand-over is on the log.
        assert client.wait_for_state(timeout=5.0).inputs[DEVICE].refused.get("ops/minimaster", 0) > 0
        handed = [e.args for e in entries if e.verb == "input_owner" and e.args and e.args.get("device") == DEVICE]
        assert handed and handed[-1]["to"] == "ops/minimaster" and handed[-1]["from"] == "afd/onscreen", handed
