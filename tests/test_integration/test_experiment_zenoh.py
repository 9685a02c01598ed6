"""Issue 19 item 5, end to end and headless: a real workstation (robot side and station afd, real MuJoCo, real
Zenoh on loopback) with ``--experiment-dir``, and ``fts-client experiment run`` as a scripted subject in its own
process: it loads a short protocol (0 and 1 s loop delay, a practice run before the 0 s one, 5 s runs, the two
keys), runs and rates every run; the session's folder then holds every run rated, one kept per condition (the
least RMS), a CSV with rows per run, and ``fts-client experiment report DIR --png`` prints it and draws it. A
second session drives the THC itself, as a device driver does."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from experiments import files
from experiments.subjects import key_levels
from server.protocol import codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from server.protocol.client import Client
from tests.conftest import free_port
from tests.test_integration.procs import EMBEDDED, run_cli, running, wait_for

pytestmark = [pytest.mark.zenoh, pytest.mark.solo]  # counts a real-time run's samples (tests/conftest.py)

CLIENT = ("fts_workstation.client",)
KEYS_PROTOCOL = """
name = "e2e-keys"
seed = 11
practice = 0
input = "keys"
key_step = 0.5
duration_s = 5.0
countdown_s = 0.5
scored_from_s = 1.0

[target]
max_hz = 0.1
amplitude_m = [0.03, 0.06]
still_s = 0.5

[[trials]]
loop_delay_s = 0.0
practice = 1

[[trials]]
loop_delay_s = 1.0
"""
THC_PROTOCOL = KEYS_PROTOCOL.replace('"e2e-keys"', '"e2e-thc"').replace('input = "keys"', 'input = "thc"').split(
    "[[trials]]")[0] + "[[trials]]\nloop_delay_s = 0.0\n"


@pytest.fixture(scope="module")
def workstation(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Path]]:
    """The embedded default writing its sessions under a temporary folder; yields its endpoint and that folder
    once station afd publishes its panel (the experiment verb is refused to a station not on the bus)."""
    base = tmp_path_factory.mktemp("experiment")
    root, log = base / "sessions", base / "workstation.log"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with running([*EMBEDDED, "--port", str(free_port()), "--zenoh-listen", endpoint, "--experiment-dir", str(root)],
                 log), Client(connect=[endpoint], timeout=5.0) as client:
        try:
            client.wait_for_state(timeout=60.0)
        except Exception:
            raise AssertionError(f"workstation did not start:\n{log.read_text()}") from None
        panels: list[Sample] = []
        sub = client.bus.subscribe(client.keys.station("afd", "panel"), panels.append)
        try:
            wait_for(lambda: bool(panels), 30.0, "station afd's panel")
        finally:
            sub.close()
        yield endpoint, root


def subject(endpoint: str, protocol_file: Path, *extra: str) -> tuple[Path, str]:
    """``fts-client experiment run`` to its end; the session's folder and what it printed."""
    # --retries: on a loaded machine the station may abort a run for telemetry stale past 0.5 s; the subject then
    # presses START again, and the aborted attempt stays in the book, marked.
    out = run_cli([*CLIENT, "--connect", endpoint, "experiment", "run", "--file", str(protocol_file), "--retries",
                   "2", *extra], timeout=90.0)
    assert out.returncode == 0, f"exit {out.returncode}\n{out.stdout}\n{out.stderr}"
    found = re.search(r"^session folder: (.+)$", out.stdout, re.M)
    assert found, out.stdout
    return Path(found.group(1)), out.stdout


