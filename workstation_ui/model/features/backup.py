"""The backup switches (seed WH-28): discretes this station merges into every command block it sends."""

from __future__ import annotations

from collections.abc import Iterable

from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import BackupSwitchDef


class BackupSwitches(Feature):
    """The switches' flags; they live in the core (:attr:`StationCore.discretes`), whose send path merges them."""

    def __init__(self, core: StationCore, switches: Iterable[BackupSwitchDef]) -> None:
        self.core = core
        self.switches = tuple(switches)
        self.flags = core.discretes
        self.flags.update({b.name: False for b in self.switches})

    def set(self, name: str, value: bool) -> None:
        """Sets a backup switch discrete.

        Raises:
            KeyError: For a switch the panel does not have.
        """
        if name not in self.flags:
            raise KeyError(f"unknown backup switch {name!r}; known: {', '.join(self.flags)}")
        if self.flags[name] != value:
            self.flags[name] = value
            self.core.bump()
            self.core.send("discretes", {})  # the flags ride in every command block; send one now
