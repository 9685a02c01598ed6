"""The robot side's half of the verb registry: one handler per robot-served verb of
:data:`server.protocol.verbs.VERBS`, and one applier per input device of ``messages.INPUTS``.

Both the robot side's node (``server/bridge/node.py``) and a station's predictor
(``workstation_ui/predictor.py``, on its local model) dispatch through :func:`execute` and
:data:`INPUT_APPLY`, so a command is decoded, validated and applied the same way on both sides of the link.
At import, :func:`check_registry` fails if a robot-served verb has no handler or a handler has no verb.

A new robot-side verb: its request and reply types in ``server/protocol/messages.py``, its
:class:`~server.protocol.verbs.VerbSpec` in ``server/protocol/verbs.py``, its ``@handler`` here, one accepted
command in ``tests/test_server/test_verbs.py``; then ``python -m server.protocol.schema --write`` for the
schemas and the docs/bus.md table. Neither the node nor the predictor changes.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, TypeVar

from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from server.protocol.keys import FULL_SOURCE_ID, ID_PATTERN
from server.protocol.vocabulary import CONTINGENCY_ENABLE, DISCRETE_NAME, MASTER_DEVICES
from server.sim.exceptions import ModeUnavailableError
from server.sim.loop import SimLoop

if TYPE_CHECKING:
    from server.bridge.authority import Authority
    from server.bridge.inputs import InputOwnership
    from server.bridge.video import VideoFeed
    from server.link.model import LinkModel


def _nothing() -> None:
    return None


@dataclass(frozen=True)
class VerbContext:
    """What a handler may use: the loop it commands, the backup-switch flags it judges the command with
    (those in the command block, else the last accepted ones), and the robot side's services a few verbs
    need. A station's predictor has none of the services; the verbs it models use none.

    Args:
        loop: The sim loop (the robot's, or the predictor's local model).
        discretes: The flags in force for this command (a contingency mode needs its enable on).
        authority: Command authority, for ``authority``.
        video: The video feed, for ``video_request``.
        link: The simulated link, for ``link``.
        rebuild_info: Re-publishes ``fts/info`` after a verb changed what it reports (``link``).
        monotonic: Clock for authority timeouts.
        inputs: Who drives each input device, for ``input_source``.
    """

    loop: SimLoop
    discretes: Mapping[str, bool] = field(default_factory=dict)
    authority: Authority | None = None
    video: VideoFeed | None = None
    link: LinkModel | None = None
    rebuild_info: Callable[[], None] = _nothing
    monotonic: Callable[[], float] = time.monotonic
    inputs: InputOwnership | None = None


@dataclass(frozen=True)
class Outcome:
    """A command applied: the reply's fields and the ``discretes`` its block carried (None: none)."""

    data: dict[str, Any]
    discretes: dict[str, bool] | None


class UnknownVerbError(ProtocolError):
    """A verb the robot side does not serve."""


Handler = Callable[[VerbContext, Any], Any]
"""``handler(ctx, request) -> reply``: applies a decoded request; raises ``ProtocolError`` or ``SimError``
(with the reason) to refuse it, having changed nothing."""
H = TypeVar("H", bound=Handler)

_HANDLERS: dict[str, Handler] = {}
HANDLERS: Mapping[str, Handler] = MappingProxyType(_HANDLERS)
"""Verb to the robot side's handler (read-only: :func:`handler` is the one way in)."""


def register_handler(verb: str, fn: Handler) -> None:
    """Registers the robot side's handler of ``verb``.

    Raises:
        ValueError: If ``verb`` is not declared in the contract, is not served by the robot, or already has
            a handler.
    """
    spec = verbs.VERBS.get(verb)
    if spec is None:
        raise ValueError(f"handler for {verb!r}: no such verb in server/protocol/verbs.py")
    if spec.served_by != "robot":
        raise ValueError(f"handler for {verb!r}: the {spec.served_by} serve it, not the robot side")
    if verb in _HANDLERS:
        raise ValueError(f"verb {verb!r} already has a handler: {_HANDLERS[verb].__qualname__}")
    _HANDLERS[verb] = fn


