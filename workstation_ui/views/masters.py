"""On-screen replica mini-masters: seven joint sliders, FREEZE, OPEN and CLOSE per FTS arm (seed WH-26), and the
force the arm reflects to its master (``fts/feedback/minimaster/<side>``, seed WH-30)."""

from __future__ import annotations

import math

import viser

from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.force import Force
from workstation_ui.views.force import FeedbackView


class MastersView:
    """One folder per arm; the sliders follow the slave until the arm is in teleop and this screen drives its
    master device, then drive it."""

    def __init__(self, server: viser.ViserServer, arms: Arms, force: Force | None = None) -> None:
        self._arms = arms
        self.feedback: dict[str, FeedbackView] = {}
        post = arms.core.post
        self.sliders: dict[str, list[viser.GuiSliderHandle]] = {}
        self.freeze: dict[str, viser.GuiCheckboxHandle] = {}
        for arm, master in arms.masters.items():
            with server.gui.add_folder(f"Mini-master {arm.removeprefix('fts_').upper()}", expand_by_default=False):
                sliders = []
                for i, name in enumerate(master.joint_names()):
                    slider = server.gui.add_slider(name.removeprefix(f"{arm}_"), min=-math.pi, max=math.pi,
                                                   step=0.001, initial_value=0.0,
                                                   hint=f"{name}, rad; drives the arm in teleop (MODE page)")
                    slider.on_update(lambda ev, arm=arm, i=i: post(
                        lambda: arms.set_master_joint(arm, i, ev.target.value)))
                    sliders.append(slider)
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
            limits = {j.name: (j.lower, j.upper) for j in info.joints}
            for arm, sliders in self.sliders.items():
                for slider, name in zip(sliders, arms.masters[arm].joint_names(), strict=True):
                    if name in limits:
                        slider.min, slider.max = limits[name]
            self._limits_applied = True
        for arm, sliders in self.sliders.items():
            if arms.master_live(arm):
                continue  # the operator drives the sliders now (else they follow the slave)
            for slider, q in zip(sliders, arms.masters[arm].q, strict=True):
                if abs(slider.value - q) > 1e-3:
                    slider.value = round(q, 3)
