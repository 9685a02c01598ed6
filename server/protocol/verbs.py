"""The command verbs of bus contract v1, each declared once: what it takes, what it replies, who serves it,
whether it needs command authority (and over which functions: :data:`AUTHORITY_RULES`) and whether a station's
predictor models it.

This is the contract half of the registry. The robot side's handlers are registered by verb name in
:mod:`server.bridge.verbs`, which checks at import that every verb served by the robot has exactly one; the
node (``server/bridge/node.py``) and the station's predictor (``workstation_ui/predictor.py``) both dispatch
through it. ``Info.verbs``, ``Info.authority.free_verbs``, the JSON Schemas and the verb table of
``docs/bus.md`` are generated from :data:`VERBS` (``python -m server.protocol.schema --write``).

A spec names its request and reply types and goes through :mod:`server.protocol.codec` to decode and
encode them, so it does not care how a type is decoded (a msgspec Struct today).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.protocol.vocabulary import ARM_FUNCTIONS, AUTHORITY_FUNCTIONS, INPUT_FUNCTIONS

ServedBy = Literal["robot", "station", "procedures", "player"]
"""Who answers ``<prefix>/station/<id>/cmd/<verb>``: the robot side's node, station ``<id>`` itself (its
``pdp_press``), the procedure service or a recording's player (``replay``, docs/recording.md). Every other server
declines the request (docs/bus.md)."""


@dataclass(frozen=True)
class VerbSpec:
    """One command verb.

    Args:
        name: The verb, the last chunk of ``<prefix>/station/<id>/cmd/<verb>``.
        request: The type its payload decodes to (without ``discretes``, which any verb but a station's
            may carry and the dispatcher takes off first).
        reply: The type of the fields beside ``"ok": true`` in a successful reply.
        served_by: Who answers it.
        free: Needs no command authority (stopping is everyone's right, negotiating authority must be
            possible without it, asking for video changes no robot state).
        predicted: A station's predictor applies it to its local model; the others change nothing the
            predictor models (lights, the link, authority) or are not the robot's. ``camera_ptz`` is predicted:
            the head camera's pan and tilt move its neck joints.
        payload: The payload column of the verb table in docs/bus.md (markdown).
        effect: Its "reply on success" column (markdown).
    """

    name: str
    request: type
    reply: type
    served_by: ServedBy = "robot"
    free: bool = False
    predicted: bool = False
    payload: str = ""
    effect: str = ""

    @property
    def carries_discretes(self) -> bool:
        """A station's backup-switch flags may ride in the command block (seed WH-28); a station's own verb
        (``pdp_press``) is read strictly and takes none."""
        return self.served_by != "station"

    def decode(self, body: Any) -> Any:
        """Validates an already-parsed payload (``discretes`` taken off) as the request type.

        Raises:
            ProtocolError: Naming the field and the problem.
        """
        return codec.from_data(self.request, body)

    def reply_data(self, reply: Any) -> dict[str, Any]:
        """The reply's fields as plain data, for ``messages.Reply(ok=True, data=...)``.

        Raises:
            TypeError: If ``reply`` is not of this verb's reply type (a handler bug, not bad input).
        """
        if not isinstance(reply, self.reply):
            raise TypeError(f"{self.name} replies {self.reply.__name__}, the handler returned {type(reply).__name__}")
        data = codec.to_data(reply)
        assert isinstance(data, dict)
        return data


_VERBS: dict[str, VerbSpec] = {}
VERBS: Mapping[str, VerbSpec] = MappingProxyType(_VERBS)  # read-only: register() is the one way in
"""Every verb of the contract, in the order ``fts/info`` and docs/bus.md list them."""


def register(spec: VerbSpec) -> VerbSpec:
    """Adds a verb to the contract; returns it.

    Raises:
        ValueError: If the verb is already declared, or its name cannot be a key chunk.
    """
    if spec.name in _VERBS:
        raise ValueError(f"verb {spec.name!r} is already declared")
    if not spec.name or "/" in spec.name or "*" in spec.name:
        raise ValueError(f"verb {spec.name!r} is not a single key chunk")
    _VERBS[spec.name] = spec
    return spec


def unregister(name: str) -> None:
    """Takes a verb out again (for tests that declare a toy verb).

    Raises:
        KeyError: For a verb that is not declared.
    """
    del _VERBS[name]


def served_by(who: ServedBy) -> tuple[str, ...]:
    """The verbs ``who`` answers, in registry order."""
    return tuple(name for name, spec in _VERBS.items() if spec.served_by == who)


def robot_verbs() -> tuple[str, ...]:
    """The verbs the robot side's node answers: ``fts/info`` ``verbs``."""
    return served_by("robot")


