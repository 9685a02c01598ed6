"""Programmable display pushbuttons: the faces a page shows and what a press does (seed WH-22).

A switch's state is derived from the station's state every time, never stored: ``latched`` when its
function is the one in force (the selected camera, the arm's mode, a light fully on, the hand-controller
arm, frame and scale the robot side reports, a gripper at that limit, the selected RMS joint, the drive
direction, REQUEST while this station holds command authority, the link preset telemetry reports, a
compensation switched on and acting, the selected procedure, RUN while it runs, REVIEW while its review
plays, PAUSE while paused), ``lit`` when it is partly so (a dimmed light, a camera on a monitor,
a pending alarm to acknowledge, a fly-to under way, this station's authority request waiting, GRANT and
DENY while another station asks, a link preset asked for and not yet reported, a compensation switched on
with no delay to act on, REVIEW once the review succeeded, CONFIRM and RESUME when the run waits for them, a
procedure the robot side runs), ``disabled`` when its condition is false or the position is blank, ``unlit``
otherwise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from server.protocol.messages import Switch
from workstation_ui.model.authority import short_id
from workstation_ui.model.delay import SETTING_TOL, link_preset, loop_delay_configured
from workstation_ui.model.panel_config import COLS, DRIVES, ROWS, SwitchDef
from workstation_ui.model.procedures import procedure_label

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
    if sw.action.kind == "proc_select":
        # The procedures come from the robot side at run time: the face names the one in its slot.
        name = model.procedure_controls().slot(int(sw.action.args[0]))
        if name is not None:
            return Switch(legend=procedure_label(name, model.config.procedure_labels), state=state_of(model, sw))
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
        hc = model.hc_setting()
        if hc.frame != args[0]:
            return "unlit"
        # The camera frame is the primary monitor's camera when pressed; after re-routing it is another one.
        return "lit" if args[0] == "camera" and hc.camera != model.monitors.get("primary") else "latched"
    if kind == "rate":
        return "latched" if model.hc_setting().scale == args[0] else "unlit"
    if kind == "hc":
        return "latched" if model.hc_setting().arm == args[0] else "unlit"
    if kind == "grip":
        return "latched" if model.gripper_at(args[0], args[1]) else "unlit"
    if kind == "joint":
        return "latched" if model.rms_joint == args[0] else "unlit"
    if kind == "drive":
        return "latched" if args[0] != "0" and model.rms_drive == DRIVES[args[0]] else "unlit"
    if kind == "flyto":
        status = model.state.fly_to.status if model.state and model.state.fly_to else None
        return "latched" if status == "arrived" else "lit" if status is not None else "unlit"
    if kind == "light":
        level = model.light_level(args[0])
        return "latched" if level >= 0.999 else "lit" if level > 0.0 else "unlit"
    if kind == "ack":
        return "lit" if model.cw.master_alarm else "unlit"
    if kind == "authority":
        return model.authority().switch_state(args[0])
    if kind in ("link_delay", "link_jitter"):
        return _link_state(model, kind, args[0])
    if kind == "toggle":
        # Lit: on but idle (no delay to compensate); latched: on and acting.
        return "unlit" if not model.toggles[args[0]] else "latched" if model.toggle_effective(args[0]) else "lit"
    if kind == "proc_select":
        return model.procedure_controls().select_state(int(args[0]))
    if kind == "proc":
        return model.procedure_controls().switch_state(args[0])
    return "unlit"


def _link_state(model: StationModel, kind: str, value: str) -> str:
    """Latched when telemetry reports the preset in force; lit while this station's request for it is on its
    way, or (a loop delay) when the same round trip is split otherwise."""
    want = link_preset(kind, value)
    link = model.configured_link()
    if link is not None and all(abs(getattr(link, k) - v) <= SETTING_TOL for k, v in want.items()):
        return "latched"
    asked = model.link_request or {}
    if all(k in asked and abs(asked[k] - v) <= SETTING_TOL for k, v in want.items()):
        return "lit"
    if kind == "link_delay" and link is not None and \
            abs(link.delay_up_s + link.delay_down_s - float(value)) <= SETTING_TOL:
        return "lit"
    return "unlit"


def enabled(model: StationModel, sw: SwitchDef) -> bool:
    kind, args = sw.action.kind, sw.action.args
    if kind == "mode" and not model.mode_available(*args):
        return False
    # What an action needs to make sense is checked here, not left to `enabled_if`, so no panel file can
    # wire a switch that sends a command the robot side must refuse.
    if kind == "frame" and args[0] == "camera" and model.monitors.get("primary") is None:
        return False
    if kind == "grip" and model.gripper_limits(args[0]) is None:
        return False
    if kind == "drive" and args[0] != "0" and not model.joint_drive_ready():
        return False
    if kind == "flyto" and not model.fly_to_ready():
        return False
    if kind == "authority" and not model.authority().enabled(args[0]):
        return False
    if kind in ("link_delay", "link_jitter") and model.configured_link() is None:
        return False  # no telemetry yet, or a robot side without a link model: `link` would be refused
    if kind == "proc_select" and model.procedure_controls().slot(int(args[0])) is None:
        return False
    if kind == "proc" and not model.procedure_controls().enabled(args[0]):
        return False
    if sw.enabled_if == "camera_selected":
        return model.selected_camera is not None
    if sw.enabled_if == "ptz":
        return model.selected_camera is not None and model.camera_ptz(model.selected_camera) is not None
    return True


def _fill(model: StationModel, line: str) -> str:
    if "{" not in line:
        return line
    auth = model.authority()
    rtt = model.delay.round_trip_s(any_setting=True)
    values = {"camera": model.camera_label(model.selected_camera), "holder": short_id(auth.holder),
              "pending": short_id(auth.pending.station if auth.pending else None),
              "loop": seconds_label(loop_delay_configured(model.configured_link())),
              "rtt": "--" if rtt is None else f"{rtt:.1f} s", "proc": model.procedure_controls().status_label()}
    values.update({m: model.camera_label(cam) for m, cam in model.monitors.items()})
    try:
        return line.format(**values)
    except (KeyError, IndexError, ValueError):
        return line


def seconds_label(value: float | None) -> str:
    """A delay on a 7-character LED line: ``2 s``, ``0.75 s``, ``--`` when unknown."""
    return "--" if value is None else f"{round(value, 2):g} s"
