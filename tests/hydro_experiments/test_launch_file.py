"""The ROS 2 launch file builds the same graph as ``hydro launch``.

``launch`` and ``launch_ros`` are not on PyPI, so the test runs the launch file
against minimal stand-ins that record what it asks for; the graph it describes comes
from the same :func:`hydro_experiments.launch.graph_nodes` as ``hydro launch``.
"""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

import yaml

LAUNCH_FILE = (Path(__file__).resolve().parents[2] / "src" / "hydro_experiments" / "launch"
               / "hydro.launch.py")


class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_modules(arguments: dict[str, str]) -> dict[str, types.ModuleType]:
    launch = types.ModuleType("launch")
    launch.LaunchDescription = lambda actions: list(actions)
    actions = types.ModuleType("launch.actions")
    for name in ("DeclareLaunchArgument", "EmitEvent", "OpaqueFunction", "RegisterEventHandler"):
        setattr(actions, name, type(name, (_Recorder,), {}))
    handlers = types.ModuleType("launch.event_handlers")
    handlers.OnProcessExit = type("OnProcessExit", (_Recorder,), {})
    events = types.ModuleType("launch.events")
    events.Shutdown = type("Shutdown", (_Recorder,), {})
    subst = types.ModuleType("launch.substitutions")

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return arguments[self.name]

    subst.LaunchConfiguration = LaunchConfiguration
    ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    ros_actions.Node = type("Node", (_Recorder,), {})
    return {"launch": launch, "launch.actions": actions, "launch.event_handlers": handlers,
            "launch.events": events, "launch.substitutions": subst, "launch_ros": ros,
            "launch_ros.actions": ros_actions}


def _load(monkeypatch, arguments):
    for name, module in _stub_modules(arguments).items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("hydro_launch_file", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_file_starts_every_node_with_its_parameters(monkeypatch, tmp_path) -> None:
    module = _load(monkeypatch, {})
    defaults = {k: v for k, (v, _) in module.ARGUMENTS.items()}
    arguments = {**defaults, "mode": "valve", "reference": "chirp", "duration": "3.0",
                 "record": str(tmp_path / "bag")}
    module = _load(monkeypatch, arguments)
    description = module.generate_launch_description()
    declared = {a.args[0] for a in description if type(a).__name__ == "DeclareLaunchArgument"}
    assert declared == set(module.ARGUMENTS)
    opaque = [a for a in description if type(a).__name__ == "OpaqueFunction"][0]
    actions = opaque.kwargs["function"](context=None)
    nodes = [a for a in actions if type(a).__name__ == "Node"]
    started = {(n.kwargs["package"], n.kwargs["executable"], n.kwargs["name"]) for n in nodes}
    assert started == {("hydro_plant", "plant_node", "plant"),
                       ("hydro_estimator", "estimator_node", "estimator"),
                       ("hydro_controller", "controller_node", "controller"),
                       ("hydro_controller", "reference_node", "reference"),
                       ("hydro_bag", "recorder_node", "recorder")}
    params = yaml.safe_load(Path(nodes[0].kwargs["parameters"][0]).read_text())
    assert params["plant"]["ros__parameters"]["mode"] == "valve"
    assert params["plant"]["ros__parameters"]["duration"] == 3.0
    assert params["reference"]["ros__parameters"]["signal"] == "chirp"
    assert params["recorder"]["ros__parameters"]["bag"] == str(tmp_path / "bag")
    handler = [a for a in actions if type(a).__name__ == "RegisterEventHandler"][0]
    assert handler.args[0].kwargs["target_action"] is nodes[0]  # the plant ends the launch


def test_launch_file_starts_the_live_view_on_the_port_given(monkeypatch) -> None:
    module = _load(monkeypatch, {})
    defaults = {k: v for k, (v, _) in module.ARGUMENTS.items()}
    module = _load(monkeypatch, {**defaults, "foxglove": "8766"})
    opaque = [a for a in module.generate_launch_description()
              if type(a).__name__ == "OpaqueFunction"][0]
    nodes = [a for a in opaque.kwargs["function"](context=None) if type(a).__name__ == "Node"]
    viewer = [n for n in nodes if n.kwargs["executable"] == "foxglove_node"]
    assert [n.kwargs["package"] for n in viewer] == ["hydro_experiments"]
    params = yaml.safe_load(Path(viewer[0].kwargs["parameters"][0]).read_text())
    assert params["foxglove"]["ros__parameters"]["port"] == 8766
