"""The station's control column: E-STOP, RESET, FLY TO, PREVIEW, link, authority and hand-controller status, joint
readout and command log."""

from __future__ import annotations

import html
import time

import viser

from workstation_ui.model.delay import InFlight
from workstation_ui.model.procedures import FINISHED
from workstation_ui.model.station import StationModel

ESTOP_LABEL = "E-STOP"
RESET_LABEL = "RESET"
FLY_TO_LABEL = "FLY TO"
PREVIEW_LABEL = "PREVIEW"


class PanelView:
    """Widgets in viser's GUI panel, bound to a :class:`StationModel`."""

    def __init__(self, server: viser.ViserServer, model: StationModel) -> None:
        self._model = model
        gui = server.gui
        # E-STOP first, at the top of the control column (issue 20: it must never be below the fold).
        self.estop = gui.add_button(ESTOP_LABEL, color="red", icon=viser.Icon.HAND_STOP,
                                    hint="Brake every joint of the RMS and the FTS (any station, any mode; "
                                         "shortcut Esc). Seed: WH-32")
        self.reset = gui.add_button(RESET_LABEL, color="gray",
                                    hint="Clear the emergency stop; arms stay in hold. Seed: WH-32")
        self.status = gui.add_markdown("**Link:** waiting for telemetry")
        self.estop.on_click(lambda _: model.post(model.press_estop))
        self.reset.on_click(lambda _: model.post(model.press_reset))
        self.fly_to: viser.GuiButtonHandle | None = None
        self.preview: viser.GuiButtonHandle | None = None
        self._shown_revision = -1

    def add_fly_to(self, server: viser.ViserServer) -> None:
        """FLY TO and PREVIEW, where the control column has room below the PDP and C&W (both are on POS CTL too)."""
        model, gui = self._model, server.gui
        self.fly_to = gui.add_button(FLY_TO_LABEL, color="gray", icon=viser.Icon.SEND, disabled=True,
                                     hint="Fly the RMS end effector to the target placed in the 3-D view "
                                          "(RMS in AUTO SEQ; also FLY TO on the POS CTL page). Seed: ES-03")
        self.preview = gui.add_button(PREVIEW_LABEL, color="gray", icon=viser.Icon.EYE, disabled=True,
                                      hint="Play the fly-to to the placed target on the station's model first, "
                                           "checking clearance along the whole motion (also PREVIEW on POS CTL). "
                                           "Seed: ES-05, WH-19 d")
        self.fly_to.on_click(lambda _: model.post(model.rms.fly_to_send))
        self.preview.on_click(lambda _: model.post(model.rms.preview_start))
        self._shown_revision = -1

    def refresh(self) -> None:
        """Pushes what changed in the model to the widgets; cheap when nothing did."""
        m = self._model
        age = m.core.telemetry_age()
        if m.state is None:
            status = "**Link:** waiting for telemetry"
        else:
            # Only what changes on events: text that changes every refresh costs the browser a
            # re-render 30 times a second (seq, sim time and ages are on the HEALTH page).
            link = "OK" if m.core.link_ok() else f"**STALE** ({age or 0.0:.1f} s)"
            stop = estop_status(m)
            modes = " · ".join(f"{arm} `{mode}`" for arm, mode in m.state.mode.items())
            status = (f"**Link:** {link} &nbsp; **E-stop:** {stop}  \n**Authority:** {m.authority.view().status()}  \n"
                      f"{modes}  \n**HC:** {m.arms.hc_status()}")
            delay = delay_status(m)
            if delay:
                status += f"  \n{delay}"
            sent = sent_status(m)
            if sent:
                status += f"  \n{sent}"
            fly = m.rms.fly_to_status()
            if fly is not None:
                status += f" &nbsp; **Fly-to:** {fly}"
            proc = procedure_status(m)
            if proc:
                status += f"  \n{proc}"
        if self.status.content != status:
            self.status.content = status
        if m.revision == self._shown_revision:
            return
        self._shown_revision = m.revision
        self.reset.color = "orange" if m.core.estop_active else "gray"
        if self.fly_to is not None:
            ready = m.rms.fly_to_ready()
            if self.fly_to.disabled == ready:
                self.fly_to.disabled = not ready
        if self.preview is not None:
            ready = m.rms.preview_ready()
            if self.preview.disabled == ready:
                self.preview.disabled = not ready


def _delayed_in_flight(model: StationModel) -> list[InFlight]:
    # Only under a delay: with none, a command is answered before the next refresh and a line for it would
    # only flicker. ``procedure`` is answered by the service before the link (core.UNMEASURED_VERBS).
    return [c for c in model.core.delay.in_flight() if c.verb != "procedure" and (c.expected_s or 0.0) > 0.0]


