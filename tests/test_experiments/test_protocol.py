"""The protocol file: the library's protocols validate, a bad file is refused naming the field, and the plan's
order comes from the seed."""

from __future__ import annotations

from pathlib import Path

import pytest

from experiments import protocol
from experiments.protocol import ProtocolFileError

HEAD = 'name = "t"\n'
ONE_TRIAL = "[[trials]]\nloop_delay_s = 2.0\n"


def test_the_library_protocols_validate() -> None:
    lib = protocol.library()
    assert {"ms05", "quick"} <= set(lib)
    ms05 = protocol.load(lib["ms05"])
    assert [t.loop_delay_s for t in ms05.trials] == [0.0, 2.0, 4.0, 2.0, 4.0]
    assert [t.predictor for t in ms05.trials] == [False, False, False, True, True]
    assert ms05.target.max_hz == 0.03 and ms05.input == "keys" and ms05.practice == 1
    assert ms05.runs_total == len(ms05.plan()) == 10
    quick = protocol.load(lib["quick"])
    assert quick.runs_total == len(quick.plan()) == 4


def test_defaults_fill_a_minimal_file() -> None:
    p = protocol.parse(HEAD + ONE_TRIAL)
    assert p.target.first_hz == p.target.max_hz == 0.03
    assert p.practice_for(p.trials[0]) == 0 and p.duration_for(p.trials[0]) == 120.0
    assert p.runs_total == 1


@pytest.mark.parametrize(("text", "names"), [
    (HEAD + '[[trials]]\nloop_delay_s = "2"\n', ["$.trials[0].loop_delay_s", "float"]),
    (HEAD + "[[trials]]\nloop_delay_s = 2\nloop_dealy = 1\n", ["unknown field `loop_dealy`", "$.trials[0]"]),
    (HEAD + "colour = 1\n" + ONE_TRIAL, ["unknown field `colour`"]),
    (HEAD + "[[trials]]\nloop_delay_s = 30\n", ["$.trials[0].loop_delay_s", "20"]),
    (HEAD + "[[trials]]\nloop_delay_s = -1\n", ["$.trials[0].loop_delay_s"]),
    (HEAD + "[[trials]]\nloop_delay_s = nan\n", ["$.trials[0].loop_delay_s"]),
    (HEAD + "[target]\nmax_hz = 0\n" + ONE_TRIAL, ["$.target.max_hz"]),
    (HEAD + "[target]\nspread = 1.0\n" + ONE_TRIAL, ["$.target.spread"]),
    (HEAD + "[target]\namplitude_m = [0.10, 0.04]\n" + ONE_TRIAL, ["amplitude_m", "$.target"]),
    (HEAD + "[target]\namplitude_m = [0.1, 0.7]\n" + ONE_TRIAL, ["amplitude_m", "0.5 m"]),
    (HEAD + "[target]\nmax_hz = 0.8\n" + ONE_TRIAL, ["0.5 Hz"]),
    (HEAD + "[[trials]]\nloop_delay_s = 0\n[[trials]]\nloop_delay_s = 2\ntarget = { amplitude_m = [0.2, 0.1] }\n",
     ["trials[1].target", "amplitude_m"]),
    (HEAD + "[[trials]]\nloop_delay_s = 2\ntarget = { spead = 0.2 }\n", ["unknown field `spead`"]),
    (HEAD + "practice = 1\n[[trials]]\nloop_delay_s = 2\nrepeats = 101\n", ["202 runs", "200"]),
    (HEAD + "[[trials]]\nloop_delay_s = 2\nrepeats = 0\n", ["$.trials[0].repeats"]),
    (HEAD + 'subject = "a b"\n' + ONE_TRIAL, ["subject", "'a b'"]),
    (HEAD + 'subject = "../etc"\n' + ONE_TRIAL, ["subject"]),
    (HEAD + 'input = "mouse"\n' + ONE_TRIAL, ["$.input"]),
    (HEAD + 'axis = "w"\n' + ONE_TRIAL, ["$.axis"]),
    (HEAD + "scored_from_s = 10\nduration_s = 10\n" + ONE_TRIAL, ["scored_from_s", "trials[0]"]),
    (HEAD + "zeta = 1.5\n" + ONE_TRIAL, ["$.zeta"]),
    (HEAD, ["trials"]),
    (HEAD + "trials = []\n", ["$.trials"]),
    ('name = ""\n' + ONE_TRIAL, ["$.name"]),
    ("name = \n", ["not TOML"]),
])
def test_a_bad_file_is_refused_naming_the_field(text: str, names: list[str]) -> None:
    with pytest.raises(ProtocolFileError) as caught:
        protocol.parse(text, "bad.toml")
    message = str(caught.value)
    assert message.startswith("bad.toml: ")
    for name in names:
        assert name in message


