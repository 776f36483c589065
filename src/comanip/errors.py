"""The exception hierarchy of comanip.

Every error raised on purpose by the package derives from :class:`ComanipError` and from the
built-in exception a caller would naturally catch (``ValueError`` for bad input, ``RuntimeError``
for a run that fails, ``ArithmeticError`` for a singular configuration). Messages name the
offending key or argument, the value, and what is allowed.
"""

from __future__ import annotations

__all__ = [
    "ComanipError",
    "ConfigError",
    "DimensionError",
    "ModelError",
    "ResultError",
    "SimulationDivergedError",
    "SingularityError",
]


class ComanipError(Exception):
    """Base class of every error raised on purpose by comanip."""


class ConfigError(ComanipError, ValueError):
    """A scenario, configuration value or start pose that cannot be used."""


class ResultError(ComanipError, ValueError):
    """A saved result folder that cannot be read: a missing or damaged file, an array of the
    wrong shape or type, a malformed meta.json (the message names the file and the problem)."""


class DimensionError(ComanipError, ValueError):
    """An array argument has the wrong shape."""


class ModelError(ComanipError, ValueError):
    """A physical or geometric description is invalid (e.g. a non-physical inertia)."""


class SingularityError(ComanipError, ArithmeticError):
    """A kinematic or dynamic singularity makes a solve impossible.

    Attributes
    ----------
    time : float or None
        Simulation time at which the singularity was met, when known.
    """

    def __init__(self, message: str, time: float | None = None) -> None:
        super().__init__(message)
        self.time = time


class SimulationDivergedError(ComanipError, RuntimeError):
    """A run left the range of sane values; the data recorded up to then is kept.

    Attributes
    ----------
    time : float
        Simulation time of the failure.
    step : int
        Index of the control step at which the guard fired.
    quantity : str
        Name of the quantity that tripped the guard.
    """

    def __init__(self, message: str, time: float, step: int, quantity: str) -> None:
        super().__init__(message)
        self.time = time
        self.step = step
        self.quantity = quantity
