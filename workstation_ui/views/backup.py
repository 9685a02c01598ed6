"""The backup switches folder (seed WH-28): one checkbox per discrete this station merges into its commands."""

from __future__ import annotations

import viser

from workstation_ui.model.features.backup import BackupSwitches


class BackupView:
    """Checkboxes that post their changes; :meth:`refresh` shows the model's flags (a change made elsewhere)."""

    def __init__(self, server: viser.ViserServer, backup: BackupSwitches) -> None:
        self._backup = backup
        self.boxes: dict[str, viser.GuiCheckboxHandle] = {}
        post = backup.core.post
        for b in backup.switches:
            box = server.gui.add_checkbox(b.legend, initial_value=False,
                                          hint="discrete merged into every command block (seed WH-28)")
            box.on_update(lambda ev, name=b.name: post(lambda: backup.set(name, ev.target.value)))
            self.boxes[b.name] = box

    def refresh(self) -> None:
        for name, box in self.boxes.items():
            if box.value != self._backup.flags[name]:
                box.value = self._backup.flags[name]
