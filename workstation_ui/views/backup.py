"""The backup switches folder (seed WH-28): one checkbox per discrete this station merges into its commands."""

from __future__ import annotations

import viser

from workstation_ui.model.features.backup import BackupSwitches


class BackupView:
    """Checkboxes that post their changes; :meth:`refresh` shows the model's flags (a change made elsewhere)."""

    def __init__(self, server: viser.ViserServer, backup: BackupSwitches) -> None:
        self._backup = backup
        self.boxes: dict[str, viser.GuiCheckboxHandle] = {}
        for b in backup.switches:
            # What it does (features/backup.py EFFECTS, else its panel.toml hint) and its seed IDs (issue 20: every
            # control has a tooltip saying what it does).
            box = server.gui.add_checkbox(b.legend, initial_value=False,
                                          hint=f"{backup.hint(b.name, b.hint)}. Seed: {b.seed or 'WH-28'}")
            box.on_update(lambda ev, name=b.name: self._flip(name, bool(ev.target.value)))
            self.boxes[b.name] = box
        self._shown = dict(backup.flags)

    def _flip(self, name: str, value: bool) -> None:
        # The value is taken now, on viser's thread: read when the post runs, it could already be the model's
        # old flag, put back by a refresh in between, and the click would be lost.
        self._backup.core.post(lambda: self._backup.set(name, value))

    def refresh(self) -> None:
        # Only a change of the model's flag is pushed to the page (another path set it): pushing whenever the
        # box differs would undo a click whose post has not run yet.
        for name, box in self.boxes.items():
            flag = self._backup.flags[name]
            if flag != self._shown[name]:
                self._shown[name] = flag
                if box.value != flag:
                    box.value = flag
