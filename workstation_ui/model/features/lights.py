"""The bay's lights as telemetry reports them, and the LIGHTS page's switches (off -> on -> dim -> off)."""

from __future__ import annotations

from typing import ClassVar

from server.protocol.vocabulary import LIGHT_DIM_LEVEL
from workstation_ui.model.actions import Action, Feature
from workstation_ui.model.core import StationCore

FULL = 0.999
"""A level at or above this shows a light fully on (a float reported back may not be exactly 1)."""


class Lights(Feature):
    ACTIONS: ClassVar[tuple[type[Action[Lights]], ...]]

    def __init__(self, core: StationCore) -> None:
        self.core = core

    def light_level(self, light: str) -> float:
        lights = getattr(self.core.state, "lights", None) or {}
        return float(lights.get(light, 0.0))


class Light(Action[Lights]):
    """``light:<name>``: steps the light off -> on -> dim -> off; latched on, lit dimmed."""

    kind, arity = "light", 1

    def state(self, args: tuple[str, ...]) -> str:
        level = self.feature.light_level(args[0])
        return "latched" if level >= FULL else "lit" if level > 0.0 else "unlit"

    def press(self, args: tuple[str, ...]) -> None:
        level = self.feature.light_level(args[0])
        following = 1.0 if level <= 0.0 else LIGHT_DIM_LEVEL if level >= FULL else 0.0
        self.feature.core.send("light", {"light": args[0], "level": following})


Lights.ACTIONS = (Light,)
