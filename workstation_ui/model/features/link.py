"""The link and delay display (seed MS-05..07): the LINK page's presets, the station's local compensations
(PREDICT, FILTER, RATE LIM), the loop delay they use, and the joint readout the display filter feeds."""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import Future
from dataclasses import dataclass
from typing import ClassVar

from server.protocol import messages as msg
from server.protocol.vocabulary import MAX_JITTER_S, MAX_LOOP_DELAY_S
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.delay import (
    SETTING_TOL,
    LowPass,
    filter_tau_s,
    link_key,
    link_preset,
    loop_delay_configured,
    rate_limit_scale,
)
from workstation_ui.model.panel_types import PanelFacts

TOGGLES = {"predict": "PREDICT", "filter": "FILTER", "rate_limit": "RATE LIM"}
"""``toggle:`` arguments (the station's local delay compensations, seed MS-06, MS-07) and their names."""


@dataclass(frozen=True)
class JointRow:
    """One line of the joint readout: position and rate in display units, and where q sits in its travel."""

    name: str
    group: str
    q: float  # deg for hinges, mm for slides
    qd: float  # deg/s or mm/s
    unit: str
    fraction: float | None  # 0 at the lower limit, 1 at the upper; None until limits are known


def seconds_label(value: float | None) -> str:
    """A delay on a 7-character LED line: ``2 s``, ``0.75 s``, ``--`` when unknown."""
    return "--" if value is None else f"{round(value, 2):g} s"


