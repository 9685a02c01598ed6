"""The clearance display (issue 16 item 4): the closest-approach lines and their distance labels and the
keep-out and caution regions in the 3-D bay, and the clearance readout under the primary monitor, where the
operator looks while flying.

Thin: :class:`workstation_ui.model.features.clearance.Clearance` decides what shows. The lines and labels are
a fixed pool of scene nodes made once and updated in place (hidden when unused), so telemetry at 60 Hz
never adds or removes nodes; the regions are rebuilt only when ``fts/info`` changes them.
"""

from __future__ import annotations

import html

import numpy as np
import trimesh
import viser

from workstation_ui.model.features.clearance import Clearance as ClearanceModel
from workstation_ui.model.features.clearance import ClearanceLine, Readout, RegionShape

ROOT = "/clearance"
MAX_LINES = 4
"""Lines in the pool: ``ClearanceState.pairs`` holds at most four (closest first); more are not drawn."""
LINE_PX = 3.0
"""Line thickness in screen pixels, so a 2 m approach and a 5 cm one read alike from the bay camera."""
_CAPSULE_SECTIONS = 16

_ROW_STYLE = {
    "clear": "color:#9c9;background:#141414;border-color:#2a2a2a",
    "caution": "color:#1a1200;background:#ffb000;border-color:#ffb000",
    "warning": "color:#fff;background:#d01010;border-color:#d01010",
}
_CELL = "font:bold 11px/14px 'Liberation Mono',monospace;padding:1px 6px;border:2px solid;border-radius:3px"


def readout_html(readout: Readout) -> str:
    """The readout as the page shows it: CLEARANCE INHIBIT if on, then one row per arm, coloured by level."""
    rows = []
    if readout.inhibit:
        # First, above the rows: the panel below the picture scrolls, and this is what must not scroll away.
        rows.append(f'<div class="fts-clearance-inhibit" style="{_CELL};{_ROW_STYLE["caution"]}">'
                    f'CLEARANCE INHIBIT</div>')
    for r in readout.rows:
        motion = f" · {html.escape(r.motion)}" if r.motion else ""
        rows.append(f'<div class="fts-clearance-row" data-arm="{html.escape(r.arm)}" data-level="{r.level}" '
                    f'style="{_CELL};{_ROW_STYLE[r.level]}">{html.escape(r.text)}{motion}</div>')
    return (f'<div class="fts-clearance" data-live="{int(readout.live)}" data-inhibit="{int(readout.inhibit)}" '
            f'style="display:grid;grid-template-columns:1fr;gap:2px">'
            f'<div style="font:bold 10px monospace;color:#888">CLEARANCE</div>'
            f'{"".join(rows)}</div>')


class ClearanceView:
    """The 3-D lines, labels and regions, and the readout (made in the GUI container it is built in).

    Args:
        server: The station's viser server.
        clearance: The clearance model.
        root: The scene node all of this hangs under.
    """

    def __init__(self, server: viser.ViserServer, clearance: ClearanceModel, root: str = ROOT) -> None:
        self._server = server
        self._model = clearance
        self._root = root
        self.lines: list[viser.LineSegmentsHandle] = []
        self.labels: list[viser.LabelHandle] = []
        for i in range(MAX_LINES):
            self.lines.append(server.scene.add_line_segments(
                f"{root}/line_{i}", np.zeros((1, 2, 3), dtype=np.float32), (255, 255, 255), thickness=LINE_PX,
                thickness_units="screen", visible=False))
            self.labels.append(server.scene.add_label(f"{root}/label_{i}", "", anchor="bottom-center",
                                                      visible=False))
        self.shown: tuple[ClearanceLine | None, ...] = (None,) * MAX_LINES
        self.regions: dict[str, viser.SceneNodeHandle] = {}
        self._region_serial = -1
        readout = clearance.readout()
        self.readout = server.gui.add_html(readout_html(readout))
        self._levels = _levels(readout)

    def refresh(self, text: bool = True) -> None:
        """Places the lines from the model (every refresh); the readout too when ``text`` (the text rate) or
        when a level or the inhibit changed (at once: a colour change is what the operator must not miss)."""
        self._refresh_regions()
        lines = self._model.lines()[:MAX_LINES]
        shown = tuple(lines[i] if i < len(lines) else None for i in range(MAX_LINES))
        for i, (line, was) in enumerate(zip(shown, self.shown, strict=True)):
            if line != was:
                self._place(i, line)
        self.shown = shown
        readout = self._model.readout()
        levels = _levels(readout)
        if text or levels != self._levels:
            content = readout_html(readout)
            if content != self.readout.content:
                self.readout.content = content
            self._levels = levels

    def _place(self, i: int, line: ClearanceLine | None) -> None:
        handle, label = self.lines[i], self.labels[i]
        if line is None:
            handle.visible = label.visible = False
            return
        handle.points = np.array([[line.start, line.end]], dtype=np.float32)
        handle.colors = np.broadcast_to(np.array(line.color, dtype=np.uint8), (1, 2, 3)).copy()
        label.text = line.text
        label.position = line.mid
        handle.visible = label.visible = True

    def _refresh_regions(self) -> None:
        model = self._model
        if model.region_serial == self._region_serial:
            return
        self._region_serial = model.region_serial
        for handle in self.regions.values():
            handle.remove()
        self.regions = {r.name: self._add_region(r) for r in model.regions}

    def _add_region(self, r: RegionShape) -> viser.SceneNodeHandle:
        name = f"{self._root}/regions/{r.name.replace('/', '_')}"  # a / would make a child of another node
        common = {"color": r.color, "opacity": r.opacity, "position": r.position, "wxyz": r.wxyz,
                  "cast_shadow": False, "receive_shadow": False, "side": "double"}
        scene = self._server.scene
        if r.shape == "box":
            return scene.add_box(name, dimensions=r.size, **common)  # type: ignore[arg-type]
        if r.shape == "sphere":
            return scene.add_icosphere(name, radius=r.size[0], subdivisions=2, **common)  # type: ignore[arg-type]
        radius, half_length = r.size
        mesh = trimesh.creation.capsule(height=2.0 * half_length, radius=radius,
                                        count=(_CAPSULE_SECTIONS, _CAPSULE_SECTIONS // 2))
        return scene.add_mesh_simple(name, np.asarray(mesh.vertices), np.asarray(mesh.faces),
                                     **common)  # type: ignore[arg-type]


def _levels(readout: Readout) -> tuple[object, ...]:
    return (readout.inhibit, readout.live, *((r.arm, r.level) for r in readout.rows))
