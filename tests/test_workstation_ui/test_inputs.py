"""InputHandoff: the refresh thread's input samples reach the input thread newest-first, grips exactly once,
and a stuck refresh thread stops the stream."""

from __future__ import annotations

import threading

from server.protocol import messages as m
from tests.test_workstation_ui.conftest import Clock
from workstation_ui.model.inputs import SNAPSHOT_MAX_AGE_S, InputHandoff

Q = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)


def test_the_newest_snapshot_is_streamed_again_until_the_next_one() -> None:
    handoff = InputHandoff(Clock(50.0))
    assert handoff.take() == ()  # nothing offered yet
    first = (("thc", m.TranslationInput((0.5, 0.0, 0.0), station="afd")),)
    handoff.offer(first)
    assert handoff.take() == first and handoff.take() == first  # 50 Hz streaming over a 30 Hz refresh
    second = (("thc", m.TranslationInput((0.0, 0.0, 0.0), station="afd")),)
    handoff.offer(second)
    assert handoff.take() == second


def test_a_grip_goes_out_with_exactly_one_sample_even_if_its_snapshot_is_missed() -> None:
    handoff = InputHandoff(Clock(50.0))
    handoff.offer([("minimaster/left", m.MinimasterInput(Q, grip="close", station="afd"))])
    # The refresh thread runs again before the input thread: the next snapshot has no grip of its own.
    handoff.offer([("minimaster/left", m.MinimasterInput(Q, station="afd"))])
    taken = [handoff.take()[0][1] for _ in range(3)]
    assert [s.grip for s in taken] == ["close", None, None]
    assert all(s.q == Q and s.station == "afd" for s in taken)


def test_a_grip_for_an_arm_that_left_teleop_is_dropped() -> None:
    handoff = InputHandoff(Clock(50.0))
    handoff.offer([("minimaster/left", m.MinimasterInput(Q, grip="open", station="afd"))])
    handoff.offer([])  # the arm left teleop before the input thread ran
    assert handoff.take() == ()
    handoff.offer([("minimaster/left", m.MinimasterInput(Q, station="afd"))])  # back in teleop
    assert handoff.take()[0][1].grip is None


def test_a_snapshot_older_than_the_limit_is_not_streamed() -> None:
    clock = Clock(50.0)
    handoff = InputHandoff(clock)
    handoff.offer([("rhc", m.RotationInput((0.0, 0.2, 0.0), station="afd"))])
    clock.t += SNAPSHOT_MAX_AGE_S - 0.01
    assert handoff.take()  # a refresh thread stalled by a slow redraw: keep streaming
    clock.t += 0.02
    assert handoff.take() == ()  # stuck: go quiet, so the robot side's stale-input hold stops the arm
    handoff.offer([("rhc", m.RotationInput((0.0, 0.0, 0.0), station="afd"))])
    assert handoff.take()


def test_offer_and_take_from_two_threads_never_tear_a_snapshot() -> None:
    handoff = InputHandoff()
    stop = threading.Event()
    torn: list[tuple] = []

    def taker() -> None:
        while not stop.is_set():
            snap = handoff.take()
            if snap and len({s.v[0] for _, s in snap if isinstance(s, m.TranslationInput)} |
                            {s.w[0] for _, s in snap if isinstance(s, m.RotationInput)}) != 1:
                torn.append(snap)

    thread = threading.Thread(target=taker)
    thread.start()
    for i in range(5000):
        x = float(i % 7) / 7
        handoff.offer([("thc", m.TranslationInput((x, 0.0, 0.0))), ("rhc", m.RotationInput((x, 0.0, 0.0)))])
    stop.set()
    thread.join()
    assert torn == []
