"""Start the node graph of a run, run it, stop it, report.

``hydro launch`` without ``ros2 launch``. The loop's nodes (the plant or the DAQ
bridge, estimator, controller, reference) share one process by default
(:mod:`hydro_experiments.composed_node`, on the fast path), the recorder has its own;
``composed=False`` (``hydro launch --separate``) gives each node its own process
(``python -m <package>.<node> --ros-args -r __node:=<name> --params-file <yaml>``),
as ``ros2 launch`` does. Either way there is a params YAML generated from the same
:class:`~hydro_analysis.runconfig.RunConfig` the offline simulator uses, and the rig
parameters written to one file all nodes read. Every process inherits the launching
environment, so ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE`` of the caller
apply to the whole graph.

The plant (or DAQ bridge) waits until its subscribers and the controller are
connected before its first sample and ends the run after ``duration``; then the other
nodes get SIGINT (the recorder last, so the bag holds everything), each is given a
few seconds, then SIGKILL. The launch fails (non-zero) if any node exits with an error
or the run does not finish in time; Ctrl-C stops everything cleanly.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from hydro_analysis.runconfig import RunConfig
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.units import M_PER_MM
from hydro_plant.params import save_params

__all__ = ["NodeSpec", "LaunchResult", "graph_nodes", "write_params", "Graph", "launch",
           "CLOCKS", "SOURCES", "COMPOSED", "NODES", "composed_by_default", "delivery"]

CLOCKS = ("lockstep", "realtime")
# module -> (executable, node class): ``ros2 run <package> <executable>``, and the class a
# composed process builds (``composed_node``)
NODES = {
    "hydro_plant.node": ("plant_node", "PlantNode"),
    "hydro_daq.node": ("daq_node", "DaqNode"),
    "hydro_estimator.node": ("estimator_node", "EstimatorNode"),
    "hydro_controller.node": ("controller_node", "ControllerNode"),
    "hydro_controller.reference_node": ("reference_node", "ReferenceNode"),
    "hydro_bag.recorder_node": ("recorder_node", "RecorderNode"),
    "hydro_bag.player_node": ("player_node", "PlayerNode"),
    "hydro_experiments.foxglove_node": ("foxglove_node", "FoxgloveNode"),
}
EXECUTABLES = {module: exe for module, (exe, _cls) in NODES.items()}
SOURCES = ("sim", "daq-sim", "daq")
COMPOSED = "graph"  #: the process of a composed launch that runs the source and control nodes
SEPARATE_ROLES = ("recorder", "viewer")  #: roles that keep their own process when composed
PROGRESS_PERIOD_S = 0.25  # [s] between two reads of the source's statistics file
FOXGLOVE_PORT_FILE = "foxglove_port"  #: in the workdir: the port the live view listens on
STOP_TIMEOUT = 10.0  # [s] after SIGINT, before SIGKILL
STACK_DUMP_WAIT_S = 0.5  # [s] for a node that did not stop to write its stacks


class LaunchError(HydroError):
    """The graph could not be started or did not run to its end."""


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph."""

    name: str  #: node name (``-r __node:=name``) and key in the params YAML
    module: str  #: ``python -m`` module (the node's entry point)
    parameters: dict[str, Any]
    role: str = "node"  #: ``source`` (plant/daq), ``node``, ``recorder``, ``viewer``

    @property
    def package(self) -> str:
        """The ROS package (``ros2 run <package> <executable>``)."""
        return self.module.split(".")[0]

    @property
    def executable(self) -> str:
        """The executable's name under ``lib/<package>``."""
        return EXECUTABLES[self.module]


@dataclass
class LaunchResult:
    """What a launch did."""

    exit_codes: dict[str, int | None]
    plant_stats: dict[str, Any]
    wall_time_s: float
    workdir: Path
    record: Path | None
    ok: bool
    message: str = ""
    logs: dict[str, Path] = field(default_factory=dict)


