"""The campaign's harness: a scenario's context (work directory, domain, processes),
the scenario registry, and :func:`wait_for`, the only way a scenario waits for something.

Every process a scenario starts runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and
the scenario's own domain id (:mod:`hydro_experiments.domains`) and is stopped by pid at
:meth:`Context.close`, also when the scenario fails.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from hydro_analysis.runconfig import RunConfig
from hydro_experiments.domains import DomainLease, lease_domain, local_env
from hydro_experiments.faults.results import Checks
from hydro_experiments.launch import (
    COMPOSED,
    STOP_TIMEOUT,
    Graph,
    NodeSpec,
    delivery,
    graph_nodes,
    stop_processes,
    write_params,
)
from hydro_msgs_py.errors import HydroError
from hydro_plant.params import save_params

__all__ = ["MS", "FaultsError", "Context", "Scenario", "SCENARIOS", "scenario", "stop_graph",
           "run_to_end", "ros_environment", "wait_for", "poll_until", "hold", "POLL_S"]

MS = 1_000_000  # [ns]


POLL_S = 0.01  # [s] how often :func:`wait_for` looks at its condition

T = TypeVar("T")


class FaultsError(HydroError):
    """A scenario name that does not exist, a campaign that cannot start, or a condition
    a scenario waited for that did not come (:func:`wait_for`)."""


def poll_until(condition: Callable[[], T], timeout: float, *, poll: float = POLL_S
               ) -> T | None:
    """Poll ``condition`` until it returns a true value: that value, or ``None`` when it
    was still false after ``timeout`` [s] (the monotonic clock)."""
    end = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            return None
        time.sleep(poll)


def wait_for(condition: Callable[[], T], timeout: float, what: str, *,
             poll: float = POLL_S) -> T:
    """Poll ``condition`` until it returns a true value; that value.

    Parameters
    ----------
    condition
        Called every ``poll`` seconds; a true result ends the wait.
    timeout
        Deadline [s] from the call (the monotonic clock).
    what
        What is awaited, in words (the error names it).
    poll
        Polling period [s].

    Raises
    ------
    FaultsError
        When ``condition`` was still false after ``timeout``.
    """
    value = poll_until(condition, timeout, poll=poll)
    if not value:
        raise FaultsError(f"{what}: not within {timeout:g} s")
    return value


def hold(seconds: float) -> None:
    """Let ``seconds`` [s] of wall time pass: a window the scenario observes (outputs
    watched for an unsafe one, a disarmed rod watched for motion), never a wait for
    something to happen (that is :func:`wait_for`)."""
    time.sleep(seconds)


# --------------------------------------------------------------------------------------
# The scenario's processes
# --------------------------------------------------------------------------------------

class Context:
    """Work directory, domain and processes of one scenario; :meth:`close` stops them all.

    Parameters
    ----------
    workdir
        The scenario's directory (logs, params, bags).
    lease
        The scenario's ROS domain.

    Attributes
    ----------
    env : dict
        Environment of every process the scenario starts (its domain, LOCALHOST).
    """

    def __init__(self, workdir: Path, lease: DomainLease) -> None:
        self.workdir = workdir
        self.lease = lease
        self.domain = lease.domain
        self.env = {**lease.env(), "PYTHONUNBUFFERED": "1"}
        self._graphs: list[Graph] = []
        self._procs: list[subprocess.Popen[bytes]] = []
        self._leases: list[DomainLease] = []
        workdir.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ domains
    def extra_domain(self) -> DomainLease:
        """Another private domain (released with the context)."""
        lease = lease_domain()
        self._leases.append(lease)
        return lease

    # ------------------------------------------------------------------ processes
    def spawn(self, name: str, argv: Sequence[str], *, env: Mapping[str, str] | None = None,
              preexec_fn: Callable[[], None] | None = None) -> subprocess.Popen[bytes]:
        """Start a process (output to ``<workdir>/<name>.log``); stopped at :meth:`close`."""
        log = self.workdir / f"{name}.log"
        with open(log, "wb") as out:
            proc = subprocess.Popen(list(argv), stdout=out, stderr=subprocess.STDOUT,
                                    env=dict(env if env is not None else self.env),
                                    start_new_session=True, preexec_fn=preexec_fn)
        self._procs.append(proc)
        return proc

    def standin(self, name: str, *args: str) -> subprocess.Popen[bytes]:
        """Start a stand-in controller (:mod:`hydro_experiments.standin`) with ``args``."""
        return self.spawn(name, [sys.executable, "-m", "hydro_experiments.standin", *args])

    def log(self, name: str) -> str:
        """The text of ``<workdir>/<name>.log`` (empty if none)."""
        try:
            return (self.workdir / f"{name}.log").read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    @staticmethod
    def log_of(graph: Graph, name: str) -> str:
        """The log of node ``name`` of ``graph`` so far (empty if none)."""
        try:
            return graph.logs[name].read_text(encoding="utf-8", errors="replace")
        except (OSError, KeyError):
            return ""

    def specs(self, config: RunConfig, *, name: str = "graph", clock: str = "lockstep",
              source: str = "daq-sim", record: Path | None = None,
              daq: Mapping[str, Any] | None = None,
              nodes: Sequence[str] | None = None,
              overrides: Mapping[str, Mapping[str, Any]] | None = None,
              composed: bool | None = None) -> tuple[list[NodeSpec], Path]:
        """The node specs of a graph and its work directory (rig file written there).

        ``daq``: more parameters of the source (a daq-sim source runs until stopped,
        ``duration: 0``, unless given); ``nodes``: only these; ``overrides``: parameters
        by node name; ``composed``: the specs of a composed graph (start it with
        ``composed=True``).
        """
        work = self.workdir / name
        work.mkdir(parents=True, exist_ok=True)
        rig_file = work / "rig.yaml"
        save_params(config.params, rig_file)
        specs = graph_nodes(config, clock=clock, source=source, record=record,
                            rig_file=rig_file, stats_file=work / "stats.json", only=nodes,
                            composed=scenario_composed(source) if composed is None
                            else composed)
        if source != "sim":
            specs[0].parameters.update({"duration": 0.0, **(daq or {})})
        elif daq:
            specs[0].parameters.update(daq)
        for spec in specs:
            spec.parameters.update((overrides or {}).get(spec.name, {}))
        return specs, work

    def graph(self, config: RunConfig, **kw: Any) -> Graph:
        """Start a graph (see :meth:`specs`; ``composed``: the source and the control
        nodes in one process, the recorder in its own); stopped at :meth:`close`."""
        specs, work = self.specs(config, **kw)
        return self.start(specs, work, composed=kw.get("composed"))

    def start(self, specs: list[NodeSpec], work: Path, *, params_name: str = "params.yaml",
              without: Sequence[str] = (), composed: bool | None = None) -> Graph:
        """Start the processes of ``specs`` (logs in ``work``) except ``without`` (their
        parameters are in the params file all the same); ``composed``: in one process
        (:data:`hydro_experiments.launch.COMPOSED`) but the recorder; None: as a launch's
        (:func:`scenario_composed`); stopped at :meth:`close`. Composed, the loop's
        nodes share one process on the fast path (direct calls, the DAQ bridge's loop too)."""
        params = write_params(specs, work / params_name)
        sim = bool(specs) and specs[0].module == "hydro_plant.node"
        source = "sim" if sim else "daq-sim"
        graph = Graph([s for s in specs if s.name not in without], params, work, env=self.env,
                      composed=scenario_composed(source) if composed is None else composed,
                      delivery=delivery(source, fast_path=True))
        self._graphs.append(graph)
        graph.start()
        return graph

    def probe(self, **kw: Any) -> Any:
        """A :class:`hydro_experiments.probe.Probe` on the scenario's domain."""
        from hydro_experiments.probe import Probe

        return Probe(domain_id=self.domain, **kw)

    def hydro(self, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
        """Run the ``hydro`` command line (a process on the scenario's domain)."""
        return run_to_end([sys.executable, "-m", "hydro_experiments.cli", *args], env=self.env,
                    timeout=timeout)

    # ------------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Stop every process by pid: graphs source first, recorder last; SIGKILL after
        :data:`STOP_TIMEOUT`; release the extra domains."""
        for graph in reversed(self._graphs):
            stop_graph(graph)
        stop_processes(self._procs, timeout=STOP_TIMEOUT)
        for lease in self._leases:
            lease.release()


def scenario_composed(source: str) -> bool:
    """Whether a scenario's graph is composed when it does not say: with the simulated
    plant, as a launch; with the DAQ sources a process per node, since their scenarios
    kill, freeze and replace single nodes (the controller, the estimator, the bridge);
    those about the composed loop itself ask for it (``composed=True``: the card's read
    faults, a second controller in realtime)."""
    return source == "sim"


def stop_graph(graph: Graph) -> None:
    """Stop a graph: source (or the composed process) first, the other nodes, the
    recorder last (all by pid)."""
    sources = [COMPOSED] + [n.name for n in graph.nodes if n.role == "source"]
    graph.stop(sources)
    graph.stop([n.name for n in graph.nodes if n.role == "node"])
    graph.stop()
    graph.kill_all()


def run_to_end(argv: Sequence[str], *, env: Mapping[str, str], timeout: float = 90.0
         ) -> subprocess.CompletedProcess[str]:
    """Run a process to its end; killed (by pid) after ``timeout`` (exit status -9)."""
    proc = subprocess.Popen(list(argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(env), start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10)
        err += f"\n(killed after {timeout:g} s)"
    return subprocess.CompletedProcess(list(argv), proc.returncode, out, err)


@contextmanager
def ros_environment(domain: int) -> Iterator[None]:
    """This process' own ROS participants (probes, the DAQ client) on ``domain``, local."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: v for k, v in local_env(domain).items() if k in keys})
    os.environ.pop("ROS_STATIC_PEERS", None)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# --------------------------------------------------------------------------------------
# The registry
# --------------------------------------------------------------------------------------

ScenarioFunction = Callable[[Context, Checks], str]


@dataclass(frozen=True)
class Scenario:
    """One fault scenario: ``run(context, checks)`` returns the observation in words.

    ``realtime``: it runs a realtime loop, whose timing depends on the host (its report
    gives the host's steal time during it, :mod:`hydro_experiments.steal`).
    """

    name: str
    expected: str
    run: ScenarioFunction
    realtime: bool = False


SCENARIOS: dict[str, Scenario] = {}


def scenario(name: str, expected: str, *, realtime: bool = False
             ) -> Callable[[ScenarioFunction], ScenarioFunction]:
    """Register a scenario function under ``name`` (``realtime``: see :class:`Scenario`)."""
    def register(fn: ScenarioFunction) -> ScenarioFunction:
        SCENARIOS[name] = Scenario(name, expected, fn, realtime)
        return fn
    return register