def declined_by_robot(verb: str) -> bool:
    """Whether another server answers ``verb``, so the robot side declines it (exactly one reply)."""
    spec = _VERBS.get(verb)
    return spec is not None and spec.served_by != "robot"


def decode_station_request(verb: str, key: str, payload: bytes, station_id: str) -> Any:
    """A request to station ``station_id``'s own verb (``pdp_press``, ``experiment``), heard on its own key
    ``key``: the payload's ``station`` may be left out (the key says who), and must be this station if given.

    Raises:
        ProtocolError: For a payload that does not decode as the verb's request, or that names another station.
        KeyError: For a verb that is not a station's own (a bug of the caller's, not bad input).
    """
    spec = _VERBS[verb]
    if spec.served_by != "station":
        raise KeyError(f"{verb!r} is not a station's own verb")
    body = codec.loads(payload) if payload.strip() else {}
    if isinstance(body, dict):
        body.setdefault("station", station_id)
    request = codec.from_data(spec.request, body)
    if request.station != station_id:
        raise ProtocolError(f"station {request.station!r} in the payload is not the station of the key {key} "
                            f"({station_id!r})")
    return request


def free_verbs() -> tuple[str, ...]:
    """The verbs that need no command authority: ``fts/info`` ``authority.free_verbs``."""
    return tuple(name for name, spec in _VERBS.items() if spec.free)


def is_free(verb: str) -> bool:
    spec = _VERBS.get(verb)
    return spec is not None and spec.free


def commands() -> dict[str, type]:
    """Verb to request type, for every verb (what ``messages.COMMANDS`` was)."""
    return {name: spec.request for name, spec in _VERBS.items()}


# --- the verbs (docs/bus.md, "Commands"; the table there is generated from these) --------------------------

register(VerbSpec(
    "estop", msg.Estop, msg.EstopReply, free=True, predicted=True, payload="`{}`",
    effect='`{"ok": true, "estop": true}`; brakes every joint and latches; every arm goes to hold'))
register(VerbSpec(
    "reset", msg.Reset, msg.EstopReply, predicted=True, payload="`{}`",
    effect='`{"ok": true, "estop": false}`; clears the latch, arms stay in hold where they are'))
register(VerbSpec(
    "joint_target", msg.JointTarget, msg.JointTargetReply, predicted=True,
    payload='`{"joint": NAME, "q": RAD}`',
    effect='`{"ok": true, "joint": NAME, "q": RAD}`; the joint slews there at its rate limit'))
register(VerbSpec(
    "camera_ptz", msg.CameraPtz, msg.CameraPtzReply, predicted=True,  # the head camera's pan/tilt move its neck
    payload='`{"camera": NAME, "pan": DEG?, "tilt": DEG?, "fovy": DEG?}`, any non-empty subset',
    effect='`{"ok": true, "camera": NAME, "pan": DEG, "tilt": DEG, "fovy": DEG}` (the whole target); the camera '
           'slews there (`fts_head`: its neck joints do, through their servos)'))
register(VerbSpec(
    "light", msg.LightLevel, msg.LightReply, payload='`{"light": NAME, "level": 0..1}`',
    effect='`{"ok": true, "light": NAME, "level": L}`'))
register(VerbSpec(
    "video_request", msg.VideoRequest, msg.VideoRequestReply, free=True,
    payload='`{"cameras": [NAME, ...], "ttl_s": S}` (ttl default 5, 0 < S <= 60)',
    effect='`{"ok": true, "cameras": [...], "ttl_s": S, "rate_hz", "width", "height"}`'))
register(VerbSpec(
    "discretes", msg.SetDiscretes, msg.DiscretesReply, payload='`{"discretes": {NAME: BOOL, ...}}`',
    effect='`{"ok": true, "discretes": {...}}`; merges the flags and does nothing else'))
register(VerbSpec(
    "mode", msg.SetMode, msg.ModeReply, predicted=True,
    payload='`{"arm": "fts_left"\\|"fts_right"\\|"rms", "mode": NAME}`',
    effect='`{"ok": true, "arm", "mode"}`; bumpless: the arm holds where its setpoints are. RMS `orbiter_loaded` '
           '(and `payload`) use the loaded rate limits (seed ES-03). `direct_drive` and `backup_drive` are '
           'refused unless the same command block carries `discretes` `direct_drive_enable` / '
           '`backup_drive_enable` true (or the last accepted block did). Modes not in `fts/info` '
           '`modes_available` are refused with the reason'))