def graph_nodes(config: RunConfig, *, clock: str = "lockstep", source: str = "sim",
                record: Path | None = None, rig_file: Path, stats_file: Path,
                executor: str = "events", daq: dict[str, Any] | None = None,
                composed: bool = False, only: tuple[str, ...] | None = None,
                foxglove: int | None = None, foxglove_port_file: Path | None = None,
                fast_path: bool = True) -> list[NodeSpec]:
    """The nodes of a run and their parameters (``daq``: more parameters of the DAQ
    bridge, e.g. ``channel_map_file``, ``calibration_file``; ``composed``: the nodes
    will share one process, so the plant's realtime loop runs on the executor: waiting
    in the executor on the fast path (``fast_path``, :func:`delivery`), polling it when
    the samples go through DDS; ``only``: just these nodes, by name, the source waiting
    for their subscriptions; ``foxglove``: also the live view, ``foxglove_node``, on this
    port (0: any free one, written to ``foxglove_port_file``))."""
    if clock not in CLOCKS:
        raise LaunchError(f"clock = {clock!r} is not allowed (allowed: {', '.join(CLOCKS)})")
    if source not in SOURCES:
        raise LaunchError(f"source = {source!r} is not allowed (allowed: {', '.join(SOURCES)})")
    if daq and source == "sim":
        raise LaunchError(f"DAQ bridge parameters {sorted(daq)!r} need source = 'daq-sim' or "
                          f"'daq' (source = 'sim' runs the plant node)")
    if config.changes and source != "sim":
        raise LaunchError(f"parameter changes during the run need source = 'sim' (the "
                          f"simulated plant), not {source!r}")
    if source == "daq" and clock != "realtime":
        raise LaunchError(f"clock = {clock!r} is not allowed with source = 'daq' (allowed: "
                          f"realtime; the card's sample clock paces the rig)")
    sim_time = clock == "lockstep" and source == "sim"
    common = {"mode": config.mode, "clock": clock, "params_file": str(rig_file),
              "executor": executor}
    if sim_time:
        common["use_sim_time"] = True
    law, ref = config.law, config.reference
    si = 1.0 if ref.unit == "V" else M_PER_MM
    plant_params = {
        **{k: v for k, v in common.items() if k != "use_sim_time"},
        "seed": config.seed, "p_sum": law.p_sum, "supply_pressure": law.supply_pressure,
        "duration": config.duration,
        # the estimator (or what stands in for it), the recorder, and in realtime the
        # reference (paced by the samples)
        "expected_subscribers": 1 + (record is not None) + (
            clock == "realtime" and (only is None or "reference" in only)) + (
            foxglove is not None and (only is None or "foxglove" in only)),
        "stats_file": str(stats_file)}
    if source == "sim":
        loop = "thread"
        if composed and clock == "realtime":
            loop = "executor" if delivery(source, fast_path=fast_path) == "direct" else "poll"
        changes = {"changes": [c.text() for c in config.changes]} if config.changes else {}
        source_node = NodeSpec("plant", "hydro_plant.node",
                               {**plant_params, "realtime_loop": loop, **changes}, role="source")
    else:
        # daq-sim arms itself (an unattended simulation); the rig waits for the operator
        daq_params = {**plant_params, "backend": "sim" if source == "daq-sim" else "nidaqmx",
                      "autostart": source == "daq-sim", **(daq or {})}
        source_node = NodeSpec("daq", "hydro_daq.node", daq_params, role="source")
    nodes = [
        source_node,
        NodeSpec("estimator", "hydro_estimator.node", {
            **common, "supply_pressure": config.estimator.supply_pressure,
            "substeps": config.estimator.substeps,
            "filter_backend": config.estimator.filter_backend}),
        NodeSpec("controller", "hydro_controller.node", {
            **common, "law": law.law, "bandwidth": law.bandwidth_hz,
            "poles": [float(complex(p).real) for p in (law.poles or ())], "design": law.design,
            "proportional_gain": law.proportional_gain, "p_sum": law.p_sum,
            "static_load_compensation": law.static_load_compensation,
            "supply_pressure": law.supply_pressure, "spool_position": law.spool_position,
            "dead_band": law.dead_band, "reference_margin": law.reference_margin * M_PER_MM}),
        NodeSpec("reference", "hydro_controller.reference_node", {
            **common, "signal": ref.kind, "unit": "V" if ref.unit == "V" else "m",
            "amplitude": ref.amplitude * si, "offset": ref.offset * si,
            "frequency": ref.frequency, "f0": ref.f0, "f1": ref.f1,
            "sweep_duration": ref.duration,
            "tau": ref.tau if ref.tau != float("inf") else 0.0}),
    ]
    if record is not None:
        nodes.append(NodeSpec("recorder", "hydro_bag.recorder_node", {
            **common, "bag": str(record)}, role="recorder"))
    if foxglove is not None:
        nodes.append(NodeSpec("foxglove", "hydro_experiments.foxglove_node", {
            **common, "port": foxglove,
            "port_file": str(foxglove_port_file) if foxglove_port_file else ""}, role="viewer"))
    return nodes if only is None else [n for n in nodes if n.name in only]


