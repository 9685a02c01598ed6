"""The PROC page as pure model logic (issue 7): procedure switches from fts/info and the robot side's listing,
REVIEW / RUN / PAUSE / RESUME / CONFIRM / ABORT states derived from the run and the review, the commands they
send, RUN enabled only after a successful review that still stands (seed WH: "graphics generated review of
task sequences"), and the step list the primary display shows."""

from __future__ import annotations

import copy
import math
import tomllib
from concurrent.futures import Future
from typing import Any

import msgspec
import pytest

from procedures import load_library
from procedures.service import describe
from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.panel_config import DEFAULT_PATH, parse_panel_config
from workstation_ui.model.panel_types import COLS, ROWS, PanelConfigError
from workstation_ui.model.procedures import ProcedureInfo, ReviewStatus, procedure_label
from workstation_ui.model.station import StationModel
from workstation_ui.views.procedure import procedure_html

LIBRARY = load_library()
LISTING = [describe(p) for p in LIBRARY.values()]
NAMES = tuple(LIBRARY)  # camera_survey, fts_stow, fts_unstow, oru_changeout, rms_to_worksite
MAIN_PROC = (2, 1)
REVIEW, RUN, PAUSE, RESUME, CONFIRM, ABORT = (2, 0), (2, 1), (2, 2), (2, 3), (2, 4), (3, 0)


