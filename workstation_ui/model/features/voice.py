"""Voice and typed commands at a station (issue 21; seed WH-36, WH-26, EV-04, ER-05): the command line's
sentences, and the ``say`` verb's, compiled by :mod:`voice.language` against this station's telemetry, vocabulary
and monitors, held by the confirmation rules (:mod:`voice.confirm`) and run by :mod:`voice.executor` through the
station's own send path, so a sentence sends exactly what the PDP keys send, with this station's authority and
backup discretes. Station functions (a camera to a monitor, ACK, a procedure's review) run in the station's own
feature models; a procedure's RUN keeps the PROC page's rule (REVIEW it first).

Every reply goes in the command log (written), on ``fts/log/cmd`` as a ``voice`` entry (through the port the
station gives, so other stations and the recorder have it too) and into :attr:`Voice.to_speak` (the page speaks
them).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from server.protocol import codec, verbs
from server.protocol import messages as msg
from server.protocol.errors import ProtocolError
from voice.confirm import CONFIRM_TIMEOUT_S, Confirmation, Decision
from voice.executor import Execution, Said
from voice.language import Context, Language, Refusal, normalise
from voice.vocabulary import Vocabulary
from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.features.cameras import Cameras
from workstation_ui.model.features.cw import CautionAndWarning
from workstation_ui.model.features.pages import Pages
from workstation_ui.model.features.procedures import Procedures

HISTORY = 20
"""Sentences the command line remembers (up and down arrows in the page)."""
RUNS_KEPT = 50
"""Runs a script may still ask about (``say`` ``{"run": N}``)."""
LOG_VERB = "voice"
"""The ``verb`` of a reply's ``fts/log/cmd`` entry (``args``: ``run``, ``heard``, ``reply``, ``spoken``)."""

_log = logging.getLogger(__name__)


@dataclass
class Run:
    """One sentence heard and what became of it."""

    run: int
    heard: str
    meaning: str
    state: msg.SayState
    replies: list[Said] = field(default_factory=list)
    execution: Execution | None = None

    @property
    def finished(self) -> bool:
        return self.state != "running"


