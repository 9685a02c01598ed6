"""The space-ground link between the robot side and every station: delay, jitter, loss, video bandwidth."""

from server.link.bus import LinkedBus
from server.link.model import LinkModel, LinkParams

__all__ = ["LinkModel", "LinkParams", "LinkedBus"]