register(VerbSpec(
    "hand_controller", msg.HandController, msg.HandControllerReply, predicted=True,
    payload='`{"arm"?, "frame"?, "camera"?, "scale"?}`, any subset',
    effect='`{"ok": true, "arm", "frame", "camera", "scale"}` (the whole setting); moves nothing, so it is '
           'accepted during an emergency stop. `frame: "camera"` needs a camera (the viewing camera)'))
register(VerbSpec(
    "shaping", msg.ShapingCommand, msg.ShapingState, predicted=True,
    payload='`{"shaper"?: "off"\\|"zv"\\|"zvd"\\|"ei"\\|"digital", "freq_hz"?: HZ, "auto"?: true, "zeta"?, '
            '"option"?: "joint"\\|"cartesian"}`',
    effect='`{"ok": true, "shaper", "auto", "freq_hz", "zeta", "option", "duration_s", "impulses", "mode_hz"}`; '
           'RMS command shaping (seed SS-01..SS-10): one sequence on all joints; refused while the RMS moves; '
           'direct and backup drive are never shaped'))
register(VerbSpec(
    "input_source", msg.InputSourceCommand, msg.InputSourceReply,
    payload='`{"source": "STATION/SOURCE"\\|null, "devices"?: [DEVICE, ...]}` (devices default: all the sender '
            'may drive)',
    effect='`{"ok": true, "selected": {DEVICE: SOURCE\\|null}}`; only that source drives those devices (null: the '
           'first source to stream after a device was idle); cleared when the holder of a device\'s authority '
           'function changes; see [Input ownership](#input-ownership)'))
register(VerbSpec(
    "fly_to", msg.FlyToCommand, msg.FlyToReply, predicted=True,
    payload='`{"position": [x, y, z], "quat": [w, x, y, z]}`, world frame',
    effect='`{"ok": true, "position", "status": "flying"}`; RMS in `auto_sequence` only; refused for a non-unit '
           'quaternion or a target beyond the 10.7 m (35 ft, TR-02) reach envelope from the shoulder'))
register(VerbSpec(
    "authority", msg.AuthorityCommand, msg.AuthorityReply, free=True,
    payload='`{"station": ID, "action": "request"\\|"release"\\|"grant"\\|"deny"\\|"takeover", "functions"?: '
            '["rms", "fts_left", "fts_right", "cameras"]}` (functions default all four)',
    effect='`{"ok": true, "holder", "outcome", "pending", "functions", "holders", "pending_functions"}`; each '
           'function on its own; see [Command authority](#command-authority)'))
register(VerbSpec(
    "link", msg.LinkCommand, msg.LinkReply,
    payload='`{"delay_up_s"?, "delay_down_s"?, "jitter_s"?, "loss"?, "video_bps"?}`',
    effect='`{"ok": true, ...}` the whole link setting; see [The link](#the-link)'))
register(VerbSpec(
    "move_tool", msg.MoveTool, msg.MoveToolReply, predicted=True,
    payload='`{"arm": "fts_left"\\|"fts_right", "position": [3], "quat": [w, x, y, z], "frame": "world"\\|SITE, '
            '"until_contact"?: N, "max_speed"?: M/S, "comply"?: {"stiffness"?: [6], "damping"?: [6]}}`',
    effect='`{"ok": true, "arm", "position" (world), "status": "flying"}`; the arm must be in `auto`; the tool '
           'flies there rate limited (1 mm / 0.5 deg arrival); with `until_contact` it is a guarded move that stops '
           'once the wrist sensor reads that much force (tared as it starts); with `comply` the tool is compliant '
           'for this move (an insertion); `fts/state` `goals[arm]` reports `flying`, `settling`, `arrived`, '
           '`contact` (stopped on force: the guarded threshold, or the load limit), `stalled` (no progress for '
           '10 s) or `blocked` (a clearance rule stopped it); the arm then holds'))
register(VerbSpec(
    "grasp", msg.GraspCommand, msg.GraspReply, predicted=True,
    payload='`{"arm", "object": "oru"\\|"oru_spare"}`',
    effect='`{"ok": true, "arm", "object"}`; refused unless the handle is within 4 cm of the tool (between the '
           'fingers); closes the gripper and activates the grasp weld at the current relative pose '
           '(`server/sim/grasp.py`)'))
