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
from typing import NamedTuple

import msgspec

from server.bridge.authority import Authority, AuthorityConfig, AuthorityError
from server.bridge.feedback import FeedbackJob, FeedbackStream
from server.bridge.inputs import InputIntake, InputOwnership, OwnerChange
from server.bridge.intake import CommandIntake, IntakeLimits, key_station
from server.bridge.mapping import encode_state, info_message, stamp, state_message
from server.bridge.verbs import INPUT_APPLY, UnknownVerbError, VerbContext, apply, lookup, prepare, station_of
from server.bridge.video import VideoFeed, VideoSettings
from server.link.bus import LinkedBus
from server.link.model import LinkModel
from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.bus import Bus, Request, Sample, Subscription
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys, source_id
from server.protocol.vocabulary import ARM_FUNCTIONS, INPUT_FUNCTIONS, MASTER_DEVICES
from server.sim.exceptions import SimError
from server.sim.loop import Capture, SimLoop
from server.sim.safety import Caution

_log = logging.getLogger(__name__)

MAX_COMMANDS_PER_TICK = 64
"""A flood of commands is served over several ticks instead of stalling one (E-STOPs are not counted: each
tick applies every one that arrived, first)."""
_MASTER_ARM = {device: arm for arm, device in MASTER_DEVICES.items()}


class _StateJob(NamedTuple):
    """One state to publish: the loop's capture and the node's own fields, as they were at ``seq``. A named
    tuple: built on the loop thread at the telemetry rate, where a frozen dataclass's init costs 3x as much."""

    capture: Capture
    extra: tuple[Caution, ...]
    seq: int
    authority: str | None
    discretes: dict[str, bool]
    pending: dict[str, object] | None
    holders: dict[str, str | None]
    pendings: dict[str, dict[str, object]]
    link: dict[str, float] | None
    procedure: dict[str, object] | None
    inputs: dict[str, dict[str, object]]


