"""A test-side ROS node for the DAQ bridge tests: diagnostics, outputs, commands, parameters.

The probe lives in the library (:class:`hydro_experiments.probe.Probe`, shared with the
fault campaign ``hydro faults``); it runs a node in its own rclpy context with an
executor thread, keeps every ``hydro/daq`` diagnostics status and every
``/hydro/daq/outputs`` message, optionally answers each sample with a command (a
stand-in controller), and sets parameters of the daq node (``/daq/set_parameters``).
Always used as a context manager, so the node and its thread are gone when the test ends.
"""

from __future__ import annotations

from hydro_experiments.probe import Probe, Responder, pump_command

__all__ = ["Probe", "Responder", "pump_command"]
