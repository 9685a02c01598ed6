"""The robot side in one process, a client in another, over Zenoh on loopback."""

from __future__ import annotations

import json
import math
import time

import pytest

from server.protocol import CommandRefused
from tests.test_integration.procs import robot_side, run_cli

pytestmark = pytest.mark.zenoh


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with robot_side(tmp_path_factory.mktemp("sim") / "sim.log") as running_sim:
        yield running_sim

def test_state_arrives_at_50_hz_or_more_with_every_v1_field(sim) -> None:
    _, client, _ = sim
    seqs: list[int] = []
    sub = client.on_state(lambda s: seqs.append(s.seq))
    time.sleep(2.0)
    sub.close()
    assert len(seqs) >= 2 * 50 * 0.9, len(seqs)  # 2 s at >= 50 Hz, 10 % slack for start/stop edges
    assert seqs == sorted(seqs)
    state = client.latest_state
    assert state is not None and set(state.mode) == {"fts_left", "fts_right", "rms"}
    assert state.estop in (True, False) and isinstance(state.cw, tuple)


def test_joint_target_moves_the_joint_in_the_other_process(sim) -> None:
    _, client, _ = sim
    start = client.wait_for_state().joints["fts_head_pan"].q
    goal = start + 0.2 if start < 0.5 else start - 0.2
    assert client.cmd("joint_target", joint="fts_head_pan", q=goal)["q"] == goal
    state = client.wait_until(lambda s: abs(s.joints["fts_head_pan"].q - goal) < math.radians(0.2), timeout=20.0)
    assert not state.estop


def test_garbage_gets_an_error_and_seq_keeps_counting(sim) -> None:
    _, client, _ = sim
    before = client.wait_for_state().seq
    for payload in (b"{oops", b'{"joint": "fts_head_pan", "q": NaN}', b'{"joint": "nope", "q": 0}', b"\x00" * 10):
        reply = client.request("joint_target", payload)
        assert not reply.ok and reply.error
    with pytest.raises(CommandRefused, match="outside its limits"):
        client.cmd("joint_target", joint="fts_head_pan", q=1e6)
    after = client.wait_for_state(newer_than=before + 20)
    assert after.seq > before + 20


def test_fts_client_cli_info_cmd_and_watch(sim) -> None:
    endpoint, client, _ = sim
    info = run_cli(["server.protocol.cli", "--connect", endpoint, "info"])
    assert info.returncode == 0, info.stderr
    assert "rms_shoulder_yaw" in {j["name"] for j in json.loads(info.stdout)["joints"]}

    stop = run_cli(["server.protocol.cli", "--connect", endpoint, "cmd", "estop", "{}"])
    assert stop.returncode == 0 and json.loads(stop.stdout) == {"ok": True, "estop": True}
    client.wait_until(lambda s: s.estop, timeout=5.0)

    watch = run_cli(["server.protocol.cli", "--connect", endpoint, "watch", "--count", "3", "--joints", "rms_*"])
    lines = watch.stdout.strip().splitlines()
    assert watch.returncode == 0 and len(lines) == 3 and all("estop=true" in ln for ln in lines)
    assert "rms_wrist_roll=" in lines[0] and "fts_head_pan" not in lines[0]

    refused = run_cli(["server.protocol.cli", "--connect", endpoint, "cmd", "joint_target",
                       '{"joint": "fts_head_pan", "q": 0.0}'])
    assert refused.returncode == 1 and "emergency stop" in json.loads(refused.stdout)["error"]
    assert json.loads(run_cli(["server.protocol.cli", "--connect", endpoint, "cmd", "reset"]).stdout)["ok"]
    client.wait_until(lambda s: not s.estop, timeout=5.0)


def test_fts_client_reports_an_unreachable_workstation_clearly(sim) -> None:
    from tests.conftest import free_port

    out = run_cli(["server.protocol.cli", "--connect", f"tcp/127.0.0.1:{free_port()}", "--timeout", "0.5", "info"])
    assert out.returncode == 3 and "is the workstation running" in out.stderr


def test_fts_client_replay_drives_the_arm_in_another_process(sim, tmp_path) -> None:
    endpoint, client, _ = sim
    client.cmd("reset")
    client.cmd("mode", arm="fts_left", mode="teleop")
    state = client.wait_for_state()
    names = [f"fts_left_{j}" for j in ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch",
                                       "forearm_roll", "wrist_pitch", "wrist_yaw")]
    home = [state.joints[n].q for n in names]
    goal = home[3] + math.radians(4)
    path = tmp_path / "master.jsonl"
    with path.open("w") as f:
        for k in range(150):  # 1.5 s at 100 Hz
            q = list(home)
            q[3] = home[3] + math.radians(4) * min(1.0, k / 50)
            f.write(json.dumps({"t": k * 0.01, "device": "minimaster/left",
                                "payload": {"q": q, "freeze": False, "grip": None}}) + "\n")
    out = run_cli(["server.protocol.cli", "--connect", endpoint, "replay", str(path)])
    assert out.returncode == 0 and "replayed 150 samples" in out.stdout, out.stderr
    client.wait_until(lambda s: abs(s.joints["fts_left_elbow_pitch"].q - goal) < math.radians(0.5), timeout=10.0)
    client.cmd("mode", arm="fts_left", mode="hold")

    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"t": 0, "device": "minimaster/left", "payload": {"q": [1, 2]}}\n')
    refused = run_cli(["server.protocol.cli", "--connect", endpoint, "replay", str(bad)])
    assert refused.returncode == 2 and "bad.jsonl:1" in refused.stderr


def test_a_driver_flies_the_rms_over_zenoh_and_a_dead_driver_holds_it(sim) -> None:
    from server.protocol import messages as m

    _, client, _ = sim
    client.cmd("reset")
    client.cmd("mode", arm="rms", mode="orbiter_unloaded")
    start = client.wait_for_state().poses["rms_end_effector"]
    assert client.wait_for_state().hc.arm == "rms"
    t_end = time.monotonic() + 3.0
    while time.monotonic() < t_end:  # a device driver at 50 Hz: full up-deflection on the THC
        client.send_input("thc", m.TranslationInput(v=(0.0, 0.0, 1.0)))
        client.send_input("rhc", m.RotationInput(w=(0.0, 0.0, 0.0)))
        time.sleep(0.02)
    moving = client.wait_for_state()
    assert moving.poses["rms_end_effector"][2] > start[2] + 0.2, "the end effector rose"
    # The driver dies mid-deflection: the arm holds and the caution says which stream went quiet.
    held = client.wait_until(lambda s: "input_stale/thc" in {a.id for a in s.cw}, timeout=5.0)
    client.wait_until(lambda s: max(abs(s.joints[j].qd) for j in s.joints if j.startswith("rms_")) < 2e-3,
                      timeout=15.0)
    with pytest.raises(Exception, match="devices"):
        client.send_input("joystick", m.TranslationInput(v=(0.0, 0.0, 0.0)))
    client.cmd("mode", arm="rms", mode="hold")
    assert held.mode["rms"] == "orbiter_unloaded"
