"""The procedure beside the primary monitor: title, purpose, E-moves and steps with the current one
highlighted and the confirmation points marked, a bar for the step and one for the whole procedure, and the
operator's messages (why it waits, why it failed). It shows while a procedure is selected, reviewed or run
(``Procedures.display``); the logic is in ``workstation_ui/model/procedures.py``."""

from __future__ import annotations

import html

import viser

from workstation_ui.model.features.procedures import Procedures
from workstation_ui.model.procedures import ProcedureDisplay, StepRow, TaskTree

_MARK = {"done": "✓", "current": "▶", "waiting": "⏸", "failed": "✗", "pending": "·"}
_ROW_STYLE = {
    "done": "color:#8a8f98",
    "current": "background:#4a3600;color:#ffe27a;font-weight:bold",
    "waiting": "background:#4a3600;color:#ffe27a;font-weight:bold;outline:1px solid #ffb000",
    "failed": "background:#4a0c0c;color:#ff8a8a;font-weight:bold",
    "pending": "color:#d0d4da",
}
_SOURCE_COLOUR = {"run": "#ffb000", "review": "#8cff78", "selected": "#a8873a"}
"""The bars: the review's is the review phantom's green (app.REVIEW_COLOR)."""
_TONE_COLOUR = {"ok": "#8cff78", "bad": "#ff6b6b", "warn": "#ffb000", "busy": "#ffe27a", "idle": "#a8873a"}
"""The headline and the run note: green only for success (issue 20), red for failed or aborted, amber when
it waits for the operator or was cancelled."""
_EMOVE_MARK = {"done": "✓", "failed": "✗", "current": "▶", "pending": "·"}


def _bar(fraction: float | None, colour: str) -> str:
    width = 0.0 if fraction is None else max(0.0, min(1.0, fraction)) * 100.0
    return (f'<div style="height:8px;background:#1b1d21;border:1px solid #3a3a3a;border-radius:2px">'
            f'<div style="height:100%;width:{width:.1f}%;background:{colour}"></div></div>')


def _step(row: StepRow) -> str:
    confirm = (' <span title="the run waits here for CONFIRM" style="color:#ffb000;font-weight:bold">'
               '◆ CONFIRM</span>') if row.confirm else ""
    expected = f' <span style="color:#8a8f98">~{row.expected_s:.1f} s</span>' if row.expected_s else ""
    return (f'<div class="fts-proc-step" data-index="{row.index}" data-status="{row.status}" '
            f'style="padding:1px 4px;{_ROW_STYLE[row.status]}">{_MARK[row.status]} {row.index + 1}. '
            f'{html.escape(row.title)} <code style="font-size:10px">{html.escape(row.verb)}</code>'
            f'{confirm}{expected}</div>')


def tree_html(tree: TaskTree) -> str:
    """The NASREM levels as nested ``<details>``: service bay > task > E-moves (each collapsible, the ones at
    work open) > primitive steps."""
    emoves = []
    for e in tree.emoves:
        marks = f' · <span style="color:#ffb000">◆ {e.confirms}</span>' if e.confirms else ""
        head = (f'{_EMOVE_MARK[e.status]} E-move {e.index + 1}: {html.escape(e.name)}' if e.name
                else f'{_EMOVE_MARK[e.status]} steps')
        colour = "#8a8f98" if e.status == "done" else "#ff8a8a" if e.status == "failed" else "#a8873a"
        emoves.append(f'<details class="fts-proc-emove" data-index="{e.index}" data-status="{e.status}" '
                      f'data-folded="{0 if e.expanded else 1}"{" open" if e.expanded else ""} '
                      f'style="margin:1px 0 1px 10px"><summary style="cursor:pointer;color:{colour}">{head} · '
                      f'{len(e.steps)} steps{marks}</summary>{"".join(_step(r) for r in e.steps)}</details>')
    return (f'<div class="fts-proc-tree" style="margin-top:4px;max-height:300px;overflow-y:auto">'
            f'<details class="fts-proc-bay" open><summary style="cursor:pointer;color:#8a8f98">Service bay: '
            f'{html.escape(tree.bay)}</summary>'
            f'<details class="fts-proc-task" open style="margin-left:10px"><summary style="cursor:pointer;'
            f'color:#d0d4da">Task: {html.escape(tree.task)} · {html.escape(tree.status)}</summary>'
            f'{"".join(emoves)}</details></details></div>')


def procedure_html(d: ProcedureDisplay) -> str:
    """The block as HTML; every text from the robot side is escaped."""
    colour = _SOURCE_COLOUR.get(d.source, "#a8873a")
    parts = [f'<div class="fts-proc" data-name="{html.escape(d.name)}" data-source="{d.source}" '
             f'data-state="{html.escape(d.state)}" style="font:12px/16px sans-serif;color:#d0d4da">',
             # Wraps rather than clips: a long title and headline share a narrow column (issue 20).
             f'<div style="display:flex;flex-wrap:wrap;justify-content:space-between;gap:0 6px">'
             f'<b style="min-width:0;overflow-wrap:anywhere">{html.escape(d.title)}</b>'
             f'<span class="fts-proc-headline" data-tone="{d.tone}" style="color:{_TONE_COLOUR[d.tone]};'
             f'font-weight:bold;overflow-wrap:anywhere">{html.escape(d.headline)}</span></div>']
    if d.message:
        tone = "#4a0c0c;color:#ff8a8a" if d.failed else "#241a00;color:#ffe27a"
        parts.append(f'<div class="fts-proc-message" style="margin:4px 0;padding:3px 5px;background:{tone};'
                     f'border-radius:3px">{html.escape(d.message)}</div>')
    shown = min(d.step + (0 if d.done else 1), len(d.steps))
    parts += [f'<div style="margin-top:4px">procedure: step {shown} of {len(d.steps)} · {d.progress * 100:.0f} %</div>',
              f'<div class="fts-proc-bar" data-progress="{d.progress:.3f}">{_bar(d.progress, colour)}</div>']
    if d.source != "selected":
        step_fill = "" if d.step_progress is None else f"{d.step_progress:.3f}"
        parts += [f'<div>step: {html.escape(d.step_label)}</div>',
                  f'<div class="fts-proc-step-bar" data-progress="{step_fill}">{_bar(d.step_progress, colour)}</div>']
    parts.append(tree_html(d.tree()))
    parts.append(f'<div class="fts-proc-run-note" data-tone="{d.note_tone}" '
                 f'style="margin-top:4px;color:{_TONE_COLOUR[d.note_tone]}">{html.escape(d.run_note)}</div>')
    # What it is for comes last: under the monitor, the message, the bars and the current step come first.
    if d.purpose:
        parts.append(f'<div style="margin-top:4px;color:#8a8f98;font-size:11px">{html.escape(d.purpose)}</div>')
    if d.preconditions:
        parts.append('<div style="color:#8a8f98;font-size:11px">needs: '
                     + ", ".join(f"<code>{html.escape(p)}</code>" for p in d.preconditions) + "</div>")
    parts.append("</div>")
    return "".join(parts)


class ProcedureView:
    """The block under the primary monitor; hidden while no procedure is selected, reviewed or running."""

    def __init__(self, gui: viser.GuiApi, procedures: Procedures) -> None:
        self._procedures = procedures
        self.block = gui.add_html("", visible=False)

    def refresh(self) -> None:
        d = self._procedures.display()
        content = "" if d is None else procedure_html(d)
        if self.block.content != content:
            self.block.content = content
        if self.block.visible != (d is not None):
            self.block.visible = d is not None
