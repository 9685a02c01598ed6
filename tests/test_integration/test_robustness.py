"""The robot side in its own process under abuse (issue 5 item 6): a 1 kHz flood with garbage keeps real
time and a continuous seq; a client killed mid-stream leaves the arm holding; a station that dies holding
authority loses it after the timeout."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from tests.test_integration.procs import ROOT, python_env, robot_side

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # wall-clock rates and delays (tests/conftest.py)

HOLDER_TIMEOUT_S = 2.0


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log", "--video-rate", "0", "--holder-timeout",
                    str(HOLDER_TIMEOUT_S)) as running_sim:
        yield running_sim

def driver(endpoint: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tests.test_integration.driver", *args, "--connect", endpoint],
                            cwd=ROOT, env=python_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_a_1_khz_flood_with_garbage_leaves_the_sim_in_real_time_with_continuous_seq(sim) -> None:
    endpoint, client, proc = sim
    before = client.diagnostics()
    seqs: list[int] = []
    sub = client.on_state(lambda s: seqs.append(s.seq))
    flooder = driver(endpoint, "flood", "--seconds", "3")
    try:
        out, _ = flooder.communicate(timeout=60)
    finally:
        if flooder.poll() is None:
            flooder.kill()
    sub.close()
    assert "flooded" in out, out
    after = client.diagnostics()
    assert proc.poll() is None, "the sim is still running"
    sim_s = after["sim_time"] - before["sim_time"]
    wall_s = after["wall_elapsed_s"] - before["wall_elapsed_s"]
    assert sim_s / wall_s > 0.9, f"sim ran {sim_s:.2f} s in {wall_s:.2f} s of wall time"
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    missing = (seqs[-1] - seqs[0] + 1) - len(seqs)
    assert missing <= 0.05 * len(seqs), f"{missing} states lost of {len(seqs)}"
    rejected = {k: after["rejected"].get(k, 0) - before["rejected"].get(k, 0) for k in after["rejected"]}
    assert rejected.get("input", 0) > 0 and rejected.get("input_unknown_device", 0) > 0


def test_a_client_killed_mid_stream_leaves_the_arm_holding_and_its_authority_lapses(sim) -> None:
    endpoint, client, _ = sim
    proc = driver(endpoint, "drive", "--station", "ssf")
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "driving"
        client.wait_until(lambda s: s.authority == "ssf" and s.mode["rms"] == "orbiter_unloaded", timeout=10.0)
        client.wait_until(lambda s: abs(s.joints["rms_shoulder_pitch"].qd) > 1e-3, timeout=10.0)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        killed = time.monotonic()
        client.wait_until(lambda s: "input_stale/thc" in {a.id for a in s.cw}, timeout=5.0)
        state = client.wait_until(lambda s: s.authority is None, timeout=HOLDER_TIMEOUT_S + 5.0)
        assert time.monotonic() - killed >= HOLDER_TIMEOUT_S * 0.8
        assert state.mode["rms"] == "hold" and "authority_lost/ssf" in {a.id for a in state.cw}
        client.wait_until(lambda s: max(abs(s.joints[j].qd) for j in s.joints if j.startswith("rms_")) < 2e-3,
                          timeout=20.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
