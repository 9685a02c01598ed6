"""The robot side with its procedure service: the one place that joins ``server`` and ``procedures``."""

from __future__ import annotations

from procedures import load_library
from procedures.service import LocalLink, ProcedureService
from server.app import RobotSide, RobotSideSettings
from server.protocol.bus import Bus
from server.sim.loop import SimLoop


def build_robot_side(bus: Bus, settings: RobotSideSettings | None = None, loop: SimLoop | None = None,
                     procedures: bool = True) -> RobotSide:
    """A robot side on ``bus`` (not started), serving ``fts/station/*/cmd/procedure`` with the shipped library unless
    ``procedures`` is False.

    Raises:
        ProcedureError: A library file that does not validate (named in the message).
    """
    library = load_library() if procedures else {}
    side = RobotSide(bus, settings, loop, procedure_names=tuple(library))
    if procedures:
        # The procedure executive sits on the robot's side of the link (local autonomy, seed MS-08): it
        # commands the node directly, authority and refusals included, while stations reach the service
        # itself (its verb and status) through the link like everything else.
        node = side.node
        side.add_service(ProcedureService(
            side.link_bus, side.keys, library,
            local=LocalLink(node.submit, node.add_state_listener, node.set_procedure_status)))
    return side
