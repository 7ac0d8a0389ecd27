"""One exception class per subsystem of the numeric core."""

from __future__ import annotations


class EhflsError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(EhflsError):
    """A configuration file or value is missing, misspelled, ill-typed or out of range."""


class SignalError(EhflsError):
    """A reference or disturbance signal cannot be built (bad CSV, bad parameters)."""


class ControllerError(EhflsError):
    """A controller cannot be configured or asked for an unknown algorithm."""


class SimulationError(EhflsError):
    """The offline simulation cannot run as asked."""
