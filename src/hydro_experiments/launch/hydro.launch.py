"""ROS 2 launch file of the hydro-servo graph, for a machine with ``ros2 launch``.

    ros2 launch hydro_experiments hydro.launch.py mode:=pump reference:=step duration:=10
    ros2 launch hydro_experiments hydro.launch.py mode:=valve reference:=chirp \\
        duration:=100 clock:=realtime record:=/tmp/valve_chirp

The nodes and their parameters come from the same code as ``hydro launch``
(:func:`hydro_experiments.launch.graph_nodes`), so both start the same graph; the run
ends (and the launch shuts down) when the plant or DAQ bridge exits after ``duration``.
Arguments: mode, reference, duration, clock (lockstep|realtime), source (sim|daq-sim|daq),
bandwidth, p_sum, supply_pressure, seed, params (rig parameter file), record (bag dir),
foxglove (port of the live view).
"""

import tempfile
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "mode": ("pump", "pump or valve"),
    "reference": ("step", "step, sine, chirp, openloop, friction"),
    "duration": ("10.0", "run length [s]"),
    "clock": ("lockstep", "lockstep or realtime"),
    "source": ("sim", "sim (plant_node), daq-sim or daq (daq_node)"),
    "bandwidth": ("5.0", "controller design bandwidth [Hz]"),
    "p_sum": ("12.0", "pump drive: chamber pressure sum [MPa]"),
    "supply_pressure": ("8.3", "valve drive: supply pressure [MPa]"),
    "seed": ("0", "noise seed"),
    "params": ("", "rig parameter file (YAML; hydro params show)"),
    "record": ("", "record the run to this bag directory (empty: no recording)"),
    "foxglove": ("", "serve the live view (foxglove_node) on this port, e.g. 8765 "
                 "(empty: no live view)"),
}


def _nodes(context, *args, **kwargs):
    from hydro_analysis.runconfig import run_config
    from hydro_experiments.launch import graph_nodes, write_params
    from hydro_plant.params import save_params

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    config = run_config(mode=arg("mode"), reference=arg("reference"),
                        duration=float(arg("duration")), bandwidth=float(arg("bandwidth")),
                        p_sum=float(arg("p_sum")), supply_pressure=float(arg("supply_pressure")),
                        seed=int(arg("seed")), params=arg("params") or None)
    work = Path(tempfile.mkdtemp(prefix="hydro-ros2-launch-"))
    rig_file = work / "rig.yaml"
    save_params(config.params, rig_file)
    record = Path(arg("record")) if arg("record") else None
    foxglove = int(arg("foxglove")) if arg("foxglove") else None
    specs = graph_nodes(config, clock=arg("clock"), source=arg("source"), record=record,
                        rig_file=rig_file, stats_file=work / "plant_stats.json",
                        foxglove=foxglove, foxglove_port_file=work / "foxglove_port")
    params_file = write_params(specs, work / "params.yaml")
    actions = []
    source = None
    for spec in specs:
        node = Node(package=spec.package, executable=spec.executable, name=spec.name,
                    parameters=[str(params_file)], output="screen")
        if spec.role == "source":
            source = node
        actions.append(node)
    actions.append(RegisterEventHandler(OnProcessExit(
        target_action=source, on_exit=[EmitEvent(event=Shutdown(reason="run finished"))])))
    return actions


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, (default, text) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)])