register(VerbSpec(
    "release", msg.GraspCommand, msg.ReleaseReply, predicted=True, payload='`{"arm"}`',
    effect='`{"ok": true, "arm", "released": OBJECT\\|null}`; opens the gripper and drops the weld'))
register(VerbSpec(
    "tare", msg.TareCommand, msg.TareReply,
    payload='`{"sensor"?: "fts_left"\\|"fts_right"\\|"rms"}` (all when absent)',
    effect='`{"ok": true, "sensors", "bias"}`; the sensor\'s reading now becomes its bias, so it reads zero; see '
           '[Force and torque](#force-and-torque)'))
register(VerbSpec(
    "comply", msg.ComplyCommand, msg.ComplianceState, predicted=True,
    payload='`{"arm": "fts_left"\\|"fts_right", "on": BOOL, "stiffness"?: [6], "damping"?: [6]}` (tool frame: N/m '
            'then N m/rad; N s/m then N m s/rad)',
    effect='`{"ok": true, "on", "active", "stiffness", "damping", "offset"}`; the COMPLY switch: the arm\'s tool '
           'yields to what it touches (admittance) in every Cartesian mode; see [Force and torque](#force-and-torque)'))
register(VerbSpec(
    "procedure", msg.ProcedureCommand, msg.ProcedureReply, served_by="procedures",
    payload='`{"action": "list"\\|"start"\\|"pause"\\|"resume"\\|"abort"\\|"confirm"\\|"status", "name"?}`',
    effect='answered by the procedure service: `{"ok": true, "status": {...}}` (`list`: `{"procedures": [{name, '
           'title, purpose, bay, preconditions, steps}]}`); a refused start says which precondition failed and why '
           '([procedures.md](procedures.md))'))
register(VerbSpec(
    "pdp_press", msg.PdpPress, msg.PdpPressReply, served_by="station",
    payload='`{"station": ID, "row": R, "col": C}` (from 0, row 0 at the top)',
    effect='answered by station ID only: `{"ok": true, "page": PAGE}`; see [Stations](#stations)'))
register(VerbSpec(
    "experiment", msg.ExperimentCommand, msg.ExperimentStatus, served_by="station",
    payload='`{"action": "load"\\|"start"\\|"rate"\\|"abort"\\|"key"\\|"input"\\|"status", "protocol"?, "toml"?, '
            '"subject"?, "rating"?: "satisfactory"\\|"marginal"\\|"unsatisfactory", "comment"?, "key"?: "-"\\|"+", '
            '"value"?: -1..1}`',
    effect='answered by station ID only: `{"ok": true, "phase", "run", "runs", "condition", "results", ...}` '
           '(`ExperimentStatus`); see [experiments.md](experiments.md)'))
register(VerbSpec(
    "replay", msg.ReplayCommand, msg.ReplayStatus, served_by="player",
    payload='`{"action": "play"\\|"pause"\\|"seek"\\|"speed"\\|"status", "t"?: S, "speed"?: 0.25..8}`',
    effect='answered by the player of a recording (`fts-workstation replay`, `fts-client play`): `{"ok": true, '
           '"file", "duration_s", "position_s", "playing", "speed", "events"}`; see [recording.md](recording.md)'))
register(VerbSpec(
    "say", msg.SayCommand, msg.SayReply, served_by="station",
    payload='`{"text": SENTENCE}` (at most 500 characters) or `{"run": N}`',
    effect='answered by station ID only: `{"ok": true, "run", "heard", "meaning", "state", "finished", "replies", '
           '"spoken", "pending"}`; runs the sentence in that station\'s model as its command line does (a motion '
           'waits for `{"text": "execute"}`); a sentence that does not parse or is unsafe is `ok: false` with the '
           'reason and sends nothing; see [voice.md](voice.md)'))


# --- command authority by function (seed WH-05, SW-14; docs/bus.md, "Command authority") --------------------


@dataclass(frozen=True)
class Needs:
    """The authority functions a command needs (:data:`~server.protocol.vocabulary.AUTHORITY_FUNCTIONS`): all of
    them, or with ``any_of`` one of them. Empty: the request names nothing the rule can place (an unknown arm or
    joint), and the handler refuses it for what it is."""

    functions: tuple[str, ...]
    any_of: bool = False


Rule = Callable[[Any, str], Needs]
"""``rule(request, hc_arm) -> Needs``: from the decoded request and the arm the hand controllers fly now."""

