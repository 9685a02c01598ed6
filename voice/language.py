"""The command language, pure: text -> words -> parse tree (``voice/grammar.lark``, lark's LALR parser) -> a
:class:`Plan` of bus commands, each built through the verb registry (:mod:`server.protocol.verbs`) so its payload
is validated as the verb's request before anything is sent (seed WH-36, EV-04).

A plan is a sequence (``then``) of groups that run together (``while``), each branch optionally waiting for contact
first (``on contact``). Relative motions ("flex right elbow 30 degrees", "pan left 5 degrees") are resolved against
the telemetry the plan is compiled with and again when their step runs, so a later step of a sequence starts from
where the earlier one left the arm. Everything that cannot be done is a :class:`Refusal` that says why, raised before
anything is sent: nothing moves on a partial parse.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

import lark
from lark import Lark, Token, Transformer, Tree
from lark.common import LexerConf
from lark.exceptions import UnexpectedInput, VisitError
from lark.lexer import Lexer

from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.protocol.verbs import VERBS
from server.protocol.vocabulary import FTS_ARMS, FTS_MODES, LIGHT_DIM_LEVEL, MONITORS, RMS_MODES
from voice.vocabulary import Vocabulary

GRAMMAR_PATH = Path(__file__).with_name("grammar.lark")
SLOT = re.compile(r'"@([a-z_]+)"')
"""A vocabulary slot in the grammar file."""

DEG = math.pi / 180.0
INCH = 0.0254
UNITS = {"degree": ("angle", DEG), "degrees": ("angle", DEG), "inch": ("length", INCH), "inches": ("length", INCH),
         "centimetre": ("length", 0.01), "centimetres": ("length", 0.01), "centimeter": ("length", 0.01),
         "centimeters": ("length", 0.01)}
DEFAULT_TURN_DEG = 10.0
"""A joint motion said without a magnitude ("rotate wrist clockwise", "extend left arm") turns this much
(assumption: small enough to stop by voice, large enough to see)."""
DEFAULT_PTZ_DEG = 5.0
"""A camera step without a magnitude: the CAMERA page's PAN, TILT and ZOOM keys' step (panel.toml)."""
DEFAULT_MOVE_M = 0.10
"""A translation without a magnitude ("move body forward slowly"): 10 cm (assumption)."""
SLOW_SPEED_M_S = 0.02
""""slowly" caps a hand's move at this speed (``move_tool`` ``max_speed``; assumption, a careful approach)."""
MONITOR_WORDS = {"one": "primary", "two": "secondary_1", "three": "secondary_2", "primary": "primary",
                 "secondary one": "secondary_1", "secondary two": "secondary_2"}
"""The panel's monitors as spoken: numbered as the panel shows them, the 9 in primary first (seed WH-19, WH-20)."""
LEVELS = {"on": 1.0, "bright": 1.0, "full": 1.0, "dim": LIGHT_DIM_LEVEL, "off": 0.0}
DIRECTIONS = {"forward": (1, 0, 0), "forwards": (1, 0, 0), "backward": (-1, 0, 0), "backwards": (-1, 0, 0),
              "back": (-1, 0, 0), "up": (0, 0, 1), "down": (0, 0, -1), "left": (0, 1, 0), "port": (0, 1, 0),
              "right": (0, -1, 0), "starboard": (0, -1, 0)}
"""Translation directions in the bay's frame (x forward, y port, z up: docs/bus.md), as the operator at the aft
flight deck sees the bay."""
JOINT_MOTIONS: dict[tuple[str, str], tuple[str, int]] = {
    ("flex", "elbow"): ("elbow_pitch", 1), ("extend", "elbow"): ("elbow_pitch", -1),
    ("flex", "arm"): ("elbow_pitch", 1), ("extend", "arm"): ("elbow_pitch", -1),
    ("flex", "wrist"): ("wrist_pitch", 1), ("extend", "wrist"): ("wrist_pitch", -1),
    ("flex", "shoulder"): ("shoulder_pitch", 1), ("extend", "shoulder"): ("shoulder_pitch", -1),
    ("raise", "shoulder"): ("shoulder_pitch", 1), ("lower", "shoulder"): ("shoulder_pitch", -1),
    ("raise", "arm"): ("shoulder_pitch", 1), ("lower", "arm"): ("shoulder_pitch", -1),
    ("raise", "wrist"): ("wrist_pitch", 1), ("lower", "wrist"): ("wrist_pitch", -1),
    ("rotate", "wrist"): ("forearm_roll", -1), ("rotate", "forearm"): ("forearm_roll", -1),
    ("rotate", "arm"): ("upper_arm_roll", -1), ("rotate", "shoulder"): ("shoulder_yaw", -1),
}
"""(verb, part) -> the FTS joint it turns and the sign of a positive magnitude. The elbow's range is -10..150 deg
with 0 straight (robots/nasa_fts), so flexing is +. ``rotate`` turns clockwise unless told otherwise, seen from
behind the part looking out along the arm: negative about the outward axis (assumption, docs/voice.md)."""

