"""The bus contract: message dataclasses, key expressions, the JSON codec and the Bus interface.

This package imports only the standard library (and numpy where needed); ``zenoh_bus`` is the one
module that imports zenoh, and it is not imported here so that tests and the UI model stay light.
"""

from server.protocol.bus import Bus as Bus
from server.protocol.bus import MemoryBus as MemoryBus
from server.protocol.bus import Request as Request
from server.protocol.bus import Sample as Sample
from server.protocol.bus import Subscription as Subscription
from server.protocol.errors import BusTimeout as BusTimeout
from server.protocol.errors import CommandRefused as CommandRefused
from server.protocol.errors import ProtocolError as ProtocolError
from server.protocol.keys import CONTRACT_VERSION as CONTRACT_VERSION
from server.protocol.keys import Keys as Keys