class SimNode:
    """Connects one :class:`SimLoop` to a :class:`Bus`.

    Bus callbacks only enqueue, through the command intake (:mod:`server.bridge.intake`: E-STOP on a path of
    its own, the other commands in per-station rate-limited queues); :meth:`step` applies every E-STOP first,
    then drains the queues round-robin, so a command takes effect in the next control tick after it arrives
    (ARCHITECTURE.md section 8). Commands are
    dispatched through the verb registry (:mod:`server.protocol.verbs`, handlers in
    :mod:`server.bridge.verbs`); this class adds authority, the merged discretes, the command log and replies.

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
        publisher_thread: Finish the state snapshot, encode it and put it on a thread of its own, fed in
            ``seq`` order from the loop thread (which then only copies what the state carries); the
            composition root turns it on. Off, :meth:`step` has published by the time it returns, which
            tests on a manual clock rely on.
        intake: Per-station command rate and queue limits (:class:`IntakeLimits`).
    """

    def __init__(self, loop: SimLoop, bus: Bus, keys: Keys | None = None, state_rate_hz: float = 60.0,
                 clock: Callable[[], float] = time.time, video: VideoSettings | None = None,
                 monotonic: Callable[[], float] = time.monotonic, authority: AuthorityConfig | None = None,
                 link: LinkModel | None = None, link_bus: LinkedBus | None = None,
                 procedures: tuple[str, ...] = (), publisher_thread: bool = False,
                 intake: IntakeLimits | None = None, feedback_rate_hz: float = 100.0) -> None:
        self.loop = loop
        self.bus = bus
        self.keys = keys or Keys()
        self.state_rate_hz = state_rate_hz
        self._clock = clock
        self.intake = CommandIntake(self.keys, intake, monotonic, station_of_request=key_station(self.keys))
        self.seq = 0
        self.log_seq = 0
        self.extra_diagnostics: Callable[[], dict[str, object]] | None = None
        self.procedure: dict[str, object] | None = None
        self._local_listeners: list[Callable[[bytes], None]] = []
        self._local_procedures = False
        self.procedures: tuple[str, ...] = procedures
        self.authority = Authority(authority or AuthorityConfig())
        self._authority_version = self.authority.version
        self._holders = dict(self.authority.holders)  # as the loop thread last saw them
        self._monotonic = monotonic
        self._heard: dict[str, float] = {}  # station -> when its panel or heartbeat last arrived
        self.discretes: dict[str, bool] = {}
        self._inputs_lock = threading.Lock()  # the heard stations and the v1 refusals (bus threads -> loop)
        # v1 keys carry no identity: what arrived on them (refused on a bus thread) is counted and logged
        # on the loop thread, with the rest of the counters.
        self._v1_inputs = 0
        self._v1_refused: list[tuple[str, bytes]] = []
        self.rejected: Counter[str] = Counter()
        self._next_publish = loop.sim_time
        self.video = VideoFeed(bus, self.keys, video or VideoSettings(rate_hz=0.0), loop.world.cameras,
                               clock=monotonic, wall_clock=clock)
        self._next_video = loop.sim_time
        self.link = link
        self._link_bus = link_bus
        self.feedback = FeedbackStream(loop, bus, self.keys, feedback_rate_hz, clock)
        self._info = b""
        self._rebuild_info()
        self.input_intake = InputIntake(self.rejected)
        stale = loop.input_stale_after_s()
        self.inputs = InputOwnership({device: stale[_MASTER_ARM.get(device, device)] for device in msg.INPUTS},
                                     may_input=self.authority.may_input, may_drive=self._may_drive)
        # Handlers reach the robot side's services through this; each command gets it with its discretes.
        self._context = VerbContext(loop, authority=self.authority, video=self.video, link=link,
                                    rebuild_info=self._rebuild_info, monotonic=monotonic, inputs=self.inputs)
        self._publisher: queue.SimpleQueue[_StateJob | FeedbackJob | None] | None = None
        self._emitted_seq = 0  # the last seq the publisher thread finished with
        self._publisher_thread: threading.Thread | None = None
        if publisher_thread:
            self._publisher = queue.SimpleQueue()
            self._publisher_thread = threading.Thread(target=self._publish_forever, name="state-publisher",
                                                      daemon=True)
            self._publisher_thread.start()
        self._subs: list[Subscription] = [
            # The sender is the <id> of the key (contract v2): the ACL lets each user speak only under its own.
            bus.serve(self.keys.station_cmd_any, self.intake.offer),
            bus.serve(self.keys.cmd_any, self._on_v1_command),
            bus.serve(self.keys.info, lambda req: req.reply(self._info)),
            bus.serve(self.keys.diagnostics, self._serve_diagnostics),
            bus.subscribe(self.keys.station_input_any, self._on_input),
            bus.subscribe(self.keys.input_any, self._on_input),
            bus.subscribe(self.keys.station_any("panel"), self._on_panel),
            bus.subscribe(self.keys.station_any("alive"), self._on_station),
            bus.subscribe(self.keys.procedure_status, self._on_procedure),
        ]

    def _may_drive(self, station: str, device: str) -> bool:
        """Whether ``station`` holds (or may command) the function ``device`` drives now: the THC and RHC drive the
        arm the hand controllers fly. Called per sample on the loop thread: a lookup and a comparison."""
        function = INPUT_FUNCTIONS.get(device) or self.loop.rate_modes.hc.arm  # verbs.input_function, inlined
        holder = self.authority.holders[function]
        return station == holder if holder is not None else not self.authority.config.required

    def _on_input(self, sample: Sample) -> None:
        route = self.keys.input_of(sample.key)
        if route is None or route.station is None:
            with self._inputs_lock:
                self._v1_inputs += 1  # no sender to judge authority by: dropped, every sample counted
            return
        self.input_intake.offer(sample.key, route, sample.payload)

    def _on_v1_command(self, request: Request) -> None:
        """``<prefix>/cmd/<verb>`` (contract v1) says nobody's name: stopping is never refused, so ``estop``
        is applied like any command; everything else is refused at once with the key to use, on this bus
        thread, which is why the refusal is counted later (:meth:`_drain_inputs`)."""
        verb = self.keys.verb_of(request.key)
        if verb == "estop":
            self.intake.offer(request)  # its own path, as from any station (the ANONYMOUS sender)
            return
        with self._inputs_lock:
            self._v1_refused.append((request.key, request.payload))
        request.reply(codec.dumps(msg.Reply(ok=False, error=self._v1_error(request.key, verb)).to_data()))

    def _v1_error(self, key: str, verb: str) -> str:
        return (f"{key} names no sending station (bus contract v1): send {verb or 'the command'} on "
                f"{self.keys.prefix}/station/<your station id>/cmd/{verb or '<verb>'} (contract v2, docs/bus.md); "
                f"only estop is answered on {self.keys.prefix}/cmd/")

    def _rebuild_info(self) -> None:
        link = self.link.params.as_dict() if self.link is not None else None
        self._info = codec.encode(info_message(self.loop, verbs.robot_verbs(), self.state_rate_hz,
                                               self.video.info(), self.authority.config, link,
                                               self.procedures, self.feedback.rate_hz if self.feedback.enabled
                                               else 0.0))

    def _link_state(self) -> dict[str, float] | None:
        if self.link is None:
            return None
        out: dict[str, float] = dict(self.link.params.as_dict())
        out["in_flight"] = self._link_bus.in_flight if self._link_bus is not None else 0
        return out

    def diagnostics(self) -> dict[str, object]:
        """Counters a maintainer or safety officer reads on ``<prefix>/diagnostics``: refused messages per
        reason, state and command-log sequence numbers, plus whatever the composition root adds (pacing)."""
        out: dict[str, object] = {"rejected": dict(self.rejected), "state_seq": self.seq, "log_seq": self.log_seq,
                                  "sim_time": self.loop.sim_time, "authority": self.authority.holder,
                                  "authority_functions": dict(self.authority.holders),
                                  "intake": self.intake.diagnostics()}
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
        self.procedure = msgspec.structs.asdict(status) if status.name else None

    def set_procedure_status(self, status: dict[str, object] | None) -> None:
        """A procedure service in this process reports here, not across the link (thread-safe: one swap)."""
        self._local_procedures = True
        self.procedure = dict(status) if status else None

    def _on_panel(self, sample: Sample) -> None:
        self._on_station(sample)
        self.intake.note_panel(sample)  # a station with a panel on the bus answers its own presses

    def _on_station(self, sample: Sample) -> None:
        station = self.keys.station_of(sample.key)
        if station:
            with self._inputs_lock:
                self._heard[station] = self._monotonic()

    def _drain_inputs(self) -> None:
        stations, picked = self.input_intake.drain()
        with self._inputs_lock:
            heard, self._heard = self._heard, {}
            v1_inputs, self._v1_inputs = self._v1_inputs, 0
            v1_refused, self._v1_refused = self._v1_refused, []
        for station, at in heard.items():
            self.authority.seen(station, at)
        if v1_inputs:
            self.rejected["input_v1_key"] += v1_inputs
        for key, payload in v1_refused:
            verb = self.keys.verb_of(key)
            self._log_v1_refusal(key, verb, payload)
        now = self._monotonic()
        sim_now = self.loop.sim_time  # once a drain: every sample of this tick arrived by now
        for station in stations:  # once a drain per station: the same moment for all its samples
            self.authority.seen(station, now)
        offer = self.inputs.offer
        for key, device, station, source, sample, n in picked:
            verdict = offer(device, station, source_id(station, source), n, sim_now)
            if verdict.apply:
                self._apply_input(key, device, sample, verdict.change)
            else:
                self.rejected[f"input_{verdict.refusal}"] += n
        self.inputs.expire(sim_now)  # owners gone quiet; logged with the other changes

    def _apply_input(self, key: str, device: str, sample: msg.InputSample, change: OwnerChange | None) -> None:
        """Applies a sample of the source that drives ``device`` (:mod:`.inputs`); ``change``: the hand-over
        this sample made, if it made one."""
        try:
            if change is not None and change.rebase and device in _MASTER_ARM:
                self.loop.rebase_master(_MASTER_ARM[device])  # bumpless: the new master re-indexes (WH-26)
            INPUT_APPLY[device](self.loop, sample)
        except (ProtocolError, SimError) as exc:
            self.rejected["input"] += 1
            _log.info("refused input on %s: %s", key, exc)
        except Exception:  # as for commands: count it, log it, carry on
            self.rejected["input_internal_error"] += 1
            _log.exception("input on %s failed", key)

    def _log_owner_changes(self) -> None:
        # Only takes are logged: a take names the source that drove the device before and why it stopped, and a
        # device merely left idle (an arm taken out of teleop, a station cut off) is no command anybody gave.
        for change in self.inputs.take_changes():
            if change.owner is not None:
                self._log_owner_change(change)

    def _log_owner_change(self, change: OwnerChange) -> None:
        self._log_event("input_owner", None, {"device": change.device, "from": change.previous,
                                              "to": change.owner, "reason": change.reason,
                                              "event": change.sentence()}, True, None)

    def step(self, dt: float) -> None:
        """Applies E-STOPs, serves queued commands, advances the sim by ``dt`` and publishes state if it is due."""
        replies: dict[bytes, tuple[bytes, bool]] = {}
        for request in self.intake.take_estops():  # first: an E-STOP is behind nothing, inputs included
            # A flood of identical E-STOPs (a stuck button, a script) is applied once a tick, answered alike.
            if request.payload not in replies:
                replies[request.payload] = self._handled(request)
            self._send(request, replies[request.payload][0])
        applied = any(ok for _, ok in replies.values())
        for request in self.intake.supersede_resets() if applied else ():
            self._refuse_request(request, "reset_superseded", "reset refused: an E-STOP arrived after it and "
                                                              "stopping wins; send reset again")
        self._drain_inputs()
        silent: list[str] = []
        for event in self.authority.tick(self._monotonic()):
            self._log_event("authority", None, event, True, None)
            if event["kind"] == "silent":
                silent += [f for f in event["functions"] if f in ARM_FUNCTIONS]  # type: ignore[attr-defined]
        if silent:
            # The station flying them went silent: nobody is flying those arms (the others fly on).
            self.loop.hold_arms(silent)
        for request in self.intake.take(MAX_COMMANDS_PER_TICK):  # round-robin across stations
            self._answer(request)
        if self.authority.version != self._authority_version:
            self._authority_version = self.authority.version
            holders, self._holders = self._holders, dict(self.authority.holders)
            changed = {f for f, h in self._holders.items() if holders[f] != h}
            if changed:
                # A selection is its function's holder's: the next one starts from first come.
                hc_arm = self.loop.rate_modes.hc.arm
                self.inputs.clear_selection(tuple(d for d in self.inputs.devices
                                                  if verbs.input_function(d, hc_arm) in changed))
        if self.inputs.changes:
            self._log_owner_changes()
        self.loop.tick(dt)
        if self.feedback.due():
            job = self.feedback.capture()
            if self._publisher is None:
                self.feedback.emit(job)
            else:
                self._publisher.put(job)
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

    def _answer(self, request: Request) -> None:
        """Handles one request and sends its one reply, whatever fails on the way."""
        self._send(request, self._reply_to(request))

    def _reply_to(self, request: Request) -> bytes:
        return self._handled(request)[0]

    def _handled(self, request: Request) -> tuple[bytes, bool]:
        """The encoded reply to ``request`` and whether it was applied."""
        try:
            reply = self.handle(request.key, request.payload)
            return codec.dumps(reply.to_data()), reply.ok
        except Exception as exc:  # a reply that cannot be encoded is a bug of ours: the client still hears
            _log.exception("reply to %s not encodable", request.key)
            return codec.dumps(self._refuse("internal_error", f"internal error replying: {type(exc).__name__}")
                               .to_data()), False

    def _send(self, request: Request, payload: bytes) -> None:
        try:
            request.reply(payload)
        except Exception:  # the transport could not send it (a closed query): nothing more to do for it
            self.rejected["reply_failed"] += 1
            _log.exception("reply to %s not sent", request.key)

    def _refuse_request(self, request: Request, reason: str, error: str) -> None:
        self._send(request, codec.dumps(self._refuse(reason, error).to_data()))

    def handle(self, key: str, payload: bytes) -> msg.Reply:
        """Decodes, validates and applies one command sent on ``key``; every failure becomes an ``ok: false``
        reply. The sender is the station of the key (``<prefix>/station/<id>/cmd/<verb>``): a payload
        ``station`` that names another is refused, one left out is filled in. On a v1 key
        (``<prefix>/cmd/<verb>``, nobody's) only ``estop`` is applied, as nobody's."""
        route = self.keys.command_of(key)
        verb = route.name if route is not None else ""
        try:
            lookup(verb)
        except UnknownVerbError as exc:
            return self._refuse("unknown_verb", str(exc))
        assert route is not None  # lookup refused every key without a verb
        if route.station is None and verb != "estop":
            return self._log_v1_refusal(key, verb, payload)
        body: object = None
        try:
            body = codec.loads(payload) if payload.strip() else {}
            claimed = station_of(body)
            assert isinstance(body, dict)  # station_of refused anything else
            station = route.station
            if station is None:
                body.pop("station", None)  # a name on a v1 key proves nothing: the estop is nobody's
            elif claimed is None:
                body["station"] = station
            elif claimed != station:
                error = (f"station {claimed!r} in the payload is not the sending station {station!r} "
                         f"(the key {key})")
                self._log_event(verb, station, body, False, error)
                return self._refuse("station_mismatch", error)
            self.authority.seen(station, self._monotonic())
            prepared = prepare(verb, body)
            try:
                # The functions a command needs follow from what it asks (server/protocol/verbs.py,
                # AUTHORITY_RULES): the arm it moves, the joint's arm, cameras for pan/tilt/zoom and lights.
                self.authority.check(station, verb, verbs.needs_of(verb, prepared.request,
                                                                   self.loop.rate_modes.hc.arm))
            except AuthorityError as exc:
                self._log_event(verb, station, body, False, str(exc))  # type: ignore[arg-type]
                return self._refuse("no_authority", str(exc))
            outcome = apply(dataclasses.replace(self._context, discretes=self.discretes), prepared)
            if outcome.discretes is not None:
                # The station's backup-switch flags ride in the command block (seed WH-28); a refused
                # command changes nothing, its flags included, and only the flags of a station that may command
                # a function the flag concerns count (Authority.merge_discretes): an estop from another station
                # must not flip the holder's contingency enables.
                flags = self.authority.merge_discretes(station, outcome.discretes, self.discretes)
                self._apply_backup_switches(flags, station)
                self.discretes = flags
            self._log_event(verb, station, body, True, None)  # type: ignore[arg-type]
            return msg.Reply(ok=True, data=outcome.data)
        except (AuthorityError, ProtocolError, SimError) as exc:  # AuthorityError: the authority verb's rules
            args = body if isinstance(body, dict) else None
            station = args.get("station") if args else None
            # A "station" that is not a string is part of what was refused: the entry's station must stay
            # a string or null, and one nested deep enough would not even encode (found by the fuzz tests).
            self._log_event(verb, station if isinstance(station, str) else None, args, False, str(exc))
            return self._refuse(verb, str(exc))
        except Exception as exc:  # a bug of ours must cost the client one refusal, never the loop
            _log.exception("command %s failed", verb)
            return self._refuse("internal_error", f"internal error handling {verb}: {type(exc).__name__}")

    def _apply_backup_switches(self, discretes: dict[str, bool], station: str) -> None:
        """The backup switches with an effect in the sim (seed WH-28) act the moment a block carrying a change is
        applied: CLEARANCE INHIBIT (the clearance rules annunciate but do not slow), RMS BRAKES, RMS SAFING and FTS
        PWR SAFE. Each change is logged on its own line besides the command that carried it, and annunciated while
        on."""
        loop = self.loop
        for name, current, switch in (("clearance_inhibit", loop.avoidance.inhibited, loop.set_clearance_inhibit),
                                      ("rms_brakes", loop.rms_brakes, loop.set_rms_brakes),
                                      ("rms_safing", loop.safing, loop.set_safing),
                                      ("fts_power_safe", not loop.fts_power, lambda on: loop.set_fts_power(not on))):
            on = bool(discretes.get(name))
            if on != current:
                switch(on)
                self._log_event(name, station, {"on": on}, True, None)

    def _log_v1_refusal(self, key: str, verb: str, payload: bytes) -> msg.Reply:
        error = self._v1_error(key, verb)
        try:
            args = codec.loads(payload) if payload.strip() else {}
        except ProtocolError:
            args = None
        self._log_event(verb, None, args if isinstance(args, dict) else None, False, error)
        return self._refuse("v1_key", error)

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
        """Publishes ``fts/state`` now: takes the loop-thread half of the snapshot here and hands it, in
        ``seq`` order, to the publisher thread (or finishes it here without one)."""
        self.seq += 1
        capture = self.loop.capture()
        extra = list(self.video.cautions())
        authority = self.authority
        for station in dict.fromkeys(authority.lost.values()) if authority.lost else ():
            functions = [f for f, s in authority.lost.items() if s == station]
            over = "" if len(functions) == len(authority.holders) else f" ({', '.join(functions).upper()})"
            extra.append(Caution(f"authority_lost/{station}", "caution", f"AUTHORITY LOST: {station.upper()}{over}"))
        now = self._monotonic()
        job = _StateJob(capture, tuple(extra), self.seq, authority.holder, dict(self.discretes),
                        authority.pending_state(now), dict(authority.holders),
                        authority.pending_states(now) if authority.pendings else {}, self._link_state(),
                        self.procedure, self.inputs.status(self.loop.sim_time))
        if self._publisher is None:
            self._emit(job)
        else:
            while self._publisher.qsize() > 4:  # the publisher is behind (a stalled bus): wait, keep every seq
                time.sleep(0.001)
            self._publisher.put(job)

    def _emit(self, job: _StateJob) -> None:
        snap = job.capture.state()
        if job.extra:
            snap = dataclasses.replace(snap, cautions=snap.cautions + job.extra)
        message = state_message(snap, job.seq, job.authority, 0.0, job.discretes, job.pending, job.link,
                                job.procedure, job.inputs, job.holders, job.pendings)
        # Stamped last, just before the put: wall_time marks publication (docs/bus.md).
        payload = stamp(encode_state(message, snap), self._clock())
        self.bus.put(self.keys.state, payload)
        for listener in self._local_listeners:
            listener(payload)

    def _publish_forever(self) -> None:
        assert self._publisher is not None
        while (job := self._publisher.get()) is not None:
            if isinstance(job, FeedbackJob):
                try:
                    self.feedback.emit(job)
                except Exception:  # as for a state: one round that cannot go out must not stop the rest
                    self.rejected["feedback_unpublishable"] += 1
                    _log.exception("force feedback not published")
                continue
            try:
                self._emit(job)
            except Exception:  # a state that cannot go out (NaN from the physics) must not stop the others
                self.rejected["state_unpublishable"] += 1
                _log.exception("state %d not published", job.seq)
            self._emitted_seq = job.seq

    def drain(self, timeout_s: float = 5.0) -> bool:
        """Waits until every state handed to the publisher thread has gone out (at once without one). It spins,
        yielding the GIL, rather than sleeping: a benchmark that waits for the publisher between ticks keeps
        this core and its caches, as a loop running back to back does.

        Returns:
            Whether it did within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while self._publisher is not None and self._emitted_seq < self.seq:
            if time.monotonic() > deadline:
                return False
            time.sleep(0)  # yields the GIL to the publisher thread without giving up this core
        return True

    def submit(self, verb: str, payload: bytes, station: str) -> Future[bytes]:
        """Hands a command to the node from this process without crossing the bus or the link, e.g. from
        the procedure service (local autonomy, seed MS-08), as ``station`` (the one that started the
        procedure); it is applied and answered like any other, in the next tick, authority and refusals
        included. Thread-safe."""
        future: Future[bytes] = Future()
        self.intake.offer_local(Request(self.keys.station_cmd(station, verb), payload, future.set_result,
                                        lambda: future.set_result(codec.dumps({"ok": False, "error": "declined"}))))
        return future

    def add_state_listener(self, listener: Callable[[bytes], None]) -> None:
        """Calls ``listener(state_payload)`` at every publication, on the thread that publishes (the loop
        thread, or the publisher thread), before the link: it must only store what it gets."""
        self._local_listeners.append(listener)

    def close(self) -> None:
        if self._publisher is not None and self._publisher_thread is not None:
            self._publisher.put(None)  # after the states already queued: every one goes out, in order
            self._publisher_thread.join()
            self._publisher = None
        self.video.close()
        for sub in self._subs:
            sub.close()
        # Anything still queued, or offered from now on, gets its one reply, so no client waits for a timeout.
        self.intake.close()

    def _refuse(self, reason: str, error: str) -> msg.Reply:
        self.rejected[reason] += 1
        _log.info("refused %s: %s", reason, error)
        return msg.Reply(ok=False, error=error)
