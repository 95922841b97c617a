"""The DAQ bridge node's parameters: one schema (type, default, unit, bounds; README tables
from it, ``hydro params nodes --markdown``).

Node side: :mod:`hydro_msgs_py.node_support` (whose ``spec`` this uses) imports rclpy, as
:mod:`hydro_daq.node` does; the rules read the parsed mapping
(:func:`hydro_daq.bridge_config.check_node_parameters`).
"""

from __future__ import annotations

from hydro_daq.backends import BACKENDS
from hydro_msgs_py.node_support import COMMON, ParamSpec, spec

__all__ = ["SPECS"]

SPECS: tuple[ParamSpec, ...] = COMMON + (
    spec("backend", "sim", "sim: the rig simulated at the card's terminals; nidaqmx: the "
         "real card (NI-DAQmx driver)", choices=BACKENDS),
    spec("channel_map_file", "", "channel map YAML (hydro_daq.channels); empty: the shipped "
         "Appendix D map of the mode"),
    spec("calibration_file", "", "calibration YAML (hydro_daq.calibration); empty: the "
         "shipped thesis-rig calibration with the drive scale of params_file"),
    spec("watchdog_timeout", 0.020, "command watchdog: outputs safe and a trip when no "
         "command was accepted for this long; also the largest command age", unit="s",
         minimum=0.001, maximum=1.0),
    spec("lockstep_trip_timeout", 2.0, "lockstep, and realtime on a composed graph's fast "
         "path: wall-clock silence (no command for the sample sent) after which a "
         "command_timeout trip latches (the outputs are safe after watchdog_timeout)",
         unit="s", minimum=0.01, maximum=600.0),
    spec("max_pressure", 0.0, "trip above this chamber (and supply) pressure; 0 = default: "
         "pump 20 MPa, valve supply_pressure + 1 MPa", unit="MPa", minimum=0.0, maximum=40.0),
    spec("stroke_limits", [], "soft limits of the position [lo, hi]; [] = 2 mm inside the "
         "stroke", unit="mm", length=2, minimum=0.0, maximum=10000.0),
    spec("pump_rate_limit", 5000.0, "largest change of a pump speed command per second",
         unit="rev/s^2", minimum=0.0, exclusive_minimum=True),
    spec("spool_rate_limit", 2000.0, "largest change of the spool command per second",
         unit="V/s", minimum=0.0, exclusive_minimum=True),
    spec("bad_command_limit", 0, "bad commands in a row tolerated (each writes the safe "
         "values) before a trip", minimum=0, maximum=1000),
    spec("autostart", False, "configure at start and arm once the loop runs and a "
         "controller publishes commands (simulation convenience)"),
    spec("allow_autostart_on_hardware", False, "also allow autostart with backend "
         "nidaqmx (arms a real rig without an operator)"),
    spec("allow_network", False, "backend nidaqmx: arm although DDS discovery reaches beyond "
         "the host (ROS_AUTOMATIC_DISCOVERY_RANGE other than LOCALHOST, or OFF without "
         "ROS_STATIC_PEERS; README: Who can move the rig)"),
    spec("sim_noise", True, "sim backend: transducer noise (the card's quantisation stays)"),
    spec("sim_fault", "", "sim backend: faults, comma separated: broken_wire:<input>, "
         "stuck:<input>[=<V>] (no value: frozen), offset:<input>=<unit>, "
         "pressure:<a|b|s>=<MPa>, read_timeout, overrun (every read fails, as NI-DAQmx "
         "-200284 / -200279) (empty: none; setting it empty clears them)", read_only=False),
    spec("sim_fault_time", 0.0, "sim backend: sample time at which the sim_fault given at "
         "start is injected", unit="s", minimum=0.0),
    spec("seed", 0, "noise seed of the simulated transducers", minimum=0),
    spec("p_sum", 12.0, "sim backend, pump drive: chamber pressure sum of the initial state",
         unit="MPa", minimum=0.0, maximum=40.0),
    spec("supply_pressure", 8.3, "valve drive: relief valve set pressure (sim) and the base "
         "of the default pressure trip", unit="MPa", minimum=0.0, exclusive_minimum=True,
         maximum=35.0),
    spec("duration", 0.0, "stop after this much time from the first arming; 0 = run until "
         "stopped", unit="s", minimum=0.0),
    spec("publish_truth", True, "sim backend: publish the true state on /hydro/sim/state"),
    spec("expected_subscribers", 1, "sim backend: subscribers of the rod position to wait "
         "for before the first sample", minimum=0, maximum=100),
    spec("resend_timeout", 0.5, "lockstep: send a sample again when no command came within",
         unit="s", minimum=0.01, maximum=60.0),
    spec("start_timeout", 60.0, "sim backend: give up when the graph is not connected "
         "within", unit="s", minimum=0.1),
    spec("stats_file", "", "write loop statistics (JSON) here with every "
         "diagnostics and when the run ends"),
    spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
         minimum=0.05, maximum=60.0),
)
