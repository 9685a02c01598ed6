"""The action registry assembled from the feature models' classes: each feature module lists its own action
kinds (``<Feature>.ACTIONS``), so a new kind in an existing feature touches that module only."""

from __future__ import annotations

from workstation_ui.model.actions import ActionRegistry, Feature
from workstation_ui.model.features.arms import Arms
from workstation_ui.model.features.authority import Authority
from workstation_ui.model.features.backup import BackupSwitches
from workstation_ui.model.features.cameras import Cameras
from workstation_ui.model.features.clearance import Clearance
from workstation_ui.model.features.cw import CautionAndWarning
from workstation_ui.model.features.experiment import Experiment
from workstation_ui.model.features.force import Force
from workstation_ui.model.features.lights import Lights
from workstation_ui.model.features.link import LinkDisplay
from workstation_ui.model.features.metrics import RunMetricsDisplay
from workstation_ui.model.features.pages import Pages
from workstation_ui.model.features.procedures import Procedures
from workstation_ui.model.features.recording import Recordings
from workstation_ui.model.features.replay import Replay
from workstation_ui.model.features.rms import RmsDrive
from workstation_ui.model.features.shaping import Shaping
from workstation_ui.model.features.sources import InputSources
from workstation_ui.model.features.viewpoints import Viewpoints
from workstation_ui.model.features.voice import Voice

FEATURES: tuple[type[Feature], ...] = (Pages, Cameras, Lights, InputSources, Arms, RmsDrive, Authority, LinkDisplay,
                                       Procedures, CautionAndWarning, BackupSwitches, Shaping, Clearance, Force,
                                       RunMetricsDisplay, Replay, Recordings, Experiment, Viewpoints,
                                       Voice)
"""Every feature model of a station, in the order they follow telemetry."""

REGISTRY = ActionRegistry(FEATURES)
"""Every action kind, ``enabled_if`` condition and station C&W condition a panel file may name."""
