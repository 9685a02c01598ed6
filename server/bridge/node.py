"""SimNode: drains bus commands into the sim loop each tick and publishes telemetry at its own rate."""

from __future__ import annotations

import dataclasses
import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future

from server.bridge.authority import Authority, AuthorityConfig, AuthorityError
from server.bridge.mapping import info_message, state_payload
from server.bridge.video import VideoFeed, VideoSettings
from server.link.bus import LinkedBus
from server.link.model import LinkError, LinkModel
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Request, Sample, Subscription
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys
from server.protocol.vocabulary import CONTINGENCY_ENABLE, DISCRETE_NAME, MASTER_DEVICES
from server.sim.exceptions import ModeUnavailableError, SimError
from server.sim.loop import SimLoop
from server.sim.safety import Caution

_log = logging.getLogger(__name__)

MAX_COMMANDS_PER_TICK = 64
"""A flood of commands is served over several ticks instead of stalling one."""


class SimNode:
    """Connects one :class:`SimLoop` to a :class:`Bus`.

    Bus callbacks only enqueue; :meth:`step` drains the queue at the start of each tick, so a command
    takes effect in the next control tick after it arrives (ARCHITECTURE.md section 8).

    Args:
        loop: The sim loop to drive.
        bus: The bus to serve on.
        keys: Key expressions of the contract.
        state_rate_hz: Telemetry rate, in sim time.
        clock: Wall clock for ``wall_time`` stamps.
        video: Video settings; off (rate 0) by default, since frames need a render thread that only the
            composition root (server/app.py) runs. :attr:`video` routes and hands it render jobs.
        monotonic: Clock for video routing expiry, feed health and authority timeouts.
        authority: Command-authority rules (:mod:`server.bridge.authority`).
        link: The simulated link (``link`` changes it); ``bus`` is then a :class:`LinkedBus` over it.
        link_bus: That linked bus, for its in-flight count.
        procedures: Names of the procedures the procedure service offers, for ``fts/info``.
    """

    def __init__(self, loop: SimLoop, bus: Bus, keys: Keys | None = None, state_rate_hz: float = 60.0,
                 clock: Callable[[], float] = time.time, video: VideoSettings | None = None,
                 monotonic: Callable[[], float] = time.monotonic, authority: AuthorityConfig | None = None,
                 link: LinkModel | None = None, link_bus: LinkedBus | None = None,
                 procedures: tuple[str, ...] = ()) -> None:
        self.loop = loop
        self.bus = bus
        self.keys = keys or Keys()
        self.state_rate_hz = state_rate_hz
        self._clock = clock
        self._requests: queue.SimpleQueue[Request] = queue.SimpleQueue()
        self._handlers: dict[str, Callable[[dict], dict]] = {
            "estop": self._estop,
            "reset": self._reset,
            "joint_target": self._joint_target,
            "camera_ptz": self._camera_ptz,
            "light": self._light,
            "video_request": self._video_request,
            "discretes": self._set_discretes,
            "mode": self._mode,
            "hand_controller": self._hand_controller,
            "fly_to": self._fly_to,
            "authority": self._authority,
            "link": self._link,
            "move_tool": self._move_tool,
            "grasp": self._grasp,
            "release": self._release,
        }
        self.seq = 0
        self.log_seq = 0
        self.extra_diagnostics: Callable[[], dict[str, object]] | None = None
        self.procedure: dict[str, object] | None = None
        self._local_listeners: list[Callable[[bytes], None]] = []
        self._local_procedures = False
        self.procedures: tuple[str, ...] = procedures
        self.authority = Authority(authority or AuthorityConfig())
        self._monotonic = monotonic
        self._heard: dict[str, float] = {}  # station -> when its panel or heartbeat last arrived
        self.discretes: dict[str, bool] = {}
        self._incoming_discretes: dict[str, bool] = {}
        self._inputs: dict[str, bytes] = {}
        self._inputs_lock = threading.Lock()
        self.rejected: Counter[str] = Counter()
        self._next_publish = loop.sim_time
        self.video = VideoFeed(bus, self.keys, video or VideoSettings(rate_hz=0.0), loop.world.cameras,
                               clock=monotonic, wall_clock=clock)
        self._next_video = loop.sim_time
        self.link = link
        self._link_bus = link_bus
        self._info = b""
        self._rebuild_info()
        self._subs: list[Subscription] = [
            bus.serve(self.keys.cmd_any, self._requests.put),
            bus.serve(self.keys.info, lambda req: req.reply(self._info)),
            bus.serve(self.keys.diagnostics, self._serve_diagnostics),
            bus.subscribe(self.keys.input_any, self._on_input),
            bus.subscribe(self.keys.station_any("panel"), self._on_station),
            bus.subscribe(self.keys.station_any("alive"), self._on_station),
            bus.subscribe(self.keys.procedure_status, self._on_procedure),
        ]

    def _on_input(self, sample: Sample) -> None:
        # Hand-controller streams are latest-wins: a flood costs one decode per device per tick.
        with self._inputs_lock:
            self._inputs[sample.key] = sample.payload

    def _rebuild_info(self) -> None:
        link = self.link.params.as_dict() if self.link is not None else None
        self._info = codec.encode(info_message(self.loop, tuple(self._handlers), self.state_rate_hz,
                                               self.video.info(), self.authority.config, link,
                                               self.procedures))

    def _link_state(self) -> dict[str, float] | None:
        if self.link is None:
            return None
        out: dict[str, float] = dict(self.link.params.as_dict())
        out["in_flight"] = self._link_bus.in_flight if self._link_bus is not None else 0
        return out

    def _link(self, body: dict) -> dict:
        cmd = codec.from_data(msg.LinkCommand, body)
        if self.link is None:
            raise ProtocolError("this robot side runs without a link model")
        try:
            params = self.link.update(delay_up_s=cmd.delay_up_s, delay_down_s=cmd.delay_down_s,
                                      jitter_s=cmd.jitter_s, loss=cmd.loss, video_bps=cmd.video_bps)
        except LinkError as exc:
            raise ProtocolError(str(exc)) from None
        self._rebuild_info()
        return params.as_dict()

    def diagnostics(self) -> dict[str, object]:
        """Counters a maintainer or safety officer reads on ``<prefix>/diagnostics``: refused messages per
        reason, state and command-log sequence numbers, plus whatever the composition root adds (pacing)."""
        out: dict[str, object] = {"rejected": dict(self.rejected), "state_seq": self.seq, "log_seq": self.log_seq,
                                  "sim_time": self.loop.sim_time, "authority": self.authority.holder}
        if self.link is not None:
            out["link_lost"] = dict(self.link.lost)
            out["video_dropped_by_link"] = self.link.video_dropped
        if self.extra_diagnostics is not None:
            out.update(self.extra_diagnostics())
        return out

    def _serve_diagnostics(self, request: Request) -> None:
        # Read from a bus thread: counters may be a tick stale, never inconsistent enough to matter.
        try:
            request.reply(codec.dumps(self.diagnostics()))
        except (RuntimeError, ProtocolError) as exc:  # a counter dict resized mid-copy: say so, don't crash
            request.reply(codec.dumps({"error": str(exc)}))

    def _on_procedure(self, sample: Sample) -> None:
        if self._local_procedures:
            return  # a service in this process reports directly (set_procedure_status)
        try:
            status = codec.decode(msg.ProcedureStatus, sample.payload)
        except ProtocolError:
            self.rejected["procedure_status"] += 1
            return
        self.procedure = dataclasses.asdict(status) if status.name else None

    def set_procedure_status(self, status: dict[str, object] | None) -> None:
        """A procedure service in this process reports here, not across the link (thread-safe: one swap)."""
        self._local_procedures = True
        self.procedure = dict(status) if status else None

    def _on_station(self, sample: Sample) -> None:
        station = self.keys.station_of(sample.key)
        if station:
            with self._inputs_lock:
                self._heard[station] = self._monotonic()

    def _drain_inputs(self) -> None:
        with self._inputs_lock:
            inputs, self._inputs = self._inputs, {}
            heard, self._heard = self._heard, {}
        for station, at in heard.items():
            self.authority.seen(station, at)
        head = f"{self.keys.prefix}/input/"
        for key, payload in inputs.items():
            device = key[len(head):]
            kind = msg.INPUTS.get(device)
            if kind is None:
                self.rejected["input_unknown_device"] += 1
                continue
            try:
                sample = codec.decode(kind, payload)
                self.authority.seen(sample.station, self._monotonic())
                if not self.authority.may_input(sample.station):
                    self.rejected["input_no_authority"] += 1
                    continue
                if isinstance(sample, msg.MinimasterInput):
                    self.loop.teleop_input(_MINIMASTERS[device], sample.q, sample.freeze, sample.grip)
                elif isinstance(sample, msg.TranslationInput):
                    self.loop.hand_input("thc", sample.v)
                elif isinstance(sample, msg.RotationInput):
                    self.loop.hand_input("rhc", sample.w)
                else:
                    self.loop.hand_input("rms_joint", [sample.rate], joint=sample.joint)
            except (ProtocolError, SimError) as exc:
                self.rejected["input"] += 1
                _log.info("refused input on %s: %s", key, exc)
            except Exception:  # as for commands: count it, log it, carry on
                self.rejected["input_internal_error"] += 1
                _log.exception("input on %s failed", key)

    def step(self, dt: float) -> None:
        """Serves queued commands, advances the sim by ``dt`` and publishes state if it is due."""
        self._drain_inputs()
        holder = self.authority.holder
        for event in self.authority.tick(self._monotonic()):
            self._log_event("authority", None, event, True, None)
        if holder is not None and self.authority.holder is None:
            self.loop.hold_all()  # the operator's station went silent: nobody is flying the arms
        for _ in range(MAX_COMMANDS_PER_TICK):
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                break
            if self.keys.verb_of(request.key) in msg.STATION_VERBS:
                request.decline()  # a station's verb: that station replies
                continue
            request.reply(codec.dumps(self.handle(request.key, request.payload).to_data()))
        self.loop.tick(dt)
        if self.video.enabled and self.loop.sim_time + 1e-9 >= self._next_video:
            self.video.offer(self.loop)
            period = 1.0 / self.video.settings.rate_hz
            while self._next_video <= self.loop.sim_time + 1e-9:
                self._next_video += period
        if self.loop.sim_time + 1e-9 >= self._next_publish:
            self.publish_state()
            period = 1.0 / self.state_rate_hz
            # Skip missed slots rather than bursting after a stall.
            while self._next_publish <= self.loop.sim_time + 1e-9:
                self._next_publish += period

    def handle(self, key: str, payload: bytes) -> msg.Reply:
        """Decodes, validates and applies one command; every failure becomes an ``ok: false`` reply."""
        verb = self.keys.verb_of(key)
        handler = self._handlers.get(verb)
        if handler is None:
            return self._refuse("unknown_verb", f"unknown verb {verb!r}; known verbs: {', '.join(self._handlers)}")
        body: object = None
        try:
            body = codec.loads(payload) if payload.strip() else {}
            if not isinstance(body, dict):
                raise ProtocolError(f"command payload must be a JSON object, got {type(body).__name__}")
            station = body.get("station")
            if station is not None and not isinstance(station, str):
                raise ProtocolError(f"station must be a string, got {type(station).__name__}")
            self.authority.seen(station, self._monotonic())
            self.authority.check(station, verb)
            discretes = _discretes(body.pop("discretes", None))
            # A handler judges the command with the flags it carries (a contingency mode needs its
            # enable switch on in the same block that asks for it).
            self._incoming_discretes = self.discretes if discretes is None else discretes
            data = handler(body)
            if discretes is not None and (self.authority.holder is None or station == self.authority.holder):
                # The station's backup-switch flags ride in the command block (seed WH-28); a refused
                # command changes nothing, its flags included, and only the holder's flags count: an
                # estop from another station must not flip the holder's contingency enables.
                self.discretes = discretes
            if verb == "discretes":
                data = {"discretes": dict(self.discretes)}
            self._log_event(verb, station, body, True, None)
            return msg.Reply(ok=True, data=data)
        except AuthorityError as exc:
            self._log_event(verb, body.get("station") if isinstance(body, dict) else None, body, False, str(exc))
            return self._refuse("no_authority" if verb != "authority" else "authority", str(exc))
        except (ProtocolError, SimError) as exc:
            args = body if isinstance(body, dict) else None
            self._log_event(verb, args.get("station") if args else None, args, False, str(exc))
            return self._refuse(verb, str(exc))
        except Exception as exc:  # a bug of ours must cost the client one refusal, never the loop
            _log.exception("command %s failed", verb)
            return self._refuse("internal_error", f"internal error handling {verb}: {type(exc).__name__}")

    def _log_event(self, verb: str, station: str | None, args: dict | None, ok: bool, error: str | None) -> None:
        """Publishes one handled command on ``<prefix>/log/cmd``: stations show and store what the others
        command (seed WH-31: "display them, act on them, or at least store them")."""
        self.log_seq += 1
        entry = {"seq": self.log_seq, "wall_time": self._clock(), "sim_time": self.loop.sim_time, "verb": verb,
                 "station": station, "args": args, "ok": ok, "error": error}
        try:
            self.bus.put(self.keys.command_log, codec.dumps(entry))
        except ProtocolError:  # args a client sent that JSON cannot carry back: log without them
            entry["args"] = None
            self.bus.put(self.keys.command_log, codec.dumps(entry))

    def publish_state(self) -> None:
        self.seq += 1
        snap = self.loop.snapshot()
        extra = list(self.video.cautions())
        if self.authority.lost is not None:
            extra.append(Caution(f"authority_lost/{self.authority.lost}", "caution",
                                 f"AUTHORITY LOST: {self.authority.lost.upper()}"))
        if extra:
            snap = dataclasses.replace(snap, cautions=snap.cautions + tuple(extra))
        payload = state_payload(snap, self.seq, self.authority.holder, self._clock, self.discretes,
                                self.authority.pending_state(self._monotonic()), self._link_state(), self.procedure)
        self.bus.put(self.keys.state, payload)
        for listener in self._local_listeners:
            listener(payload)

    def submit(self, verb: str, payload: bytes) -> Future[bytes]:
        """Hands a command to the node from this process without crossing the bus or the link, e.g. from
        the procedure service (local autonomy, seed MS-08); it is applied and answered like any other, in
        the next tick, authority and refusals included. Thread-safe."""
        future: Future[bytes] = Future()
        self._requests.put(Request(self.keys.cmd(verb), payload, future.set_result,
                                   lambda: future.set_result(codec.dumps({"ok": False, "error": "declined"}))))
        return future

    def add_state_listener(self, listener: Callable[[bytes], None]) -> None:
        """Calls ``listener(state_payload)`` at every publication, on the loop thread, before the link: it
        must only store what it gets."""
        self._local_listeners.append(listener)

    def close(self) -> None:
        self.video.close()
        for sub in self._subs:
            sub.close()
        # Anything still queued gets its one reply, so no client waits for a timeout.
        while True:
            try:
                self._requests.get_nowait().reply(codec.dumps({"ok": False, "error": "robot side shutting down"}))
            except queue.Empty:
                break

    def _mode(self, body: dict) -> dict:
        cmd = codec.from_data(msg.SetMode, body)
        enable = _CONTINGENCY_ENABLE.get(cmd.mode) if cmd.arm == "rms" else None
        if enable is not None and not self._incoming_discretes.get(enable):
            # Seed ES-03: direct and backup drive are hardwired paths; here their panel enable switch
            # (WH-28 backup switches) must be on, as the real ones are armed before use.
            raise ModeUnavailableError(f"{cmd.mode} needs the {enable.upper().replace('_', ' ')} backup switch on")
        self.loop.set_mode(cmd.arm, cmd.mode)
        return {"arm": cmd.arm, "mode": cmd.mode}

    def _authority(self, body: dict) -> dict:
        cmd = codec.from_data(msg.AuthorityCommand, body)
        outcome = self.authority.act(cmd.station, cmd.action, self._monotonic())
        return {"holder": self.authority.holder, "outcome": outcome,
                "pending": self.authority.pending_state(self._monotonic())}

    def _hand_controller(self, body: dict) -> dict:
        cmd = codec.from_data(msg.HandController, body)
        hc = self.loop.set_hand_controller(cmd.arm, cmd.frame, cmd.camera, cmd.scale)
        return {"arm": hc.arm, "frame": hc.frame, "camera": hc.camera, "scale": hc.scale}

    def _move_tool(self, body: dict) -> dict:
        cmd = codec.from_data(msg.MoveTool, body)
        position, quat = self.loop.frame_to_world(cmd.frame, cmd.position, cmd.quat)
        goal = self.loop.set_tool_goal(cmd.arm, position, quat, cmd.until_contact, cmd.max_speed)
        return {"arm": cmd.arm, "position": goal.position_world.tolist(), "status": goal.status}

    def _grasp(self, body: dict) -> dict:
        cmd = codec.from_data(msg.GraspCommand, body)
        if cmd.object is None:
            raise ProtocolError('grasp needs "object": the object whose handle is between the fingers')
        self.loop.grasp(cmd.arm, cmd.object)
        return {"arm": cmd.arm, "object": cmd.object}

    def _release(self, body: dict) -> dict:
        cmd = codec.from_data(msg.GraspCommand, body)
        return {"arm": cmd.arm, "released": self.loop.release(cmd.arm)}

    def _fly_to(self, body: dict) -> dict:
        cmd = codec.from_data(msg.FlyToCommand, body)
        target = self.loop.set_fly_to(cmd.position, cmd.quat)
        return {"position": target.position_world.tolist(), "status": target.status}

    def _set_discretes(self, body: dict) -> dict:
        codec.from_data(msg.SetDiscretes, body)
        return {}  # handle() merges the flags and replies with them

    def _refuse(self, reason: str, error: str) -> msg.Reply:
        self.rejected[reason] += 1
        _log.info("refused %s: %s", reason, error)
        return msg.Reply(ok=False, error=error)

    # --- verbs ---------------------------------------------------------------------------------------

    def _estop(self, body: dict) -> dict:
        codec.from_data(msg.Estop, body)
        self.loop.emergency_stop()
        return {"estop": True}

    def _reset(self, body: dict) -> dict:
        codec.from_data(msg.Reset, body)
        self.loop.reset()
        return {"estop": False}

    def _joint_target(self, body: dict) -> dict:
        cmd = codec.from_data(msg.JointTarget, body)
        self.loop.set_joint_target(cmd.joint, cmd.q)
        return {"joint": cmd.joint, "q": cmd.q}

    def _camera_ptz(self, body: dict) -> dict:
        cmd = codec.from_data(msg.CameraPtz, body)
        pan, tilt, fovy = self.loop.set_camera_ptz(cmd.camera, cmd.pan, cmd.tilt, cmd.fovy)
        return {"camera": cmd.camera, "pan": pan, "tilt": tilt, "fovy": fovy}

    def _light(self, body: dict) -> dict:
        cmd = codec.from_data(msg.LightLevel, body)
        return {"light": cmd.light, "level": self.loop.set_light(cmd.light, cmd.level)}

    def _video_request(self, body: dict) -> dict:
        return self.video.request(codec.from_data(msg.VideoRequest, body))


_MINIMASTERS = {device: arm for arm, device in MASTER_DEVICES.items()}
_CONTINGENCY_ENABLE = CONTINGENCY_ENABLE
_DISCRETE_NAME = DISCRETE_NAME


def _discretes(obj: object) -> dict[str, bool] | None:
    """Validates a command block's ``discretes``: up to 32 ``snake_case`` names, each true or false."""
    if obj is None:
        return None
    flags = codec.from_data(dict[str, bool], obj)
    if len(flags) > msg.MAX_DISCRETES:
        raise ProtocolError(f"discretes: at most {msg.MAX_DISCRETES} flags, got {len(flags)}")
    for name in flags:
        if not _DISCRETE_NAME.match(name):
            raise ProtocolError(f"discretes: invalid name {name!r} (lower-case letters, digits, '_')")
    return flags