def test_load_names_a_file_it_cannot_read(tmp_path: Path) -> None:
    with pytest.raises(ProtocolFileError, match="cannot read"):
        protocol.load(tmp_path / "absent.toml")
    (tmp_path / "latin.toml").write_bytes(b'name = "\xe9"\n')
    with pytest.raises(ProtocolFileError, match="latin.toml"):
        protocol.load(tmp_path / "latin.toml")


def test_a_trial_override_changes_only_its_fields() -> None:
    p = protocol.parse(HEAD + "[target]\nmax_hz = 0.05\namplitude_m = [0.04, 0.08]\n"
                       "[[trials]]\nloop_delay_s = 0\n"
                       "[[trials]]\nloop_delay_s = 2\ntarget = { max_hz = 0.02, start_hz = 0.01 }\n")
    plain, changed = (p.target_for(t) for t in p.trials)
    assert plain == p.target
    assert (changed.max_hz, changed.start_hz, changed.amplitude_m) == (0.02, 0.01, (0.04, 0.08))
    plan = p.plan()
    assert sorted((r.condition.loop_delay_s, r.condition.max_hz) for r in plan) == [(0.0, 0.05), (2.0, 0.02)]


MANY = HEAD + "seed = {seed}\npractice = 1\nrandomise = {randomise}\n" + "".join(
    f"[[trials]]\nloop_delay_s = {d}\n" for d in (0, 1, 2, 3, 4, 5))


def _order(seed: int, randomise: bool = True) -> list[int]:
    """The trials' indices in the order the plan runs them, one per condition."""
    p = protocol.parse(MANY.format(seed=seed, randomise=str(randomise).lower()))
    return [r.trial for r in p.plan() if r.condition.attempt == r.condition.attempts]


def test_the_order_is_randomised_from_the_seed_and_reproducible() -> None:
    assert _order(11) == _order(11)
    assert sorted(_order(11)) == list(range(6))
    orders = {tuple(_order(seed)) for seed in range(8)}
    assert len(orders) > 1  # the seed changes the order
    assert _order(11, randomise=False) == list(range(6))


def test_practice_runs_precede_their_condition() -> None:
    p = protocol.parse(MANY.format(seed=5, randomise="true"))
    plan = p.plan()
    assert [r.run for r in plan] == list(range(1, 13))
    for first, second in zip(plan[::2], plan[1::2], strict=True):
        assert first.trial == second.trial and first.condition.condition == second.condition.condition
        assert (first.condition.attempt, second.condition.attempt) == (1, 2)
        assert first.condition.attempts == second.condition.attempts == 2
    # Every run has its own target motion.
    assert len({r.motion_seed for r in plan}) == len(plan)


def test_conditions_are_numbered_in_the_protocol_order_not_the_shuffled_one() -> None:
    # The contract (ExperimentCondition.condition): 1-based in [[trials]] order after repeats.
    p = protocol.parse(MANY.format(seed=11, randomise="true"))
    assert _order(11) != list(range(6))
    for r in p.plan():
        assert r.condition.condition == r.trial + 1
        assert r.condition.loop_delay_s == p.trials[r.trial].loop_delay_s


def test_repeats_are_separate_conditions_with_their_own_practice() -> None:
    p = protocol.parse(HEAD + "practice = 2\n[[trials]]\nloop_delay_s = 2\nrepeats = 2\n"
                       "[[trials]]\nloop_delay_s = 4\npractice = 0\n")
    plan = p.plan()
    assert p.runs_total == len(plan) == 7
    by_condition: dict[int, list[int]] = {}
    for r in plan:
        by_condition.setdefault(r.condition.condition, []).append(r.condition.attempt)
    assert sorted(by_condition.items()) == [(1, [1, 2, 3]), (2, [1, 2, 3]), (3, [1])]
