"""The contract's fixed names, once: arms, modes, frames, scales, RMS joints, authority actions, link limits,
light levels, monitors, ORUs and the discrete-name rule.

Every layer that names these reads them from here. The sim core may not import the contract
(docs/architecture.md, "Layers"), so :mod:`server.sim.modes` keeps its own copy of what it needs, and
``tests/test_protocol/test_vocabulary.py`` holds the two equal. Where a name list can be discovered at run
time (joints, cameras, lights, procedures, sites), a client reads ``fts/info`` instead of this module.
"""

from __future__ import annotations

import re

# --- arms and their modes (seed ES-03 for the RMS) ---------------------------------------------------------

FTS_ARMS = ("fts_left", "fts_right")
ARMS = (*FTS_ARMS, "rms")
FTS_MODES = ("hold", "teleop", "cartesian", "auto", "stow")
RMS_MODES = ("hold", "orbiter_unloaded", "orbiter_loaded", "end_effector", "payload", "auto_sequence",
             "single_joint", "direct_drive", "backup_drive")
MODES = {"fts_left": FTS_MODES, "fts_right": FTS_MODES, "rms": RMS_MODES}
HC_MODES = {"fts_left": ("cartesian",), "fts_right": ("cartesian",),
            "rms": ("orbiter_unloaded", "orbiter_loaded", "end_effector", "payload")}
"""Modes the hand controllers (THC, RHC) fly."""
LOADED_MODES = ("orbiter_loaded", "payload")
"""RMS modes whose rate limits come from the grappled payload's mass (seed ES-03)."""
JOINT_DRIVE_MODES = ("single_joint", "direct_drive", "backup_drive")
"""RMS modes driven joint by joint (``input/rms_joint``)."""
BYPASS_MODES = ("direct_drive", "backup_drive")
"""The hardwired contingency modes: they bypass the computer and need their backup switch (ES-03, WH-28)."""
CONTINGENCY_ENABLE = {"direct_drive": "direct_drive_enable", "backup_drive": "backup_drive_enable"}
"""The backup-switch discrete each contingency mode needs on in the command block that asks for it."""
FLY_TO_MODE = "auto_sequence"
"""The RMS mode in which ``fly_to`` flies the end effector."""
MASTER_DEVICES = {"fts_left": "minimaster/left", "fts_right": "minimaster/right"}
"""The mini-master input device of each FTS arm (``<prefix>/input/<device>``)."""

# --- joints ------------------------------------------------------------------------------------------------

RMS_JOINTS = ("rms_shoulder_yaw", "rms_shoulder_pitch", "rms_elbow_pitch", "rms_wrist_pitch", "rms_wrist_yaw",
              "rms_wrist_roll")
MINIMASTER_JOINTS = ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch", "forearm_roll",
                     "wrist_pitch", "wrist_yaw")
"""The order of a mini-master sample's ``q``: an FTS arm's joints base to tip (``fts_<side>_<joint>``)."""

# --- hand controllers ------------------------------------------------------------------------------------

FRAMES = ("body", "tool", "camera")
"""FTS rate frames of the hand controllers (``hand_controller``)."""
SCALES = ("coarse", "vernier")
GRIPS = ("open", "close")

# --- command authority (seed WH-31) -------------------------------------------------------------------------

AUTHORITY_ACTIONS = ("request", "release", "grant", "deny", "takeover")
AUTHORITY_FUNCTIONS = ("rms", "fts_left", "fts_right", "cameras")
"""The functions command authority is split by (seed WH-05, SW-14: "different numbers of operators sharing different
functions at different workstation panels"): each has its own holder. An arm's function is named as the arm;
``cameras`` is camera pan/tilt/zoom, the FTS head's neck and the lights. An authority action without
``functions`` acts on all four: the whole station, as before the split."""
ARM_FUNCTIONS = ARMS
"""The functions that fly an arm (an arm's function has the arm's name)."""
INPUT_FUNCTIONS = {"minimaster/left": "fts_left", "minimaster/right": "fts_right", "rms_joint": "rms"}
"""The function an input device's samples need; ``thc`` and ``rhc`` need the function of the arm the hand
controllers fly (``State.hc.arm``)."""
DISCRETE_FUNCTIONS = {
    "direct_drive_enable": ("rms",), "backup_drive_enable": ("rms",), "rms_brakes": ("rms",),
    "rms_safing": ARMS, "clearance_inhibit": ARMS, "fts_power_safe": FTS_ARMS,
}
"""The functions a backup-switch flag concerns: a station's flag counts if it may command any of them (it holds
one, or nobody does). A flag not listed concerns every function."""

# --- the simulated link ---------------------------------------------------------------------------------------

MAX_DELAY_S = 10.0
"""Each one-way delay of the link is in [0, MAX_DELAY_S] s."""
MAX_JITTER_S = 2.0
MAX_LOOP_DELAY_S = 2 * MAX_DELAY_S

# --- cameras, monitors and lights ---------------------------------------------------------------------------

MONITORS = ("primary", "secondary_1", "secondary_2")
"""The aft-deck monitors: the 9 in primary and two 5 in secondaries (seed WH-19, WH-20)."""
PTZ_AXES = ("pan", "tilt", "fovy")
NECK_CAMERAS = ("fts_head",)
"""Cameras pointed by neck joints (the FTS head, WH-18): ``State.cameras`` reports those joints' angles as their
pan and tilt, so a consumer that poses cameras from the joints must not turn them by pan/tilt again (their fovy
still applies). ``fts/info`` ``ptz.<camera>.joints`` names the joints."""
SYNTHETIC = "synthetic"
"""The station's synthetic view (seed WH-20: the scene generator's output is an input of the video distribution
unit): a camera source a station renders itself from its own 3-D scene and routes like a camera. The robot side
has no such camera and is never asked for it (its video routing ignores names it cannot render)."""
STATION_CAMERAS = (SYNTHETIC,)
"""Camera sources a station renders itself."""
LIGHT_DIM_LEVEL = 0.3
"""The level a panel's DIM position sends (a convention of the stations, assumption)."""

# --- objects ----------------------------------------------------------------------------------------------------

ORUS = ("oru", "oru_spare")
"""The free orbital replacement units of the scene: what a hand grasps and ``State.poses`` reports."""
POSE_SITES = ("fts_left_tool", "fts_right_tool", "fts_body", "rms_end_effector")
"""The control points whose world pose ``State.poses`` reports (besides the ORUs and ``hc_frame``)."""

# --- backup-switch discretes (seed WH-28) -------------------------------------------------------------------

MAX_DISCRETES = 32
"""Every command may carry ``"discretes": {name: bool}``, a station's backup-switch flags."""
DISCRETE_NAME = re.compile(r"^[a-z][a-z0-9_]{0,39}$")
"""A discrete's name: lower-case letters, digits and ``_``, starting with a letter, at most 40 characters."""
