"""The DAQ bridge's configuration from the node parameters and the rig files, without ROS.

``daq_node`` parses its parameters (``hydro_daq.node.SPECS``) into a mapping; the
functions here turn that mapping into what the bridge runs with:

* :func:`check_node_parameters`: the combinations refused at start (lockstep or
  ``autostart`` or ``sim_fault`` with the real card);
* :func:`load_rig_files`: the rig parameters (``params_file``; the valve circuit's relief
  set to ``supply_pressure``), the channel map and the calibration;
* :func:`bridge_config`: the frozen :class:`~hydro_daq.bridge.BridgeConfig` — channel
  map, calibration, the supervisor's limits and the fixed commands.

Limits are those of :func:`hydro_daq.safety.default_safety_config` with the node's
parameters (``watchdog_timeout`` as the command timeout and largest command age, the
rate limits, ``bad_command_limit``, ``max_pressure`` and ``stroke_limits`` where set),
except that

* a pump speed command is *valid* up to the pumps' ``max_speed_rpm`` (the controller's
  saturation, 65 rev/s, Table 3-2), beyond the drive's command span (+-10 V =
  +-50 rev/s) to which it is clipped: a saturated controller is not a fault; only
  values no controller asks for are ``command_out_of_range``;
* in lockstep no command may lead the sample (``max_command_lead_ns = 0``): no command
  can be for a sample that was not sent yet.

The valve circuit's supply pump, which no controller commands, runs at
``valve_circuit.supply_pump_speed_rpm`` (a fixed command).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from hydro_daq.backends import make_backend
from hydro_daq.bridge import Bridge, BridgeConfig, SimFault, parse_sim_faults
from hydro_daq.calibration import RigCalibration, default_calibration, load_calibration
from hydro_daq.channels import ChannelMap, default_channel_map, load_channel_map
from hydro_daq.safety import OutputLimit, default_safety_config
from hydro_daq.signals import AI, SIGNALS, engineering_key
from hydro_daq.stuck import STUCK_FALSE_ALARM
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams, load_params

__all__ = ["ALL_INPUTS", "make_bridge", "check_node_parameters", "load_rig_files", "bridge_config",
           "saturation_valid", "hardware_watchdog_text", "limits_summary"]

#: Every analog input signal (the inputs a ``sim_fault`` may name before a map is loaded).
ALL_INPUTS = tuple(name for name, s in SIGNALS.items() if s.kind == AI)


def check_node_parameters(p: Mapping[str, Any]) -> None:
    """Refuse the parameter combinations that are not allowed at start.

    Raises
    ------
    ParameterError
        ``clock: lockstep``, ``autostart: true`` (without ``allow_autostart_on_hardware``)
        or a ``sim_fault`` with ``backend: nidaqmx``.
    SafetyError
        When ``sim_fault`` does not parse (:func:`~hydro_daq.bridge.parse_sim_faults`).
    """
    if p["backend"] == "nidaqmx":
        if p["clock"] == "lockstep":
            raise ParameterError("parameter 'clock' = 'lockstep' is not allowed with backend: "
                                 "nidaqmx (allowed: realtime; the card's sample clock paces "
                                 "the loop, lockstep is for the simulated backend)")
        if p["autostart"] and not p["allow_autostart_on_hardware"]:
            raise ParameterError("parameter 'autostart' = true is not allowed with backend: "
                                 "nidaqmx (allowed: false; arm with `hydro daq arm`, or set "
                                 "allow_autostart_on_hardware: true as well)")
        if p["sim_fault"]:
            raise ParameterError(f"parameter 'sim_fault' = {p['sim_fault']!r} is not allowed "
                                 f"with backend: nidaqmx (allowed: empty)")
    parse_sim_faults(p["sim_fault"], inputs=ALL_INPUTS)  # the syntax, early


def load_rig_files(p: Mapping[str, Any]) -> tuple[RigParams, ChannelMap, RigCalibration]:
    """Rig parameters, channel map and calibration of the node parameters.

    ``params_file``, ``channel_map_file`` and ``calibration_file`` (empty: the defaults,
    the shipped Appendix D map of ``mode``, the thesis-rig calibration with the drive
    scale of the rig parameters); the valve circuit's relief valve is set to
    ``supply_pressure`` [MPa].

    Raises
    ------
    ParameterError
        When the channel map is not of the circuit of ``mode``.
    ConfigFileError
        From the files (unreadable, malformed).
    """
    mode = p["mode"]
    rig = load_params(p["params_file"] or None)
    if mode == "valve":
        rig = rig.with_values({"valve_circuit": {"relief_pressure_MPa": p["supply_pressure"]}})
    cmap = (load_channel_map(p["channel_map_file"]) if p["channel_map_file"]
            else default_channel_map(mode))
    if cmap.circuit != mode:
        raise ParameterError(f"parameter 'channel_map_file' = {p['channel_map_file']!r} is "
                             f"a {cmap.circuit} circuit map (allowed: a {mode} map, "
                             f"as parameter 'mode')")
    cal = (load_calibration(p["calibration_file"]) if p["calibration_file"]
           else default_calibration(rig))
    return rig, cmap, cal


def saturation_valid(output: OutputLimit, max_speed_rev_per_s: float) -> OutputLimit:
    """A pump speed output whose ``valid`` range also holds +-``max_speed_rev_per_s``
    (the controller's saturation); other outputs unchanged."""
    if not output.key.endswith("_rev_per_s"):
        return output
    lo, hi = output.valid
    return replace(output, valid=(min(lo, -max_speed_rev_per_s), max(hi, max_speed_rev_per_s)))


def bridge_config(p: Mapping[str, Any], rig: RigParams, cmap: ChannelMap,
                  cal: RigCalibration) -> BridgeConfig:
    """The bridge's configuration (see the module docstring for the limits).

    Parameters
    ----------
    p
        Parsed node parameters: ``backend``, ``sim_noise`` (noise-free simulated
        transducers: no stuck-sensor check), ``watchdog_timeout`` [s], ``pump_rate_limit``
        [rev/s^2], ``spool_rate_limit`` [V/s], ``bad_command_limit``, ``clock``,
        ``max_pressure`` [MPa] (0: the default), ``stroke_limits`` [mm] (empty: the
        default).
    rig, cmap, cal
        From :func:`load_rig_files`.

    Raises
    ------
    SafetyError
        When the limits or the fixed commands are not allowed (checked by
        :class:`~hydro_daq.safety.SafetyConfig` and :class:`BridgeConfig`).
    """
    noise_free = p["backend"] == "sim" and not p["sim_noise"]  # repeats are all it reads
    safety = default_safety_config(
        cmap, cal, rig, command_timeout_s=p["watchdog_timeout"],
        pump_rate_rev_per_s2=p["pump_rate_limit"], spool_rate_V_per_s=p["spool_rate_limit"],
        stuck_false_alarm=None if noise_free else STUCK_FALSE_ALARM)
    max_speed = rig.pump_circuit.max_speed_rev_s
    changes: dict[str, Any] = {
        "bad_command_limit": p["bad_command_limit"],
        "outputs": tuple(saturation_valid(o, max_speed) for o in safety.outputs)}
    if p["clock"] == "lockstep":
        changes["max_command_lead_ns"] = 0
    if p["max_pressure"] > 0:
        changes["max_pressure_MPa"] = p["max_pressure"]
    if p["stroke_limits"]:
        changes["stroke_limits_mm"] = tuple(p["stroke_limits"])
    fixed = {}
    if "supply_speed_command" in cmap.output_names:
        fixed[engineering_key("supply_speed_command")] = \
            rig.valve_circuit.supply_pump_speed_rev_s
    return BridgeConfig(cmap, cal, replace(safety, **changes), fixed)


def hardware_watchdog_text(cmap: ChannelMap) -> str:
    """The hardware watchdog of a channel map, for the log and the diagnostics."""
    return ("device timer" if cmap.watchdog.device_timer
            else f"external relay on {cmap.watchdog.heartbeat}")


def limits_summary(config: BridgeConfig) -> str:
    """One line of what was configured: files, limits, hardware watchdog."""
    s, cmap = config.safety, config.channel_map
    return (f"{cmap.source}, {config.calibration.source}; limits: pressure "
            f"{s.max_pressure_MPa:g} MPa, stroke {s.stroke_limits_mm[0]:g}-"
            f"{s.stroke_limits_mm[1]:g} mm, watchdog {s.command_timeout_ns / 1e6:g} ms; "
            f"hardware watchdog: {hardware_watchdog_text(cmap)}")


def make_bridge(p: Mapping[str, Any]) -> tuple[Bridge, RigParams, tuple[SimFault, ...]]:
    """The bridge of the node parameters ``p`` (files loaded, limits built, the backend
    made but not opened), the rig's parameters and the ``sim_fault`` of ``p``.

    Raises
    ------
    ParameterError, SafetyError
        For a bad file, limit or ``sim_fault``.
    """
    rig, cmap, cal = load_rig_files(p)
    config = bridge_config(p, rig, cmap, cal)
    faults = parse_sim_faults(p["sim_fault"], inputs=cmap.input_names)
    if p["backend"] == "nidaqmx":
        backend = make_backend("nidaqmx", cmap)
    else:
        backend = make_backend("sim", cmap, calibration=cal, params=rig, seed=p["seed"],
                               noise=p["sim_noise"], p_sum=p["p_sum"])
    return Bridge(config, backend), rig, faults
