"""The graphical review (seed WH: "graphics generated review of task sequences"): a robot side built in the
station's process, seeded from telemetry (joints, ORU poses, grasps, latches), plays a procedure through the
real runner faster than real time, paced, cancellable, and refuses to review a copy that differs from the
robot side's listing."""

from __future__ import annotations

import dataclasses
import time

import msgspec
import numpy as np
import pytest

from procedures import Runner, load, load_library
from procedures.service import describe
from server.protocol import messages as m
from server.sim import SimLoop
from tests.test_procedures.harness import ProcedureRobot
from workstation_ui.model.procedures import ProcedureInfo, ReviewStatus
from workstation_ui.review import ProcedureReview, seed_loop

LIBRARY = load_library()


def listed(name: str) -> ProcedureInfo:
    return ProcedureInfo.from_listing(describe(LIBRARY[name]))


@pytest.fixture(scope="module")
def world():
    return SimLoop().world


@pytest.fixture
def robot(world):
    r = ProcedureRobot(world)
    yield r
    r.close()


@pytest.fixture
def review():
    rev = ProcedureReview(speed=8.0)
    yield rev
    rev.close()


def wait_end(rev: ProcedureReview, timeout: float = 30.0) -> ReviewStatus:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = rev.status()
        if status is not None and not status.busy:
            return status
        time.sleep(0.02)
    raise AssertionError(f"review still {rev.status()} after {timeout} s")


def test_a_review_plays_the_procedure_paced_and_auto_confirmed(robot: ProcedureRobot, review: ProcedureReview) -> None:
    review.start(1, "camera_survey", listed("camera_survey"), robot.state)
    assert review.status().state == "starting"
    status = wait_end(review)
    assert status.state == "done", status.message
    assert status.message.startswith("review complete: 5 steps, ") and status.confirms == 1
    assert len(status.durations) == 5 and sum(status.durations) == pytest.approx(status.sim_s, abs=0.1)
    assert status.sim_s / status.speed * 0.9 <= status.wall_s, "never faster than speed x real time"
    serial, q, objects = review.pose()
    assert serial > 5 and set(objects) == {"oru", "oru_spare"} and "rms_shoulder_yaw" in q
    print(f"camera_survey: {status.sim_s:.1f} s reviewed in {status.wall_s:.2f} s, thread busy "
          f"{review.wall_busy_s:.2f} s")


def test_seeding_puts_the_review_where_telemetry_says_the_robot_is(robot: ProcedureRobot) -> None:
    # Take the spare out of its slot with the left hand, leave the failed ORU floating half out of the receptacle.
    r = Runner(LIBRARY["oru_changeout"], robot.send, robot.sites, clock=lambda: robot.t)
    r.start(robot.state)

    def each() -> None:
        if r.status.state == "confirm":
            r.confirm()
        if r.status.step_title == "Lift the spare out":
            r.pause()
    robot.run(r, 60.0, each=each)
    assert r.status.state == "paused" and robot.state.grasped["fts_left"] == "oru_spare"
    loop = robot.node.loop
    d, mdl = loop.world.data, loop.world.model
    loop.grasping._unlatch("oru")
    d.qpos[mdl.jnt_qposadr[mdl.joint("oru_free").id] + 2] += 0.05
    robot.node.step(0.02)
    state = robot.state
    assert state.latched == {"oru": None, "oru_spare": None}

    fresh = SimLoop()
    assert seed_loop(fresh, state) == []
    snap = fresh.snapshot()
    q = dict(zip(snap.joint_names, snap.q, strict=True))
    assert max(abs(q[n] - j.q) for n, j in state.joints.items()) < 1e-9
    assert snap.grasped == {"fts_left": "oru_spare", "fts_right": None} and snap.latched == state.latched
    assert snap.modes == state.mode
    for _ in range(50):
        fresh.tick(0.02)
    for obj in ("oru", "oru_spare"):
        assert np.linalg.norm(np.array(fresh.snapshot().poses[obj][:3]) - state.poses[obj][:3]) < 0.002, \
            f"{obj} stays where telemetry put it (held, or floating unlatched)"


