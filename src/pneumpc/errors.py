"""Exceptions raised by pneumpc.

Every error that a user can cause by a bad value subclasses a built-in
exception (``ValueError`` or ``TypeError``) so generic handlers still work,
and its message names the offending key or value and what is allowed.
"""

from __future__ import annotations


class PneumpcError(Exception):
    """Base class of all pneumpc errors."""


class PneumpcConfigError(PneumpcError, ValueError):
    """A parameter or configuration value is invalid (unknown key, bad range)."""


class PneumpcInputError(PneumpcError, ValueError):
    """Input data (a measurement, a time series, a command) is invalid."""


class SimulationError(PneumpcError, RuntimeError):
    """A simulation could not continue (numerical blow-up, invalid state).

    Attributes
    ----------
    last_good_state : object or None
        The last state that was valid before the failure, so nothing is lost.
    """

    def __init__(self, message: str, last_good_state: object | None = None) -> None:
        super().__init__(message)
        self.last_good_state = last_good_state
