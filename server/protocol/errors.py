"""Errors raised by the bus contract."""

from __future__ import annotations


class ProtocolError(ValueError):
    """A message did not match the contract (bad JSON, wrong type, non-finite number, unknown field)."""


class BusTimeout(TimeoutError):
    """A request got no reply in time (nobody serves the key, or the server is gone)."""


class CommandRefused(RuntimeError):
    """A command was answered with ``{"ok": false, "error": ...}``.

    Attributes:
        verb: The verb that was refused.
        error: The server's reason, verbatim.
    """

    def __init__(self, verb: str, error: str) -> None:
        super().__init__(f"{verb}: {error}")
        self.verb = verb
        self.error = error
