"""The command language as a JSGF grammar and a pronouncing dictionary for pocketsphinx, generated from
``voice/grammar.lark`` with a vocabulary filled in (issue 21 item 4): the recogniser then hears only sentences the
parser takes, which keeps a small model accurate.

The grammar file's EBNF is close to JSGF's: each rule is written as it stands, ``x?`` as ``[x]``. Digits are for
typing: the spoken grammar has the number words only. A word the recogniser's dictionary lacks gets a
pronunciation made from words it has (``changeout`` = change + out) or, for a short one, from its letters (``rms`` =
R M S); a word that gets neither is left out of the spoken grammar, with the sentences that need it
(:func:`unpronounceable` says which).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from functools import cache
from pathlib import Path

from voice.language import Language, filled_grammar

SKIP_TERMINALS = ("NUMBER", "VOID")
"""Terminals no speaker says: digits (said as words) and an empty slot."""
TYPED_ONLY = frozenset({"degree", "inch", "centimetre", "centimeter", "centimeters", "wrists", "elbows", "shoulders",
                        "forearms", "flexing", "extending", "rotating", "raising", "lowering", "closing", "moving",
                        "forwards", "backwards", "anticlockwise", "slow", "fast", "full"})
"""Forms the parser takes when typed but the recogniser is not offered: each has a twin that means the same
("degrees", "both wrists") or nearly ("slowly"), and a pair of near-homophones is where a small model errs ("wrist"
heard as "wrists" would move both arms)."""
SPELLED_MAX = 4
"""A word this short that the dictionary lacks is said letter by letter (``rms``, ``fts``, ``oru``)."""


TOKEN = re.compile(r'"(?:[^"\\]|\\.)*"|/(?:[^/\\]|\\.)*/|[A-Za-z_][A-Za-z0-9_]*|[()|?*+]|->|\S')


def jsgf(language: Language, pronounceable: Iterable[str] | None = None) -> str:
    """The JSGF grammar of ``language``: ``voice/grammar.lark`` rule by rule (``x?`` as ``[x]``, a rule as
    ``<rule>``, the vocabulary slots filled in), without digits; words outside ``pronounceable`` (if given) are left
    out, with every alternative that needs them. Written from the grammar's own EBNF rather than lark's compiled
    rules, whose optional parts multiply into alternatives the recogniser would expand into a huge search graph."""
    allowed = None if pronounceable is None else set(pronounceable) - TYPED_ONLY
    rules = _rules(filled_grammar(language.vocabulary))
    out: dict[str, list[list[str]]] = {}
    for name, alts in rules.items():
        kept = []
        for alt in alts:
            words = [t[1:-1] for t in alt if t.startswith('"')]
            if any(t in SKIP_TERMINALS or re.fullmatch(r"[A-Z_][A-Z0-9_]*", t) for t in alt):
                continue
            if any(w in TYPED_ONLY for w in words) or (allowed is not None and any(w not in allowed for w in words)):
                continue
            kept.append(alt)
        out[name] = kept
    alive = _productive(out)
    lines = ["#JSGF V1.0;", "grammar fts;"]
    for name, alts in out.items():
        if name not in alive:
            continue
        body = " | ".join(_jsgf_alt(a) for a in alts if all(_rule_ref(t) is None or _rule_ref(t) in alive for t in a))
        lines.append(f"{'public ' if name == 'start' else ''}<r{name}> = {body};")
    return "\n".join(lines) + "\n"


def _rules(text: str) -> dict[str, list[list[str]]]:
    """Each rule's top-level alternatives as token lists (comments and directives dropped, ``?`` rules kept)."""
    rules: dict[str, list[list[str]]] = {}
    body: list[str] = []
    name = None
    for raw in text.splitlines():
        line = raw.split("//", 1)[0].rstrip()
        if not line.strip() or line.startswith("%"):
            continue
        m = re.match(r"^\??([a-z_][a-z0-9_]*)\s*:(.*)$", line)
        if m and not raw.startswith((" ", "\t")):
            if name is not None:
                rules[name] = _alternatives(body)
            name, body = m.group(1), TOKEN.findall(m.group(2))
        elif re.match(r"^[A-Z_]+\s*:", line):
            if name is not None:
                rules[name] = _alternatives(body)
            name, body = None, []
        elif name is not None:
            body += TOKEN.findall(line)
    if name is not None:
        rules[name] = _alternatives(body)
    return rules


