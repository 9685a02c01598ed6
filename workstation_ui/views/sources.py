"""Who drives each input device (the control column's INPUT SOURCES folder): the model's readout, as markdown."""

from __future__ import annotations

import viser

from workstation_ui.model.features.sources import InputSources


class InputSourcesView:
    """One row per input device: owner, rate, age, refusals, selection, and whether this screen streams it."""

    def __init__(self, server: viser.ViserServer, sources: InputSources) -> None:
        self._sources = sources
        with server.gui.add_folder("Input sources"):
            self.table = server.gui.add_markdown(_wrapped(sources.readout()))

    def refresh(self) -> None:
        content = _wrapped(self._sources.readout())
        if self.table.content != content:
            self.table.content = content


def _wrapped(markdown: str) -> str:
    # A class to find the table by (tests, and a page script); the blank lines keep it markdown inside.
    return f'<div class="fts-input-sources">\n\n{markdown}\n\n</div>'