def composed_by_default(source: str) -> bool:
    """Whether a launch composes the loop's nodes when not told: yes, for every source
    (the simulated plant and the DAQ bridge each drive the fast path's loop)."""
    if source not in SOURCES:
        raise LaunchError(f"source = {source!r} is not allowed (allowed: {', '.join(SOURCES)})")
    return True


def delivery(source: str, *, fast_path: bool) -> str:
    """How the composed graph's nodes hand each other their messages
    (:data:`hydro_experiments.composed_node.DELIVERIES`): ``direct`` (the fast path: the
    source's loop, the plant's or the DAQ bridge's, drives the graph), ``dds`` without
    ``fast_path``."""
    if source not in SOURCES:
        raise LaunchError(f"source = {source!r} is not allowed (allowed: {', '.join(SOURCES)})")
    return "direct" if fast_path else "dds"


def write_params(nodes: list[NodeSpec], path: Path) -> Path:
    """One params YAML for all nodes (``node: ros__parameters: ...``), ROS 2 format."""
    doc = {n.name: {"ros__parameters": n.parameters} for n in nodes}
    path.write_text(yaml.safe_dump(doc, sort_keys=True), encoding="utf-8")
    return path


def stop_processes(procs: list[subprocess.Popen], *, timeout: float = STOP_TIMEOUT) -> None:
    """SIGINT to every running process, wait up to ``timeout`` in all, SIGKILL the rest
    (a node first prints its threads' stacks into its log: ``STACK_DUMP_SIGNAL``)."""
    for p in procs:
        if p.poll() is None:
            try:
                p.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            from hydro_msgs_py.node_support import STACK_DUMP_SIGNAL  # rclpy: only here

            p.send_signal(STACK_DUMP_SIGNAL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=STACK_DUMP_WAIT_S)
            p.kill()
            p.wait(timeout=5)