def test_a_scripted_subject_runs_a_short_session_end_to_end(workstation: tuple[str, Path], tmp_path: Path) -> None:
    endpoint, root = workstation
    protocol_file = tmp_path / "keys.toml"
    protocol_file.write_text(KEYS_PROTOCOL)
    folder, printed = subject(endpoint, protocol_file, "--subject-id", "e2e-keys", "--operator", "move-and-wait")
    assert folder.parent == root and folder.name.startswith("e2e-keys-")
    for n in (1, 2, 3):
        assert re.search(rf"^run {n}/3: T .* rated (satisfactory|marginal|unsatisfactory)", printed, re.M), printed
    assert "ratings" in printed  # the summary's header

    session = files.read_session(folder)
    assert (session.protocol, session.subject, session.station) == ("e2e-keys", "e2e-keys", "afd")
    done = [r for r in session.runs if not r.aborted]
    assert all(not r.kept and r.rating is None for r in session.runs if r.aborted)
    assert [r.run for r in done] == [1, 2, 3]
    assert all(r.rating is not None and r.metrics is not None for r in done)
    assert all(r.comment.startswith("scripted move-and-wait operator") for r in done)
    by_condition: dict[float, list[m.ExperimentRun]] = {}
    for r in done:
        by_condition.setdefault(r.condition.loop_delay_s, []).append(r)
    assert sorted(by_condition) == [0.0, 1.0]
    assert len(by_condition[0.0]) == 2 and len(by_condition[1.0]) == 1  # the 0 s condition's practice run
    for runs in by_condition.values():
        kept = [r for r in runs if r.kept]
        assert len(kept) == 1
        assert kept[0].metrics is not None
        assert kept[0].metrics.rms_error_m == min(r.metrics.rms_error_m for r in runs if r.metrics is not None)

    levels = set(key_levels(0.5))
    traces = files.read_traces(folder, session)
    assert sorted(traces) == [1, 2, 3]
    for r in done:
        assert r.csv is not None and (folder / r.csv).is_file()
        trace = traces[r.run]
        assert len(trace) > 60, (r.run, len(trace))  # 5 s at the station's refresh
        assert set(trace.command) <= levels and any(c != 0.0 for c in trace.command)  # the keys drove it
        assert max(abs(x) for x in trace.tool) > 0.005  # and the tool moved

    report = run_cli([*CLIENT, "experiment", "report", str(folder), "--png"], timeout=60.0)
    assert report.returncode == 0, report.stderr
    assert str(folder) in report.stdout
    pngs = [Path(line.removeprefix("wrote ")) for line in report.stdout.splitlines() if line.startswith("wrote ")]
    assert folder / "summary.png" in pngs and len(pngs) >= 2
    assert all(p.is_file() and p.read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_a_scripted_subject_drives_the_thc_as_a_device_driver(workstation: tuple[str, Path], tmp_path: Path) -> None:
    endpoint, _ = workstation
    protocol_file = tmp_path / "thc.toml"
    protocol_file.write_text(THC_PROTOCOL)
    heard: list[m.State] = []
    with Client(connect=[endpoint], timeout=5.0) as client:
        client.on_state(heard.append)
        folder, printed = subject(endpoint, protocol_file, "--subject-id", "e2e-thc", "--operator", "fixed-gain")
    assert "run 1/1" in printed
    session = files.read_session(folder)
    (run,) = [r for r in session.runs if not r.aborted]
    assert run.rating is not None and run.kept and run.comment.startswith("scripted fixed-gain operator")
    trace = files.read_traces(folder, session)[1]
    assert any(abs(c) > 0.05 for c in trace.command)  # the station read the script's THC as the command
    assert max(abs(x) for x in trace.tool) > 0.005
    # The robot side gave the THC to the script's source, on station afd's key.
    assert any(s.inputs.get("thc") is not None and s.inputs["thc"].source == "afd/script" for s in heard)


def test_a_station_that_is_not_there_and_an_aborted_run_exit_1_naming_why(workstation: tuple[str, Path],
                                                                          tmp_path: Path) -> None:
    endpoint, _ = workstation
    out = run_cli([*CLIENT, "--connect", endpoint, "experiment", "run", "--protocol", "quick", "--target-station",
                   "nosuch"], timeout=30.0)
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr.startswith("fts-client experiment run: station nosuch refused experiment load: "), out.stderr

    protocol_file = tmp_path / "long.toml"
    protocol_file.write_text(THC_PROTOCOL.replace("duration_s = 5.0", "duration_s = 60.0"))
    statuses: list[m.ExperimentStatus] = []
    with Client(connect=[endpoint], timeout=5.0) as client:
        sub = client.bus.subscribe(client.keys.experiment_status("afd"),
                                   lambda s: statuses.append(codec.decode(m.ExperimentStatus, s.payload)))
        log = tmp_path / "subject.log"
        try:
            with running([*CLIENT, "--connect", endpoint, "experiment", "run", "--file", str(protocol_file)],
                         log) as proc:
                wait_for(lambda: any(s.phase == "running" and s.protocol == "e2e-thc" for s in statuses), 30.0,
                         "the run to start")
                client.cmd("estop")
                proc.wait(timeout=30.0)
                assert proc.returncode == 1, log.read_text()
        finally:
            sub.close()
            client.cmd("reset")
    assert "fts-client experiment run: run 1 was aborted: aborted: E-STOP" in log.read_text()
