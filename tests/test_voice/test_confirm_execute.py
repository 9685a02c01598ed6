"""The confirmation rules on a manual clock, and the executor against a port that records what it is sent."""

from __future__ import annotations

from collections.abc import Mapping
from concurrent.futures import Future
from typing import Any

import msgspec
import pytest

from server.protocol import messages as m
from tests.test_voice.helpers import context, info, language, state
from voice.confirm import Confirmation
from voice.executor import CONTACT_TIMEOUT_S, Execution, in_contact
from voice.language import Language, Plan


@pytest.fixture(scope="module")
def lang() -> Language:
    return language()


def plan(lang: Language, text: str, **changes: Any) -> Plan:
    return lang.compile(text, context(**changes))


def test_motion_waits_for_execute_and_times_out(lang: Language) -> None:
    c = Confirmation(timeout_s=10.0)
    d = c.hear(plan(lang, "flex right elbow 10 degrees"), now=0.0)
    assert d.outcome == "echo" and d.reply == "ready to flex right elbow 10 degrees; say execute"
    assert c.left_s(4.0) == 6.0
    d = c.hear(plan(lang, "execute"), now=4.0)
    assert d.outcome == "run" and d.plan is not None and d.plan.commands[0].verb == "joint_target"
    assert c.pending is None
    c.hear(plan(lang, "close hand"), now=20.0)
    assert c.tick(29.9) is None
    cancelled = c.tick(30.0)
    assert cancelled is not None and cancelled.outcome == "cancelled" and "no execute within 10 s" in cancelled.reply
    late = c.hear(plan(lang, "execute"), now=31.0)
    assert late.outcome == "refused" and "nothing waits" in late.reply


def test_state_only_acts_at_once_and_leaves_the_motion_waiting(lang: Language) -> None:
    c = Confirmation()
    c.hear(plan(lang, "close hand"), now=0.0)
    for text in ("camera one head", "lights worksite bright", "freeze left", "pan left"):
        d = c.hear(plan(lang, text), now=1.0)
        assert d.outcome == "run", text
    assert c.pending is not None
    assert c.hear(plan(lang, "freeze left"), now=1.0).reply == "freeze acknowledged"
    d = c.hear(plan(lang, "open hand"), now=2.0)  # a newer motion replaces the one waiting
    assert d.outcome == "echo" and c.pending is d.plan


@pytest.mark.parametrize("stop", ["stop", "all stop", "emergency stop"])
def test_stop_acts_at_once_in_every_state_and_drops_the_waiting_motion(lang: Language, stop: str) -> None:
    c = Confirmation()
    assert c.hear(plan(lang, stop), now=0.0).outcome == "run"
    c.hear(plan(lang, "close hand"), now=0.0)
    d = c.hear(plan(lang, stop, estop=True), now=1.0)
    assert d.outcome == "run" and d.reply == "all stop" and c.pending is None
    assert c.hear(plan(lang, "execute"), now=1.5).outcome == "refused"


def test_cancel(lang: Language) -> None:
    c = Confirmation()
    assert c.hear(plan(lang, "cancel"), now=0.0).outcome == "refused"
    c.hear(plan(lang, "close hand"), now=0.0)
    assert c.hear(plan(lang, "cancel"), now=1.0).outcome == "cancelled"
    assert c.pending is None


class Port:
    """Records commands; answers each as ``answer`` says; telemetry is whatever the test sets."""

    def __init__(self) -> None:
        self.state: m.State = state()
        self.sent: list[tuple[str, dict[str, Any]]] = []
        self.locals: list[tuple[str, dict[str, Any]]] = []
        self.futures: list[Future[m.Reply]] = []
        self.refuse: dict[str, str] = {}
        self.answer_at_once = True

    def send(self, verb: str, payload: dict[str, Any]) -> Future[m.Reply]:
        self.sent.append((verb, payload))
        f: Future[m.Reply] = Future()
        self.futures.append(f)
        if self.answer_at_once:
            self.answer(f, verb)
        return f

    def answer(self, f: Future[m.Reply], verb: str) -> None:
        why = self.refuse.get(verb)
        f.set_result(m.Reply(ok=False, error=why) if why else m.Reply(ok=True))

    def local(self, verb: str, payload: Mapping[str, Any]) -> str | None:
        self.locals.append((verb, dict(payload)))
        return None

    def telemetry(self) -> tuple[m.State | None, m.Info | None]:
        return self.state, info()

    def move(self, joint: str, q: float) -> None:
        joints = {**self.state.joints, joint: m.JointSample(q, 0.0)}
        self.state = msgspec.structs.replace(self.state, joints=joints)


def test_then_waits_for_the_motion_and_resolves_the_next_step_from_where_the_arm_is(lang: Language) -> None:
    port = Port()
    run = Execution(plan(lang, "flex right elbow 10 degrees then flex right elbow 10 degrees"), port, now=0.0)
    assert len(port.sent) == 1
    first = port.sent[0][1]["q"]
    run.step(0.1)
    assert len(port.sent) == 1 and not run.finished  # the elbow is not there yet
    port.move("fts_right_elbow_pitch", first)
    run.step(0.2)
    assert len(port.sent) == 2 and port.sent[1][1]["q"] == pytest.approx(first + 10 * 3.14159265 / 180, abs=1e-5)
    run.step(0.3)
    assert run.finished and run.ok
    assert [s.spoken for s in run.replies] == ["moving", "moving", "complete"]


def test_while_sends_together_and_a_refusal_stops_the_rest(lang: Language) -> None:
    port = Port()
    port.refuse["joint_target"] = "station ssf does not hold command authority; afd does"
    run = Execution(plan(lang, "extend both arms while opening both hands then camera one head"), port, now=0.0)
    assert len(port.sent) == 4  # both branches of the first group at once
    run.step(0.1)
    assert run.finished and not run.ok and port.locals == []
    assert run.replies[-1].spoken == "command refused: no authority"
    assert "does not hold command authority" in run.replies[-1].text


def test_on_contact_waits_for_a_touch_then_sends(lang: Language) -> None:
    port = Port()
    run = Execution(plan(lang, "on contact close hands"), port, now=0.0)
    assert port.sent == [] and run.replies[0].spoken == "waiting"
    run.step(1.0)
    assert port.sent == []
    wrench = m.Wrench((0.0, 0.0, -8.0), (0.0, 0.0, 0.0))
    port.state = msgspec.structs.replace(port.state, wrench={"fts_left": wrench})
    assert in_contact(port.state)
    run.step(2.0)
    assert [v for v, _ in port.sent] == ["joint_target", "joint_target"]
    run.step(2.1)
    assert run.finished and run.ok


def test_on_contact_gives_up_cleanly(lang: Language) -> None:
    port = Port()
    run = Execution(plan(lang, "on contact close hands"), port, now=0.0)
    run.step(CONTACT_TIMEOUT_S)
    assert run.finished and not run.ok and port.sent == [] and run.replies[-1].spoken == "command refused: no contact"


def test_replies_wait_for_the_robot_side(lang: Language) -> None:
    port = Port()
    port.answer_at_once = False
    run = Execution(plan(lang, "lights worksite bright"), port, now=0.0)
    run.step(0.1)
    assert not run.finished and run.replies == []
    for f in port.futures:
        port.answer(f, "light")
    run.step(0.2)
    assert run.finished and [s.spoken for s in run.replies] == ["lights worksite bright"]