class Graph:
    """The running processes of one launch (context manager: always stopped).

    ``env``: the processes' environment (default: this process'), e.g. another
    ``ROS_DOMAIN_ID`` (:func:`hydro_experiments.domains.local_env`).
    """

    def __init__(self, nodes: list[NodeSpec], params_file: Path, workdir: Path, *,
                 env: Mapping[str, str] | None = None, composed: bool = False,
                 delivery: str = "direct", alone: tuple[str, ...] = ()) -> None:
        self.nodes = nodes
        self.composed = composed
        self.delivery = delivery
        self.alone = alone
        self.params_file = params_file
        self.workdir = workdir
        self.env = dict(env) if env is not None else None
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}

    def processes(self) -> dict[str, list[str]]:
        """Process name -> command line. Composed: the source and the control nodes in
        one process ``COMPOSED`` (``composed_node``, with ``--delivery``), the recorder,
        the live view and the nodes named in ``alone`` each in its own."""
        ros = ["--ros-args", "--params-file", str(self.params_file)]
        procs: dict[str, list[str]] = {}
        together = [n for n in self.nodes if n.role not in SEPARATE_ROLES
                    and n.name not in self.alone] if self.composed else []
        if together:
            procs[COMPOSED] = [sys.executable, "-m", "hydro_experiments.composed_node",
                               f"--delivery={self.delivery}",
                               *(f"{n.name}={n.module}" for n in together), *ros]
        for n in self.nodes:
            if n not in together:
                procs[n.name] = [sys.executable, "-m", n.module, "--ros-args", "-r",
                                 f"__node:={n.name}", *ros[1:]]
        return procs

    def start(self) -> None:
        env = {**(os.environ if self.env is None else self.env), "PYTHONUNBUFFERED": "1"}
        for name, cmd in self.processes().items():
            log = self.workdir / f"{name}.log"
            self.logs[name] = log
            with open(log, "wb") as out:
                self.procs[name] = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                                    env=env, start_new_session=True)

    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.procs.items()}

    def poll(self) -> dict[str, int | None]:
        return {name: p.poll() for name, p in self.procs.items()}

    def stop(self, names: list[str] | None = None, *, timeout: float = STOP_TIMEOUT) -> None:
        """SIGINT, wait, SIGKILL what is left (of ``names``, default all)."""
        stop_processes([self.procs[n] for n in (names or list(self.procs)) if n in self.procs],
                       timeout=timeout)

    def kill_all(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.kill()
                p.wait(timeout=5)

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            text = self.logs[name].read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def __enter__(self) -> Graph:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
        self.kill_all()


def _prepare_rig(node: str, *, arm: bool, timeout: float = 30.0) -> str:
    """``--source daq``: configure the bridge (and arm it with ``arm``); an error message
    or ``""``."""
    from hydro_experiments.daq_client import DaqClient

    try:
        with DaqClient(f"/{node}", timeout=timeout) as client:
            ok, why = client.change("configure")
            if not ok:
                return f"daq configure failed: {why or 'see the daq log'}"
            print("launch: the rig is configured and DISARMED (outputs safe, enables off); arm "
                  "it with `hydro daq arm` (`hydro daq status`, `hydro daq disarm`; Ctrl-C "
                  "stops the graph)", file=sys.stderr, flush=True)
            if not arm:
                return ""
            end = time.monotonic() + timeout  # the controller needs a moment to keep up
            while True:
                ok, why = client.change("activate")
                if ok:
                    print("launch: armed (--arm)", file=sys.stderr, flush=True)
                    return ""
                if time.monotonic() > end:
                    return f"daq arm refused: {why or 'see the daq log'}"
                time.sleep(0.5)
    except HydroError as err:
        return f"daq: {err}"


def read_stats(path: Path) -> dict[str, Any]:
    """The source's statistics file (``samples``, counts, latencies), ``{}`` while it
    does not exist or is being written."""
    try:
        stats = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}
    return stats if isinstance(stats, dict) else {}


def _announce_live_view(port_file: Path) -> bool:
    """Print the live view's address once its port is known; whether it was."""
    from hydro_experiments.live_view import DEFAULT_HOST, read_port_file

    try:
        port = read_port_file(port_file)
    except (OSError, HydroError):
        return False  # being written
    print(f"launch: live view on ws://{DEFAULT_HOST}:{port} (Foxglove: Open connection, "
          f"Foxglove WebSocket)", file=sys.stderr, flush=True)
    return True


