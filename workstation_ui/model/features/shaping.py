"""The RMS's command shaping on the SHAPING page (seed SS-01..SS-10): which shaper, its frequency (AUTO, or
set in 0.05 Hz steps), and where a Cartesian command is shaped (SS-10); the legends show the frequency the
sequence is designed for, how long it makes a move, the arm's first-mode estimate where it is now and the tip's
vibration amplitude (both live from telemetry). The robot side refuses a change while the RMS moves
(the refusal is on the log); telemetry's ``shaping`` is what the keys show."""

from __future__ import annotations

from typing import ClassVar

from server.protocol import messages as msg
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import PanelFacts

SHAPERS = ("off", "zv", "zvd", "ei", "digital")
OPTIONS = ("joint", "cartesian")
FREQ_STEP_HZ = 0.05
FREQ_RANGE_HZ = (0.05, 5.0)
"""FREQ +/- stays inside the robot side's accepted 0.01-5 Hz (the RMS's modes are well under 2 Hz)."""


class Shaping(Feature):
    ACTIONS: ClassVar[tuple[type[Action[Shaping]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core

    def setting(self) -> msg.ShapingState | None:
        state = self.core.state
        return state.shaping if state is not None else None

    def send(self, **fields: object) -> None:
        self.core.send("shaping", dict(fields))

    def legend_fields(self) -> dict[str, str]:
        state = self.core.state
        tip = state.rms_tip if state is not None else None
        vibration = f"{tip.vibration_m * 1000:.0f}MM" if tip is not None else "--"
        s = self.setting()
        if s is None:
            return {"shaper": "--", "shaping_freq": "--", "shaping_len": "--", "mode_freq": "--",
                    "tip_vib": vibration}
        return {"shaper": s.shaper.upper()[:7], "shaping_freq": f"{s.freq_hz:.2f}HZ",
                "shaping_len": f"{s.duration_s:.2f}S" if s.shaper != "off" else "--",
                "mode_freq": f"{s.mode_hz:.2f}HZ" if s.mode_hz > 0 else "--", "tip_vib": vibration}


class ShaperChoice(Action[Shaping]):
    """``shaper:NAME``: shape the RMS's commands with ``off``, ``zv``, ``zvd``, ``ei`` or ``digital``."""

    kind, arity = "shaper", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in SHAPERS else f"unknown shaper {args[0]!r}; shapers: {', '.join(SHAPERS)}"

    def state(self, args: tuple[str, ...]) -> str:
        s = self.feature.setting()
        return "latched" if s is not None and s.shaper == args[0] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.send(shaper=args[0])


class ShapingFrequency(Action[Shaping]):
    """``shaping_freq:auto|+|-``: the design frequency follows the configuration (AUTO), or steps by 0.05 Hz
    from the one designed for now."""

    kind, arity = "shaping_freq", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in ("auto", "+", "-") else f"shaping_freq takes auto, + or -, not {args[0]!r}"

    def enabled(self, args: tuple[str, ...]) -> bool:
        return self.feature.setting() is not None

    def state(self, args: tuple[str, ...]) -> str:
        s = self.feature.setting()
        return "latched" if args[0] == "auto" and s is not None and s.auto else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        s = self.feature.setting()
        if s is None:
            return
        if args[0] == "auto":
            self.feature.send(auto=True)
            return
        step = FREQ_STEP_HZ if args[0] == "+" else -FREQ_STEP_HZ
        lo, hi = FREQ_RANGE_HZ
        self.feature.send(freq_hz=round(min(hi, max(lo, s.freq_hz + step)), 2))


class ShapingOption(Action[Shaping]):
    """``shaping_option:joint|cartesian``: shape a resolved command's joint rates (SS-10 a) or the Cartesian
    command itself (SS-10 b)."""

    kind, arity = "shaping_option", 1

    @classmethod
    def check(cls, args: tuple[str, ...], facts: PanelFacts) -> str | None:
        return None if args[0] in OPTIONS else f"shaping_option takes joint or cartesian, not {args[0]!r}"

    def state(self, args: tuple[str, ...]) -> str:
        s = self.feature.setting()
        return "latched" if s is not None and s.option == args[0] else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        self.feature.send(option=args[0])


Shaping.ACTIONS = (ShaperChoice, ShapingFrequency, ShapingOption)