class Sink:
    """Answers every command at once; the listing comes from the shipped library."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def send(self, verb: str, body: dict[str, Any], timeout: float | None = None) -> Future[m.Reply]:
        self.sent.append((verb, dict(body)))
        future: Future[m.Reply] = Future()
        data = {"procedures": LISTING} if verb == "procedure" and body.get("action") == "list" else {}
        future.set_result(m.Reply(ok=True, data=data))
        return future


class FakeReviewer:
    def __init__(self) -> None:
        self.started: list[tuple[int, str, ProcedureInfo, m.State]] = []
        self.cancels = 0

    def start(self, review_id: int, name: str, listed: ProcedureInfo, state: m.State) -> None:
        self.started.append((review_id, name, listed, state))

    def cancel(self) -> None:
        self.cancels += 1


INFO = m.Info(version="t", contract=1, joints=(), cameras=(), lights=(), modes={}, verbs=(), procedures=NAMES)


def telemetry(model: StationModel, procedure: m.ProcedureStatus | None = None, q: float = 0.0) -> m.State:
    seq = model.state.seq + 1 if model.state else 1
    state = m.State(seq=seq, sim_time=float(seq), wall_time=1000.0 + seq,
                    joints={"rms_elbow_pitch": m.JointSample(q, 0.0), "fts_left_elbow_pitch": m.JointSample(0.2, 0.0)},
                    mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=False,
                    poses={"oru": (-10.0, 0.3, -0.579, 1.0, 0.0, 0.0, 0.0)}, grasped={"fts_left": None},
                    latched={"oru": "receptacle_target"}, procedure=procedure)
    model.apply_state(state)
    return state


def run(name: str, state: str, step: int = 1) -> m.ProcedureStatus:
    steps = len(LIBRARY[name].steps)
    return m.ProcedureStatus(name=name, title=LIBRARY[name].title, state=state, step=step, steps=steps,
                             message="Inspect the worksite" if state == "confirm" else "", progress=step / steps)


@pytest.fixture
def station():
    sink, reviewer, clock = Sink(), FakeReviewer(), Clock()
    model = StationModel("afd", sink, clock=clock, reviewer=reviewer)
    telemetry(model)
    model.apply_info(INFO)
    model.poll()  # the listing's reply
    return model, sink, reviewer, clock


def faces(model: StationModel) -> tuple[tuple[m.Switch, ...], ...]:
    return model.panel_state().switches


def state_at(model: StationModel, pos: tuple[int, int]) -> str:
    return faces(model)[pos[0]][pos[1]].state


def slot_of(name: str) -> tuple[int, int]:
    i = NAMES.index(name)
    return divmod(i, COLS)


def done_review(model: StationModel, reviewer: FakeReviewer, name: str = "camera_survey") -> ReviewStatus:
    review_id = reviewer.started[-1][0]
    steps = len(LIBRARY[name].steps)
    status = ReviewStatus(review_id, name, "done", step=steps, steps=steps, sim_s=4.4, wall_s=0.8, speed=6.0,
                          durations=(0.05,) * (steps - 1) + (1.0,), confirms=1,
                          message=f"review complete: {steps} steps, 4.4 s")
    model.procedures.apply_review(status)
    return status


def test_main_reaches_the_proc_page_which_keeps_the_4_by_5_matrix(station) -> None:
    model, _, _, _ = station
    assert faces(model)[MAIN_PROC[0]][MAIN_PROC[1]].legend == ("PROC", "--")
    assert model.press(*MAIN_PROC) is None and model.page == "PROC"
    page = model.config.pages["PROC"]
    assert all(0 <= r < ROWS and 0 <= c < COLS for r, c in page.switches)
    assert page.switches[(3, 4)].legend == ("MAIN",), "MAIN at the bottom right, as on every page"
    assert [page.switches[p].action.args[0] for p in (REVIEW, RUN, PAUSE, RESUME, CONFIRM, ABORT)] == \
        ["review", "run", "pause", "resume", "confirm", "abort"]


def test_one_switch_per_procedure_from_info_with_the_listing_asked_once(station) -> None:
    model, sink, _, _ = station
    asked = [(v, b) for v, b in sink.sent if v == "procedure"]
    # No backup discretes: the procedure service reads its commands strictly.
    assert asked == [("procedure", {"action": "list", "station": "afd"})]
    assert set(model.procedures.listing) == set(NAMES)
    assert model.procedures.listing["oru_changeout"].steps[1].confirm, "confirmation points come with the listing"
    model.page = "PROC"
    legends = [faces(model)[r][c].legend for r in range(2) for c in range(COLS)]
    assert legends[:5] == [("CAMERA", "SURVEY"), ("FTS", "STOW"), ("FTS", "UNSTOW"), ("ORU", "CHG OUT"),
                           ("RMS TO", "WRKSITE")]
    assert legends[5] == ("PROC 6",) and state_at(model, (1, 0)) == "disabled", "an empty slot"
    assert all(state_at(model, slot_of(n)) == "unlit" for n in NAMES)
    telemetry(model)
    assert [v for v, _ in sink.sent].count("procedure") == 1, "not asked again once it came"


def test_review_then_run_and_run_is_enabled_only_after_a_successful_review(station) -> None:
    model, sink, reviewer, _ = station
    model.page = "PROC"
    assert state_at(model, REVIEW) == "disabled" and state_at(model, RUN) == "disabled", "nothing selected"
    assert model.press(*slot_of("camera_survey")) is None
    assert state_at(model, slot_of("camera_survey")) == "latched"
    assert state_at(model, REVIEW) == "unlit" and state_at(model, RUN) == "disabled"
    assert "disabled" in (model.press(*RUN) or "")
    assert model.procedures.controls().run_blocked().startswith("REVIEW it first")
    assert model.press(*REVIEW) is None
    review_id, name, listed, seeded = reviewer.started[-1]
    assert name == "camera_survey" and listed == model.procedures.listing[name] and seeded is model.state
    assert state_at(model, REVIEW) == "latched" and state_at(model, ABORT) == "unlit"
    assert state_at(model, RUN) == "disabled", "not while the review plays"
    assert faces(model)[0][0].state == "latched"
    model.page = "MAIN"
    assert faces(model)[MAIN_PROC[0]][MAIN_PROC[1]].legend == ("PROC", "REVIEW")
    model.page = "PROC"
    model.procedures.apply_review(ReviewStatus(review_id, name, "failed", step=2, steps=5,
                                               message="review failed at step 3"))
    assert state_at(model, REVIEW) == "unlit" and state_at(model, RUN) == "disabled", "a failed review runs nothing"
    model.press(*REVIEW)
    done_review(model, reviewer)
    assert state_at(model, REVIEW) == "lit" and state_at(model, RUN) == "unlit"
    assert model.log[-1].text == "REVIEW camera_survey: review complete: 5 steps, 4.4 s"
    before = len(sink.sent)
    assert model.press(*RUN) is None
    assert sink.sent[before:] == [("procedure", {"action": "start", "name": "camera_survey", "station": "afd"})]


def test_run_pause_resume_confirm_and_abort_follow_the_runs_state(station) -> None:
    model, sink, reviewer, clock = station
    model.page = "PROC"
    model.press(*slot_of("camera_survey"))
    model.press(*REVIEW)
    done_review(model, reviewer)
    model.press(*RUN)
    telemetry(model, run("camera_survey", "running"))
    assert model.procedures.review is None, "a review is good for one run: the run consumed it"
    assert state_at(model, RUN) == "latched" and state_at(model, PAUSE) == "unlit"
    assert state_at(model, RESUME) == "disabled" and state_at(model, CONFIRM) == "disabled"
    assert state_at(model, ABORT) == "unlit" and state_at(model, REVIEW) == "disabled"
    n = len(sink.sent)
    assert model.press(*RUN) is None and len(sink.sent) == n and "already running" in model.log[-1].text
    telemetry(model, run("camera_survey", "confirm", 4))
    assert state_at(model, CONFIRM) == "lit"
    model.page = "MAIN"
    assert faces(model)[MAIN_PROC[0]][MAIN_PROC[1]].legend == ("PROC", "CONFIRM")
    model.page = "PROC"
    model.press(*CONFIRM)
    assert sink.sent[-1] == ("procedure", {"action": "confirm", "name": "camera_survey", "station": "afd"})
    telemetry(model, run("camera_survey", "running", 4))
    model.press(*PAUSE)
    assert sink.sent[-1] == ("procedure", {"action": "pause", "name": "camera_survey", "station": "afd"})
    telemetry(model, run("camera_survey", "paused", 4))
    assert state_at(model, PAUSE) == "latched" and state_at(model, RESUME) == "lit"
    n = len(sink.sent)
    model.press(*PAUSE)
    assert len(sink.sent) == n, "pausing a paused run sends nothing"
    model.press(*RESUME)
    assert sink.sent[-1][1]["action"] == "resume"
    telemetry(model, run("camera_survey", "running", 4))
    model.press(*ABORT)
    assert sink.sent[-1] == ("procedure", {"action": "abort", "name": "camera_survey", "station": "afd"})
    telemetry(model, run("camera_survey", "aborted", 4))
    assert state_at(model, RUN) == "disabled" and state_at(model, ABORT) == "disabled"
    assert state_at(model, REVIEW) == "unlit", "review again from where the robot is now"


def test_a_review_no_longer_stands_once_the_robot_has_moved(station) -> None:
    model, _, reviewer, _ = station
    model.page = "PROC"
    model.press(*slot_of("rms_to_worksite"))
    model.press(*REVIEW)
    done_review(model, reviewer, "rms_to_worksite")
    telemetry(model, q=math.radians(0.1))  # servo jitter: still the world that was reviewed
    assert state_at(model, RUN) == "unlit"
    telemetry(model, q=math.radians(1.0))
    assert state_at(model, RUN) == "disabled"
    assert "rms_elbow_pitch moved 1.0 deg" in model.procedures.controls().run_blocked()
    assert "REVIEW again" in model.procedures.display().run_note


def test_selecting_another_procedure_or_abort_cancels_the_review(station) -> None:
    model, sink, reviewer, _ = station
    model.page = "PROC"
    model.press(*slot_of("oru_changeout"))
    model.press(*REVIEW)
    first = reviewer.started[-1][0]
    model.press(*slot_of("fts_stow"))
    assert reviewer.cancels == 1 and model.procedures.review is None
    model.procedures.apply_review(ReviewStatus(first, "oru_changeout", "running", step=3, steps=36))
    assert model.procedures.review is None, "the old review's status is ignored"
    model.press(*REVIEW)
    n = len(sink.sent)
    assert model.press(*ABORT) is None
    assert reviewer.cancels == 2 and model.procedures.review.state == "cancelled"
    assert len(sink.sent) == n, "nothing to abort"
    model.procedures.apply_review(ReviewStatus(reviewer.started[-1][0], "fts_stow", "running", step=1, steps=5))
    assert model.procedures.review.state == "cancelled", "a status from before the cancel took effect"
    assert state_at(model, ABORT) == "disabled"


def test_another_stations_run_lights_its_switch_and_blocks_review_and_run(station) -> None:
    model, _, reviewer, _ = station
    model.page = "PROC"
    model.press(*slot_of("fts_stow"))
    telemetry(model, run("oru_changeout", "running", 3))
    assert state_at(model, slot_of("oru_changeout")) == "lit" and state_at(model, slot_of("fts_stow")) == "latched"
    assert state_at(model, REVIEW) == "disabled" and state_at(model, RUN) == "disabled"
    assert "oru_changeout is running" in model.procedures.controls().run_blocked()
    display = model.procedures.display()
    assert display.name == "oru_changeout" and display.source == "run", "the run holding the robot is shown"


def test_the_step_list_marks_the_current_step_confirmation_points_and_progress(station) -> None:
    model, _, reviewer, clock = station
    model.page = "PROC"
    assert model.procedures.display() is None, "nothing selected or running: nothing shown"
    model.press(*slot_of("camera_survey"))
    d = model.procedures.display()
    assert d.source == "selected" and d.title == "Worksite camera survey" and "RUN disabled: REVIEW" in d.run_note
    assert [r.status for r in d.steps] == ["pending"] * 5 and d.steps[4].confirm
    assert [e for e, _ in d.emoves] == ["Light the worksite", "Point the cameras"]
    model.press(*REVIEW)
    model.procedures.apply_review(ReviewStatus(reviewer.started[-1][0], "camera_survey", "running", step=2, steps=5,
                                               speed=6.0, step_elapsed_s=0.7))
    d = model.procedures.display()
    assert d.headline == "REVIEW 6x · running" and [r.status for r in d.steps] == \
        ["done", "done", "current", "pending", "pending"]
    assert d.progress == pytest.approx(0.4) and d.step_label == "0.7 s (review time)"
    done_review(model, reviewer)
    model.press(*RUN)
    telemetry(model, run("camera_survey", "running", 3))
    clock.t += 0.66
    d = model.procedures.display()
    assert d.source == "run" and d.steps[3].status == "current" and d.steps[3].expected_s == pytest.approx(0.05)
    assert d.step_progress == 1.0 and "as reviewed" in d.step_label
    telemetry(model, run("camera_survey", "confirm", 4))
    d = model.procedures.display()
    assert d.steps[4].status == "waiting" and d.message == "Inspect the worksite" and d.step_label == \
        "waiting for CONFIRM"
    page = procedure_html(d)
    assert 'data-index="4" data-status="waiting"' in page and "◆ CONFIRM" in page
    assert "Inspect the worksite" in page and 'data-progress="0.800"' in page
    telemetry(model, msgspec.structs.replace(run("camera_survey", "failed", 4), message="Operator inspection: refused"))
    d = model.procedures.display()
    assert d.failed and d.steps[4].status == "failed" and "refused" in procedure_html(d)


def test_a_long_procedure_folds_the_e_moves_away_from_the_current_one(station) -> None:
    model, _, _, _ = station
    telemetry(model, run("oru_changeout", "running", 12))
    page = procedure_html(model.procedures.display())
    assert page.count('data-folded="1"') == 4 and 'data-index="12" data-status="current"' in page
    assert "✓ E-move 1: RMS to the worksite" in page


def test_procedure_labels_fit_a_face() -> None:
    assert procedure_label("rms_to_worksite") == ("RMS TO", "WORKSIT")
    assert procedure_label("fts_stow") == ("FTS", "STOW")
    assert procedure_label("a_b_c_d_e_f_g_h_i") == ("A B C D", "E F G H", "I")
    assert procedure_label("x", {"x": ("X",)}) == ("X",)


@pytest.mark.parametrize(("mutate", "fragment"), [
    (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "proc_select:20"}),
     "slot 0..19"),
    (lambda d: d["pages"][0]["switches"].append({"row": 3, "col": 4, "legend": ["X"], "action": "proc:launch"}),
     "unknown procedure action 'launch'"),
    (lambda d: d["procedure_labels"].update(oru_changeout=["ORU", "CHANGEOUT"]), "at most 7 characters"),
])
def test_a_bad_proc_definition_is_refused_with_a_reason(mutate, fragment: str) -> None:  # noqa: ANN001
    with open(DEFAULT_PATH, "rb") as f:
        data = copy.deepcopy(tomllib.load(f))
    mutate(data)
    with pytest.raises(PanelConfigError, match=fragment):
        parse_panel_config(data)


def test_without_a_reviewer_nothing_can_be_run() -> None:
    model = StationModel("afd", Sink(), reviewer=None)
    telemetry(model)
    model.apply_info(INFO)
    model.poll()
    model.page = "PROC"
    model.press(*slot_of("camera_survey"))
    assert state_at(model, REVIEW) == "disabled" and state_at(model, RUN) == "disabled"


def test_the_step_list_is_the_nasrem_tree_with_collapsible_e_moves(station) -> None:
    """Issue 20: service bay > task > E-move > primitive, the current step and done/failed marks, as data."""
    model, _, _, _ = station
    assert LISTING[NAMES.index("oru_changeout")]["bay"] == "Orbiter payload bay · FTS worksite"
    telemetry(model, run("oru_changeout", "running", 12))
    tree = model.procedures.display().tree()
    assert (tree.bay, tree.task, tree.status) == ("Orbiter payload bay · FTS worksite", "ORU changeout", "running")
    assert [e.name for e in tree.emoves][:2] == ["RMS to the worksite", "Take the spare from the stow slot"]
    assert sum(len(e.steps) for e in tree.emoves) == len(LIBRARY["oru_changeout"].steps)
    current = next(e for e in tree.emoves if e.status == "current")
    assert current.expanded and any(r.status == "current" and r.index == 12 for r in current.steps)
    assert [e.status for e in tree.emoves[:current.index]] == ["done"] * current.index
    assert [e.expanded for e in tree.emoves] == [e.index in (current.index, current.index + 1) for e in tree.emoves]
    page = procedure_html(model.procedures.display())
    assert page.count('<details class="fts-proc-emove"') == len(tree.emoves)
    assert f'data-index="{current.index}" data-status="current" data-folded="0" open' in page
    assert "Service bay: Orbiter payload bay · FTS worksite" in page and "Task: ORU changeout · running" in page
    model.page = "PROC"
    model.press(*slot_of("oru_changeout"))  # a finished run shows while its procedure is selected
    telemetry(model, msgspec.structs.replace(run("oru_changeout", "failed", 30), message="seat: no contact"))
    tree = model.procedures.display().tree()
    bad = next(e for e in tree.emoves if e.status == "failed")
    assert bad.expanded and [r.status for r in bad.steps if r.index == 30] == ["failed"]
    assert "✗ E-move" in procedure_html(model.procedures.display())
    # A procedure file without a bay: the default level.
    bare = {k: v for k, v in LISTING[0].items() if k != "bay"}
    assert ProcedureInfo.from_listing(bare).bay == "Orbiter payload bay"


def test_when_a_run_ends_its_status_stays_and_reads_as_an_outcome_not_an_error(station) -> None:
    """Issue 20: the status line vanished, the note said "RUN disabled: REVIEW it first", and "REVIEW 6x ·
    failed" was green and clipped."""
    from workstation_ui.views.panel import procedure_status

    model, _, reviewer, _ = station
    model.page = "PROC"
    model.press(*slot_of("camera_survey"))
    model.press(*REVIEW)
    model.procedures.apply_review(ReviewStatus(reviewer.started[-1][0], "camera_survey", "failed", step=2, steps=5,
                                               speed=6.0, message="clearance: stop distance broken"))
    d = model.procedures.display()
    assert d.headline == "REVIEW 6x · failed" and d.tone == "bad" and d.note_tone == "idle"
    assert d.run_note == "review failed: REVIEW again before RUN"
    page = procedure_html(d)
    assert 'data-tone="bad" style="color:#ff6b6b' in page and "#8cff78;font-weight:bold" not in page
    assert "white-space:nowrap" not in page, "the headline wraps instead of being clipped"
    model.press(*REVIEW)
    done_review(model, reviewer)
    assert model.procedures.display().tone == "ok" and model.procedures.display().note_tone == "ok"
    model.press(*RUN)
    telemetry(model, run("camera_survey", "running", 3))
    assert procedure_status(model).startswith("**Procedure:** Worksite camera survey · running · step 4 of 5")
    telemetry(model, run("camera_survey", "done", 5))
    d = model.procedures.display()
    assert d.tone == "ok" and d.run_note == "run done; REVIEW it again before the next run" and d.note_tone == "idle"
    assert procedure_status(model) == "**Procedure:** Worksite camera survey · **done** · 5 of 5 steps"
    telemetry(model, msgspec.structs.replace(run("camera_survey", "aborted", 2), message="aborted by afd"))
    assert model.procedures.display().tone == "bad"
    assert procedure_status(model) == \
        "**Procedure:** Worksite camera survey · **ABORTED** at step 3 of 5 · aborted by afd"