def unregister_handler(verb: str) -> None:
    """Takes a handler out again (for tests that register a toy verb).

    Raises:
        KeyError: For a verb without a handler.
    """
    del _HANDLERS[verb]


def handler(verb: str) -> Callable[[H], H]:
    """Decorator form of :func:`register_handler`."""
    def register(fn: H) -> H:
        register_handler(verb, fn)
        return fn

    return register


def check_registry() -> None:
    """Every robot-served verb has a handler and every handler a robot-served verb; every input device an
    applier and every applier a device.

    Raises:
        RuntimeError: Naming what is missing.
    """
    problems = [f"verb {v!r} has no handler" for v in verbs.robot_verbs() if v not in _HANDLERS]
    problems += [f"handler {v!r} has no robot-served verb" for v in _HANDLERS
                 if v not in verbs.VERBS or verbs.VERBS[v].served_by != "robot"]
    problems += [f"input device {d!r} has no applier" for d in msg.INPUTS if d not in INPUT_APPLY]
    problems += [f"applier {d!r} has no input device" for d in INPUT_APPLY if d not in msg.INPUTS]
    if problems:
        raise RuntimeError("verb registry inconsistent: " + "; ".join(problems))


# --- dispatch -------------------------------------------------------------------------------------------


def lookup(verb: str) -> tuple[verbs.VerbSpec, Handler]:
    """The spec and handler of a robot-served verb.

    Raises:
        UnknownVerbError: Listing the verbs the robot side serves.
    """
    spec = verbs.VERBS.get(verb)
    fn = _HANDLERS.get(verb)
    if spec is None or fn is None:
        raise UnknownVerbError(f"unknown verb {verb!r}; known verbs: {', '.join(verbs.robot_verbs())}")
    return spec, fn


STATION_ID = re.compile(rf"{ID_PATTERN}\Z")
"""A command's ``station``: one key chunk, as in its panel's key, at most 64 characters."""


def station_of(body: object) -> str | None:
    """The ``station`` of a parsed command payload, which must be an object.

    Raises:
        ProtocolError: For a payload that is not an object or a ``station`` that is not a station id.
    """
    if not isinstance(body, dict):
        raise ProtocolError(f"command payload must be a JSON object, got {type(body).__name__}")
    station = body.get("station")
    if station is not None and not isinstance(station, str):
        raise ProtocolError(f"station must be a string, got {type(station).__name__}")
    if station is not None and not STATION_ID.match(station):
        # A station's id is one key chunk (its panel's key holds it); anything else would reach authority
        # messages and logs raw (newlines, bidi controls), so it is refused here.
        raise ProtocolError(f"station: invalid id {station[:64]!r}: use up to 64 letters, digits, '_', '-' or '.'")
    return station


def take_discretes(body: dict[str, Any]) -> dict[str, bool] | None:
    """Takes a command block's ``discretes`` off ``body`` and validates them: up to 32 ``snake_case`` names,
    each true or false (seed WH-28).

    Raises:
        ProtocolError: Naming the bad flag.
    """
    obj = body.pop("discretes", None)
    if obj is None:
        return None
    flags = codec.from_data(dict[str, bool], obj)
    if len(flags) > msg.MAX_DISCRETES:
        raise ProtocolError(f"discretes: at most {msg.MAX_DISCRETES} flags, got {len(flags)}")
    for name in flags:
        if not DISCRETE_NAME.match(name):
            raise ProtocolError(f"discretes: invalid name {name!r} (lower-case letters, digits, '_')")
    return flags


def execute(ctx: VerbContext, verb: str, body: object) -> Outcome:
    """Decodes, validates and applies one command: the one path of the node and the predictor. Command
    authority is the caller's (the node checks it first; a predictor has none). ``body`` is the parsed
    payload; its ``discretes`` are taken off it, so what remains is what the command log shows.

    Raises:
        UnknownVerbError: For a verb the robot side does not serve.
        ProtocolError: For a malformed payload, or a refusal by a robot-side service.
        SimError: For a refusal by the sim (unknown name, out of range, emergency stop, ...).
    """
    return apply(ctx, prepare(verb, body))


