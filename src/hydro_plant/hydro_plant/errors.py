"""The error classes of hydro-servo (defined in :mod:`hydro_msgs_py.errors`)."""

from hydro_msgs_py.errors import ConfigFileError, DesignError, HydroError, ParameterError

__all__ = ["HydroError", "ParameterError", "ConfigFileError", "DesignError"]