class LinkDisplay(Feature):
    """The LINK page's switches and what the station does about the delay it measures.

    ``delay`` is the core's measurement of every command's round trip and of the downlink.
    """

    ACTIONS: ClassVar[tuple[type[Action[LinkDisplay]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core
        self.delay = core.delay
        self.toggles: dict[str, bool] = {"predict": True, "filter": False, "rate_limit": False}
        self._filter = LowPass()
        self._displayed_q: dict[str, float] = {}

    def on_state(self, last: msg.State | None, state: msg.State) -> None:
        self._filter_display(state)

    @property
    def link_request(self) -> dict[str, float] | None:
        """The link setting this station asked for and telemetry does not show yet."""
        return self.core.link_request

    def loop_delay(self) -> tuple[float | None, str]:
        """The loop delay the compensation uses and where it comes from (seed MS-06 d: the current delay,
        measured): the median round trip of this station's latest commands under the link setting in force;
        before any reply under it, the measured downlink delay plus the configured uplink delay."""
        link = self.core.configured_link()
        rtt = self.delay.round_trip_s(link_key(link))
        if rtt is not None:
            return rtt, "measured round trip"
        if link is None:
            return None, "no link reported"
        down = self.delay.downlink_s()
        if down is None:
            return link.delay_up_s + link.delay_down_s, "configured"
        return down + link.delay_up_s, "measured downlink + configured uplink"

    def loop_delay_s(self) -> float | None:
        return self.loop_delay()[0]

    def set_link(self, **changes: float) -> Future[msg.Reply]:
        """Sends ``link`` with any of ``delay_up_s``, ``delay_down_s``, ``jitter_s`` (the LINK page)."""
        self.core.link_request = {**(self.core.link_request or {}), **changes}
        return self.core.send("link", dict(changes))

    def set_toggle(self, name: str, on: bool) -> None:
        """Switches a local compensation on or off: ``predict``, ``filter``, ``rate_limit`` (LINK page).

        Raises:
            KeyError: For another name.
        """
        if name not in self.toggles:
            raise KeyError(f"unknown switch {name!r}; switches: {', '.join(self.toggles)}")
        if self.toggles[name] == on:
            return
        self.toggles[name] = on
        if name == "filter" and self.core.state is not None:
            self._filter_display(self.core.state)  # on: starts from the value shown; off: the raw value at once
        self.core.note(f"{TOGGLES[name]}: {'ON' if on else 'OFF'} (this station)", ok=True)

    def toggle_effective(self, name: str) -> bool:
        """Whether a switched-on compensation acts now: the phantom shows, the filter filters, the rate
        limit scales (each needs a delay)."""
        if name == "predict":
            return self.phantom_wanted()
        if name == "filter":
            return self.filter_tau_s() > 0.0
        return self.rate_limit_factor() < 1.0

    def phantom_wanted(self) -> bool:
        """The phantom (3-D and video overlay) shows while PREDICT is on and the link has a delay (MS-07)."""
        delay = loop_delay_configured(self.core.configured_link())
        return self.toggles["predict"] and delay is not None and delay > 0.0

    def filter_tau_s(self) -> float:
        """The display filter's time constant now: 0.25 x the loop delay with FILTER on, else 0 (MS-06 a, d)."""
        return filter_tau_s(self.loop_delay_s()) if self.toggles["filter"] else 0.0

    def rate_limit_factor(self) -> float:
        """The factor on hand-controller commands: 1 / (1 + T / 1 s) with RATE LIM on, else 1 (MS-06 b, d)."""
        return rate_limit_scale(self.loop_delay_s()) if self.toggles["rate_limit"] else 1.0

    def displayed_q(self) -> dict[str, float]:
        """The joint positions the readout and the 3-D robot show: telemetry, low-pass filtered with FILTER."""
        return dict(self._displayed_q)

    def _filter_display(self, state: msg.State) -> None:
        raw = {name: j.q for name, j in state.joints.items()}
        if not self.toggles["filter"]:
            self._filter.reset()
            self._displayed_q = raw
            return
        self._displayed_q = self._filter.update(raw, self.core.state_received_at or self.core.clock(),
                                                self.filter_tau_s())

    def joint_rows(self, names: Sequence[str] | None = None) -> list[JointRow]:
        """The joint readout (filtered with FILTER), in telemetry's order."""
        state = self.core.state
        if state is None:
            return []
        rows = []
        for name, sample in state.joints.items():
            if names is not None and name not in names:
                continue
            info = self.core.joint_info.get(name)
            slide = info is not None and info.kind == "slide"
            scale, unit = (1000.0, "mm") if slide else (180.0 / math.pi, "deg")
            shown = self._displayed_q.get(name, sample.q)
            fraction = None
            if info is not None and info.upper > info.lower:
                fraction = min(1.0, max(0.0, (shown - info.lower) / (info.upper - info.lower)))
            group = info.group if info is not None else name.split("_")[0]
            rows.append(JointRow(name, group, shown * scale, sample.qd * scale, unit, fraction))
        return rows

    def legend_fields(self) -> dict[str, str]:
        # Under the setting in force only: one measured under an earlier setting is not this link's.
        rtt = self.delay.round_trip_s(link_key(self.core.configured_link()))
        return {"loop": seconds_label(loop_delay_configured(self.core.configured_link())),
                "rtt": "--" if rtt is None else f"{rtt:.1f} s"}


class _LinkPreset(Action[LinkDisplay]):
    """Latched when telemetry reports the preset in force; lit while this station's request for it is on its
    way. Disabled before telemetry, or with a robot side without a link model (``link`` would be refused)."""

    top: ClassVar[float]

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        try:
            value = float(args[0])
        except ValueError:
            value = math.nan
        if not 0.0 <= value <= cls.top:  # NaN fails too
            return f"{cls.kind} {args[0]!r} must be a number of seconds in [0, {cls.top:g}]"
        return None

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.core.configured_link() is not None

    def state(self, args: tuple[str, ...]) -> str:
        want = link_preset(self.kind, args[0])
        link = self.feature.core.configured_link()
        if link is not None and all(abs(getattr(link, k) - v) <= SETTING_TOL for k, v in want.items()):
            return "latched"
        asked = self.feature.core.link_request or {}
        if all(k in asked and abs(asked[k] - v) <= SETTING_TOL for k, v in want.items()):
            return "lit"
        return "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_link(**link_preset(self.kind, args[0]))


class LinkDelay(_LinkPreset):
    """``link_delay:<s>``: a loop delay, half each way; also lit when the same round trip is split otherwise."""

    kind, arity, top = "link_delay", 1, MAX_LOOP_DELAY_S

    def state(self, args: tuple[str, ...]) -> str:
        shown = super().state(args)
        link = self.feature.core.configured_link()
        if shown == "unlit" and link is not None and \
                abs(link.delay_up_s + link.delay_down_s - float(args[0])) <= SETTING_TOL:
            return "lit"
        return shown


class LinkJitter(_LinkPreset):
    """``link_jitter:<s>``: the link's jitter."""

    kind, arity, top = "link_jitter", 1, MAX_JITTER_S


class Toggle(Action[LinkDisplay]):
    """``toggle:<name>``: a local compensation; lit when on but idle (no delay to act on), latched when acting."""

    kind, arity = "toggle", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in TOGGLES else f"unknown switch {args[0]!r}; switches: {', '.join(TOGGLES)}"

    def state(self, args: tuple[str, ...]) -> str:
        f = self.feature
        return "unlit" if not f.toggles[args[0]] else "latched" if f.toggle_effective(args[0]) else "lit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.set_toggle(args[0], not self.feature.toggles[args[0]])


LinkDisplay.ACTIONS = (LinkDelay, LinkJitter, Toggle)