WHOLE = Needs(AUTHORITY_FUNCTIONS)
ANY_ARM = Needs(ARM_FUNCTIONS, any_of=True)
_JOINT_PREFIXES = (("rms_", "rms"), ("fts_left_", "fts_left"), ("fts_right_", "fts_right"), ("fts_head_", "cameras"))


def arm_needs(arm: str | None) -> Needs:
    return Needs((arm,)) if arm in ARM_FUNCTIONS else Needs(())


def joint_function(joint: str) -> str | None:
    """The function that moves ``joint`` (the FTS head's neck points the head cameras: ``cameras``)."""
    return next((function for prefix, function in _JOINT_PREFIXES if joint.startswith(prefix)), None)


def input_function(device: str, hc_arm: str) -> str | None:
    """The function whose holder may drive ``device`` (``thc``/``rhc``: the arm the hand controllers fly)."""
    return hc_arm if device in ("thc", "rhc") else INPUT_FUNCTIONS.get(device)


def _fixed(needs: Needs) -> Rule:
    return lambda request, hc_arm: needs


def _joint(request: Any, hc_arm: str) -> Needs:
    function = joint_function(request.joint)
    return Needs((function,) if function else ())


def _arm(request: Any, hc_arm: str) -> Needs:
    return arm_needs(request.arm)


def _hand_controller(request: Any, hc_arm: str) -> Needs:
    return arm_needs(request.arm or hc_arm)


def _tare(request: Any, hc_arm: str) -> Needs:
    return arm_needs(request.sensor) if request.sensor is not None else Needs(ARM_FUNCTIONS)


def _input_source(request: Any, hc_arm: str) -> Needs:
    if not request.devices:
        return ANY_ARM  # the handler takes the devices the sender may drive
    functions = dict.fromkeys(f for d in request.devices if (f := input_function(d, hc_arm)) is not None)
    return Needs(tuple(functions))


AUTHORITY_RULES: dict[str, tuple[Rule, str]] = {
    "reset": (_fixed(ANY_ARM), "any one arm function (`rms`, `fts_left`, `fts_right`): it clears the latch for "
                               "every arm and moves none"),
    "joint_target": (_joint, "the joint's: `rms_*` `rms`, `fts_left_*` `fts_left`, `fts_right_*` `fts_right`, "
                             "`fts_head_*` (the head cameras' neck) `cameras`"),
    "camera_ptz": (_fixed(Needs(("cameras",))), "`cameras`"),
    "light": (_fixed(Needs(("cameras",))), "`cameras`"),
    "discretes": (_fixed(Needs(AUTHORITY_FUNCTIONS, any_of=True)),
                  "any one function; each flag counts only from a station that may command a function it concerns"),
    "mode": (_arm, "`arm`'s"),
    "hand_controller": (_hand_controller, "the arm it selects (`arm`), else the arm the hand controllers fly now"),
    "shaping": (_fixed(Needs(("rms",))), "`rms`"),
    "input_source": (_input_source, "the functions of the `devices` (`thc`/`rhc`: the arm the hand controllers fly); "
                                    "without `devices`, any arm function, and it selects the devices the sender may "
                                    "drive"),
    "fly_to": (_fixed(Needs(("rms",))), "`rms`"),
    "link": (_fixed(WHOLE), "all four (the link is everyone's)"),
    "move_tool": (_arm, "`arm`'s"),
    "grasp": (_arm, "`arm`'s"),
    "release": (_arm, "`arm`'s"),
    "tare": (_tare, "`sensor`'s arm; without `sensor` (every sensor) all three arm functions"),
    "comply": (_arm, "`arm`'s"),
}
"""Per robot-served verb that needs authority: which functions a request needs, and the rule in words (``fts/info``
``authority.rules``, the verb table of docs/bus.md). A verb without an entry needs all four functions."""
WHOLE_RULE = "all four (the whole station)"


def needs_of(verb: str, request: Any, hc_arm: str) -> Needs:
    """The functions ``request`` (decoded, of ``verb``) needs; none for a free verb or one another server answers."""
    spec = _VERBS.get(verb)
    if spec is None or spec.free or spec.served_by != "robot":
        return Needs(())
    rule = AUTHORITY_RULES.get(verb)
    return rule[0](request, hc_arm) if rule is not None else WHOLE


def authority_rule(verb: str) -> str:
    """``verb``'s authority rule in words: ``no`` for a verb that needs none."""
    spec = _VERBS[verb]
    if spec.free or spec.served_by != "robot":
        return "no"
    rule = AUTHORITY_RULES.get(verb)
    return rule[1] if rule is not None else WHOLE_RULE
