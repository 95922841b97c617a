"""The error classes of the DAQ bridge.

All of them are :class:`hydro_plant.errors.HydroError` (a ``ValueError``): library code
raises them with the bad value and the allowed range in the message; only the node
turns them into diagnostics, trips and exit codes.
"""

from __future__ import annotations

from hydro_plant.errors import ConfigFileError, HydroError, ParameterError

__all__ = ["CalibrationError", "ChannelMapError", "DaqError", "SafetyError"]


class CalibrationError(ConfigFileError):
    """A calibration (file or value) is malformed, not monotonic, or does not cover its range."""


class ChannelMapError(ConfigFileError):
    """A channel map names an unknown signal, a channel the card does not have, or a clash."""


class DaqError(HydroError):
    """The acquisition hardware, its driver or a backend call failed or was refused.

    Attributes
    ----------
    code : str
        A short machine-readable cause: ``"driver"``, ``"config"``, ``"watchdog"``,
        ``"late"``, ``"overrun"``, ``"timeout"``, ``"output"``, ``"state"``, ``"io"``.
    """

    def __init__(self, message: str, *, code: str = "io") -> None:
        super().__init__(message)
        self.code = code


class SafetyError(ParameterError):
    """A safety supervisor call is not allowed in its state, or its configuration is invalid."""
