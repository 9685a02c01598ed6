"""Arm modes (ARCHITECTURE.md section 5; seed ES-03 for the RMS) and which of them this version runs."""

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
