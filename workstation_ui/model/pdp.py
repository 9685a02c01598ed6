"""Programmable display pushbuttons: the faces a page shows and what a press does (seed WH-22).

A switch's state is derived from the station's state every time, never stored: ``latched`` when its
function is the one in force (the selected camera, the arm's mode, a light fully on), ``lit`` when it is
partly so (a dimmed light, a camera on a monitor, a pending alarm to acknowledge), ``disabled`` when its
condition is false or the position is blank, ``unlit`` otherwise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from server.protocol.messages import Switch
from workstation_ui.model.panel_config import COLS, ROWS, SwitchDef

if TYPE_CHECKING:
    from workstation_ui.model.station import StationModel

BLANK = Switch(legend=(), state="disabled")


def faces(model: StationModel) -> tuple[tuple[Switch, ...], ...]:
    """The 4 x 5 faces of the current page, row 0 first."""
    page = model.config.pages[model.page]
    return tuple(
        tuple(face(model, page.switches[(r, c)]) if (r, c) in page.switches else BLANK for c in range(COLS))
        for r in range(ROWS)
    )


def face(model: StationModel, sw: SwitchDef) -> Switch:
    return Switch(legend=tuple(_fill(model, line) for line in sw.legend), state=state_of(model, sw))


def state_of(model: StationModel, sw: SwitchDef) -> str:
    if not enabled(model, sw):
        return "disabled"
    kind, args = sw.action.kind, sw.action.args
    if kind == "camera":
        if model.selected_camera == args[0]:
            return "latched"
        return "lit" if args[0] in model.monitors.values() else "unlit"
    if kind == "route":
        return "latched" if model.monitors.get(args[0]) == model.selected_camera else "unlit"
    if kind == "mode":
        modes = model.state.mode if model.state else {}
        arms = list(modes) if args[0] == "all" else [args[0]]
        return "latched" if arms and all(modes.get(a) == args[1] for a in arms) else "unlit"
    if kind == "frame":
        return "latched" if model.frame == args[0] else "unlit"
    if kind == "rate":
        return "latched" if model.rate_scale == args[0] else "unlit"
    if kind == "light":
        level = model.light_level(args[0])
        return "latched" if level >= 0.999 else "lit" if level > 0.0 else "unlit"
    if kind == "ack":
        return "lit" if model.cw.master_alarm else "unlit"
    return "unlit"


def enabled(model: StationModel, sw: SwitchDef) -> bool:
    if sw.action.kind == "mode" and not model.mode_available(*sw.action.args):
        return False
    if sw.enabled_if == "camera_selected":
        return model.selected_camera is not None
    if sw.enabled_if == "ptz":
        return model.selected_camera is not None and model.camera_ptz(model.selected_camera) is not None
    return True


def _fill(model: StationModel, line: str) -> str:
    if "{" not in line:
        return line
    values = {"camera": model.camera_label(model.selected_camera)}
    values.update({m: model.camera_label(cam) for m, cam in model.monitors.items()})
    try:
        return line.format(**values)
    except (KeyError, IndexError, ValueError):
        return line