def estop_status(model: StationModel) -> str:
    """The status line's E-stop part: ``EMERGENCY STOP`` once telemetry shows it; before that, an E-STOP of this
    station's on its way counts down (``E-STOP sent, arriving in 2.1 s``), so a delayed stop is never shown as
    ``clear`` (issue 20's walk-through)."""
    if model.core.estop_active:
        return "**EMERGENCY STOP**"
    pending = [c for c in model.core.delay.in_flight() if c.verb == "estop"]
    return f"**{pending[-1].text()}**" if pending else "clear"


def sent_status(model: StationModel, limit: int = 3) -> str:
    """The status line's commands on their way under a delay, each with the control that sent it and when it
    arrives (``**Sent:** MODE (PDP MODE 1,2) arriving in 1.2 s``); E-STOP has its own place. Empty otherwise."""
    shown = [c for c in _delayed_in_flight(model) if c.verb != "estop"]
    if not shown:
        return ""
    parts = [html.escape(c.text()) for c in shown[-limit:]]
    more = len(shown) - limit
    return "**Sent:** " + " · ".join(parts) + (f" · and {more} more" if more > 0 else "")


def delay_status(model: StationModel) -> str:
    """The status line's delay part: the loop delay set, and the compensations acting on it (RATE LIM shows
    its factor, seed MS-06 b: the operator should know his inputs are impeded)."""
    link = model.core.configured_link()
    if link is None or link.delay_up_s + link.delay_down_s <= 0.0:
        return ""
    parts = [f"**Delay:** loop {link.delay_up_s + link.delay_down_s:.1f} s"]
    if model.link.phantom_wanted():
        parts.append("PREDICT")
    if model.link.filter_tau_s() > 0.0:
        parts.append(f"FILTER tau {model.link.filter_tau_s():.1f} s")
    if model.link.rate_limit_factor() < 1.0:
        parts.append(f"**RATE LIM x{model.link.rate_limit_factor():.2f}**")
    return " · ".join(parts)


def procedure_status(model: StationModel) -> str:
    """The status line's procedure part: the run while one holds the robot (with what it waits for), else a
    review while one plays, else how the last run ended, which stays until another starts (issue 20: the line
    vanished when a run ended); empty before any."""
    controls = model.procedures.controls()
    run = controls.run
    if controls.run_active and run is not None:
        text = f"**Procedure:** {html.escape(run.title or run.name)} · {run.state} · step {run.step + 1} of {run.steps}"
        if run.state in ("confirm", "manual", "paused") and run.message:
            text += f" · {html.escape(run.message)}"
        return text
    review = model.procedures.review
    if review is not None and review.busy:
        return f"**Review:** {html.escape(review.name)} · step {min(review.step + 1, review.steps)} of {review.steps}"
    if run is not None and run.state in FINISHED and run.name:
        title = html.escape(run.title or run.name)
        if run.state == "done":
            return f"**Procedure:** {title} · **done** · {run.steps} of {run.steps} steps"
        text = f"**Procedure:** {title} · **{run.state.upper()}** at step {min(run.step + 1, run.steps)} of {run.steps}"
        return text + (f" · {html.escape(run.message)}" if run.message else "")
    return ""


def command_log(model: StationModel, limit: int = 40) -> str:
    """The station's commands and their replies, and other stations' commands marked with their id (seed
    WH-31), newest first."""
    lines = []
    for e in reversed(list(model.log)[-limit:]):
        stamp = time.strftime("%H:%M:%S", time.localtime(e.wall_time))
        # Other stations' arguments come off the bus: escape them rather than let them format the page.
        who = "" if e.origin is None else f"**[{html.escape(e.origin)}]** "
        lines.append(f"`{stamp}` {who}{html.escape(e.text)}")
    return "  \n".join(lines) or "_no commands yet_"


def joint_table(model: StationModel) -> str:
    """The joint readout as a markdown table (position, rate and a text limit bar)."""
    rows = model.link.joint_rows()
    if not rows:
        return "_no telemetry_"
    lines = ["| joint | q | rate | travel |", "|:--|--:|--:|:--|"]
    for r in rows:
        # + 0.0 folds -0.0 into 0.0, so a still joint does not flicker between signs.
        q, qd = round(r.q, 1) + 0.0, round(r.qd, 1) + 0.0
        lines.append(f"| {r.name} | {q:+.1f} {r.unit} | {qd:+.1f}/s | {limit_bar(r.fraction)} |")
    return "\n".join(lines)


def limit_bar(fraction: float | None, width: int = 8) -> str:
    """``▕···●····▏``: where a joint sits between its limits; ``◆`` when within 5 % of either."""
    if fraction is None:
        return "?"
    pos = min(width - 1, int(fraction * width))
    cells = ["·"] * width
    cells[pos] = "◆" if fraction < 0.05 or fraction > 0.95 else "●"
    return "▕" + "".join(cells) + "▏"