@dataclass(frozen=True)
class Prepared:
    """A command decoded and validated, not yet applied: the node judges its authority from ``request`` in
    between (:func:`server.protocol.verbs.needs_of`)."""

    verb: str
    request: Any
    discretes: dict[str, bool] | None


def prepare(verb: str, body: object) -> Prepared:
    """The first half of :func:`execute`: decodes ``body`` (its ``discretes`` taken off it) as ``verb``'s request.

    Raises:
        UnknownVerbError: For a verb the robot side does not serve.
        ProtocolError: For a malformed payload.
    """
    spec, _ = lookup(verb)
    station_of(body)
    assert isinstance(body, dict)
    discretes = take_discretes(body)
    return Prepared(verb, spec.decode(body), discretes)


def apply(ctx: VerbContext, prepared: Prepared) -> Outcome:
    """The second half of :func:`execute`: applies a prepared command.

    Raises:
        ProtocolError: For a refusal by a robot-side service.
        SimError: For a refusal by the sim.
    """
    spec, fn = lookup(prepared.verb)
    if prepared.discretes is not None:
        # A handler judges the command with the flags it carries (a contingency mode needs its enable switch
        # on in the same block that asks for it).
        ctx = dataclasses.replace(ctx, discretes=prepared.discretes)
    return Outcome(spec.reply_data(fn(ctx, prepared.request)), prepared.discretes)


# --- inputs: device -> applier on the loop (samples are messages.INPUTS types) -----------------------------


def _minimaster(arm: str) -> Callable[[SimLoop, Any], None]:
    def apply(loop: SimLoop, s: msg.MinimasterInput) -> None:
        loop.teleop_input(arm, s.q, s.freeze, s.grip)  # type: ignore[arg-type]

    return apply


def _thc(loop: SimLoop, s: msg.TranslationInput) -> None:
    loop.hand_input("thc", s.v)  # type: ignore[arg-type]


def _rhc(loop: SimLoop, s: msg.RotationInput) -> None:
    loop.hand_input("rhc", s.w)  # type: ignore[arg-type]


def _rms_joint(loop: SimLoop, s: msg.RmsJointInput) -> None:
    loop.hand_input("rms_joint", [s.rate], joint=s.joint)  # type: ignore[arg-type]


INPUT_APPLY: dict[str, Callable[[SimLoop, Any], None]] = {
    **{device: _minimaster(arm) for arm, device in MASTER_DEVICES.items()},
    "thc": _thc,
    "rhc": _rhc,
    "rms_joint": _rms_joint,
}
"""Input device to what one decoded sample does to the loop (latest wins: one sample per device per tick)."""


def decode_input(device: str, obj: Any) -> Any:
    """Validates a parsed input sample of ``device``.

    Raises:
        ProtocolError: For an unknown device or a malformed sample.
    """
    kind = msg.INPUTS.get(device)
    if kind is None:
        raise ProtocolError(f"unknown input device {device!r}; devices: {', '.join(msg.INPUTS)}")
    return codec.from_data(kind, obj)


# --- the handlers ----------------------------------------------------------------------------------------


@handler("estop")
def _estop(ctx: VerbContext, cmd: msg.Estop) -> msg.EstopReply:
    ctx.loop.emergency_stop()
    return msg.EstopReply(estop=True)


@handler("reset")
def _reset(ctx: VerbContext, cmd: msg.Reset) -> msg.EstopReply:
    ctx.loop.reset()
    return msg.EstopReply(estop=False)


@handler("joint_target")
def _joint_target(ctx: VerbContext, cmd: msg.JointTarget) -> msg.JointTargetReply:
    ctx.loop.set_joint_target(cmd.joint, cmd.q)
    return msg.JointTargetReply(cmd.joint, cmd.q)