def launch(config: RunConfig, *, clock: str = "lockstep", source: str = "sim",
           record: str | Path | None = None, workdir: str | Path | None = None,
           timeout: float | None = None, executor: str = "events",
           echo: bool = False, arm: bool = False,
           daq: dict[str, Any] | None = None,
           env: Mapping[str, str] | None = None, composed: bool | None = None,
           fast_path: bool = True, alone: tuple[str, ...] = (),
           foxglove: int | None = None,
           progress: Callable[[int], None] | None = None) -> LaunchResult:
    """Run ``config`` on the node graph and return what happened.

    With ``source="daq"`` (the rig) the DAQ bridge is configured through its lifecycle
    service once the graph is up (outputs safe, disarmed) and the launch waits for the
    operator's ``hydro daq arm`` (``duration`` counts from the arming; no time limit
    unless ``timeout`` is given); ``arm`` arms it right after configuring. ``daq``: more
    parameters of the DAQ bridge (``channel_map_file``, ``calibration_file``, limits).

    Parameters
    ----------
    record
        Bag directory to record into (must not exist).
    workdir
        Where params, rig parameters and logs go (default: a new temporary directory).
    timeout
        Wall-clock limit [s]; default generous for the clock (lockstep at 200 steps/s).
    echo
        Print progress lines to stderr.
    env
        Environment of the node processes (default: this process'); lets two graphs
        run at the same time on different ``ROS_DOMAIN_ID`` s.
    composed
        Run the source and control nodes in one process on one executor
        (:mod:`hydro_experiments.composed_node`); the recorder keeps its own process.
        ``exit_codes`` then has ``graph`` (:data:`COMPOSED`) for them. None (the
        default): composed (:func:`composed_by_default`).
    fast_path
        Composed: the nodes hand each other the samples by direct calls
        (:func:`delivery`); False: through DDS within the process.
    alone
        Composed: these nodes (by name, e.g. ``("controller",)``) keep their own process;
        their edges to the composed nodes go through DDS.
    foxglove
        Also start the live view (:mod:`hydro_experiments.foxglove_node`) on this port
        of 127.0.0.1 (0: any free one; it is written to ``workdir/foxglove_port``).
    progress
        Called with the source's sample count while the run goes on (every
        ``PROGRESS_PERIOD_S``, from its statistics file) and once at the end.
    """
    if composed is None:
        composed = composed_by_default(source)
    record_path = Path(record) if record is not None else None
    if record_path is not None and record_path.exists():
        raise LaunchError(f"record directory {str(record_path)!r} exists (allowed: a new path)")
    work = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hydro-launch-"))
    work.mkdir(parents=True, exist_ok=True)
    rig_file = work / "rig.yaml"
    save_params(config.params, rig_file)
    stats_file = work / "plant_stats.json"
    nodes = graph_nodes(config, clock=clock, source=source, record=record_path,
                        rig_file=rig_file, stats_file=stats_file, executor=executor, daq=daq,
                        composed=composed, fast_path=fast_path, foxglove=foxglove,
                        foxglove_port_file=work / FOXGLOVE_PORT_FILE)
    params_file = write_params(nodes, work / "params.yaml")
    if timeout is None:
        timeout = 60.0 + config.duration * (5.0 if clock == "lockstep" else 1.5)
        if source == "daq":
            timeout = float("inf")  # the operator arms when the rig is ready
    source_name = COMPOSED if composed and nodes[0].name not in alone else nodes[0].name
    others = [n.name for n in nodes if n.role == "node" and (not composed or n.name in alone)]
    separate = [n.name for n in nodes if n.role in SEPARATE_ROLES]  # the recorder last
    start = time.monotonic()
    message = ""
    announce = foxglove is not None and echo
    next_progress = start
    graph = Graph(nodes, params_file, work, env=env, composed=composed,
                  delivery=delivery(source, fast_path=fast_path), alone=alone)
    try:
        with graph:
            if echo:
                print(f"launch: {', '.join(f'{k} (pid {v})' for k, v in graph.pids().items())}",
                      file=sys.stderr)
            if source == "daq":
                message = _prepare_rig(nodes[0].name, arm=arm)
            while not message:
                codes = graph.poll()
                if codes[source_name] is not None:
                    break
                failed = [n for n, c in codes.items() if c is not None]
                if failed:
                    message = f"{', '.join(failed)} exited early"
                    break
                if time.monotonic() - start > timeout:
                    message = f"run did not finish within {timeout:.0f} s"
                    break
                if announce and (work / FOXGLOVE_PORT_FILE).exists():
                    announce = not _announce_live_view(work / FOXGLOVE_PORT_FILE)
                if progress is not None and time.monotonic() >= next_progress:
                    next_progress = time.monotonic() + PROGRESS_PERIOD_S
                    progress(int(read_stats(stats_file).get("samples", 0)))
                time.sleep(0.05)
            graph.stop([source_name])
            graph.stop(others)
            graph.stop(separate)
    except KeyboardInterrupt:
        graph.stop()
        graph.kill_all()
        raise
    codes = graph.poll()
    ok = not message and all(c == 0 for c in codes.values())
    if not ok and not message:
        message = "; ".join(f"{n} exited with {c}" for n, c in codes.items() if c != 0)
    if not ok:
        for name, code in codes.items():
            if code != 0:
                message += f"\n--- {name} (exit {code}), last lines of {graph.logs[name]}:\n"
                message += graph.tail(name)
    stats = read_stats(stats_file)
    if progress is not None:
        progress(int(stats.get("samples", 0)))
    return LaunchResult(exit_codes=codes, plant_stats=stats,
                        wall_time_s=time.monotonic() - start, workdir=work,
                        record=record_path, ok=ok, message=message, logs=dict(graph.logs))