def _alternatives(tokens: list[str]) -> list[list[str]]:
    alts: list[list[str]] = [[]]
    depth = 0
    for t in tokens:
        if t == "(":
            depth += 1
        elif t == ")":
            depth -= 1
        if t == "|" and depth == 0:
            alts.append([])
        else:
            alts[-1].append(t)
    return alts


def _rule_ref(token: str) -> str | None:
    return token if re.fullmatch(r"[a-z_][a-z0-9_]*", token) else None


def _jsgf_alt(tokens: list[str]) -> str:
    """One alternative in JSGF: words bare, rules in angle brackets, ``x?`` and ``(...)?`` in square brackets."""
    out: list[str] = []
    starts: list[int] = []
    for t in tokens:
        if t == "(":
            starts.append(len(out))
            out.append("(")
        elif t == ")":
            out.append(")")
            opened = starts.pop()
            out[opened:] = [" ".join(out[opened:])]
        elif t == "?":
            unit = out.pop()
            out.append("[" + (unit[1:-1] if unit.startswith("(") and unit.endswith(")") else unit) + "]")
        elif t in ("*", "+"):
            out[-1] += t
        elif t == "|":
            out.append("|")
        elif t.startswith('"'):
            out.append(t[1:-1])
        else:
            out.append(f"<r{t}>")
    return " ".join(out)


def _productive(rules: Mapping[str, list[list[str]]]) -> set[str]:
    """The rules that can produce a sentence (a rule whose every alternative needs a dropped word cannot)."""
    alive: set[str] = set()
    changed = True
    while changed:
        changed = False
        for name, alts in rules.items():
            if name not in alive and any(all(_rule_ref(t) is None or t in alive for t in a) for a in alts):
                alive.add(name)
                changed = True
    return alive


@cache
def cmudict(path: str) -> dict[str, str]:
    """The recogniser's dictionary: word -> phones (the first pronunciation of each)."""
    out: dict[str, str] = {}
    with open(path, encoding="utf-8") as f:
        for line in f:
            word, _, phones = line.strip().partition(" ")
            if word and "(" not in word:
                out.setdefault(word, phones.strip())
    return out


def pronunciations(words: Iterable[str], dictionary: Mapping[str, str]) -> dict[str, str]:
    """Phones for every word that has or can be given a pronunciation (see the module's note)."""
    out: dict[str, str] = {}
    for word in words:
        phones = dictionary.get(word) or _compound(word, dictionary)
        if phones is None and len(word) <= SPELLED_MAX and all(c in dictionary for c in word):
            phones = " ".join(dictionary[c] for c in word)
        if phones is not None:
            out[word] = phones
    return out


def _compound(word: str, dictionary: Mapping[str, str]) -> str | None:
    for i in range(len(word) - 2, 2, -1):
        head, tail = word[:i], word[i:]
        if head in dictionary and tail in dictionary and len(tail) > 1:
            return f"{dictionary[head]} {dictionary[tail]}"
    return None


def unpronounceable(language: Language, dictionary: Mapping[str, str]) -> list[str]:
    """The language's words the recogniser cannot be given (the spoken grammar leaves them out)."""
    words = set(language.words) - set(pronunciations(language.words, dictionary))
    return sorted(w for w in words if re.fullmatch(r"[a-z]+", w))


def write(language: Language, folder: Path, dictionary: Mapping[str, str]) -> tuple[Path, Path]:
    """Writes ``fts.gram`` (JSGF) and ``fts.dict`` (its words' phones) into ``folder``; returns both paths."""
    spoken = pronunciations((w for w in language.words if re.fullmatch(r"[a-z]+", w)), dictionary)
    folder.mkdir(parents=True, exist_ok=True)
    gram, dic = folder / "fts.gram", folder / "fts.dict"
    gram.write_text(jsgf(language, spoken), encoding="utf-8")
    dic.write_text("".join(f"{w} {p}\n" for w, p in sorted(spoken.items())), encoding="utf-8")
    return gram, dic
