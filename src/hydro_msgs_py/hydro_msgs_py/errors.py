"""The error classes of hydro-servo.

Every error a user can cause (a bad parameter, a malformed file, a command that
cannot be carried out) is a :class:`HydroError`. Library code raises; only command
lines and nodes turn errors into messages and exit codes. They live in the
workspace's base package (no ROS import here) so that every package, pure or node,
shares one base class; ``hydro_plant.errors`` re-exports them.
"""

from __future__ import annotations

__all__ = ["HydroError", "ParameterError", "ConfigFileError", "DesignError"]


class HydroError(ValueError):
    """Base of all hydro-servo errors: the message names the bad value and what is allowed."""


class ParameterError(HydroError):
    """A parameter is out of its allowed range, of the wrong type, or unknown."""


class ConfigFileError(HydroError):
    """A parameter or calibration file cannot be read or is not of the expected shape."""


class DesignError(HydroError):
    """A controller or filter cannot be designed from the given inputs (e.g. poles)."""
