"""Who drives each input device, as this station sees it (docs/bus.md, "Input ownership"): whether its own
on-screen controls stream, the SOURCE choice on the POS CTL page, and the per-device readout.

The robot side lets one source drive a device at a time and reports it in ``fts/state`` ``inputs``. The
station's on-screen controls (mini-master sliders, hand-controller gizmo, RMS joint drive; source
``<station>/onscreen``) stream a device only when that can be what flies the arm:

- the authority holder selected a source for the device: only if it is this screen;
- first come (no selection): while the device is idle or this screen owns it, unless another source that is
  not a screen and could own the device (any station's while nobody holds authority, else the holder's
  station's) is heard on it. A hardware driver or a replay beats the screen: this screen's stream stopping
  lets the robot side hand the device over once the screen has been quiet for the stale time, where a
  screen that kept streaming its resting sliders would hold the device for ever. Two screens never yield to
  each other, so two stations cannot hand a device back and forth.

A device this screen does not stream has its control follow the arm, as outside teleop (the features that
own the controls ask :meth:`InputSources.streams`), so taking it back later does not jump.
"""

from __future__ import annotations

from collections.abc import Iterable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import ClassVar, TypeVar

from server.protocol import messages as msg
from server.protocol.keys import source_id, station_of_source
from server.protocol.verbs import input_function
from server.protocol.vocabulary import AUTHORITY_FUNCTIONS
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.inputs import ONSCREEN

AUTO_LEGEND = "AUTO"
ONSCREEN_LEGEND = "ONSCRN"
LEGEND_CHARS = 7
"""A PDP legend line holds about 7 characters (panel.toml)."""
PENDING_AFTER_REPLY_S = 1.0
"""How long a SOURCE press that was accepted shows as the choice before telemetry reports it: a state captured
before the command was applied may still arrive after its reply."""

S = TypeVar("S")


def is_onscreen(source: str) -> bool:
    """Whether ``source`` (a full id) is some station's on-screen controls."""
    return source.partition("/")[2] == ONSCREEN


@dataclass
class _Pending:
    source: str | None
    future: Future[msg.Reply]
    replied_at: float | None = None