class Voice(Feature):
    """The command line and the ``say`` verb of one station.

    Args:
        core: The station's shared core.
        cameras: Routes a camera to a monitor; the primary's camera is the one "pan left" steers.
        procedures: Selects and reviews procedures; RUN keeps its review rule.
        cw: ACK.
        pages: E-STOP (stops this station's own rate inputs at once, as the button does).
        camera_labels: The panel's camera legends (more phrases for the cameras).
        procedure_labels: The panel's procedure legends.
        confirm_timeout_s: How long a motion waits for "execute".
        publish_log: Puts one ``fts/log/cmd`` entry on the bus (the station's session); None: replies stay in
            this station's command log.
    """

    def __init__(self, core: StationCore, cameras: Cameras, procedures: Procedures, cw: CautionAndWarning,
                 pages: Pages, camera_labels: Mapping[str, str] | None = None,
                 procedure_labels: Mapping[str, Iterable[str]] | None = None,
                 confirm_timeout_s: float = CONFIRM_TIMEOUT_S,
                 publish_log: Callable[[msg.CommandLogEntry], None] | None = None) -> None:
        self.core = core
        self._publish_log = publish_log
        self._log_seq = 0
        """This station's own count of its ``voice`` entries: ``seq`` on ``fts/log/cmd`` counts per publisher."""
        self._cameras = cameras
        self._procedures = procedures
        self._cw = cw
        self._pages = pages
        self._camera_labels = dict(camera_labels or {})
        self._procedure_labels = {k: tuple(v) for k, v in (procedure_labels or {}).items()}
        self._language: Language | None = None
        self.confirmation = Confirmation(confirm_timeout_s)
        self.history: deque[str] = deque(maxlen=HISTORY)
        self.runs: dict[int, Run] = {}
        self._serial = 0
        self.to_speak: deque[tuple[int, str]] = deque(maxlen=20)
        """(serial, text) of every spoken reply, newest last: the page speaks those it has not yet."""
        self._spoken_serial = 0
        self.last: Run | None = None
        self._live: list[Run] = []
        """The runs still going (running, or an echo waiting for execute): what :meth:`tick` steps."""

    # --- telemetry -------------------------------------------------------------------------------------------

    @property
    def language(self) -> Language:
        """The parser for this robot side's names. Built when ``fts/info`` comes (lark's LALR tables: about 1 s the
        first time on this machine, 0.15 s from lark's cache in the temp folder after), or at first use before."""
        if self._language is None:
            self._language = Language(Vocabulary.of(self.core.info, self._camera_labels, self._procedure_labels))
        return self._language

    def on_info(self, info: msg.Info) -> None:
        self._language = Language(Vocabulary.of(info, self._camera_labels, self._procedure_labels))

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        if state.estop and (last is None or not last.estop):
            # An E-STOP from anywhere (the button, another station, a script): nothing said before it may start
            # after it.
            self._abandon("the emergency stop was pressed")

    # --- what the page shows ---------------------------------------------------------------------------------

    def complete(self, text: str) -> list[str]:
        """The words that may come next (the command line's completion)."""
        return self.language.complete(text)

    def preview(self, text: str) -> str:
        """What ``text`` would do, as the page shows it before it is sent: its meaning, or why it would be
        refused, or the words that may come next while it is incomplete."""
        if not text.strip():
            return ""
        try:
            plan = self.language.compile(text, self._context())
        except Refusal as exc:
            nxt = [w or "(end)" for w in self.complete(text if text.endswith(" ") else text + " ")][:8]
            if nxt and "not a whole command" in exc.reason:
                return f"next: {' '.join(nxt)}"
            return f"refused: {exc.reason}"
        return plan.meaning + (" (waits for execute)" if plan.motion else "")

    def preview_key(self) -> tuple[object, ...]:
        """What the command line's preview depends on, cheaply: not the core's revision, which every telemetry sample
        bumps (a compile and a completion cost about a millisecond each: at 30 Hz that would be a few per cent of a
        core for nothing). The joints are left out: a preview near a joint's limit may lag a motion until another
        of these changes, and the sentence is compiled again when it is said."""
        state, last = self.core.state, self.last
        return (self.pending_text(), last.run if last else 0, len(last.replies) if last else 0,
                state and (tuple(state.mode.items()), state.estop, state.procedure and state.procedure.state),
                tuple(self._cameras.monitors.values()), id(self._language))

    def pending_text(self) -> str | None:
        plan = self.confirmation.pending
        if plan is None:
            return None
        left = self.confirmation.left_s(self.core.clock())
        return f"{plan.meaning}: say execute ({left:.0f} s)" if left is not None else plan.meaning

    # --- hearing a sentence --------------------------------------------------------------------------------------

    def hear(self, text: str) -> Run:
        """Takes one sentence (typed, spoken, or from ``say``); returns its run."""
        self._serial += 1
        heard = " ".join(normalise(text))
        if heard and heard not in ("execute", "cancel"):
            if not self.history or self.history[-1] != text.strip():
                self.history.append(text.strip())
        now = self.core.clock()
        run = Run(self._serial, heard, "", "done")
        self._keep(run)
        self._live.append(run)
        try:
            plan = self.language.compile(text, self._context())
        except Refusal as exc:
            run.state = "failed"
            self._said(run, Said(f"command refused: {exc.reason}", f"command refused: {exc.spoken}", ok=False))
            return run
        run.meaning = plan.meaning
        self._decide(run, self.confirmation.hear(plan, now), now)
        return run

    def _decide(self, run: Run, decision: Decision, now: float) -> None:
        if decision.outcome == "refused":
            run.state = "failed"
            self._said(run, Said(decision.reply, decision.reply, ok=False))
            return
        if decision.outcome == "cancelled":
            run.state = "cancelled"
            self._said(run, Said(decision.reply, decision.reply))
            return
        if decision.outcome == "echo":
            run.state = "echo"
            self._said(run, Said(decision.reply, decision.reply))
            return
        plan = decision.plan
        assert plan is not None
        if plan.stop:
            self._abandon("all stop")
        elif plan.motion:
            self._abandon("a new motion was commanded")  # one motion plan at a time: the newest wins
        if plan is not None and run.meaning != plan.meaning:
            run.meaning = plan.meaning  # "execute": the run is the motion it released
        run.state = "running"
        run.execution = Execution(plan, self, now, reply=lambda said: self._said(run, said))
        self._settle(run)

    def _settle(self, run: Run) -> None:
        ex = run.execution
        if ex is not None and ex.finished:
            run.state = "done" if ex.ok else "failed"

    def _abandon(self, why: str) -> None:
        self.confirmation.drop()
        for run in self.runs.values():
            if run.execution is not None and not run.execution.finished and not run.execution.plan.stop:
                run.execution.finished = True
                run.state = "cancelled"
                self._said(run, Said(f"{run.meaning}: stopped ({why})", "stopped", ok=False))

    def tick(self) -> None:
        """Advances the waiting motion's timeout and every running plan (the refresh calls it)."""
        now = self.core.clock()
        expired = self.confirmation.tick(now)
        if expired is not None:
            waiting = next((r for r in reversed(self._live) if r.state == "echo"), None)
            if waiting is not None:
                waiting.state = "cancelled"
                self._said(waiting, Said(expired.reply, "command cancelled"))
        if not self._live:
            return  # the refresh calls this 30 times a second: nothing to do costs two checks
        for run in list(self._live):
            if run.execution is not None and run.state == "running":
                run.execution.step(now)
                self._settle(run)
            elif run.state == "echo" and self.confirmation.pending is None:
                run.state = "done"  # released by "execute" (that run carries it on) or replaced
        self._live = [r for r in self._live if r.state in ("running", "echo")]

    def _said(self, run: Run, said: Said) -> None:
        run.replies.append(said)
        self.core.note(f"VOICE: {said.text}", ok=said.ok)
        self._spoken_serial += 1
        self.to_speak.append((self._spoken_serial, said.spoken))
        self._put_log(run, said)

    def _put_log(self, run: Run, said: Said) -> None:
        """The reply on ``fts/log/cmd`` (issue 21 item 4), so a cooperative station shows what this one's voice said
        and the recorder keeps it beside the commands it sent."""
        if self._publish_log is None:
            return
        self._log_seq += 1
        state = self.core.state
        entry = msg.CommandLogEntry(seq=self._log_seq, wall_time=self.core.wall_clock(),
                                    sim_time=state.sim_time if state is not None else 0.0, verb=LOG_VERB,
                                    station=self.core.station_id,
                                    args={"run": run.run, "heard": run.heard, "reply": said.text,
                                          "spoken": said.spoken},
                                    ok=said.ok, error=None if said.ok else said.text)
        try:
            self._publish_log(entry)
        except Exception:  # a closing bus: the reply is still in this station's log and the say reply
            _log.warning("putting a voice reply on the command log failed", exc_info=True)

    def _keep(self, run: Run) -> None:
        self.runs[run.run] = run
        self.last = run
        while len(self.runs) > RUNS_KEPT:
            del self.runs[next(iter(self.runs))]
        self.core.bump()

    def _context(self) -> Context:
        return Context(self.core.state, self.core.info, dict(self._cameras.monitors))

    # --- the executor's port: the station's own send path and functions -----------------------------------------

    def send(self, verb: str, payload: dict[str, Any]) -> Future[msg.Reply]:
        if verb == "estop":
            return self._pages.press_estop()
        if verb == "procedure" and payload.get("action") == "start":
            blocked = self._run_blocked(str(payload.get("name")))
            if blocked is not None:
                done: Future[msg.Reply] = Future()
                done.set_result(msg.Reply(ok=False, error=f"procedure not started: {blocked}"))
                return done
        return self.core.send(verb, payload)

    def _run_blocked(self, name: str) -> str | None:
        """The PROC page's rule: RUN starts only the selected procedure after a review that still stands."""
        try:
            self._procedures.select(name)
        except KeyError as exc:
            return str(exc.args[0])
        blocked = self._procedures.controls().run_blocked()
        return None if blocked is None else blocked.replace("REVIEW it first", "say 'review procedure' first")

    def local(self, verb: str, payload: Mapping[str, Any]) -> str | None:
        try:
            if verb == "route":
                self._cameras.route(payload["monitor"], payload["camera"])
            elif verb == "ack":
                self._cw.acknowledge()
            elif verb in ("select", "review"):
                self._procedures.select(payload["name"])
                if verb == "review":
                    self._procedures.start_review()
            else:
                return f"no station function {verb!r}"
        except KeyError as exc:
            return str(exc.args[0])
        return None

    def telemetry(self) -> tuple[msg.State | None, msg.Info | None]:
        return self.core.state, self.core.info

    # --- the say verb ------------------------------------------------------------------------------------------

    def reply(self, key: str, payload: bytes) -> dict[str, Any]:
        """The ``say`` verb's reply to one request on this station's own key: the run of a new sentence (``ok:
        false`` with the reason when it is refused: nothing was sent), or how an earlier run is going."""
        try:
            cmd = verbs.decode_station_request("say", key, payload, self.core.station_id)
        except ProtocolError as exc:
            return {"ok": False, "error": str(exc)}
        if cmd.text is not None:
            run = self.hear(cmd.text)
            if run.state == "failed" and run.execution is None:
                return {"ok": False, "error": run.replies[-1].text if run.replies else "command refused"}
        else:
            found = self.runs.get(cmd.run)
            if found is None:
                return {"ok": False, "error": f"no run {cmd.run} at station {self.core.station_id} (the last "
                                              f"{RUNS_KEPT} are kept)"}
            run = found
        return {"ok": True, **codec.to_data(self.status(run))}

    def status(self, run: Run) -> msg.SayReply:
        return msg.SayReply(run=run.run, heard=run.heard, meaning=run.meaning, state=run.state,
                            finished=run.finished, replies=tuple(s.text for s in run.replies),
                            spoken=tuple(s.spoken for s in run.replies), pending=self.pending_text())

