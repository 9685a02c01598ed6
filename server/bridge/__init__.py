"""The bridge between the sim core and the bus contract."""

from server.bridge.node import SimNode as SimNode