@handler("camera_ptz")
def _camera_ptz(ctx: VerbContext, cmd: msg.CameraPtz) -> msg.CameraPtzReply:
    pan, tilt, fovy = ctx.loop.set_camera_ptz(cmd.camera, cmd.pan, cmd.tilt, cmd.fovy)
    return msg.CameraPtzReply(cmd.camera, pan, tilt, fovy)


@handler("light")
def _light(ctx: VerbContext, cmd: msg.LightLevel) -> msg.LightReply:
    return msg.LightReply(cmd.light, ctx.loop.set_light(cmd.light, cmd.level))


@handler("video_request")
def _video_request(ctx: VerbContext, cmd: msg.VideoRequest) -> msg.VideoRequestReply:
    return codec.from_data(msg.VideoRequestReply, _service(ctx.video, "video").request(cmd))


@handler("discretes")
def _discretes(ctx: VerbContext, cmd: msg.SetDiscretes) -> msg.DiscretesReply:
    # The dispatcher merged nothing yet: the flags in force are the block's own (or the last accepted), and
    # an accepted command makes them the robot side's.
    return msg.DiscretesReply(dict(ctx.discretes))


@handler("mode")
def _mode(ctx: VerbContext, cmd: msg.SetMode) -> msg.ModeReply:
    enable = CONTINGENCY_ENABLE.get(cmd.mode) if cmd.arm == "rms" else None
    if enable is not None and not ctx.discretes.get(enable):
        # Seed ES-03: direct and backup drive are hardwired paths; here their panel enable switch (WH-28 backup
        # switches) must be on, as the real ones are armed before use.
        raise ModeUnavailableError(f"{cmd.mode} needs the {enable.upper().replace('_', ' ')} backup switch on")
    ctx.loop.set_mode(cmd.arm, cmd.mode)
    return msg.ModeReply(cmd.arm, cmd.mode)


@handler("hand_controller")
def _hand_controller(ctx: VerbContext, cmd: msg.HandController) -> msg.HandControllerReply:
    hc = ctx.loop.set_hand_controller(cmd.arm, cmd.frame, cmd.camera, cmd.scale)
    return msg.HandControllerReply(hc.arm, hc.frame, hc.camera, hc.scale)  # type: ignore[arg-type]


@handler("shaping")
def _shaping(ctx: VerbContext, cmd: msg.ShapingCommand) -> msg.ShapingState:
    for name in ("freq_hz", "zeta"):
        value = getattr(cmd, name)
        if value is not None and not math.isfinite(value):
            raise ProtocolError(f"{name} must be finite, got {value!r}")
    state = ctx.loop.set_shaping(cmd.shaper, cmd.freq_hz, cmd.auto, cmd.zeta, cmd.option)
    return codec.from_data(msg.ShapingState, state)


@handler("input_source")
def _input_source(ctx: VerbContext, cmd: msg.InputSourceCommand) -> msg.InputSourceReply:
    inputs = _service(ctx.inputs, "input ownership")
    if cmd.source is not None and not FULL_SOURCE_ID.match(cmd.source):
        raise ProtocolError(f"source: {cmd.source[:130]!r} is not a full source id STATION/SOURCE "
                            "(e.g. afd/onscreen; fts/state inputs[device].heard lists the sources heard)")
    devices = cmd.devices
    if not devices and ctx.authority is not None:
        # Without devices: the devices the sender may drive (all of them for the whole-station holder or on an
        # unheld bench), so a station holding one arm's function selects a source for that arm's devices only.
        hc_arm = ctx.loop.rate_modes.hc.arm
        devices = tuple(d for d in inputs.devices
                        if (f := verbs.input_function(d, hc_arm)) is not None and ctx.authority.may(cmd.station, f))
        if not devices:
            raise ProtocolError(f"input_source: station {cmd.station} may drive no input device")
    try:
        inputs.select(cmd.source, devices)
    except KeyError as exc:
        raise ProtocolError(f"devices: {exc.args[0]}") from None
    return msg.InputSourceReply(inputs.selected())


