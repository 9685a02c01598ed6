"""Errors of the sim core, under one root so callers can catch them together."""

from __future__ import annotations


class SimError(Exception):
    """Root of every error the sim core raises for a bad command; the sim state is left unchanged."""


class UnknownNameError(SimError, KeyError):
    """A joint, camera or light name that the model does not have."""

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0]) if self.args else "unknown name"


class OutOfRangeError(SimError, ValueError):
    """A value outside its limits, or not finite."""


class EstopActiveError(SimError):
    """A motion command while the emergency stop is latched."""


class ModeUnavailableError(SimError):
    """A mode the contract names but this version has no controller for."""
