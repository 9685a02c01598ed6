"""Pure workstation logic: no viser, zenoh or mujoco imports (enforced by tests/test_import_boundaries.py)."""

from workstation_ui.model.commands import BusCommandSink as BusCommandSink
from workstation_ui.model.commands import CommandSink as CommandSink
from workstation_ui.model.features.link import JointRow as JointRow
from workstation_ui.model.station import StationModel as StationModel
