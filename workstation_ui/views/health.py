"""The primary display's HEALTH & STATUS page and the SAFETY page's diagnostics (seed WH-19 a, c)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import viser

from workstation_ui.model.station import StationModel
from workstation_ui.views.annunciators import history_markdown


def health_markdown(model: StationModel, extra: Sequence[tuple[str, str]] = ()) -> str:
    """The HEALTH & STATUS rows; ``extra`` adds (item, status) rows."""
    s = model.state
    if s is None:
        return "_waiting for telemetry_"
    core, cameras = model.core, model.cameras
    age = core.telemetry_age() or 0.0
    rows = [
        "| item | status |", "|:--|:--|",
        f"| telemetry | {'OK' if core.link_ok() else '**STALE**'} · age {age:.1f} s · seq {s.seq} |",
        f"| sim time | {s.sim_time:.2f} s |",
        f"| emergency stop | {'**ACTIVE**' if s.estop else 'clear'} |",
        *(f"| {arm} mode | `{mode}` |" for arm, mode in s.mode.items()),
        f"| command authority | {model.authority.view().status()} |",
        f"| station | `{model.station_id}` · page {model.page} |",
    ]
    for monitor, camera in cameras.monitors.items():
        fa = cameras.frame_age(camera) if camera else None
        rows.append(f"| {monitor} | {cameras.camera_label(camera)}"
                    + (f" · frame age {fa:.1f} s |" if fa is not None and camera in cameras.frames else " |"))
    on = [name for name, value in model.backup.flags.items() if value]
    rows.append(f"| backup discretes | {', '.join(on) or 'none set'} |")
    link = core.configured_link()
    if link is not None:
        down = core.delay.downlink_s()
        rtt = core.delay.round_trip_s(any_setting=True)
        rows.append(f"| link | loop {link.delay_up_s + link.delay_down_s:.2f} s set · measured round trip "
                    f"{'--' if rtt is None else f'{rtt:.2f} s'} · downlink "
                    f"{'--' if down is None else f'{down:.2f} s'} · {link.in_flight} in flight |")
    rows += [f"| {item} | {status} |" for item, status in extra]
    return "\n".join(rows)


def diagnostics_markdown(model: StationModel, dropped: Mapping[str, int], extra: Sequence[str] = ()) -> str:
    """Safety messages and system diagnostics: active C&W with their sources, what the station dropped
    (``dropped``: what -> count), and ``extra`` lines (the station's own threads: predictor, video overlay)."""
    lines = ["**Active conditions**", ""]
    active = [a for a in model.cw.annunciators.values() if a.lit]
    if not active:
        lines.append("_none_")
    for a in active:
        lines.append(f"- **{a.definition.legend}** ({a.definition.level}, {a.state}): "
                     + (", ".join(a.sources) or "cleared, not yet acknowledged"))
    lines.append("")
    lines += [f"{what} dropped: {count}  " for what, count in dropped.items()]
    lines += [f"  \n{line}" for line in extra]
    return "\n".join(lines)


class HealthView:
    """HEALTH rows, SAFETY diagnostics and the C&W history, each in a markdown handle the page placed.

    Args:
        model: The station model.
        health, diagnostics, history: Where each goes (in the primary display's tabs).
        rows: Extra HEALTH rows now: (item, status).
        dropped: What the station dropped so far: what -> count.
        lines: Extra diagnostics lines now.
    """

    def __init__(self, model: StationModel, health: viser.GuiMarkdownHandle, diagnostics: viser.GuiMarkdownHandle,
                 history: viser.GuiMarkdownHandle, rows: Callable[[], Sequence[tuple[str, str]]],
                 dropped: Callable[[], Mapping[str, int]], lines: Callable[[], Sequence[str]]) -> None:
        self._model = model
        self.health, self.diagnostics, self.history = health, diagnostics, history
        self._rows, self._dropped, self._lines = rows, dropped, lines

    def refresh(self) -> None:
        m = self._model
        for handle, content in ((self.health, health_markdown(m, self._rows())),
                                (self.diagnostics, diagnostics_markdown(m, self._dropped(), self._lines())),
                                (self.history, history_markdown(m.cw))):
            if handle.content != content:
                handle.content = content
