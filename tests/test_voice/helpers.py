"""A robot side's ``fts/info`` and a state, built by hand with the real robot's names (no sim: the language is pure)."""

from __future__ import annotations

import math
from typing import Any

import msgspec

from server.protocol import messages as m
from server.protocol.vocabulary import FTS_ARMS, MINIMASTER_JOINTS, RMS_JOINTS
from voice.language import Context, Language
from voice.vocabulary import Vocabulary
from workstation_ui.model.panel_config import DEFAULT_PATH, load_panel_config

CAMERAS = ("fts_head", "fts_left_wrist", "fts_right_wrist", "fts_aux", "rms_elbow", "rms_wrist", "bay_fwd_port",
           "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd")
PTZ = ("bay_fwd_port", "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd", "rms_elbow")
LIGHTS = ("bay_flood_fwd_port", "bay_flood_fwd_stbd", "bay_flood_mid_port", "bay_flood_mid_stbd",
          "bay_flood_aft_port", "bay_flood_aft_stbd", "fts_worklight_left", "fts_worklight_right")
SITES = {"receptacle_target": (-8.9, 0.4, 0.3, 1.0, 0.0, 0.0, 0.0),
         "stow_target": (-8.9, -0.4, 0.3, 1.0, 0.0, 0.0, 0.0),
         "bay_aft_port_corner": (-18.3, 2.3, 0.0, 1.0, 0.0, 0.0, 0.0)}
PROCEDURES = ("camera_survey", "fts_stow", "fts_unstow", "oru_changeout", "rms_to_worksite")
GRIPPER = (0.0, 0.04)
ELBOW = (-0.17, 2.62)


def joints() -> tuple[m.JointInfo, ...]:
    out = [m.JointInfo(j, "rms", "hinge", -math.pi, math.pi, 0.01) for j in RMS_JOINTS]
    for arm in FTS_ARMS:
        for j in MINIMASTER_JOINTS:
            lo, hi = ELBOW if j == "elbow_pitch" else (-2.9, 2.9)
            out.append(m.JointInfo(f"{arm}_{j}", arm, "hinge", lo, hi, 0.5))
        out.append(m.JointInfo(f"{arm}_gripper", arm, "slide", *GRIPPER, 0.05))
    return tuple(out)


def info() -> m.Info:
    ptz = m.PtzInfo((-170.0, 170.0), (-80.0, 80.0), (8.0, 60.0), 15.0, 15.0, 10.0)
    return m.Info(version="test", contract=2, joints=joints(), cameras=CAMERAS, lights=LIGHTS, modes={},
                  verbs=(), procedures=PROCEDURES, ptz={c: ptz for c in PTZ}, sites=SITES)


def state(**changes: Any) -> m.State:
    q = {j.name: m.JointSample(0.5 if "elbow" in j.name else 0.0, 0.0) for j in joints()}
    q["fts_left_gripper"] = q["fts_right_gripper"] = m.JointSample(0.02, 0.0)
    poses = {"fts_left_tool": (-8.0, 0.3, 0.5, 1.0, 0.0, 0.0, 0.0),
             "fts_right_tool": (-8.0, -0.3, 0.5, 1.0, 0.0, 0.0, 0.0),
             "rms_end_effector": (-7.0, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0)}
    base = m.State(seq=1, sim_time=1.0, wall_time=1.0, joints=q,
                   mode={"fts_left": "hold", "fts_right": "hold", "rms": "hold"}, estop=False,
                   cameras={c: m.PtzSample(0.0, 0.0, 40.0) for c in PTZ}, poses=poses,
                   hc=m.HcState("fts_right", "body", None, "coarse"))
    return msgspec.structs.replace(base, **changes)


def language() -> Language:
    config = load_panel_config(DEFAULT_PATH)
    return Language(Vocabulary.of(info(), config.camera_labels, config.procedure_labels))


def context(**changes: Any) -> Context:
    return Context(state=state(**changes), info=info(),
                   monitors={"primary": "bay_aft_port", "secondary_1": "fts_left_wrist", "secondary_2": None})