def test_the_oru_pose_matters_a_displaced_oru_fails_the_review_at_its_precondition(
        robot: ProcedureRobot, review: ProcedureReview) -> None:
    loop = robot.node.loop
    loop.grasping._unlatch("oru")
    d, mdl = loop.world.data, loop.world.model
    d.qpos[mdl.jnt_qposadr[mdl.joint("oru_free").id] + 2] += 0.05
    robot.node.step(0.02)
    review.start(1, "oru_changeout", listed("oru_changeout"), robot.state)
    status = wait_end(review)
    assert status.state == "failed"
    assert "precondition 'object_at oru receptacle_target' does not hold: oru is 5.0 cm" in status.message


def test_a_review_is_cancelled_or_replaced_within_a_batch(robot: ProcedureRobot, review: ProcedureReview) -> None:
    review.start(1, "oru_changeout", listed("oru_changeout"), robot.state)
    deadline = time.monotonic() + 20.0
    while review.status().state != "running" and time.monotonic() < deadline:
        time.sleep(0.02)
    review.cancel()
    t0 = time.monotonic()
    assert wait_end(review, 2.0).state == "cancelled"
    print(f"cancelled in {time.monotonic() - t0:.3f} s")
    review.start(2, "fts_stow", listed("fts_stow"), robot.state)
    review.start(3, "camera_survey", listed("camera_survey"), robot.state)  # replaces the one before it starts
    status = wait_end(review)
    assert (status.review_id, status.name, status.state) == (3, "camera_survey", "done")


def test_a_copy_that_differs_from_the_robot_sides_listing_is_not_reviewed(robot: ProcedureRobot,
                                                                           review: ProcedureReview) -> None:
    info = listed("fts_stow")
    other = dataclasses.replace(info, steps=info.steps[:-1])
    review.start(1, "fts_stow", other, robot.state)
    status = wait_end(review)
    assert status.state == "failed" and "differs from the robot side's (5 steps here, 4 on the robot side)" in \
        status.message
    review.start(2, "make_tea", dataclasses.replace(info, name="make_tea"), robot.state)
    assert "no copy of make_tea" in wait_end(review).message


def test_an_estopped_robot_is_reviewed_estopped(robot: ProcedureRobot, review: ProcedureReview) -> None:
    state = msgspec.structs.replace(robot.state, estop=True)
    assert isinstance(state, m.State)
    review.start(1, "camera_survey", listed("camera_survey"), state)
    status = wait_end(review)
    assert status.state == "failed" and "emergency stop is latched" in status.message


def test_a_review_of_a_procedure_edited_to_pass_through_structure_refuses_run_naming_the_pair(
        robot: ProcedureRobot, review: ProcedureReview, tmp_path) -> None:  # noqa: ANN001
    # Issue 16 item 5: the RMS fly-to of rms_to_worksite edited to put the FTS half a metre into the worksite. The
    # rules stop the arm short (its goal is blocked), and the review says which pair and which rule, so RUN is
    # refused; the unedited procedure reviews clean with its closest approach reported.
    source = LIBRARY["rms_to_worksite"].source
    assert source is not None
    text = source.read_text()
    edited = text.replace("position = [-8.7, 0.0, 0.15]", "position = [-8.0, 0.0, -0.5]")
    assert edited != text
    path = tmp_path / "rms_to_worksite.toml"
    path.write_text(edited)
    proc = load(path)
    rev = ProcedureReview(speed=20.0, library={proc.name: proc})
    try:
        rev.start(1, proc.name, ProcedureInfo.from_listing(describe(proc)), robot.state)
        status = wait_end(rev, timeout=60.0)
        assert status.state == "failed", status.message
        assert status.message.startswith("review refused"), status.message
        assert "worksite" in status.message and "payload_worksite" in status.message, status.message
        assert status.min_clearance_m is not None and status.min_clearance_m < 0.2
        review.start(2, "rms_to_worksite", listed("rms_to_worksite"), robot.state)  # the library's own
        clean = wait_end(review, timeout=60.0)
        assert clean.state == "done", clean.message
        assert "closest" in clean.message and clean.min_clearance_m is not None and clean.min_clearance_m > 0.1
    finally:
        rev.close()
