"""The names a sentence may use, as spoken phrases: cameras, lights, sites and procedures from ``fts/info`` and the
panel's labels, modes and RMS joints from the contract's fixed names (:mod:`server.protocol.vocabulary`).

Nothing here lists a camera or a light by name: a phrase is made from each name the robot side reports (its words,
abbreviations spelled out, a leading ``fts``/``bay`` optional) and from the panel's short legends; a phrase two
names would share is dropped, so no sentence is ambiguous.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from server.protocol import messages as msg
from server.protocol.vocabulary import MODES, RMS_JOINTS

SPOKEN = {"fwd": "forward", "stbd": "starboard", "aux": "auxiliary", "wrst": "wrist", "l": "left", "r": "right",
          "p": "port", "s": "starboard", "chg": "change", "worklight": "work light", "pwr": "power",
          "teleop": "teleop", "ee": "end effector", "unld": "unloaded", "seq": "sequence", "orb": "orbiter",
          "wrksite": "worksite", "wr": "wrist"}
"""Abbreviations in names and legends and how they are said. To add a word a name needs, add it here
(docs/voice.md, "Adding a word")."""
OPTIONAL_FIRST = ("fts", "bay")
"""A leading word that may be left out (``head`` for ``fts_head``, ``forward port`` for ``bay_fwd_port``)."""
OPTIONAL_LAST = ("target",)
"""A trailing word that may be left out (``receptacle`` for ``receptacle_target``)."""
LIGHT_GROUPS = {"worksite": "worklight", "work lights": "worklight", "floods": "flood", "bay": "flood", "all": ""}
"""Phrases for several lights at once: every light whose name holds the text (``""``: every light)."""


def words_of(text: str) -> tuple[str, ...]:
    """A name or legend as spoken words: split at ``_``, spaces and digits' edges, abbreviations spelled out."""
    out: list[str] = []
    for part in re.split(r"[\s_]+", text.strip().lower()):
        if not part:
            continue
        spoken = SPOKEN.get(part, part)
        out.extend(spoken.split())
    return tuple(out)


def phrases_of(name: str, labels: Iterable[str] = ()) -> set[tuple[str, ...]]:
    """Every phrase that names ``name``: its words, without an optional first or last word, and each label's."""
    words = words_of(name)
    found = {words}
    if len(words) > 1 and words[0] in OPTIONAL_FIRST:
        found.add(words[1:])
    if len(words) > 1 and words[-1] in OPTIONAL_LAST:
        found.add(words[:-1])
    for label in labels:
        spoken = words_of(label)
        if spoken and all(w.isalpha() for w in spoken):
            found.add(spoken)
    return {p for p in found if p and all(re.fullmatch(r"[a-z]+", w) for w in p)}


def _unambiguous(candidates: Mapping[str, set[tuple[str, ...]]]) -> dict[str, str]:
    owners: dict[tuple[str, ...], set[str]] = {}
    for name, phrases in candidates.items():
        for phrase in phrases:
            owners.setdefault(phrase, set()).add(name)
    return {" ".join(p): next(iter(names)) for p, names in sorted(owners.items()) if len(names) == 1}


@dataclass(frozen=True)
class Vocabulary:
    """Spoken phrase -> name, per slot of the grammar (``"@camera"``, ``"@light"``, ...)."""

    cameras: dict[str, str] = field(default_factory=dict)
    lights: dict[str, tuple[str, ...]] = field(default_factory=dict)
    sites: dict[str, str] = field(default_factory=dict)
    procedures: dict[str, str] = field(default_factory=dict)
    modes: dict[str, str] = field(default_factory=dict)
    rms_joints: dict[str, str] = field(default_factory=dict)

    @classmethod
    def of(cls, info: msg.Info | None, camera_labels: Mapping[str, str] | None = None,
           procedure_labels: Mapping[str, Iterable[str]] | None = None) -> Vocabulary:
        """The vocabulary of a robot side (its ``fts/info``) and a panel (its ``[camera_labels]`` and
        ``[procedure_labels]``); without ``info`` only the contract's fixed names."""
        camera_labels = camera_labels or {}
        procedure_labels = procedure_labels or {}
        cameras = tuple(info.cameras) if info is not None else tuple(camera_labels)
        cams = _unambiguous({c: phrases_of(c, [camera_labels[c]] if c in camera_labels else []) for c in cameras})
        light_names = tuple(info.lights) if info is not None else ()
        lights: dict[str, tuple[str, ...]] = {p: (n,) for p, n in _unambiguous(
            {n: phrases_of(n) for n in light_names}).items()}
        for phrase, part in LIGHT_GROUPS.items():
            members = tuple(n for n in light_names if part in n)
            if members and phrase not in lights:
                lights[phrase] = members
        sites = _unambiguous({s: phrases_of(s) for s in (info.sites if info is not None else {})})
        procs = _unambiguous({p: phrases_of(p, [" ".join(procedure_labels.get(p, ()))])
                              for p in (info.procedures if info is not None else ())})
        modes = {" ".join(words_of(m)): m for m in sorted({m for ms in MODES.values() for m in ms})}
        joints = {" ".join(words_of(j.removeprefix("rms_"))): j for j in RMS_JOINTS}
        return cls(cams, lights, sites, procs, modes, joints)

    def slots(self) -> dict[str, Iterable[str]]:
        """Each grammar slot's phrases."""
        return {"camera": self.cameras, "light": self.lights, "site": self.sites, "procedure": self.procedures,
                "mode": self.modes, "rms_joint": self.rms_joints}

    def spoken(self, slot: str, name: str) -> str:
        """The shortest phrase for ``name`` in ``slot`` (how a reply names it)."""
        table: Mapping[str, object] = self.slots()[slot]  # type: ignore[assignment]
        phrases = [p for p, n in table.items() if n == name or n == (name,)]
        return min(phrases, key=lambda p: (len(p), p)) if phrases else " ".join(words_of(name))
