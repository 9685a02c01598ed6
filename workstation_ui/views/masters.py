"""On-screen replica mini-masters: seven joint sliders, FREEZE, OPEN and CLOSE per FTS arm (seed WH-26), and the
force the arm reflects to its master (``fts/feedback/minimaster/<side>``, seed WH-30)."""

from __future__ import annotations

import math

import viser

from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.force import Force
from workstation_ui.views.force import FeedbackView

HINGE = ("deg", 180.0 / math.pi, 0.1)
SLIDE = ("mm", 1000.0, 0.1)


def slider_units(kind: str | None) -> tuple[str, float, float]:
    """(unit, factor from SI, step) of a master slider: degrees for a hinge, millimetres for a slide, as the
    joint readout shows them (issue 20: the number boxes had no units, and were in radians)."""
    return SLIDE if kind == "slide" else HINGE


def slider_label(joint: str, arm: str, unit: str) -> str:
    """``shoulder_pitch (deg)``: the unit on every number box's label (viser's slider has no suffix)."""
    return f"{joint.removeprefix(f'{arm}_')} ({unit})"


class MastersView:
    """One folder per arm; the sliders follow the slave until the arm is in teleop and this screen drives its
    master device, then drive it."""

    def __init__(self, server: viser.ViserServer, arms: Arms, force: Force | None = None) -> None:
        self._arms = arms
        self.feedback: dict[str, FeedbackView] = {}
        post = arms.core.post
        self.sliders: dict[str, list[viser.GuiSliderHandle]] = {}
        self._scale: dict[str, list[float]] = {}  # display units per SI unit, per slider
        self.freeze: dict[str, viser.GuiCheckboxHandle] = {}
        for arm, master in arms.masters.items():
            with server.gui.add_folder(f"Mini-master {arm.removeprefix('fts_').upper()}", expand_by_default=False):
                sliders = []
                for i, name in enumerate(master.joint_names()):
                    # Every master joint is a hinge until fts/info says otherwise (then refresh re-scales).
                    unit, k, step = slider_units("hinge")
                    slider = server.gui.add_slider(slider_label(name, arm, unit), min=-180.0, max=180.0, step=step,
                                                   initial_value=0.0,
                                                   hint=f"{name} in {unit}; drives the arm in teleop (MODE page)")
                    slider.on_update(lambda ev, arm=arm, i=i: post(
                        lambda: arms.set_master_joint(arm, i, ev.target.value / self._scale[arm][i])))
                    sliders.append(slider)
                self._scale[arm] = [k] * len(sliders)
                self.sliders[arm] = sliders
                box = server.gui.add_checkbox("FREEZE", initial_value=False,
                                              hint="the slave holds while the master moves; re-indexes on release")
                box.on_update(lambda ev, arm=arm: post(lambda: arms.set_master_freeze(arm, ev.target.value)))
                self.freeze[arm] = box
                if force is not None:
                    self.feedback[arm] = FeedbackView(server, force, (master.device,))
                grips = server.gui.add_button_group("Gripper", ["OPEN", "CLOSE"])
                grips.on_click(lambda ev, arm=arm: post(lambda: arms.master_grip(arm, ev.target.value.lower())))
        self._limits_applied = False

    def refresh(self) -> None:
        for view in self.feedback.values():
            view.refresh()
        arms, info = self._arms, self._arms.core.info
        if not self._limits_applied and info is not None:
            joints = {j.name: j for j in info.joints}
            for arm, sliders in self.sliders.items():
                for i, (slider, name) in enumerate(zip(sliders, arms.masters[arm].joint_names(), strict=True)):
                    j = joints.get(name)
                    if j is None:
                        continue
                    unit, k, step = slider_units(j.kind)
                    self._scale[arm][i] = k
                    slider.label, slider.step = slider_label(name, arm, unit), step
                    slider.min, slider.max = round(j.lower * k, 1), round(j.upper * k, 1)
            self._limits_applied = True
        for arm, sliders in self.sliders.items():
            if arms.master_live(arm):
                continue  # the operator drives the sliders now (else they follow the slave)
            for slider, q, k in zip(sliders, arms.masters[arm].q, self._scale[arm], strict=True):
                if abs(slider.value - q * k) > 0.05:
                    slider.value = round(q * k, 1)
