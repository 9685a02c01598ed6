"""The backup switches (seed WH-28): discretes this station merges into every command block it sends."""

from __future__ import annotations

from collections.abc import Iterable

from workstation_ui.model.actions import Feature
from workstation_ui.model.core import StationCore
from workstation_ui.model.panel_types import BackupSwitchDef

EFFECTS = {
    "rms_brakes": "RMS joint brakes on: the RMS stops and is held against every command (lights RMS BRAKES)",
    "rms_safing": "both robots stop and hold; the computer path is inhibited, only the RMS's direct and backup "
                  "drive remain (ES-03; lights SAFING)",
    "direct_drive_enable": "enables the RMS's DIRECT DRIVE mode: one joint by hardwire, bypassing the software (ES-03)",
    "backup_drive_enable": "enables the RMS's BACKUP DRIVE mode: one joint on the alternate power source (ES-03)",
    "fts_power_safe": "FTS power off: its arms, grippers and head stop on their brakes and refuse commands "
                      "(lights FTS PWR OFF)",
    "clearance_inhibit": "the clearance rules annunciate but neither slow nor stop (lights CLR INHIBIT)",
}
"""What each backup switch does, for its tooltip (docs/panel.md, "Backup switches")."""


class BackupSwitches(Feature):
    """The switches' flags; they live in the core (:attr:`StationCore.discretes`), whose send path merges them."""

    def __init__(self, core: StationCore, switches: Iterable[BackupSwitchDef]) -> None:
        self.core = core
        self.switches = tuple(switches)
        self.flags = core.discretes
        self.flags.update({b.name: False for b in self.switches})

    def hint(self, name: str, fallback: str = "") -> str:
        """The switch's tooltip: what it does (else ``fallback``, its panel.toml hint), and that it rides in every
        command block (seed WH-28)."""
        effect = EFFECTS.get(name, fallback)
        tail = "a discrete merged into every command block (seed WH-28)"
        return f"{effect}; {tail}" if effect else tail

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
