"""The sim core's names: arms, modes (ARCHITECTURE.md section 5; seed ES-03 for the RMS) and which of them this
version runs, frames, scales, RMS joints, the ORUs.

The contract defines the same names in :mod:`server.protocol.vocabulary`; the sim may not import the contract
(docs/architecture.md, "Layers"), so this is its own copy, and tests/test_protocol/test_vocabulary.py keeps
the two equal."""

from __future__ import annotations

ARMS = ("fts_left", "fts_right", "rms")
FTS_MODES = ("hold", "teleop", "cartesian", "auto", "stow")
RMS_MODES = ("hold", "orbiter_unloaded", "orbiter_loaded", "end_effector", "payload", "auto_sequence",
             "single_joint", "direct_drive", "backup_drive")
MODES = {"fts_left": FTS_MODES, "fts_right": FTS_MODES, "rms": RMS_MODES}

AVAILABLE = {
    "fts_left": FTS_MODES,
    "fts_right": FTS_MODES,
    "rms": RMS_MODES,
}
"""Modes with a controller behind them: all of them. FTS ``auto`` flies the tool to ``move_tool`` goals
(the E-moves of a procedure)."""

LOADED_MODES = ("orbiter_loaded", "payload")
"""RMS modes whose rate limits come from the payload-specific constants (seed ES-03, L7434)."""

ARM_GROUPS = {"fts_left": ("fts_left",), "fts_right": ("fts_right",), "rms": ("rms",)}
"""The joint groups each arm's mode governs (the FTS head is not an arm)."""

ARM_JOINTS = ("shoulder_yaw", "shoulder_pitch", "upper_arm_roll", "elbow_pitch", "forearm_roll", "wrist_pitch",
              "wrist_yaw")
"""An FTS arm's joints in kinematic order: the order of a mini-master sample (``fts_<side>_<joint>``).
The contract has the same tuple (``messages.MINIMASTER_JOINTS``); the sim may not import the contract, so a
test keeps the two equal."""

HC_MODES = {"fts_left": ("cartesian",), "fts_right": ("cartesian",),
            "rms": ("orbiter_unloaded", "orbiter_loaded", "end_effector", "payload")}
"""Modes the hand controllers fly."""
JOINT_DRIVE_MODES = ("single_joint", "direct_drive", "backup_drive")
BYPASS_MODES = ("direct_drive", "backup_drive")
"""Hardware contingency modes: they bypass rate resolution and are flagged on the panel (ES-03)."""
FLY_TO_MODE = "auto_sequence"
FRAMES = ("body", "tool", "camera")
SCALES = ("coarse", "vernier")
RMS_JOINTS = ("rms_shoulder_yaw", "rms_shoulder_pitch", "rms_elbow_pitch", "rms_wrist_pitch", "rms_wrist_yaw",
              "rms_wrist_roll")
ORUS = ("oru", "oru_spare")
"""The free bodies a hand can grasp."""
POSE_SITES = ("fts_left_tool", "fts_right_tool", "fts_body", "rms_end_effector")
"""The control points whose world pose the snapshot reports."""
