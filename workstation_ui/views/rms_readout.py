"""The RMS's D&C readout block under the PDP keys on the RMS pages (issue 20; seed ES-03, TR-07): the point of
resolution's position, attitude and rates in the selected frame, the reach against the envelope, the RMS LOAD
caution, and on the RMS JNT page the selected joint's angle against its limits.

Thin: :meth:`workstation_ui.model.features.rms.RmsDrive.dc_readout` and ``joint_readout`` decide what shows; this
formats them as one HTML block, pushed only when its text changes.
"""

from __future__ import annotations

import html

import viser

from workstation_ui.model.features.pages import Pages
from workstation_ui.model.features.rms import RMS_PAGES, DcReadout, JointReadout, RmsDrive

_STYLE = {
    "clear": "color:#9c9;background:#141414;border-color:#2a2a2a",
    "caution": "color:#1a1200;background:#ffb000;border-color:#ffb000",
    "warning": "color:#fff;background:#d01010;border-color:#d01010",
}
_CELL = "font:bold 11px/14px 'Liberation Mono',monospace;padding:1px 6px;border:2px solid;border-radius:3px"


def _r(values: tuple[float, ...], digits: int) -> tuple[float, ...]:
    # + 0.0 folds -0.0 into 0.0, so a still arm does not flicker between signs (as the joint table does).
    return tuple(round(v, digits) + 0.0 for v in values)


def _row(cls: str, level: str, text: str) -> str:
    return f'<div class="{cls}" data-level="{level}" style="{_CELL};{_STYLE[level]}">{html.escape(text)}</div>'


def readout_html(dc: DcReadout | None, joint: JointReadout | None, jnt_page: bool) -> str:
    """The block: POS, ATT, RATE, REACH rows (then RMS LOAD while it is on), and on the RMS JNT page the joint row."""
    rows = []
    if dc is None:
        rows.append(_row("fts-rms-dc", "clear", "no RMS readout in telemetry"))
    else:
        x, y, z = _r(dc.position_m, 2)
        p, yw, r = _r(dc.attitude_deg, 1)
        v, w = _r(dc.linear_rate_m_s, 3), _r(dc.angular_rate_deg_s, 2)
        rows.append(_row("fts-rms-dc", "clear", f"POS {dc.frame:<7} X {x:+7.2f} Y {y:+7.2f} Z {z:+7.2f} m"))
        rows.append(_row("fts-rms-dc", "clear", f"ATT  P {p:+7.1f} Y {yw:+7.1f} R {r:+7.1f} deg"))
        rows.append(_row("fts-rms-dc", "clear",
                         f"RATE {dc.frame:<7} {v[0]:+.3f} {v[1]:+.3f} {v[2]:+.3f} m/s "
                         f"{w[0]:+.2f} {w[1]:+.2f} {w[2]:+.2f} deg/s"))
        pct = 100.0 * dc.reach_m / dc.envelope_m if dc.envelope_m > 0 else 0.0
        rows.append(_row("fts-rms-reach", dc.reach_level,
                         f"REACH {dc.reach_m:5.2f} of {dc.envelope_m:.2f} m ({pct:.0f} %) · {dc.payload_kg:.0f} kg"))
        if dc.load is not None:
            rows.append(_row("fts-rms-load", "caution", dc.load))
    if jnt_page:
        if joint is None:
            rows.append(_row("fts-rms-joint", "clear", "JNT: select a joint"))
        else:
            name = joint.joint.removeprefix("rms_").upper().replace("_", " ")
            angle, rate = _r((joint.angle_deg,), 1)[0], _r((joint.rate_deg_s,), 2)[0]
            rows.append(_row("fts-rms-joint", joint.level,
                             f"{name} {angle:+7.1f} deg [{joint.lower_deg:+.0f} .. {joint.upper_deg:+.0f}] "
                             f"{rate:+.2f} of {joint.rate_limit_deg_s:.2f} deg/s"))
    return (f'<div class="fts-rms-readout" style="display:grid;grid-template-columns:1fr;gap:2px">'
            f'<div style="font:bold 10px monospace;color:#888">RMS D&amp;C</div>{"".join(rows)}</div>')


class RmsReadoutView:
    """The block, made in the GUI container it is built in; shown only on the RMS pages (:data:`RMS_PAGES`)."""

    def __init__(self, server: viser.ViserServer, rms: RmsDrive, pages: Pages) -> None:
        self._rms = rms
        self._pages = pages
        self.block = server.gui.add_html(self._content(), visible=pages.page in RMS_PAGES)

    def _content(self) -> str:
        jnt = self._pages.page == "RMS JNT"
        return readout_html(self._rms.dc_readout(), self._rms.joint_readout() if jnt else None, jnt)

    def refresh(self) -> None:
        visible = self._pages.page in RMS_PAGES
        if self.block.visible != visible:
            self.block.visible = visible
        if not visible:
            return
        content = self._content()
        if self.block.content != content:
            self.block.content = content