class InputSources(Feature):
    """The station's side of input ownership: which devices its on-screen controls stream, the SOURCE choice.

    Args:
        core: The station's shared core (telemetry's ``inputs``, authority, the send path).
    """

    ACTIONS: ClassVar[tuple[type[Action[InputSources]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core
        self._pending: _Pending | None = None

    @property
    def own(self) -> str:
        """This station's on-screen source, full id."""
        return source_id(self.core.station_id, ONSCREEN)

    def _inputs(self) -> dict[str, msg.InputStatus]:
        state = self.core.state
        return state.inputs if state is not None else {}

    # --- whether the screen streams ------------------------------------------------------------------------

    def may_own(self, source: str, device: str | None = None) -> bool:
        """Whether the robot side would let ``source`` own ``device`` now (the command authority of the function the
        device drives; without a device, of every function)."""
        view = self.core.authority()
        station = station_of_source(source)
        if device is None:
            return all(view.may_station(station, f) for f in AUTHORITY_FUNCTIONS)
        state = self.core.state
        function = input_function(device, state.hc.arm if state is not None and state.hc is not None else "rms")
        return function is not None and view.may_station(station, function)

    def streams(self, device: str) -> bool:
        """Whether this station's on-screen control of ``device`` streams (the module's rule); True for a
        device telemetry does not report (before any, or from a robot side without ownership)."""
        status = self._inputs().get(device)
        if status is None:
            return True
        own = self.own
        if status.selected is not None:
            return status.selected == own
        owner = status.source
        if owner is not None and owner != own and self.may_own(owner, device):
            return False
        return not any(s != own and not is_onscreen(s) and self.may_own(s, device) for s in status.heard)

    def filter(self, samples: Iterable[tuple[str, S]]) -> tuple[tuple[str, S], ...]:
        """The (device, sample) pairs of the devices this screen streams."""
        return tuple((device, sample) for device, sample in samples if self.streams(device))

    # --- the SOURCE choice ----------------------------------------------------------------------------------

    def selected(self) -> str | None:
        """The selection telemetry reports, as one choice: another source selected on some device, else this
        screen if selected on some device, else None (first come on every device)."""
        chosen = {s.selected for s in self._inputs().values()} - {None}
        others = sorted(s for s in chosen if s is not None and s != self.own)
        if others:
            return others[0]
        return self.own if chosen else None

    def choice(self) -> str | None:
        """The SOURCE choice shown: the one last pressed until telemetry reports it, else :meth:`selected`."""
        return self._pending.source if self._pending is not None else self.selected()

    def options(self) -> list[str | None]:
        """What SOURCE cycles through: first come (None), this screen, every other source heard, sorted."""
        heard = {s for status in self._inputs().values() for s in status.heard} - {self.own}
        return [None, self.own, *sorted(heard)]

    def next_choice(self) -> str | None:
        """The choice after the current one; first come after a choice no longer heard."""
        options, current = self.options(), self.choice()
        if current not in options:
            return None
        return options[(options.index(current) + 1) % len(options)]

    def cycle(self) -> Future[msg.Reply]:
        """SOURCE pressed: selects the next choice with ``input_source``. First come and this screen apply to
        every device; a heard source to the devices it is heard on."""
        source = self.next_choice()
        body: dict[str, object] = {"source": source}
        if source is not None and source != self.own:
            body["devices"] = sorted(d for d, s in self._inputs().items() if source in s.heard)
        future = self.core.send("input_source", body)
        self._pending = _Pending(source, future)
        self.core.bump()
        return future

    @property
    def pending(self) -> bool:
        """A SOURCE press telemetry does not show yet."""
        return self._pending is not None

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        pending = self._pending
        if pending is None:
            return
        if self.selected() == pending.source:
            self._pending = None
        elif pending.future.done():
            now = self.core.clock()
            if not pending.future.result().ok:
                self._pending = None  # refused: the log says why; the legend shows what holds
            elif pending.replied_at is None:
                pending.replied_at = now
            elif now - pending.replied_at > PENDING_AFTER_REPLY_S:
                self._pending = None  # accepted, then changed again (a new holder clears selections)

    def short(self, source: str | None) -> str:
        """A choice on a PDP legend: AUTO, ONSCRN, or the source (without this station's own prefix), cut to
        :data:`LEGEND_CHARS`."""
        if source is None:
            return AUTO_LEGEND
        if source == self.own:
            return ONSCREEN_LEGEND
        station, _, name = source.partition("/")
        return (name if station == self.core.station_id else source)[:LEGEND_CHARS]

    def legend_fields(self) -> dict[str, str]:
        return {"source": self.short(self.choice())}

    # --- the readout ------------------------------------------------------------------------------------

    def readout(self) -> str:
        """Markdown: one row per device: its owner (or idle), rate, age of its newest sample, samples refused
        from other sources, and the holder's selection; and which devices this screen streams."""
        state = self.core.state
        if state is None:
            return "waiting for telemetry"
        if not state.inputs:
            return "the robot side reports no input devices"
        choice = self.choice()
        what = ("first come" if choice is None else "this screen" if choice == self.own else choice)
        rows = [f"**SOURCE** {self.short(choice)} ({what}{', sent' if self.pending else ''})", "",
                "| device | owner | Hz | age | refused | selected | screen |",
                "| --- | --- | --- | --- | --- | --- | --- |"]
        for device in sorted(state.inputs):
            s = state.inputs[device]
            age = "--" if s.age_s is None else f"{s.age_s:.2f} s"
            selected = "" if s.selected is None else "SEL" if s.selected == s.source else s.selected
            screen = "streams" if self.streams(device) else "follows"
            rows.append(f"| {device} | {s.source or 'idle'} | {s.rate_hz:.0f} | {age} | {sum(s.refused.values())} "
                        f"| {selected} | {screen} |")
        return "\n".join(rows)


class InputSourceSwitch(Action[InputSources]):
    """``input_source``: cycles SOURCE: AUTO (first come) -> ONSCRN (this screen) -> each other source heard on
    the bus -> AUTO. Latched while a selection is in force, lit while a press is on its way; disabled while
    this station may command no arm (the verb needs an arm's authority function)."""

    kind, arity = "input_source", 0

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.core.authority().may_command_an_arm  # it selects for the devices of those arms

    def state(self, args: tuple[str, ...]) -> str:
        if self.feature.pending:
            return "lit"
        return "unlit" if self.feature.choice() is None else "latched"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.cycle()


InputSources.ACTIONS = (InputSourceSwitch,)
