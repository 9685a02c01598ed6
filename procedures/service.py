"""The procedure service: serves ``<prefix>/station/*/cmd/procedure`` and runs one procedure at a time,
publishing its status on ``<prefix>/procedure/status`` (the robot side echoes it in ``fts/state``
``procedure``).

It is a bus client like any station: its commands go out as the station that started the procedure (the
``<id>`` of the key the start came on), so command authority applies to them, and on a delayed link they
travel it. Over the bus that means sending on that station's keys, which a Zenoh ACL grants only to that
station's user: a service outside the robot side's process needs a user allowed to (docs/bus.md). The
robot side's composition root starts one with the robot side (fts_workstation/robot.py);
``fts-client run-procedure NAME`` drives it.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

import msgspec

from procedures.model import Procedure, load_library
from procedures.runner import Runner
from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.bus import Bus, Request
from server.protocol.client import Client
from server.protocol.errors import ProtocolError
from server.protocol.keys import Keys
from server.protocol.poses import poses_rp
from server.threads import Periodic


def bus_sender(bus: Bus, keys: Keys, station: str, timeout: float = 30.0):  # noqa: ANN201
    """A ``send(verb, body) -> Future[Reply]`` over ``bus`` that sends as ``station`` (on its keys)."""
    def send(verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
        out: Future[msg.Reply] = Future()
        raw = bus.request_async(keys.station_cmd(station, verb), codec.dumps({**body, "station": station}),
                                timeout=timeout)

        def done(f: Future[bytes]) -> None:
            try:
                out.set_result(msg.Reply.from_obj(codec.loads(f.result())))
            except Exception as exc:  # a timeout or a malformed reply is a refusal with its reason
                out.set_result(msg.Reply(ok=False, error=str(exc) or type(exc).__name__))

        raw.add_done_callback(done)
        return out

    return send


def describe(proc: Procedure) -> dict[str, Any]:
    return {"name": proc.name, "title": proc.title, "purpose": proc.purpose, "bay": proc.bay,
            "preconditions": [c.text for c in proc.preconditions],
            "steps": [{"emove": proc.emoves[i].name, "title": s.title, "verb": s.verb, "confirm": s.confirm}
                      for i, s in proc.steps]}


class LocalLink:
    """The procedure service's path to a robot side in the same process: commands handed straight to the
    node and state taken straight from it, on the robot's side of the space-ground link (the executive is
    local autonomy, seed MS-08; stations reach the service itself through the link)."""

    def __init__(self, submit: Callable[[str, bytes, str], Future[bytes]],
                 add_state_listener: Callable[[Callable[[bytes], None]], None],
                 set_status: Callable[[dict[str, Any] | None], None] | None = None) -> None:
        self._submit = submit
        self._latest: bytes | None = None
        self.set_status = set_status
        add_state_listener(self._on_state)

    def _on_state(self, payload: bytes) -> None:
        self._latest = payload

    def latest_state(self) -> msg.State | None:
        raw = self._latest
        return codec.decode(msg.State, raw) if raw is not None else None

    def sender(self, station: str) -> Callable[[str, dict[str, Any]], Future[msg.Reply]]:
        def send(verb: str, body: dict[str, Any]) -> Future[msg.Reply]:
            out: Future[msg.Reply] = Future()
            raw = self._submit(verb, codec.dumps({**body, "station": station}), station)
            raw.add_done_callback(lambda f: out.set_result(msg.Reply.from_obj(codec.loads(f.result()))))
            return out

        return send


class ProcedureService:
    """Args:
        bus: The bus its own verb and status travel on (the robot side's linked view of it).
        keys: Key expressions.
        library: Procedures by name (the shipped library by default).
        rate_hz: How often the runner ticks.
        local: A direct path to the robot side in this process; without one the service commands and
            listens over ``bus`` like any client.
    """

    def __init__(self, bus: Bus, keys: Keys | None = None, library: dict[str, Procedure] | None = None,
                 rate_hz: float = 20.0, local: LocalLink | None = None) -> None:
        self.bus = bus
        self.keys = keys or Keys()
        self.library = library if library is not None else load_library()
        self.local = local
        # With a local path the service must not also decode every state the bus carries (60 Hz of GIL
        # time that showed up in the telemetry latency of everything else).
        self.client = None if local is not None else Client(bus=bus, prefix=self.keys.prefix)
        self.runner: Runner | None = None
        self._requests: queue.SimpleQueue[Request] = queue.SimpleQueue()
        # Every station's key: the station that starts a procedure is the one it commands as.
        self._sub = bus.serve(self.keys.station_verb_any("procedure"), self._requests.put)
        # The service outlives any bug in one step (logged and counted), as the robot side's loop does.
        self._loop = Periodic("procedures", 1.0 / rate_hz, self._step)
        self._closed = False
        self._sites: dict | None = None
        self._last_published = 0.0
        self._last_status: dict[str, Any] | None = None

    @property
    def running(self) -> bool:
        """Whether the service's thread is alive (started and not stopped)."""
        return self._loop.running

    def start(self) -> ProcedureService:
        self._loop.start()
        return self

    def stop(self) -> None:
        """Stops the thread and closes the service's verb and client; safe before :meth:`start` and twice."""
        self._loop.stop()
        if self._closed:
            return
        self._closed = True
        self._sub.close()
        if self.client is not None:
            self.client.close()

    def _step(self) -> None:
        while True:
            try:
                req = self._requests.get_nowait()
            except queue.Empty:
                break
            req.reply(codec.dumps(self._handle(req.key, req.payload)))
        if self.runner is not None and not self.runner.finished:
            # Decoding a state costs about a millisecond of GIL; only a running procedure needs one.
            state = self._state()
            if state is not None:
                self.runner.tick(state)
        status = self.status()
        now = time.monotonic()
        if status != self._last_status or now - self._last_published > 1.0:
            if self.local is not None and self.local.set_status is not None:
                self.local.set_status(status)  # into fts/state at once; the bus copy crosses the link
            self.bus.put(self.keys.procedure_status, codec.dumps(status or {"state": "idle"}))
            self._last_status, self._last_published = status, now

    def _state(self) -> msg.State | None:
        if self.local is not None:
            return self.local.latest_state()
        assert self.client is not None
        return self.client.latest_state

    def status(self) -> dict[str, Any] | None:
        return self.runner.status.as_dict() if self.runner is not None else None

    def _handle(self, key: str, payload: bytes) -> dict[str, Any]:
        route = self.keys.command_of(key)
        if route is None or route.station is None:
            return {"ok": False, "error": f"{key} names no sending station: send on "
                                          f"{self.keys.prefix}/station/<your station id>/cmd/procedure"}
        try:
            body = codec.loads(payload) if payload.strip() else {}
            if isinstance(body, dict):
                body.pop("discretes", None)  # every station command carries them; they mean nothing here
            cmd = codec.from_data(msg.ProcedureCommand, body)
        except ProtocolError as exc:
            return {"ok": False, "error": str(exc)}
        if cmd.station is not None and cmd.station != route.station:
            return {"ok": False, "error": f"station {cmd.station!r} in the payload is not the sending station "
                                          f"{route.station!r} (the key {key})"}
        cmd = msgspec.structs.replace(cmd, station=route.station)
        if cmd.action == "list":
            return {"ok": True, "procedures": [describe(p) for p in self.library.values()]}
        if cmd.action == "status":
            return {"ok": True, "status": self.status()}
        if cmd.action == "start":
            return self._start(cmd)
        if self.runner is None or self.runner.finished:
            return {"ok": False, "error": f"no procedure is running to {cmd.action}"}
        getattr(self.runner, cmd.action)()
        return {"ok": True, "status": self.status()}

    def _start(self, cmd: msg.ProcedureCommand) -> dict[str, Any]:
        if self.runner is not None and not self.runner.finished:
            return {"ok": False, "error": f"{self.runner.procedure.name} is running: abort it first"}
        proc = self.library.get(cmd.name or "")
        if proc is None:
            return {"ok": False, "error": f"unknown procedure {cmd.name!r}; procedures: {', '.join(self.library)}"}
        state = self._state()
        if state is None:
            return {"ok": False, "error": "no telemetry yet"}
        if self._sites is None:
            info = codec.decode(msg.Info, self.bus.request(self.keys.info, b"", 10.0))
            self._sites = poses_rp(info.sites)
        assert cmd.station is not None  # _handle took it from the key
        send = self.local.sender(cmd.station) if self.local is not None else bus_sender(self.bus, self.keys,
                                                                                          cmd.station)
        runner = Runner(proc, send, self._sites)
        try:
            runner.start(state)
        except RuntimeError as exc:
            return {"ok": False, "error": str(exc)}
        self.runner = runner
        return {"ok": True, "status": self.status()}