@handler("fly_to")
def _fly_to(ctx: VerbContext, cmd: msg.FlyToCommand) -> msg.FlyToReply:
    target = ctx.loop.set_fly_to(cmd.position, cmd.quat)  # type: ignore[arg-type]
    return msg.FlyToReply(tuple(target.position_world.tolist()), target.status)  # type: ignore[arg-type]


@handler("authority")
def _authority(ctx: VerbContext, cmd: msg.AuthorityCommand) -> msg.AuthorityReply:
    authority = _service(ctx.authority, "command authority")
    if cmd.station is None:  # the node fills it from the key before decoding; a caller that did not is a bug
        raise ProtocolError("authority: no station: send it on <prefix>/station/<id>/cmd/authority")
    acted = authority.decide(cmd.station, cmd.action, ctx.monotonic(), cmd.functions)
    now = ctx.monotonic()
    pending = authority.pending_state(now)
    return msg.AuthorityReply(authority.holder, acted.outcome,
                              codec.from_data(msg.AuthorityPending, pending) if pending is not None else None,
                              acted.functions, dict(authority.holders),
                              {f: codec.from_data(msg.AuthorityPending, p)
                               for f, p in authority.pending_states(now).items()})


@handler("link")
def _link(ctx: VerbContext, cmd: msg.LinkCommand) -> msg.LinkReply:
    from server.link.model import LinkError

    if ctx.link is None:
        raise ProtocolError("this robot side runs without a link model")
    try:
        params = ctx.link.update(delay_up_s=cmd.delay_up_s, delay_down_s=cmd.delay_down_s, jitter_s=cmd.jitter_s,
                                 loss=cmd.loss, video_bps=cmd.video_bps)
    except LinkError as exc:
        raise ProtocolError(str(exc)) from None
    ctx.rebuild_info()
    return msg.LinkReply(**params.as_dict())


@handler("move_tool")
def _move_tool(ctx: VerbContext, cmd: msg.MoveTool) -> msg.MoveToolReply:
    position, quat = ctx.loop.frame_to_world(cmd.frame, cmd.position, cmd.quat)
    comply = (cmd.comply.stiffness, cmd.comply.damping) if cmd.comply is not None else None
    goal = ctx.loop.set_tool_goal(cmd.arm, position, quat, cmd.until_contact, cmd.max_speed,  # type: ignore[arg-type]
                                  comply)
    return msg.MoveToolReply(cmd.arm, tuple(goal.position_world.tolist()), goal.status)  # type: ignore[arg-type]


@handler("tare")
def _tare(ctx: VerbContext, cmd: msg.TareCommand) -> msg.TareReply:
    bias = ctx.loop.tare(cmd.sensor)
    return msg.TareReply(tuple(bias), bias)  # type: ignore[arg-type]


@handler("comply")
def _comply(ctx: VerbContext, cmd: msg.ComplyCommand) -> msg.ComplianceState:
    return msg.ComplianceState(**ctx.loop.set_compliance(cmd.arm, cmd.on, cmd.stiffness, cmd.damping))  # type: ignore[arg-type]


@handler("grasp")
def _grasp(ctx: VerbContext, cmd: msg.GraspCommand) -> msg.GraspReply:
    if cmd.object is None:
        raise ProtocolError('grasp needs "object": the object whose handle is between the fingers')
    ctx.loop.grasp(cmd.arm, cmd.object)
    return msg.GraspReply(cmd.arm, cmd.object)


@handler("release")
def _release(ctx: VerbContext, cmd: msg.GraspCommand) -> msg.ReleaseReply:
    return msg.ReleaseReply(cmd.arm, ctx.loop.release(cmd.arm))


T = TypeVar("T")


def _service(service: T | None, what: str) -> T:
    if service is None:
        raise ProtocolError(f"{what} is not available here")
    return service


check_registry()
