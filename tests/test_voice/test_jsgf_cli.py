"""The spoken grammar generated from the grammar file, the recogniser's dictionary for it, and ``fts-client say`` /
``listen``'s argument checks (before any bus opens)."""

from __future__ import annotations

import argparse
import re

import pytest

from tests.test_voice.helpers import language
from voice import cli, jsgf


def test_the_jsgf_is_the_grammar_files_rules_with_the_vocabulary_and_without_digits() -> None:
    lang = language()
    text = jsgf.jsgf(lang)
    assert text.startswith("#JSGF V1.0;\ngrammar fts;\npublic <rstart> = <rutterance>;\n")
    assert "<rsequence> = <rparallel> ( then <rparallel> )*;" in text
    assert "<rfreeze> = freeze [<rarms>];" in text
    assert "left wrist" in text and "receptacle target" in text  # the vocabulary's slots are filled in
    assert "NUMBER" not in text and "VOID" not in text and '"' not in text
    words = set(re.findall(r"(?<![<\w])([a-z]+)(?![\w>])", text.split("\n", 2)[2])) - {"public"}
    assert words <= set(lang.words)  # every word the recogniser may hear is one the parser takes


def test_a_word_without_a_pronunciation_is_left_out_with_what_needs_it() -> None:
    lang = language()
    dictionary = {w: "AH" for w in lang.words if w not in ("freeze", "oru")}
    dictionary.update({"o": "OW", "r": "AA R", "u": "Y UW"})
    spoken = jsgf.pronunciations(lang.words, dictionary)
    assert spoken["oru"] == "OW AA R Y UW"  # a short word said letter by letter
    assert "freeze" not in spoken and "freeze" in jsgf.unpronounceable(lang, dictionary)
    text = jsgf.jsgf(lang, spoken)
    assert "<rfreeze>" not in text and "<rstop>" in text


def test_compound_words_get_a_pronunciation_from_their_parts() -> None:
    assert jsgf.pronunciations(["changeout"], {"change": "CH EY N JH", "out": "AW T"}) == {
        "changeout": "CH EY N JH AW T"}


def _args(**kw: object) -> argparse.Namespace:
    base = {"text": ["camera", "two", "head"], "to": None, "station": None, "execute": False, "max_seconds": 90.0,
            "speak": False, "wav": None, "quiet": True}
    return argparse.Namespace(**{**base, **kw})


def test_say_and_listen_check_their_arguments_before_the_bus_opens(tmp_path, capsys) -> None:  # noqa: ANN001
    assert callable(cli._start_say(_args()))
    assert cli._start_say(_args(text=["x" * 501])) == 2
    assert cli._start_say(_args(max_seconds=0.0)) == 2
    assert cli._start_listen(_args(wav=[tmp_path / "missing.wav"])) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli._target(_args()) == "afd" and cli._target(_args(station="ssf")) == "ssf"
    assert cli._target(_args(station="ssf", to="afd")) == "afd"


@pytest.mark.parametrize("data", [{"replies": ["a", "b"], "spoken": ["a", "b"], "finished": True, "state": "done",
                                   "run": 1}])
def test_say_prints_each_reply_once(data: dict[str, object]) -> None:
    class Client:
        timeout = 1.0

        def request(self, verb: str, payload: bytes, timeout: float, sender: str):  # noqa: ANN201
            from server.protocol import messages as m

            assert (verb, sender) == ("say", "afd")
            return m.Reply(ok=True, data=dict(data))

    out: list[str] = []
    assert cli.say(Client(), "afd", "freeze", out=out.append) == 0  # type: ignore[arg-type]
    assert out == ["a", "b"]


def test_docs_voice_md_shows_the_grammar_file_as_it_is() -> None:
    from voice import docs

    doc = docs.DOC.read_text(encoding="utf-8")
    assert docs.render(doc) == doc, "docs/voice.md is stale: run python -m voice.docs --write"
    assert "flex: " not in doc and 'joint_verb: "flex"' in doc


def test_the_noise_floor_fills_digital_silence_the_same_way_every_time() -> None:
    import numpy as np

    from voice.speech import NOISE_FLOOR, with_noise_floor

    silence = bytes(2 * 16000)  # exact digital silence, as between a synthesiser's words
    once, again = with_noise_floor(silence), with_noise_floor(silence)
    samples = np.frombuffer(once, dtype="<i2").astype(float)
    assert once == again and len(once) == len(silence)
    assert abs(samples.std() - NOISE_FLOOR) < 0.05 * NOISE_FLOOR and abs(samples.mean()) < 2.0
    loud = np.full(16000, 32767, dtype="<i2").tobytes()
    noisy = np.frombuffer(with_noise_floor(loud), dtype="<i2")
    assert noisy.max() == 32767 and noisy.min() > 32000  # clipped at full scale, not wrapped round to negative
