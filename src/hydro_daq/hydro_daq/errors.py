"""The error classes of the DAQ bridge.

All of them are :class:`hydro_plant.errors.HydroError` (a ``ValueError``): library code
raises them with the bad value and the allowed range in the message; only the node
turns them into diagnostics, trips and exit codes.
"""

from __future__ import annotations

from hydro_plant.errors import ConfigFileError, HydroError, ParameterError

__all__ = ["CalibrationError", "ChannelMapError", "DaqError", "SafetyError",
           "SAMPLES_NO_LONGER_AVAILABLE", "SAMPLES_NOT_YET_AVAILABLE", "overrun_error",
           "read_timeout_error"]

SAMPLES_NO_LONGER_AVAILABLE = -200279  #: NI-DAQmx: the input buffer overran
SAMPLES_NOT_YET_AVAILABLE = -200284  #: NI-DAQmx: no sample within the read timeout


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


def overrun_error(where: str) -> DaqError:
    """The error of a read whose samples were overwritten (NI-DAQmx -200279).

    Parameters
    ----------
    where
        The call that failed (``"read"``).
    """
    return DaqError(f"{where}: acquisition overrun, the loop fell a whole buffer behind "
                    f"(NI-DAQmx error {SAMPLES_NO_LONGER_AVAILABLE}); safe values written",
                    code="overrun")


def read_timeout_error(where: str, read_timeout_s: float) -> DaqError:
    """The error of a read that got no sample in time (NI-DAQmx -200284).

    Parameters
    ----------
    where
        The call that failed (``"read"``).
    read_timeout_s
        The read's timeout [s] (the channel map's ``timing.read_timeout_s``).
    """
    return DaqError(f"{where}: no sample within read_timeout_s = {read_timeout_s:g} s "
                    f"(NI-DAQmx error {SAMPLES_NOT_YET_AVAILABLE}); safe values written",
                    code="timeout")
