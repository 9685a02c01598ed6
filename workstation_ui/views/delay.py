"""The delay made visible (seed MS-06 c): the configured link beside what this station measures, the
compensations in force, and a timeline of this station's commands in flight."""

from __future__ import annotations

import html

import viser

from workstation_ui.model.delay import InFlight, link_key
from workstation_ui.model.features.link import LinkDisplay

_BAR_CSS = ("position:relative;height:9px;background:#1b1b1b;border:1px solid #3a3a3a;border-radius:2px;"
            "overflow:hidden")
_ROW_CSS = "display:grid;grid-template-columns:8.5em 4em 1fr;gap:6px;align-items:center;font:11px monospace"


def _s(value: float | None, digits: int = 2) -> str:
    return "--" if value is None else f"{value:.{digits}f} s"


def delay_markdown(link_display: LinkDisplay) -> str:
    """Configured against measured, and what the compensations do with the measurement."""
    core = link_display.core
    link = core.configured_link()
    if link is None:
        configured = "no link reported" if core.state is not None else "waiting for telemetry"
    else:
        configured = (f"{_s(link.delay_up_s + link.delay_down_s)} (up {_s(link.delay_up_s)} · down "
                      f"{_s(link.delay_down_s)} · jitter {_s(link.jitter_s)}"
                      + (f" · loss {100 * link.loss:.0f} %" if link.loss else "") + ")")
    d = link_display.delay
    spread = d.downlink_range_s()
    downlink = _s(d.downlink_s()) + (f" ({spread[0]:.2f}..{spread[1]:.2f})" if spread else "")
    loop, source = link_display.loop_delay()
    lines = [
        f"**Loop delay** set {configured}",
        f"**Measured** {round_trip_text(link_display)}"
        + f" · downlink **{downlink}**" + (f" · {d.lost} lost" if d.lost else ""),
        f"**Compensating for** {_s(loop)} ({source}) · reply timeout {_s(core.reply_timeout_s(), 1)}",
        "**" + " · ".join(_toggle(link_display, name) for name in ("predict", "filter", "rate_limit")) + "**",
    ]
    return "  \n".join(lines)


def round_trip_text(link_display: LinkDisplay) -> str:
    """The measured round trip under the link setting in force only, with how many replies it is the median of,
    and the last reply only if it was under that setting too. Issue 20: the median over every setting beside
    the last reply read "round trip 0.01 s (last MODE 4.02 s)", both true and contradicting each other."""
    d = link_display.delay
    key = link_key(link_display.core.configured_link())
    rtt, n = d.round_trip_s(key), d.round_trip_count(key)
    last = d.last_round_trip
    if rtt is None:
        text = "round trip **--** (no reply yet under this setting"
        if last is not None:
            text += f"; the last, {html.escape(last[0].upper())} {_s(last[1])}, was under an earlier one"
        return text + ")"
    text = f"round trip **{_s(rtt)}** ({'median of the last ' + str(n) + ' replies' if n > 1 else '1 reply'}"
    if last is not None and n > 1 and d.last_round_trip_key == key:
        text += f", last {html.escape(last[0].upper())} {_s(last[1])}"
    return text + ")"


def _toggle(link: LinkDisplay, name: str) -> str:
    on = link.toggles[name]
    if name == "predict":
        shown = "phantom shown" if link.phantom_wanted() else "no delay: phantom hidden"
        return f"PREDICT {'on, ' + shown if on else 'off'}"
    if name == "filter":
        tau = link.filter_tau_s()
        return f"FILTER {'off' if not on else f'on, tau {tau:.2f} s' if tau > 0 else 'on, idle'}"
    k = link.rate_limit_factor()
    return f"RATE LIM {'off' if not on else f'on, x{k:.2f}' if k < 1.0 else 'on, idle'}"


def in_flight_html(commands: list[InFlight], limit: int = 8) -> str:
    """One row per command in flight: verb, age, and a bar filling toward its expected round trip."""
    if not commands:
        return '<div class="fts-in-flight" data-count="0" style="font:11px monospace;color:#888">' \
               "no commands in flight</div>"
    rows = []
    for c in commands[-limit:]:
        p = c.progress
        fill = 100.0 * min(1.0, p) if p is not None else 100.0
        # Amber while on its way, red once overdue (the reply should have come: lost, or a longer delay).
        color = "#ffb000" if p is None or p <= 1.1 else "#d01010"
        label = "?" if p is None else f"{100 * p:.0f} %"
        rows.append(f'<div class="fts-in-flight-row" data-verb="{html.escape(c.verb)}" style="{_ROW_CSS}">'
                    f'<span>{html.escape(c.verb.upper())}</span><span>{c.age_s:.1f} s</span>'
                    f'<div style="{_BAR_CSS}" title="{label} of the expected round trip">'
                    f'<div style="width:{fill:.0f}%;height:100%;background:{color}"></div></div></div>')
    more = len(commands) - limit
    tail = f'<div style="font:11px monospace;color:#888">and {more} more</div>' if more > 0 else ""
    return f'<div class="fts-in-flight" data-count="{len(commands)}">{"".join(rows)}{tail}</div>'


class DelayView:
    """The control column's LINK & DELAY folder."""

    def __init__(self, server: viser.ViserServer, link: LinkDisplay) -> None:
        self._link = link
        with server.gui.add_folder("Link & delay"):
            self.numbers = server.gui.add_markdown("")
            self.timeline = server.gui.add_html("")
        self.refresh()

    def refresh(self) -> None:
        for handle, content in ((self.numbers, delay_markdown(self._link)),
                                (self.timeline, in_flight_html(self._link.delay.in_flight()))):
            if handle.content != content:
                handle.content = content
