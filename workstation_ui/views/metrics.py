"""The RUN METRICS folder in the control column (issue 18 item 4): the recorders on the bus (file, size, or why one
stopped), the live metrics of the run so far, NEW RUN,
and, when a procedure run ends, its summary at the top of the folder, in the folder's title and as a
notification on every open page, so the operator sees it without asking.

Thin: :class:`workstation_ui.model.features.metrics.RunMetricsDisplay` computes and words everything.
"""

from __future__ import annotations

import html

import viser

from workstation_ui.model.features.metrics import RunMetricsDisplay, Summary
from workstation_ui.model.station import StationModel

TITLE = "Run metrics"
NOTIFY_CLOSE_S = 30.0
"""The summary's notification closes itself after this; the folder keeps it until the next run ends."""


def live_html(rows: list[tuple[str, str]]) -> str:
    cells = "".join(f'<tr><td style="color:#999;padding-right:8px">{html.escape(k)}</td>'
                    f'<td class="fts-metric">{html.escape(v)}</td></tr>' for k, v in rows)
    return f'<table class="fts-metrics" style="font:11px/15px monospace">{cells}</table>'


def summary_html(summary: Summary | None) -> str:
    if summary is None:
        return ""
    colour = "#2c8" if summary.ok else "#ffb000"
    lines = "".join(f"<div>{html.escape(line)}</div>" for line in summary.lines)
    return (f'<div class="fts-metrics-summary" data-seq="{summary.seq}" style="font:11px/15px monospace;'
            f'border-left:3px solid {colour};padding-left:6px;margin-bottom:6px">'
            f'<div style="font-weight:bold;color:{colour}">{html.escape(summary.headline)}</div>{lines}</div>')


class MetricsView:
    """The folder: the last run's summary, the live rows and NEW RUN.

    Args:
        server: The station's viser server (for the notifications).
        model: The station model (NEW RUN is posted to it).
    """

    def __init__(self, server: viser.ViserServer, model: StationModel) -> None:
        self._server = server
        self._metrics: RunMetricsDisplay = model.metrics
        self._recordings = model.recordings
        self._shown_seq = 0
        self.folder = server.gui.add_folder(TITLE, expand_by_default=False)
        with self.folder:
            self.summary = server.gui.add_html("", visible=False)
            self.live = server.gui.add_html(live_html([]))
            self.new_run = server.gui.add_button("NEW RUN", hint="Start the run metrics again from now")
        self.new_run.on_click(lambda _: model.post(self._metrics.new_run))

    def refresh(self, text: bool = True) -> None:
        summary = self._metrics.summary
        seq = summary.seq if summary is not None else 0
        if seq != self._shown_seq:
            self._shown_seq = seq
            self.summary.content = summary_html(summary)
            self.summary.visible = summary is not None
            self.folder.label = f"{TITLE}: {summary.headline.removeprefix('procedure ')}" if summary else TITLE
            if summary is not None:
                self.folder.expand_by_default = True  # pages opened from now on; an open page gets the notification
                # The notification shows plain text on one flow (newlines collapse): the steps follow the headline.
                body = "; ".join((summary.headline, *summary.lines))
                for client in self._server.get_clients().values():
                    client.add_notification("Procedure run ended", body, auto_close_seconds=NOTIFY_CLOSE_S,
                                            color="green" if summary.ok else "yellow")
        if text:
            content = live_html(self._recordings.rows() + self._metrics.live_rows())
            if self.live.content != content:
                self.live.content = content
