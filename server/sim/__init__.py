"""The pure sim core: physics, servos, the tickable loop, safety. Imports numpy, mujoco, mink, robots."""

from server.sim.exceptions import EstopActiveError as EstopActiveError
from server.sim.exceptions import OutOfRangeError as OutOfRangeError
from server.sim.exceptions import SimError as SimError
from server.sim.exceptions import UnknownNameError as UnknownNameError
from server.sim.loop import SimLoop as SimLoop
from server.sim.loop import SimState as SimState
from server.sim.world import World as World