AUTHORITY_FUNCTIONS = "functions" in msg.AuthorityCommand.__struct_fields__
"""Whether the contract splits command authority by function ("take authority rms" sends ``functions``); until it
does, a function word is refused and "take authority" takes all of it."""

Kind = Literal["commands", "execute", "cancel"]


class Refusal(Exception):
    """A sentence that will not be carried out, and why: ``reason`` is written in full, ``spoken`` is the short
    form a speaker says after "command refused:" (ER-05's style)."""

    def __init__(self, reason: str, spoken: str | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.spoken = spoken or reason


# --- the plan ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Relative:
    """A payload field set from telemetry when the command is resolved: ``joint`` (a joint's ``q`` + delta),
    ``ptz`` (a camera axis + delta), ``tool`` (an FTS tool's pose + a world offset), ``body`` (the RMS end
    effector's pose + a world offset)."""

    kind: Literal["joint", "ptz", "tool", "body"]
    name: str
    delta: tuple[float, ...]
    axis: str = ""


@dataclass(frozen=True)
class Command:
    """One bus command of a plan (or a station action, ``local``): its verb and payload, what it means in words,
    whether it moves the arm (then the plan waits for "execute"), and its reply in the seed's style."""

    verb: str
    payload: Mapping[str, Any]
    meaning: str
    motion: bool = False
    reply: str = ""
    relative: Relative | None = None
    local: bool = False
    """A function of the station, not a bus verb: ``route``, ``ack``, ``review`` (the station runs it itself)."""
    settle: bool = False
    """A following ``then`` waits until the motion is done (the joint there, the goal arrived), not just accepted."""

    def resolve(self, state: msg.State | None, info: msg.Info | None = None) -> dict[str, Any]:
        """The payload with its relative field filled in from ``state``, validated as the verb's request.

        Raises:
            Refusal: Without the telemetry it needs, outside a joint's limits, or for a payload the verb refuses.
        """
        payload = dict(self.payload)
        rel = self.relative
        if rel is not None:
            payload.update(_resolved(rel, state, info))
        if not self.local:
            try:
                VERBS[self.verb].decode(payload)
            except (ProtocolError, KeyError) as exc:
                raise Refusal(f"{self.meaning}: {exc}", "invalid command") from exc
        return payload


def _resolved(rel: Relative, state: msg.State | None, info: msg.Info | None) -> dict[str, Any]:
    if state is None:
        raise Refusal("no telemetry yet: a relative motion needs to know where the arm is", "no telemetry")
    if rel.kind == "joint":
        sample = state.joints.get(rel.name)
        if sample is None:
            raise Refusal(f"no joint {rel.name} in telemetry", "unknown joint")
        q = sample.q + rel.delta[0]
        joint = next((j for j in info.joints if j.name == rel.name), None) if info is not None else None
        if joint is not None and not joint.lower <= q <= joint.upper:
            raise Refusal(f"{rel.name} would go to {q / DEG:.0f} deg, outside its limits "
                          f"[{joint.lower / DEG:.0f}, {joint.upper / DEG:.0f}] deg", "beyond the joint limit")
        return {"q": round(q, 6)}
    if rel.kind == "ptz":
        ptz = state.cameras.get(rel.name)
        if ptz is None:
            raise Refusal(f"camera {rel.name} has no pan, tilt or zoom", "camera has no pan or tilt")
        return {rel.axis: round(float(getattr(ptz, rel.axis)) + rel.delta[0], 6)}
    pose = state.poses.get(rel.name)
    if pose is None:
        raise Refusal(f"no pose of {rel.name} in telemetry", "no telemetry")
    position = [round(pose[i] + rel.delta[i], 6) for i in range(3)]
    return {"position": position, "quat": list(pose[3:])}


@dataclass(frozen=True)
class Branch:
    """Commands sent together; with ``on_contact`` only once an FTS hand touches something (``contact``)."""

    commands: tuple[Command, ...]
    on_contact: bool = False

    @property
    def meaning(self) -> str:
        text = " and ".join(_dedupe(c.meaning for c in self.commands))
        return f"on contact {text}" if self.on_contact else text


@dataclass(frozen=True)
class Plan:
    """What a sentence compiled to: ``execute`` or ``cancel`` (the confirmation's words), or ``commands``: a
    sequence of groups (``then``), each of branches that run together (``while``)."""

    text: str
    kind: Kind = "commands"
    steps: tuple[tuple[Branch, ...], ...] = ()

    @property
    def motion(self) -> bool:
        """Whether any command moves the arm: the plan is echoed and waits for "execute"."""
        return any(c.motion for group in self.steps for b in group for c in b.commands)

    @property
    def stop(self) -> bool:
        """An E-STOP: acts at once in every state (seed WH-32)."""
        return any(c.verb == "estop" for group in self.steps for b in group for c in b.commands)

    @property
    def commands(self) -> tuple[Command, ...]:
        return tuple(c for group in self.steps for b in group for c in b.commands)

    @property
    def meaning(self) -> str:
        if self.kind != "commands":
            return self.kind
        return " then ".join(" while ".join(b.meaning for b in group) for group in self.steps)


def _dedupe(items: Iterator[str]) -> list[str]:
    out: list[str] = []
    for item in items:
        if item not in out:
            out.append(item)
    return out


# --- the parser ---------------------------------------------------------------------------------------------


def grammar_text() -> str:
    return GRAMMAR_PATH.read_text(encoding="utf-8")


def filled_grammar(vocabulary: Vocabulary) -> str:
    """The grammar with each ``"@slot"`` replaced by its phrases (a slot without any matches nothing)."""
    slots = vocabulary.slots()

    def fill(m: re.Match[str]) -> str:
        phrases = sorted(slots[m.group(1)])
        if not phrases:
            return "VOID"
        return "(" + " | ".join(" ".join(f'"{w}"' for w in p.split()) for p in phrases) + ")"

    return SLOT.sub(fill, grammar_text()) + "\n%declare VOID\n"


class WordLexer(Lexer):
    """Each whole word to the terminal of that literal word, digits to ``NUMBER``, anything else to ``UNKNOWN``
    (which no rule accepts): lark's own lexer would read "one" as "on" + "e" where only "on" may follow."""

    def __init__(self, lexer_conf: LexerConf) -> None:
        self.words = {t.pattern.value: t.name for t in lexer_conf.terminals if t.pattern.type == "str"}

    def lex(self, data: Any, *args: Any) -> Iterator[Token]:
        yield from tokens(data, self.words)


def tokens(words: Sequence[str], table: Mapping[str, str]) -> Iterator[Token]:
    pos = 0
    for i, word in enumerate(words):
        kind = table.get(word) or ("NUMBER" if re.fullmatch(r"[0-9]+(\.[0-9]+)?", word) else "UNKNOWN")
        yield Token(kind, word, start_pos=pos, line=1, column=i + 1)
        pos += len(word) + 1


def normalise(text: str) -> list[str]:
    """Lower-case words: punctuation dropped (a decimal point kept), ``counter-clockwise`` and ``°`` spelled as the
    grammar has them."""
    text = text.lower().replace("°", " degrees ").replace("counter-clockwise", "counterclockwise")
    text = text.replace("anti-clockwise", "anticlockwise")
    text = re.sub(r"(?<![0-9])\.|\.(?![0-9])|[^a-z0-9.\s]", " ", text)
    return text.split()


class Language:
    """The parser for one vocabulary, and what it compiles sentences to.

    Args:
        vocabulary: The names a sentence may use (:meth:`Vocabulary.of` a robot side's ``fts/info``).
    """

    def __init__(self, vocabulary: Vocabulary) -> None:
        self.vocabulary = vocabulary
        self.parser = _parser(filled_grammar(vocabulary))
        self.words = {t.pattern.value: t.name for t in self.parser.terminals if t.pattern.type == "str"}
        self._names = {name: word for word, name in self.words.items()}

    def parse(self, text: str) -> Tree[Token]:
        """The parse tree of a whole sentence.

        Raises:
            Refusal: Naming the first word that does not fit, and what could come there instead.
        """
        words = normalise(text)
        if not words:
            raise Refusal("nothing was said", "nothing heard")
        try:
            return self.parser.parse(words)  # type: ignore[arg-type]
        except UnexpectedInput as exc:
            raise self._refusal(words, exc) from None

    def _refusal(self, words: list[str], exc: UnexpectedInput) -> Refusal:
        token = getattr(exc, "token", None)
        expected = sorted(self._word(n) for n in (getattr(exc, "expected", None) or getattr(exc, "allowed", ())))
        hint = f"; expected {', '.join(w for w in expected if w)}" if expected and len(expected) <= 12 else ""
        if token is None or token.type == "$END":
            return Refusal(f"'{' '.join(words)}' is not a whole command{hint}", "incomplete command")
        if token.type == "UNKNOWN":
            return Refusal(f"'{token.value}' is not a word of the command language{hint}", f"unknown word {token}")
        return Refusal(f"'{token.value}' does not fit after '{' '.join(words[:token.column - 1])}'{hint}",
                       "not understood")

    def _word(self, terminal: str) -> str:
        if terminal == "NUMBER":
            return "<number>"
        return self._names.get(terminal, "")

    def complete(self, text: str) -> list[str]:
        """The words that may come next after ``text`` (the last word completed if it is not followed by a space);
        ``<number>`` where a number may, and an empty string where the sentence may end."""
        words = normalise(text)
        partial = "" if not text or text[-1].isspace() or not words else words.pop()
        interactive = self.parser.parse_interactive([])  # type: ignore[arg-type]
        for tok in tokens(words, self.words):
            try:
                interactive.feed_token(tok)
            except UnexpectedInput:
                return []
        found = sorted({self._word(t) if t != "$END" else "" for t in interactive.accepts()})
        return [w for w in found if w.startswith(partial) and (w or not partial)]

    def compile(self, text: str, context: Context) -> Plan:
        """The plan of a sentence, every command resolved and validated against ``context``.

        Raises:
            Refusal: Unparseable, incomplete, unsafe in the arms' modes, unknown names; nothing is sent.
        """
        tree = self.parse(text)
        try:
            plan = _Compiler(self.vocabulary, context, text.strip()).transform(tree)
        except VisitError as exc:
            if isinstance(exc.orig_exc, Refusal):
                raise exc.orig_exc from None
            raise
        assert isinstance(plan, Plan)
        for command in plan.commands:
            command.resolve(context.state, context.info)
        return plan


@lru_cache(maxsize=8)
def _parser(grammar: str) -> Lark:
    return Lark(grammar, parser="lalr", lexer=WordLexer, keep_all_tokens=True, start="start", cache=True)


@dataclass(frozen=True)
class Context:
    """What a sentence is compiled against: the latest telemetry and ``fts/info``, the station's monitors (the
    primary's camera is the one "pan left" steers)."""

    state: msg.State | None = None
    info: msg.Info | None = None
    monitors: Mapping[str, str | None] = field(default_factory=dict)


# --- from the tree to the plan --------------------------------------------------------------------------------


def _text(children: Sequence[Any]) -> str:
    return " ".join(str(c) for c in children if isinstance(c, Token | str))


class _Compiler(Transformer[Token, Any]):
    """Bottom up: words to values, actions to branches' commands, connectives to the plan."""

    def __init__(self, vocabulary: Vocabulary, context: Context, text: str) -> None:
        super().__init__()
        self.v = vocabulary
        self.c = context
        self.text = text

    # --- words ---------------------------------------------------------------------------------------------
    def side(self, ch: list[Any]) -> str:
        return f"fts_{ch[0]}"

    def ones(self, ch: list[Any]) -> float:
        return float(["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine"].index(str(ch[0])))

    def teens(self, ch: list[Any]) -> float:
        return 10.0 + ["ten", "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen",
                       "eighteen", "nineteen"].index(str(ch[0]))

    def tens(self, ch: list[Any]) -> float:
        return 20.0 + 10 * ["twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety"].index(
            str(ch[0]))

    def spoken_number(self, ch: list[Any]) -> float:
        values = [c for c in ch if isinstance(c, float)]
        if any(str(c) == "hundred" for c in ch):
            return values[0] * 100 + sum(values[1:])
        return sum(values)

    def number(self, ch: list[Any]) -> float:
        if isinstance(ch[0], Token) and ch[0].type == "NUMBER":
            return float(ch[0])
        whole = ch[0]
        return whole + ch[-1] / 10 if len(ch) == 3 else whole

    def below_hundred(self, ch: list[Any]) -> float:
        return sum(c for c in ch if isinstance(c, float))

    def magnitude(self, ch: list[Any]) -> tuple[str, float, str]:
        value, unit = ch[0], str(ch[1])
        dimension, scale = UNITS[unit]
        return dimension, value * scale, f"{_number_text(value)} {unit}"

    def _word(self, ch: list[Any]) -> str:
        return _text(ch)

    pan_dir = tilt_dir = zoom_dir = level = scale = frame_name = grip_verb = joint_verb = turn = direction = _word
    speed = sign = proc_verb = proc_action = unit = _word

    def monitor(self, ch: list[Any]) -> str:
        return MONITOR_WORDS[_text(ch)]

    def _slot(self, slot: str, ch: list[Any]) -> Any:
        return self.v.slots()[slot][_text(ch)]  # type: ignore[index]

    def camera(self, ch: list[Any]) -> str:
        return self._slot("camera", ch)

    def light(self, ch: list[Any]) -> tuple[str, tuple[str, ...]]:
        return _text(ch), self._slot("light", ch)

    def site(self, ch: list[Any]) -> str:
        return self._slot("site", ch)

    def procedure_name(self, ch: list[Any]) -> str:
        return self._slot("procedure", ch)

    def mode_name(self, ch: list[Any]) -> str:
        return self._slot("mode", ch)

    def rms_joint_name(self, ch: list[Any]) -> str:
        return self._slot("rms_joint", ch)

    def arms(self, ch: list[Any]) -> tuple[str, ...]:
        first = str(ch[0]) if isinstance(ch[0], Token) else ch[0]
        if first in FTS_ARMS:
            return (first,)
        return {"both": FTS_ARMS, "rms": ("rms",)}.get(first, (*FTS_ARMS, "rms"))

    def arm(self, ch: list[Any]) -> str:
        return ch[0] if ch[0] in FTS_ARMS else "rms"

    def hands(self, ch: list[Any]) -> tuple[str, ...]:
        first = ch[0]
        if first in FTS_ARMS:
            return (first,)
        if str(first) in ("both", "hands"):
            return FTS_ARMS
        return (self._default_arm("hand"),)

    def limb(self, ch: list[Any]) -> tuple[tuple[str, ...], str]:
        part = str(ch[-1])
        singular = part.removesuffix("s") if part != "arms" else "arm"
        if ch[0] in FTS_ARMS:
            return (ch[0],), singular
        if str(ch[0]) == "both" or part != singular:
            return FTS_ARMS, singular
        return (self._default_arm(singular),), singular

    def part(self, ch: list[Any]) -> Token:
        return ch[0]

    def mover(self, ch: list[Any]) -> str:
        if str(ch[0]) == "body":
            return "body"
        return ch[0] if ch[0] in FTS_ARMS else self._default_arm("hand")

    def function(self, ch: list[Any]) -> str:
        return ch[0] if ch[0] in FTS_ARMS else str(ch[0])

    def tare_sensor(self, ch: list[Any]) -> str:
        return ch[0] if ch[0] in FTS_ARMS else str(ch[0])

    def _default_arm(self, what: str) -> str:
        """An FTS part said without a side is the one the hand controllers fly, when that is an FTS arm."""
        hc = self.c.state.hc if self.c.state is not None else None
        if hc is not None and hc.arm in FTS_ARMS:
            return hc.arm
        raise Refusal(f"which {what}? say left or right (the hand controllers fly "
                      f"{hc.arm if hc else 'no arm yet'}, not an FTS arm)", f"which {what}, left or right")

    # --- actions: each a tuple of commands ------------------------------------------------------------------
    def stop(self, ch: list[Any]) -> tuple[Command, ...]:
        return (Command("estop", {}, "all stop", reply="all stop"),)

    def reset(self, ch: list[Any]) -> tuple[Command, ...]:
        return (Command("reset", {}, "reset the emergency stop", motion=True, reply="reset"),)

    def freeze(self, ch: list[Any]) -> tuple[Command, ...]:
        arms = ch[1] if len(ch) > 1 else (*FTS_ARMS, "rms")
        words = "freeze " + _arms_text(arms)
        return tuple(Command("mode", {"arm": a, "mode": "hold"}, words.strip(), reply="freeze acknowledged")
                     for a in arms)

    def route(self, ch: list[Any]) -> tuple[Command, ...]:
        values = [c for c in ch if not isinstance(c, Token)]
        monitor, camera = (values[0], values[1]) if values[0] in MONITORS else (values[1], values[0])
        number = {v: k for k, v in MONITOR_WORDS.items() if " " not in k and k != "primary"}[monitor]
        words = f"monitor {number} {self.v.spoken('camera', camera)}"
        return (Command("route", {"monitor": monitor, "camera": camera}, words, local=True, reply=words),)

    def ptz(self, ch: list[Any]) -> tuple[Command, ...]:
        verb = str(ch[0])
        values = [c for c in ch[1:] if not isinstance(c, Token)]
        named = len(values) > 1 and isinstance(values[0], str) and isinstance(values[1], str)
        camera = values.pop(0) if named else self.c.monitors.get("primary")
        direction = values.pop(0)
        magnitude = values.pop(0) if values else None
        if camera is None:
            raise Refusal("no camera on the primary monitor to steer; name one", "which camera")
        info = self.c.info
        if info is not None and camera not in info.ptz:
            raise Refusal(f"camera {camera} has no pan, tilt or zoom; these have: {', '.join(info.ptz)}",
                          "camera has no pan or tilt")
        amount = DEFAULT_PTZ_DEG
        if magnitude is not None:
            if magnitude[0] != "angle":
                raise Refusal(f"{verb} takes degrees, not {magnitude[2]}", f"{verb} takes degrees")
            amount = magnitude[1] / DEG
        axis, sign = {"pan": ("pan", {"left": 1, "right": -1}), "tilt": ("tilt", {"up": 1, "down": -1}),
                      "zoom": ("fovy", {"in": -1, "out": 1})}[verb]
        words = f"{verb} {self.v.spoken('camera', camera)} {direction} {_number_text(amount)} degrees"
        return (Command("camera_ptz", {"camera": camera}, words, reply=words,
                        relative=Relative("ptz", camera, (sign[direction] * amount,), axis)),)

    def lights(self, ch: list[Any]) -> tuple[Command, ...]:
        (phrase, names), level = ch[1], ch[2]
        words = f"lights {phrase} {level}"
        return tuple(Command("light", {"light": n, "level": LEVELS[level]}, words, reply=words) for n in names)

    def mode(self, ch: list[Any]) -> tuple[Command, ...]:
        arm, mode = ch[1], ch[2]
        allowed = RMS_MODES if arm == "rms" else FTS_MODES
        if mode not in allowed:
            raise Refusal(f"{_arm_text(arm)} has no mode {mode}; its modes: {', '.join(allowed)}", "no such mode")
        words = f"{_arm_text(arm)} {mode.replace('_', ' ')}"
        if mode == "hold":
            return (Command("mode", {"arm": arm, "mode": mode}, words, reply="freeze acknowledged"),)
        return (Command("mode", {"arm": arm, "mode": mode}, f"mode {words}", motion=True, reply="mode set"),)

    def controllers(self, ch: list[Any]) -> tuple[Command, ...]:
        arm = ch[-1]
        words = f"hand controllers {_arm_text(arm)}"
        return (Command("hand_controller", {"arm": arm}, words, reply=words),)

    def rate(self, ch: list[Any]) -> tuple[Command, ...]:
        return (Command("hand_controller", {"scale": ch[-1]}, f"rate {ch[-1]}", reply=f"rate {ch[-1]}"),)

    def frame(self, ch: list[Any]) -> tuple[Command, ...]:
        body: dict[str, Any] = {"frame": ch[1]}
        if ch[1] == "camera":
            camera = self.c.monitors.get("primary")
            if camera is None:
                raise Refusal("frame camera needs a camera on the primary monitor", "no camera on the primary")
            body["camera"] = camera
        return (Command("hand_controller", body, f"frame {ch[1]}", reply=f"frame {ch[1]}"),)

    def grip(self, ch: list[Any]) -> tuple[Command, ...]:
        verb = str(ch[0]).removesuffix("ing")
        verb = "close" if verb.startswith("clos") else "open"
        arms = next((c for c in ch[1:] if isinstance(c, tuple)), None) or (self._default_arm("hand"),)
        out = []
        for arm in arms:
            joint = f"{arm}_gripper"
            limits = self._limits(joint)
            q = limits[0] if verb == "close" else limits[1]
            words = f"{verb} {_hand_text(arms)}"
            out.append(Command("joint_target", {"joint": joint, "q": q}, words, motion=True, settle=True,
                               reply=f"{'closing' if verb == 'close' else 'opening'} hand"))
        return tuple(out)

    def joint_move(self, ch: list[Any]) -> tuple[Command, ...]:
        verb = _infinitive(str(ch[0]))
        arms, part = ch[1]
        magnitude = next((c for c in ch[2:] if isinstance(c, tuple)), None)
        turn = next((c for c in ch[2:] if isinstance(c, str) and c.endswith("clockwise")), None)
        motion = JOINT_MOTIONS.get((verb, part))
        if motion is None:
            raise Refusal(f"cannot {verb} the {part}; {verb} works on "
                          f"{', '.join(sorted(p for v, p in JOINT_MOTIONS if v == verb))}", f"cannot {verb} the {part}")
        suffix, sign = motion
        if turn is not None:
            if verb != "rotate":
                raise Refusal(f"{turn} goes with rotate, not {verb}", "clockwise goes with rotate")
            sign = -1 if turn == "clockwise" else 1
        amount = DEFAULT_TURN_DEG * DEG
        if magnitude is not None:
            if magnitude[0] != "angle":
                raise Refusal(f"a joint turns by degrees, not {magnitude[2]}", "joints turn by degrees")
            amount = magnitude[1]
        out = []
        for arm in arms:
            self._arm_still(arm)
            joint = f"{arm}_{suffix}"
            words = f"{verb} {_limb_text(arms, part)} {_number_text(amount / DEG)} degrees"
            if turn is not None:
                words += f" {turn}"
            out.append(Command("joint_target", {"joint": joint}, words, motion=True, settle=True, reply="moving",
                               relative=Relative("joint", joint, (sign * amount,))))
        return tuple(out)

    def move(self, ch: list[Any]) -> tuple[Command, ...]:
        mover, direction = ch[1], ch[2]
        magnitude = next((c for c in ch[3:] if isinstance(c, tuple)), None)
        speed = next((c for c in ch[3:] if isinstance(c, str)), None)
        distance = DEFAULT_MOVE_M
        if magnitude is not None:
            if magnitude[0] != "length":
                raise Refusal(f"a move goes by inches or centimetres, not {magnitude[2]}", "moves go by length")
            distance = magnitude[1]
        offset = tuple(distance * a for a in DIRECTIONS[direction])
        how = f" {speed}" if speed else ""
        amount = f"{_number_text(round(distance * 100, 1))} centimetres"
        if mover == "body":
            mode = self._mode("rms")
            if mode is not None and mode != "auto_sequence":
                raise Refusal(f"the body moves on the RMS's fly-to: the RMS is in {mode.replace('_', ' ')}; say "
                              "'mode rms auto sequence' first", "the RMS is not in auto sequence")
            # The fly-to flies at the RMS's own rates: a spoken speed does not change them (docs/voice.md).
            return (Command("fly_to", {}, f"move body {direction} {amount}{how}", motion=True, settle=True,
                            reply="moving", relative=Relative("body", "rms_end_effector", offset)),)
        mode = self._mode(mover)
        if mode is not None and mode != "auto":
            raise Refusal(f"a hand moves in auto: {_arm_text(mover)} is in {mode}; say 'mode {_arm_text(mover)} "
                          "auto' first", f"{_arm_text(mover)} is not in auto")
        payload: dict[str, Any] = {"arm": mover, "frame": "world"}
        if speed in ("slowly", "slow"):
            payload["max_speed"] = SLOW_SPEED_M_S
        return (Command("move_tool", payload, f"move {_hand_text((mover,))} {direction} {amount}{how}", motion=True,
                        settle=True, reply="moving", relative=Relative("tool", f"{mover}_tool", offset)),)

    def rms_joint(self, ch: list[Any]) -> tuple[Command, ...]:
        joint, sign, magnitude = ch[1], ch[2], ch[3]
        if magnitude[0] != "angle":
            raise Refusal(f"a joint turns by degrees, not {magnitude[2]}", "joints turn by degrees")
        self._arm_still("rms")
        delta = magnitude[1] * (1 if sign == "plus" else -1)
        words = f"rms {self.v.spoken('rms_joint', joint)} {sign} {_number_text(magnitude[1] / DEG)} degrees"
        return (Command("joint_target", {"joint": joint}, words, motion=True, settle=True, reply="moving",
                        relative=Relative("joint", joint, (delta,))),)

    def fly_to(self, ch: list[Any]) -> tuple[Command, ...]:
        site = ch[-1]
        info = self.c.info
        pose = info.sites.get(site) if info is not None else None
        if pose is None:
            raise Refusal(f"no site {site} in fts/info", "unknown site")
        mode = self._mode("rms")
        if mode is not None and mode != "auto_sequence":
            raise Refusal(f"fly-to needs the RMS in auto sequence, not {mode.replace('_', ' ')}; say 'mode rms "
                          "auto sequence' first", "the RMS is not in auto sequence")
        words = f"fly to {self.v.spoken('site', site)}"
        return (Command("fly_to", {"position": list(pose[:3]), "quat": list(pose[3:])}, words, motion=True,
                        settle=True, reply="flying"),)

    def procedure(self, ch: list[Any]) -> tuple[Command, ...]:
        action = str(ch[0])
        name = ch[-1] if len(ch) == 3 else None
        spoken = f" {self.v.spoken('procedure', name)}" if name else ""
        if action == "run":
            return (Command("procedure", {"action": "start", "name": name}, f"run procedure{spoken}", motion=True,
                            reply="running procedure"),)
        if action in ("review", "select"):
            return (Command(action, {"name": name}, f"{action} procedure{spoken}", local=True,
                            reply=f"{action} procedure{spoken}"),)
        state = self.c.state
        run = state.procedure if state is not None else None
        if run is None:
            raise Refusal(f"no procedure to {action}", f"no procedure to {action}")
        # Pause and abort stop motion: at once. Resume moves the arm again, so it waits for "execute".
        return (Command("procedure", {"action": action, "name": run.name}, f"{action} procedure",
                        motion=action == "resume", reply=f"{action} acknowledged"),)

    def confirm(self, ch: list[Any]) -> tuple[Command, ...]:
        # The procedure's own confirmation point (PROC page CONFIRM): it is itself the operator's "execute".
        state = self.c.state
        run = state.procedure if state is not None else None
        if run is None:
            raise Refusal("no procedure waits for a confirmation", "nothing to confirm")
        return (Command("procedure", {"action": "confirm", "name": run.name}, "confirm", reply="confirmed"),)

    def authority(self, ch: list[Any]) -> tuple[Command, ...]:
        first, words = str(ch[0]), [str(c) for c in ch if isinstance(c, Token)]
        action = {"take": "takeover" if "over" in words else "request", "request": "request"}.get(first, first)
        payload: dict[str, Any] = {"action": action}
        function = next((c for c in ch if not isinstance(c, Token)), None)
        meaning = f"{action} authority"
        if function is not None:
            if not AUTHORITY_FUNCTIONS:
                raise Refusal(f"this robot side takes authority as a whole, not by function ({function}); say "
                              "'take authority'", "authority is not split by function")
            payload["functions"] = [function]
            meaning += f" {_arm_text(function) if function in FTS_ARMS else function}"
        return (Command("authority", payload, meaning, reply=f"authority {action}"),)

    def acknowledge(self, ch: list[Any]) -> tuple[Command, ...]:
        return (Command("ack", {}, "acknowledge caution and warning", local=True, reply="acknowledged"),)

    def tare(self, ch: list[Any]) -> tuple[Command, ...]:
        sensor = ch[1] if len(ch) > 1 else "all"
        payload = {} if sensor == "all" else {"sensor": sensor}
        words = f"tare {_arm_text(sensor) if sensor in FTS_ARMS else sensor}"
        return (Command("tare", payload, words, reply="tare acknowledged"),)

    # --- connectives ----------------------------------------------------------------------------------------
    def on_contact(self, ch: list[Any]) -> bool:
        return True

    def branch(self, ch: list[Any]) -> Branch:
        if len(ch) == 2:
            return Branch(ch[1], on_contact=True)
        return Branch(ch[0])

    def parallel(self, ch: list[Any]) -> tuple[Branch, ...]:
        return tuple(c for c in ch if isinstance(c, Branch))

    def sequence(self, ch: list[Any]) -> Plan:
        groups = tuple(c for c in ch if isinstance(c, tuple))
        plan = Plan(self.text, "commands", groups)
        if plan.stop and len(plan.commands) > 1:
            raise Refusal("stop is said alone: it acts at once and drops everything else", "say stop alone")
        for group in groups:
            verbs = [c for b in group for c in b.commands if c.local or c.verb == "procedure"]
            if verbs and any(b.on_contact for b in group):
                raise Refusal("on contact waits to move an arm; station functions act at once", "not on contact")
        return plan

    def execute(self, ch: list[Any]) -> Plan:
        return Plan(self.text, "execute")

    def cancel(self, ch: list[Any]) -> Plan:
        return Plan(self.text, "cancel")

    def start(self, ch: list[Any]) -> Plan:
        return ch[0]

    # --- checks against the arms' modes -----------------------------------------------------------------------
    def _mode(self, arm: str) -> str | None:
        state = self.c.state
        return state.mode.get(arm) if state is not None else None

    def _arm_still(self, arm: str) -> None:
        """A joint is moved by voice only with its arm in hold: in another mode the mode's controller owns the
        joints (a master, the hand controllers, a procedure), and a target would fight it."""
        if self.c.state is not None and self.c.state.estop:
            raise Refusal("the emergency stop is latched: say reset first", "emergency stop latched")
        mode = self._mode(arm)
        if mode is not None and mode not in ("hold", "stow" if arm != "rms" else "hold"):
            raise Refusal(f"{_arm_text(arm)} is in {mode.replace('_', ' ')}: a joint is moved by voice in hold; "
                          f"say 'freeze {_arm_text(arm).split()[0]}' first", f"{_arm_text(arm)} is not in hold")

    def _limits(self, joint: str) -> tuple[float, float]:
        info = self.c.info
        found = next((j for j in info.joints if j.name == joint), None) if info is not None else None
        if found is None:
            raise Refusal(f"no limits of {joint} known yet (fts/info)", "no joint information")
        return found.lower, found.upper


def _infinitive(verb: str) -> str:
    if verb.endswith("ing"):
        stem = verb[:-3]
        return {"rotat": "rotate", "rais": "raise", "lower": "lower"}.get(stem, stem)
    return verb


def _arm_text(arm: str) -> str:
    return {"fts_left": "left arm", "fts_right": "right arm", "rms": "rms"}.get(arm, arm)


def _arms_text(arms: Sequence[str]) -> str:
    if tuple(arms) == (*FTS_ARMS, "rms"):
        return "all"
    if tuple(arms) == FTS_ARMS:
        return "both arms"
    return " ".join(_arm_text(a) for a in arms)


def _hand_text(arms: Sequence[str]) -> str:
    if len(arms) == 2:
        return "both hands"
    return f"{arms[0].removeprefix('fts_')} hand"


def _limb_text(arms: Sequence[str], part: str) -> str:
    if len(arms) == 2:
        return f"both {part}s"
    return f"{arms[0].removeprefix('fts_')} {part}"


def _number_text(value: float) -> str:
    return f"{value:g}"


__all__ = ["Branch", "Command", "Context", "Language", "Plan", "Refusal", "Relative", "lark"]
