"""A whole ORU changeout recorded (issue 18 item 5) on a local robot side: the real sim, node and procedure
runner on a memory bus, stepped faster than real time (the same run over Zenoh against the robot side's process
takes 200 s of real time; tests/test_integration/test_recording_zenoh.py records a shorter procedure there).
Every message a plain subscriber counted is in the file, channel for channel; every channel validates against
its contract or Foxglove schema; the Foxglove messages and the run metrics derived from the run are there."""

from __future__ import annotations

import time
from pathlib import Path

from procedures import load_library
from procedures.runner import Runner
from recording.model import CW_TOPIC, JOINTS_TOPIC, METRICS_METADATA, SCENE_TOPIC, TF_TOPIC
from recording.reader import open_recording
from recording.recorder import Recorder, RecordSettings
from server.protocol import codec
from server.protocol import messages as m
from server.protocol.bus import Sample
from tests.test_procedures.harness import ProcedureRobot
from tests.test_recording.checks import validate_channels


def service_like(robot: ProcedureRobot, runner: Runner):  # noqa: ANN201 - the harness's per-tick hook
    """What the procedure service adds around its runner (procedures/service.py ``_step``): the status on
    ``<prefix>/procedure/status`` when it changes and once a second, and here an operator who confirms."""
    last: list = [None, -1.0]

    def each() -> None:
        if runner.status.state == "confirm":
            runner.confirm()
        status = runner.status.as_dict()
        if status != last[0] or robot.t - last[1] > 1.0:
            robot.bus.put(robot.keys.procedure_status, codec.dumps(status))
            last[:] = [status, robot.t]
    return each


def test_an_oru_changeout_is_recorded_whole_and_every_channel_validates(tmp_path: Path) -> None:
    robot = ProcedureRobot()
    keys = robot.keys
    heard: dict[str, int] = {}

    def tap(sample: Sample) -> None:
        heard[sample.key] = heard.get(sample.key, 0) + 1

    path = tmp_path / "changeout.mcap"
    # The recorder's clock is the sim's: the file's times are the run's, however fast the test steps it.
    rec = Recorder(robot.bus, keys, record=RecordSettings(path=path, max_bytes=None, max_seconds=None),
                   clock_ns=lambda: int(robot.t * 1e9) + 1_700_000_000 * 10**9).start()
    sub = robot.bus.subscribe(f"{keys.prefix}/**", tap)
    try:
        runner = Runner(load_library()["oru_changeout"], robot.send, robot.sites, clock=lambda: robot.t)
        runner.start(robot.state)
        sim_s = robot.run(runner, 300.0, each=service_like(robot, runner))
        assert runner.status.state == "done", runner.status.message
        time.sleep(0.3)  # the recorder's own status put, once a second of wall time, is not what is counted here
    finally:
        sub.close()
        status = rec.stop()
        robot.close()
    assert status.error is None and status.dropped == 0 and status.files == [path]

    recording = open_recording(path)
    assert not recording.truncated
    counts = recording.counts()
    # Exactly what was put, key for key (the recorder's own status aside: it put one more at its stop).
    status_key = keys.recorder_status(rec.recorder_id)
    assert {k: n for k, n in counts.items() if k in heard and k != status_key} == {
        k: n for k, n in heard.items() if k != status_key}
    assert heard[keys.state] > 0.9 * sim_s / 0.02  # one state per 20 ms step of the harness
    commands = {k: n for k, n in counts.items() if keys.command_of(k) is not None}
    assert sum(commands.values()) == len([e for e in recording.topic(keys.command_log)]) > 30
    log = [codec.decode(m.CommandLogEntry, p.payload) for p in recording.topic(keys.command_log)]
    assert {"grasp", "release", "move_tool", "mode"} <= {e.verb for e in log if e.ok}
    last = codec.decode(m.State, recording.topic(keys.state)[-1].payload)
    assert last.latched == {"oru": "stow_target", "oru_spare": "receptacle_target"}

    decoded = validate_channels(path, keys)
    assert decoded[TF_TOPIC] == decoded[JOINTS_TOPIC] == heard[keys.state]
    assert decoded[SCENE_TOPIC] >= 1 and CW_TOPIC in decoded
    # The run metrics: written when the procedure ended and at the close, and as the file's metadata.
    reports = [codec.decode(m.RunMetrics, p.payload) for p in recording.topic(keys.metrics)]
    assert len(reports) == 2
    changeout = reports[-1].procedures[-1]
    assert changeout.name == "oru_changeout" and changeout.outcome == "completed"
    assert len(changeout.steps) == runner.status.steps and abs(sum(s.seconds for s in changeout.steps)
                                                               - changeout.seconds) < 0.05
    assert recording.metadata[METRICS_METADATA]["procedure_outcome/1:oru_changeout"] == "completed"
