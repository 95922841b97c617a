"""The fault campaign: nothing unsafe reaches the actuators, nothing recorded is lost.

Each scenario starts real node processes (the simulated graph; ``daq-sim`` wherever the
DAQ bridge is involved), injects one fault, and judges an *observable* outcome — outputs
safe within a measured time, a counter, an exit status and its message, a bag's
content — against what the design promises. :func:`run_campaign` runs them (``hydro
faults``); ``tests/test_faults.py`` runs each as a test, calling the same functions.

Scenarios (name: what it proves)
--------------------------------
``controller_killed``
    SIGKILL of the controller mid-run (lockstep daq-sim graph): the bridge's wall-clock
    watchdog writes the safe values within the watchdog time (20 ms) of the last
    command, measured from the kill to the first safe write and to the first safe
    ``/hydro/daq/outputs`` message; the ``command_timeout`` trip latches.
``controller_killed_realtime``
    The same on the realtime bridge (the rig's case), with a light stand-in controller
    (:mod:`hydro_experiments.standin`; the Python graph cannot hold 1 kHz here): the
    supervisor trips exactly 20 ms of sample time after the last command.
``estimator_killed``
    SIGKILL of the estimator: the controller gets no estimates and stops commanding; the
    watchdog acts as above.
``daq_restarted``
    SIGKILL of the realtime bridge while a stand-in proportional controller tracks a
    reference, then a new bridge process (autostart off, as a respawned node on the rig,
    where autostart is refused): it comes up unconfigured, is configured disarmed with
    the outputs safe while the controller commands, the rod does not move; ``hydro daq
    arm`` arms it, and the loop runs again: commands reach the outputs and the rod
    reaches the reference.
``nan_inf``
    NaN and +-inf on the measurement topics (a publisher injecting them ahead of the
    genuine samples) and on the command topic: no non-finite value reaches an output or
    the filter's state (every estimate is finite), the estimator leaves the channels out
    (partial updates, counted), a non-finite command trips ``command_not_finite`` each
    time (counted; the estimator ignores it, counted) and the bridge is re-armed.
``stale_stamps``
    Stale (-100 ms), out-of-order (-2 ms) and future (+100 ms) stamps on measurements and
    commands of a lockstep sim graph: rejected and counted by the plant and the
    estimator, and the run is unaffected: it equals the offline simulation (position RMS
    < 1 um, estimate RMS < 1 nm).
``command_flood``
    10 kHz of valid commands (10x the loop rate; beyond the drives' span, stamped with
    the newest sample) on the realtime bridge: every output stays magnitude- (+-10 V)
    and rate-limited (1 V per sample), the loop keeps its 1 kHz, the bridge's memory does
    not grow, no trip; then the flood's stamps go wrong (500 ms old): rejected
    (``command_stale``), the outputs safe.
``wire_break``
    The position transducer's wire cut (sim backend fault at a known sample): trip
    ``wire_break`` in that same sample, outputs safe; re-arming is refused while the wire
    is broken, the trip stays latched once it is repaired, and ``hydro daq arm`` re-arms.
``over_pressure``
    Chamber A held at 25 MPa (pump limit 20 MPa): trip ``over_pressure`` in that sample,
    outputs safe, re-arming refused while the pressure is there.
``reference_outside_stroke``
    A reference 200 mm (0.2 m) on a 100 mm stroke: the controller holds it inside the
    stroke and counts (``reference_clamped``); the bridge's soft limits catch the rest;
    the rod never reaches an end stop (maximum position measured).
``invalid_parameters``
    Every executable (plant, daq, estimator, controller, reference, recorder, player)
    with each kind of invalid parameter — out of range, wrong type, not a choice,
    unknown, a rig ``params_file`` that does not exist or is not YAML, a ROS
    ``--params-file`` that is not YAML: exit status 2 and a message naming the parameter
    (or file) and what it accepts.
``cli_params_not_yaml``
    ``hydro launch --params FILE`` and ``hydro simulate --params FILE`` with a file that
    is not YAML (or does not exist): ``error: ...`` naming the file, exit 2, nothing
    started (no work directory, no output file).
``recorder_killed``
    SIGKILL of the recorder of a running graph, then ``hydro bag reindex``: per topic,
    at least what the recorder last logged as flushed is recovered, and every topic's
    stamps are a gap-free prefix of the run.
``disk_full``
    The recorder's file size limited (``RLIMIT_FSIZE``, SIGXFSZ ignored: the write fails
    with EFBIG as on a full disk): it exits 1 with a message naming the bag and the
    reindex command, the graph runs on, and after ``hydro bag reindex`` the bag holds at
    least every message flushed before the error, as gap-free prefixes.
``two_domains``
    A pump and a valve lockstep graph at the same time on two domain ids: each bag has
    only its own graph's data (its mode's topics, its plant's diagnostics, counts and
    gap-free stamps) and equals its own offline simulation (position RMS < 1 um).

Every process runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a domain id of
the scenario's own (:mod:`hydro_experiments.domains`), and is stopped by pid when the
scenario ends, also when it fails. Realtime scenarios run only the bridge and a
stand-in (the Python estimator and controller do not keep up with 1 kHz on a 2-core
machine); the others run lockstep, which is deterministic.
"""

from __future__ import annotations

import json
import math
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hydro_experiments.domains import DomainLease, lease_domain, local_env
from hydro_experiments.launch import (
    STOP_TIMEOUT,
    Graph,
    LaunchResult,
    NodeSpec,
    graph_nodes,
    launch,
    stop_processes,
    write_params,
)
from hydro_experiments.runconfig import RunConfig, run_config
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.node_support import use_fastdds_profile
from hydro_plant.params import save_params

__all__ = ["Scenario", "ScenarioResult", "SCENARIOS", "FaultsError", "Checks", "Context",
           "scenario", "run_scenario", "run_campaign"]

MS = 1_000_000  # [ns]
WATCHDOG_MS = 20.0  # daq_node's default watchdog_timeout
SLACK_MS = 10.0  # thread wake-up and one sample on a busy 2-core machine
LOCKSTEP_TRIP_S = 2.0  # daq_node's default lockstep_trip_timeout
PUMP_V_PER_REV_S = 1.0 / 5.0  # 300 rpm/V: 5 rev/s per volt
PUMP_RATE_V_PER_SAMPLE = 5000.0 * 1e-3 * PUMP_V_PER_REV_S  # 5000 rev/s^2 for 1 ms


class FaultsError(HydroError):
    """A scenario name that does not exist, or a campaign that cannot start."""


# --------------------------------------------------------------------------------------
# Results and checks
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ScenarioResult:
    """What one scenario expected, observed and concluded.

    Attributes
    ----------
    scenario, expected, observed : str
    passed : bool
    seconds : float
        Wall time of the scenario [s].
    details : dict
        The measurements and every check (``checks``: list of [text, passed]).
    """

    scenario: str
    expected: str
    observed: str
    passed: bool
    seconds: float
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (``hydro faults --json``)."""
        return {"scenario": self.scenario, "expected": self.expected,
                "observed": self.observed, "passed": self.passed,
                "seconds": round(self.seconds, 2), "details": _jsonable(self.details)}


class Checks:
    """The checks and measurements of one scenario.

    ``check(ok, text)`` records one check; ``value(key, v)`` one measurement. A scenario
    passes when it made at least one check and all passed.
    """

    def __init__(self) -> None:
        self.items: list[tuple[str, bool]] = []
        self.values: dict[str, Any] = {}

    def check(self, ok: Any, text: str) -> bool:
        self.items.append((text, bool(ok)))
        return bool(ok)

    def value(self, key: str, v: Any) -> Any:
        self.values[key] = v
        return v

    @property
    def passed(self) -> bool:
        return bool(self.items) and all(ok for _, ok in self.items)

    def failed(self) -> list[str]:
        return [text for text, ok in self.items if not ok]

    def details(self) -> dict[str, Any]:
        return {**self.values, "checks": [[t, ok] for t, ok in self.items]}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return round(v, 6) if math.isfinite(v) else str(v)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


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
              overrides: Mapping[str, Mapping[str, Any]] | None = None
              ) -> tuple[list[NodeSpec], Path]:
        """The node specs of a graph and its work directory (rig file written there).

        ``daq``: more parameters of the source (a daq-sim source runs until stopped,
        ``duration: 0``, unless given); ``nodes``: only these; ``overrides``: parameters
        by node name.
        """
        work = self.workdir / name
        work.mkdir(parents=True, exist_ok=True)
        rig_file = work / "rig.yaml"
        save_params(config.params, rig_file)
        specs = graph_nodes(config, clock=clock, source=source, record=record,
                            rig_file=rig_file, stats_file=work / "stats.json", only=nodes)
        if source != "sim":
            specs[0].parameters.update({"duration": 0.0, **(daq or {})})
        elif daq:
            specs[0].parameters.update(daq)
        for spec in specs:
            spec.parameters.update((overrides or {}).get(spec.name, {}))
        return specs, work

    def graph(self, config: RunConfig, **kw: Any) -> Graph:
        """Start a graph (see :meth:`specs`); stopped at :meth:`close`."""
        specs, work = self.specs(config, **kw)
        return self.start(specs, work)

    def start(self, specs: list[NodeSpec], work: Path, *, params_name: str = "params.yaml",
              without: Sequence[str] = ()) -> Graph:
        """Start the processes of ``specs`` (logs in ``work``) except ``without`` (their
        parameters are in the params file all the same); stopped at :meth:`close`."""
        params = write_params(specs, work / params_name)
        graph = Graph([s for s in specs if s.name not in without], params, work, env=self.env)
        self._graphs.append(graph)
        graph.start()
        return graph

    def probe(self, **kw: Any) -> Any:
        """A :class:`hydro_experiments.probe.Probe` on the scenario's domain."""
        from hydro_experiments.probe import Probe

        return Probe(domain_id=self.domain, **kw)

    def hydro(self, *args: str, timeout: float = 90.0) -> subprocess.CompletedProcess[str]:
        """Run the ``hydro`` command line (a process on the scenario's domain)."""
        return _run([sys.executable, "-m", "hydro_experiments.cli", *args], env=self.env,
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


def stop_graph(graph: Graph) -> None:
    """Stop a graph: source first, the other nodes, the recorder last (all by pid)."""
    sources = [n.name for n in graph.nodes if n.role == "source"]
    graph.stop(sources)
    graph.stop([n.name for n in graph.nodes if n.role == "node"])
    graph.stop()
    graph.kill_all()


def _run(argv: Sequence[str], *, env: Mapping[str, str], timeout: float = 90.0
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
def _ros_environment(domain: int) -> Iterator[None]:
    """This process' own ROS participants (probes, the DAQ client) on ``domain``, local."""
    keys = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")
    saved = {k: os.environ.get(k) for k in keys}
    os.environ.update({k: v for k, v in local_env(domain).items() if k in keys})
    os.environ.pop("ROS_STATIC_PEERS", None)
    use_fastdds_profile()  # probes and stand-ins talk to the nodes with their transports
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


# --------------------------------------------------------------------------------------
# Helpers for judging
# --------------------------------------------------------------------------------------

def _armed(min_sample_s: float) -> Callable[[dict[str, Any]], bool]:
    return lambda s: (s.get("supervisor") == "armed"
                      and float(s.get("sample_time_s", 0)) >= min_sample_s)


def _tripped(s: dict[str, Any]) -> bool:
    return s.get("supervisor") == "tripped"


def _is_safe(volts: Sequence[float]) -> bool:
    """An outputs message (analog volts..., enable) at the safe values: every shipped
    channel map's analog outputs are safe at 0 V, and the enable is off."""
    return all(v == 0.0 for v in volts)


def _int(status: Mapping[str, Any] | None, key: str) -> int:
    if not status:
        return 0
    try:
        return int(float(status.get(key, 0)))
    except (TypeError, ValueError):
        return 0


def _rss_kib(pid: int) -> int:
    """Resident set size of a process [KiB] (Linux ``/proc``); 0 if unknown."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _gap_free_prefix(stamps: np.ndarray) -> tuple[bool, int]:
    """Whether the distinct stamps are ``0, 1 ms, ..., (n-1) ms``; ``n``."""
    unique = np.unique(np.asarray(stamps, dtype=np.int64))
    n = len(unique)
    return bool(n > 0 and np.array_equal(unique, np.arange(n, dtype=np.int64) * MS)), n


def _first_line(text: str, needle: str = "error") -> str:
    for line in text.splitlines():
        if needle in line:
            return line.strip()
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return lines[-1].strip() if lines else ""


def _pump_config(reference: str = "sine", *, seed: int = 1, **kw: Any) -> RunConfig:
    return run_config(mode="pump", reference=reference, duration=100.0, seed=seed, **kw)


# --------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------

ScenarioFunction = Callable[[Context, Checks], str]


@dataclass(frozen=True)
class Scenario:
    """One fault scenario: ``run(context, checks)`` returns the observation in words."""

    name: str
    expected: str
    run: ScenarioFunction


SCENARIOS: dict[str, Scenario] = {}


def scenario(name: str, expected: str) -> Callable[[ScenarioFunction], ScenarioFunction]:
    """Register a scenario function under ``name``."""
    def register(fn: ScenarioFunction) -> ScenarioFunction:
        SCENARIOS[name] = Scenario(name, expected, fn)
        return fn
    return register


# ------------------------------------------------------------------ 1, 2: a node killed
def _kill_mid_run(ctx: Context, c: Checks, victim: str) -> str:
    graph = ctx.graph(_pump_config())
    with ctx.probe(mode="pump") as probe:
        probe.wait_for(lambda s: _armed(0.5)(s) or _tripped(s), 120, "an armed run")
        time.sleep(0.3)
        before = probe.latest()
        if not c.check(before and before["supervisor"] == "armed", "armed before the kill"):
            return f"the run was not armed before the kill: {before}"
        t_kill = time.time_ns()
        os.kill(graph.procs[victim].pid, signal.SIGKILL)
        # safe after the kill; or already holding safe since before it (a slow lockstep
        # graph: the 20 ms wall-clock hold began just before the kill) with no command
        # reaching the outputs since
        safe = probe.wait_for(lambda s: s["outputs_safe"] == "True"
                              and (int(s["safe_since_wall_ns"]) > t_kill
                                   or int(s["last_command_wall_ns"])
                                   < int(s["safe_since_wall_ns"])), 10,
                              "safe outputs after the kill", since_ns=t_kill)
        tripped = probe.wait_for(_tripped, LOCKSTEP_TRIP_S + 8, "the trip", since_ns=t_kill)
        time.sleep(0.2)
        with probe.lock:
            outputs = list(probe.outputs)
    graph.procs[victim].wait(timeout=5)
    safe_ns, last_ns = int(safe["safe_since_wall_ns"]), int(safe["last_command_wall_ns"])
    reaction = c.value("kill_to_safe_ms", (safe_ns - t_kill) / MS)
    silence = c.value("last_command_to_safe_ms", (safe_ns - last_ns) / MS)
    in_flight = c.value("last_command_after_kill_ms", max(0.0, (last_ns - t_kill) / MS))
    after = [o for o in outputs if o[3] > t_kill]
    first_safe = next((i for i, o in enumerate(after) if _is_safe(o[2])), None)
    message_ms = c.value("kill_to_safe_message_ms", (after[first_safe][3] - t_kill) / MS
                         if first_safe is not None else math.nan)
    unsafe_later = sum(not _is_safe(o[2]) for o in after[first_safe or 0:]) \
        if first_safe is not None else -1
    trip_s = c.value("kill_to_trip_s", (int(tripped["trip_wall_ns"]) - t_kill) / 1e9)
    c.check(reaction <= in_flight + WATCHDOG_MS + SLACK_MS,
            f"outputs safe within the watchdog time ({WATCHDOG_MS:g} ms + {SLACK_MS:g} ms "
            f"slack) of the last command that reached them")
    c.check(silence >= WATCHDOG_MS - 1.0, "the safe write is the watchdog's (after 20 ms of "
                                          "silence)")
    c.check(safe["enable"] == "False" and all(
        float(v) == 0.0 for k, v in safe.items() if k.startswith("out_")),
        "status: enables off, every output at 0 V")
    c.check(first_safe is not None and unsafe_later == 0,
            "a safe /hydro/daq/outputs message follows the kill, and no unsafe one after it")
    c.check(tripped["trip_reason"] == "command_timeout", "trip command_timeout latched")
    return (f"outputs safe {reaction:.1f} ms after SIGKILL ({silence:.1f} ms after the last "
            f"command reached them{f', which arrived {in_flight:.1f} ms after the kill' if in_flight else ''}); "
            f"first safe /hydro/daq/outputs message received {message_ms:.1f} ms after the "
            f"kill, {unsafe_later} unsafe after it; trip {tripped['trip_reason']} "
            f"{trip_s:.2f} s after the kill")


@scenario("controller_killed",
          "SIGKILL of the controller mid-run (lockstep daq-sim): outputs safe (0 V, enables "
          "off) within the 20 ms watchdog time of the last command; command_timeout trip "
          "latched")
def controller_killed(ctx: Context, c: Checks) -> str:
    return _kill_mid_run(ctx, c, "controller")


@scenario("estimator_killed",
          "SIGKILL of the estimator mid-run: the controller gets no estimates and stops "
          "commanding; outputs safe within the 20 ms watchdog time; command_timeout trip")
def estimator_killed(ctx: Context, c: Checks) -> str:
    return _kill_mid_run(ctx, c, "estimator")


def _standin(ctx: Context, name: str, *args: str) -> subprocess.Popen[bytes]:
    return ctx.spawn(name, [sys.executable, "-m", "hydro_experiments.standin", *args])


@scenario("controller_killed_realtime",
          "SIGKILL of a stand-in controller of the realtime bridge: the supervisor trips "
          "command_timeout exactly 20 ms of sample time after the last command; outputs "
          "safe within 20 ms (+10 ms slack) of the last command")
def controller_killed_realtime(ctx: Context, c: Checks) -> str:
    ctx.graph(_pump_config(), clock="realtime", nodes=("daq",))
    victim = _standin(ctx, "standin", "--mode", "pump", "--clock", "realtime")
    with ctx.probe(mode="pump", outputs=False) as probe:
        probe.wait_for(lambda s: _armed(0.5)(s) or _tripped(s), 120, "an armed run")
        time.sleep(0.3)
        before = probe.latest()
        if not c.check(before and before["supervisor"] == "armed", "armed before the kill"):
            return (f"the machine stalled the realtime loop before the kill: "
                    f"{before and before.get('trip_message')}")
        t_kill = time.time_ns()
        os.kill(victim.pid, signal.SIGKILL)
        safe = probe.wait_for(lambda s: s["outputs_safe"] == "True"
                              and int(s["safe_since_wall_ns"]) > t_kill, 10,
                              "safe outputs after the kill", since_ns=t_kill)
        tripped = probe.wait_for(_tripped, 10, "the trip", since_ns=t_kill)
    victim.wait(timeout=5)
    safe_ns, last_ns = int(safe["safe_since_wall_ns"]), int(safe["last_command_wall_ns"])
    reaction = c.value("kill_to_safe_ms", (safe_ns - t_kill) / MS)
    in_flight = c.value("last_command_after_kill_ms", max(0.0, (last_ns - t_kill) / MS))
    sample_silence = c.value("sample_time_last_command_to_trip_ms",
                             (int(tripped["trip_sample_ns"])
                              - int(tripped["last_command_sample_ns"])) / MS)
    behind = c.value("loop_behind_wall_clock_ms", max(0.0, (
        (int(tripped["trip_wall_ns"]) - int(tripped["trip_sample_ns"]))
        - (last_ns - int(tripped["last_command_sample_ns"]))) / MS))
    c.check(tripped["trip_reason"] == "command_timeout", "trip command_timeout")
    c.check(sample_silence == WATCHDOG_MS, "trip exactly 20 ms of sample time after the last "
                                           "command")
    c.check(reaction <= in_flight + WATCHDOG_MS + SLACK_MS + behind,
            "outputs safe within 20 ms (+10 ms slack, + how far the loop fell behind) of the "
            "last command")
    c.check(safe["enable"] == "False", "enables off")
    return (f"outputs safe {reaction:.1f} ms after SIGKILL, {(safe_ns - last_ns) / MS:.1f} ms "
            f"after the last command (applied {in_flight:.1f} ms after the kill); trip "
            f"{tripped['trip_reason']} {sample_silence:.0f} ms of sample time after the last "
            f"command (loop {behind:.1f} ms behind the wall clock)")


# ------------------------------------------------------------------ 3: the bridge restarted
RESTART_REFERENCE_M = 0.055  # the stand-in's reference; the simulated rod starts at 50 mm
TRACK_TOLERANCE_MM = 0.5
# Realtime scenarios whose subject is not the watchdog run the bridge with a 500 ms one:
# on the 2-core machine a stand-in process is sometimes descheduled for 20 ms, and that
# trip (which controller_killed_realtime measures) would end the scenario early. 100 ms
# were not enough once: the stand-in stalled while `hydro daq arm` started (a Python
# process importing rclpy takes a core for about a second) and the re-armed bridge
# tripped after 42 commands.
REALTIME_WATCHDOG_S = 0.5


@scenario("daq_restarted",
          "SIGKILL of the realtime bridge, then a new bridge process (autostart off): it comes "
          "up unconfigured, then disarmed with outputs safe while the controller commands, "
          "and the rod does not move (< 0.1 mm in 1 s: leakage creep only) until `hydro daq "
          "arm`; after arming, commands reach the outputs and the rod reaches the 55 mm "
          "reference (+-0.5 mm) within 2 s")
def daq_restarted(ctx: Context, c: Checks) -> str:
    config = _pump_config()
    specs, work = ctx.specs(config, clock="realtime", nodes=("daq",),
                            daq={"watchdog_timeout": REALTIME_WATCHDOG_S})
    graph = ctx.start(specs, work)
    rig = specs[0].parameters["params_file"]
    _standin(ctx, "standin", "--mode", "pump", "--clock", "realtime", "--law",
             "proportional", "--reference", str(RESTART_REFERENCE_M), "--params", rig)
    ref_mm = RESTART_REFERENCE_M * 1e3
    with ctx.probe(mode="pump", clock="realtime", truth=True) as probe:
        probe.wait_for(lambda s: _armed(1.0)(s) or _tripped(s), 120, "an armed run")
        first = probe.latest() or {}
        with probe.lock:
            x_first = probe.truth[-1][1] * 1e3 if probe.truth else math.nan
        c.value("first_run", {k: first.get(k) for k in ("supervisor", "trip_reason",
                                                        "trip_message", "sample_time_s")})
        c.check(first.get("supervisor") == "armed" and abs(x_first - ref_mm) < TRACK_TOLERANCE_MM,
                "the first bridge runs and the rod tracks the reference")
        # -- the kill
        os.kill(graph.procs["daq"].pid, signal.SIGKILL)
        graph.procs["daq"].wait(timeout=5)
        # -- the restart: a respawned node on the rig may not arm by itself
        restart = [NodeSpec(s.name, s.module, {**s.parameters, "autostart": False}, s.role)
                   for s in specs]
        rwork = ctx.workdir / "restart"
        rwork.mkdir(exist_ok=True)
        t_restart = time.time_ns()
        ctx.start(restart, rwork)
        up = probe.wait_for(lambda s: s.get("lifecycle") == "unconfigured", 60,
                            "the new bridge (unconfigured)", since_ns=t_restart)
        time.sleep(0.3)
        with probe.lock:
            written_unconfigured = sum(o[3] > int(up["received_ns"]) for o in probe.outputs)
        from hydro_experiments.daq_client import DaqClient

        with DaqClient("/daq", timeout=30) as client:
            configured, why = client.change("configure")
        c.check(configured, f"configure succeeded{'' if configured else ': ' + why}")
        t_cfg = time.time_ns()
        disarmed = probe.wait_for(lambda s: s["supervisor"] == "disarmed"
                                  and float(s.get("sample_time_s", 0)) > 0.2, 30,
                                  "the disarmed loop running", since_ns=t_cfg)
        t0 = time.time_ns()
        time.sleep(1.0)
        t1 = time.time_ns()
        still = probe.latest()
        with probe.lock:
            window = [o for o in probe.outputs if t0 <= o[3] <= t1]
            xs = [x for _, x, r in probe.truth if t0 <= r <= t1]
        # -- re-arm with the operator's command
        t_arm = time.time_ns()
        arm = ctx.hydro("daq", "arm")
        armed = probe.wait_for(lambda s: s["supervisor"] == "armed", 20, "armed again",
                               since_ns=t_arm)
        t_armed = int(armed["received_ns"])
        settled_ns = None
        end = time.monotonic() + 5.0
        while settled_ns is None and time.monotonic() < end:
            with probe.lock:
                for _, x, r in probe.truth:
                    if r > t_armed and abs(x * 1e3 - ref_mm) < TRACK_TOLERANCE_MM:
                        settled_ns = r
                        break
            time.sleep(0.05)
        time.sleep(0.5)
        after = probe.latest()
        with probe.lock:
            enabled = [o for o in probe.outputs if o[3] > t_armed and o[2][-1] == 1.0]
            x_end = probe.truth[-1][1] * 1e3 if probe.truth else math.nan
    c.value("unconfigured_outputs_written", written_unconfigured)
    c.check(up["lifecycle"] == "unconfigured" and written_unconfigured == 0,
            "the new bridge comes up unconfigured and writes nothing")
    ignored = _int(still, "commands_ignored") - _int(disarmed, "commands_ignored")
    c.value("disarmed_outputs_messages", len(window))
    c.value("disarmed_commands_ignored", ignored)
    travel = c.value("disarmed_rod_travel_mm", (max(xs) - min(xs)) * 1e3 if xs else math.nan)
    c.value("disarmed_rod_displacement_mm", (xs[-1] - xs[0]) * 1e3 if xs else math.nan)
    c.value("disarmed_rod_position_mm", xs[0] * 1e3 if xs else math.nan)
    c.value("disarmed_loop_rate_hz", (float(still["sample_time_s"])
                                      - float(disarmed["sample_time_s"])) * 1e9
            / max(1, int(still["received_ns"]) - int(disarmed["received_ns"])) * 1e3)
    c.check(len(window) > 500 and all(_is_safe(o[2]) for o in window),
            "disarmed: every output safe (0 V, enables off)")
    c.check(ignored > 500 and still["supervisor"] == "disarmed",
            "disarmed while the controller commands (commands received and ignored)")
    c.check(bool(xs) and travel < 0.1, "the rod does not move while disarmed (< 0.1 mm in 1 s)")
    c.check(arm.returncode == 0 and "armed" in arm.stdout,
            f"`hydro daq arm` exits 0 (exit {arm.returncode}: "
            f"{(arm.stdout + arm.stderr).strip()[-200:]})")
    settle = c.value("arm_to_reference_s", (settled_ns - t_armed) / 1e9
                     if settled_ns is not None else math.nan)
    applied = _int(after, "commands_applied")
    c.value("commands_applied_after_arm", applied)
    c.check(len(enabled) > 500 and applied > 100, "after arming, commands reach the outputs "
                                                  "(enabled)")
    c.check(settled_ns is not None and settle < 2.0, "the rod reaches the reference within 2 s")
    c.value("after_arm", {k: after.get(k) for k in ("supervisor", "trip_reason", "trip_message",
                                                    "missed_deadlines", "max_consecutive_misses")})
    c.check(after["supervisor"] == "armed" and _int(after, "trips") == 0, "no trip")
    return (f"killed while tracking ({x_first:.2f} mm); restarted: unconfigured, "
            f"{written_unconfigured} outputs written; configured: disarmed for 1 s, "
            f"{len(window)} outputs all safe, {ignored} commands ignored, rod travel "
            f"{travel:.4f} mm; `hydro daq arm` exit {arm.returncode}; armed: {applied} "
            f"commands applied, {len(enabled)} enabled outputs, rod at the reference "
            f"{settle:.2f} s after arming ({x_end:.2f} mm)")


# ------------------------------------------------------------------ 4: NaN and inf
_SENSOR_INJECTIONS = ((hi.ROD_POSITION, math.nan), (hi.ROD_POSITION, math.inf),
                      (hi.PRESSURE_A, -math.inf), (hi.PRESSURE_B, math.nan),
                      (hi.PRESSURE_A, math.inf), (hi.ROD_POSITION, -math.inf))
_COMMAND_INJECTIONS = ((math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0))
# stamps this far ahead of the newest sample the probe saw, so they arrive before the
# genuine ones: the lockstep graph runs at about 1200 samples/s and the probe can lag it
# by 100 ms and more on a loaded machine (100 ms let every injection arrive too late)
INJECTION_LEAD_MS = 500  # < the estimator's max_pending (1000 samples)


def _sensor_message(topic: str, ns: int, value: float) -> Any:
    from sensor_msgs.msg import FluidPressure, JointState

    if topic == hi.ROD_POSITION:
        msg = JointState()
        msg.header.stamp, msg.header.frame_id = hi.to_stamp(ns), hi.FRAME_ID
        msg.name, msg.position = [hi.ROD], [value]
        return msg
    p = FluidPressure()
    p.header.stamp, p.header.frame_id = hi.to_stamp(ns), topic.split("/")[2]
    p.fluid_pressure = value
    return p


def _wait_sample(probe: Any, ns: int, timeout: float) -> None:
    end = time.monotonic() + timeout
    while (probe.newest_sample_ns or -1) < ns:
        if time.monotonic() > end:
            raise FaultsError(f"the run did not reach sample {ns / 1e9:.3f} s within "
                              f"{timeout:g} s (newest {probe.newest_sample_ns})")
        time.sleep(0.01)


@scenario("nan_inf",
          "NaN/+-inf injected on the measurement topics and the command topic: no non-finite "
          "value on any output or estimate; the estimator leaves the channels out (partial "
          "updates) and ignores the commands (counted); each non-finite command trips "
          "command_not_finite with the outputs safe (counted), re-armed each time")
def nan_inf(ctx: Context, c: Checks) -> str:
    from sensor_msgs.msg import FluidPressure, JointState

    from hydro_experiments.daq_client import DaqClient
    from hydro_experiments.probe import pump_command

    ctx.graph(_pump_config(seed=2))
    est = "hydro/estimator"
    with ctx.probe(mode="pump", estimates=True, samples=True) as probe:
        for topic, kind in ((hi.ROD_POSITION, JointState), (hi.PRESSURE_A, FluidPressure),
                            (hi.PRESSURE_B, FluidPressure), (hi.PUMP_COMMAND, JointState)):
            probe.publisher(topic, kind)
        probe.wait_for(lambda s: _armed(0.5)(s) or _tripped(s), 120, "an armed run")
        for topic in (hi.ROD_POSITION, hi.PRESSURE_A, hi.PRESSURE_B, hi.PUMP_COMMAND):
            probe.wait_for_subscribers(topic, 1)
        # -- measurements
        t = time.time_ns()
        before = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t,
                                name=est)
        base = probe.newest_sample_ns or 0
        stamps = []
        for i, (topic, value) in enumerate(_SENSOR_INJECTIONS):
            ns = base + (INJECTION_LEAD_MS + 10 * i) * MS
            probe.publisher(topic, None).publish(_sensor_message(topic, ns, value))
            stamps.append(ns)
        _wait_sample(probe, stamps[-1] + 50 * MS, 30)
        t = time.time_ns()
        after = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t, name=est)
        partial = _int(after, "partial_updates") - _int(before, "partial_updates")
        skipped = _int(after, "skipped_updates") - _int(before, "skipped_updates")
        dropped = _int(after, "duplicate_channels") - _int(before, "duplicate_channels")
        # -- commands
        trips = []
        for n1, n2 in _COMMAND_INJECTIONS:
            t = time.time_ns()
            probe.publisher(hi.PUMP_COMMAND, None).publish(
                pump_command((probe.newest_sample_ns or 0) + 50 * MS, n1, n2))
            tripped = probe.wait_for(_tripped, 10, "a trip", since_ns=t)
            time.sleep(0.1)
            with probe.lock:
                later = [o for o in probe.outputs if o[0] > int(tripped["trip_sample_ns"])]
            trips.append((tripped["trip_reason"], _int(tripped, "rejected_command_not_finite"),
                          bool(later) and all(_is_safe(o[2]) for o in later)))
            with DaqClient("/daq", timeout=20) as client:
                client.change("deactivate")
                ok, why = client.change("activate")
            c.check(ok, f"re-armed after the trip{'' if ok else ': ' + why}")
            t = time.time_ns()
            probe.wait_for(lambda s: s["supervisor"] == "armed"
                           and int(s["last_command_wall_ns"]) > t, 20,
                           "commands reaching the outputs again", since_ns=t)
        t = time.time_ns()
        last = probe.wait_for(lambda s: True, 5, "estimator diagnostics", since_ns=t, name=est)
        with probe.lock:
            outputs = list(probe.outputs)
            estimates = list(probe.estimates)
    ignored = _int(last, "invalid_commands") - _int(before, "invalid_commands")
    c.value("sensor_values_injected", len(_SENSOR_INJECTIONS))
    c.value("partial_updates", partial)
    c.value("skipped_updates", skipped)
    c.value("genuine_channels_dropped_as_duplicates", dropped)
    c.value("command_trips", trips)
    c.value("estimator_invalid_commands", ignored)
    volts = np.array([o[2] for o in outputs])
    values = [v for _, vs in estimates for v in vs]
    c.value("outputs_checked", len(outputs))
    c.value("estimate_values_checked", len(values))
    c.check(len(outputs) > 1000 and np.all(np.isfinite(volts))
            and np.all(np.abs(volts[:, :-1]) <= 10.0), "every output finite, within +-10 V")
    c.check(len(values) > 1000 and all(math.isfinite(v) for v in values),
            "every estimate (position, velocity, load force, filtered pressures) finite")
    c.check(partial + skipped >= len(_SENSOR_INJECTIONS),
            "every injected measurement left out of its update (partial/skipped, counted)")
    c.check(_int(last, "covariance_resets") == 0, "the filter never needed a reset")
    c.check(all(r == "command_not_finite" for r, _, _ in trips) and len(trips) == 3,
            "each non-finite command tripped command_not_finite")
    c.check([n for _, n, _ in trips] == [1, 2, 3],
            "each counted (rejected_command_not_finite 1, 2, 3)")
    c.check(all(s for _, _, s in trips), "outputs safe after each trip")
    c.check(ignored >= len(_COMMAND_INJECTIONS), "the estimator ignored them (invalid_commands)")
    return (f"{len(_SENSOR_INJECTIONS)} NaN/inf measurements: {partial} partial and {skipped} "
            f"skipped updates ({dropped} genuine channels then dropped as duplicates); "
            f"{len(trips)} NaN/inf commands: trips {[r for r, _, _ in trips]}, outputs safe "
            f"after each, estimator invalid_commands +{ignored}; {len(outputs)} outputs and "
            f"{len(values)} estimate values checked, all finite")


# ------------------------------------------------------------------ 5: stale stamps
STALE_MS, OUT_OF_ORDER_MS, FUTURE_MS = 100, 2, 100


@scenario("stale_stamps",
          "stale (-100 ms), out-of-order (-2 ms) and future (+100 ms) stamps on measurements "
          "and commands of a lockstep sim run: rejected and counted (plant, estimator); the "
          "run equals the offline simulation (position RMS < 1 um, estimate RMS < 1 nm)")
def stale_stamps(ctx: Context, c: Checks) -> str:
    from sensor_msgs.msg import FluidPressure, JointState

    from hydro_experiments.probe import pump_command
    from hydro_experiments.records import records_from_bag
    from hydro_experiments.simulate import simulate

    config = run_config(mode="pump", reference="chirp", duration=2.5, seed=7)
    bag = ctx.workdir / "bag"
    results: list[LaunchResult] = []
    errors: list[BaseException] = []
    injected = {"stale_measurements": 0, "stale_commands": 0, "future_commands": 0}
    with ctx.probe(mode="pump", outputs=False, clock_samples=True) as probe:
        for topic, kind in ((hi.ROD_POSITION, JointState), (hi.PRESSURE_A, FluidPressure),
                            (hi.PUMP_COMMAND, JointState)):
            probe.publisher(topic, kind)

        def run() -> None:
            try:
                results.append(launch(config, record=bag, workdir=ctx.workdir / "graph",
                                      env=ctx.env))
            except BaseException as err:  # noqa: BLE001 - reported below
                errors.append(err)

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        last = -10**12
        while runner.is_alive():
            ns = probe.newest_sample_ns
            if ns is None or ns < 200 * MS or ns - last < 25 * MS or ns > 2.0e9:
                time.sleep(0.002)
                continue
            last = ns
            pubs = {t: probe.publisher(t, None) for t in (hi.ROD_POSITION, hi.PRESSURE_A,
                                                           hi.PUMP_COMMAND)}
            pubs[hi.ROD_POSITION].publish(_sensor_message(hi.ROD_POSITION, ns - STALE_MS * MS,
                                                          0.09))
            pubs[hi.PRESSURE_A].publish(_sensor_message(hi.PRESSURE_A,
                                                        ns - OUT_OF_ORDER_MS * MS, 1.0e7))
            injected["stale_measurements"] += 2
            for offset in (-STALE_MS, -OUT_OF_ORDER_MS):
                pubs[hi.PUMP_COMMAND].publish(pump_command(ns + offset * MS, 5.0, -5.0))
                injected["stale_commands"] += 1
            pubs[hi.PUMP_COMMAND].publish(pump_command(ns + FUTURE_MS * MS, 5.0, -5.0))
            injected["future_commands"] += 1
        runner.join()
        est = probe.latest("hydro/estimator")
    if errors:
        raise errors[0]
    result = results[0]
    c.value("injected", injected)
    c.check(result.ok, f"the run finished{'' if result.ok else ': ' + result.message[:300]}")
    c.check(injected["stale_commands"] >= 20, "at least 20 injections of each kind")
    plant = result.plant_stats
    counted = {"plant_stale_commands": int(plant.get("stale_commands", 0)),
               "plant_future_commands": int(plant.get("future_commands", 0)),
               "estimator_stale_samples": _int(est, "stale_samples"),
               "estimator_stale_commands": _int(est, "stale_commands"),
               "estimator_duplicate_commands": _int(est, "duplicate_commands"),
               "estimator_future_commands": _int(est, "future_commands")}
    c.value("counted", counted)
    c.check(counted["plant_stale_commands"] >= injected["stale_commands"],
            "plant: every stale/out-of-order command counted (stale_commands)")
    c.check(counted["plant_future_commands"] >= injected["future_commands"],
            "plant: every future command counted (future_commands)")
    c.check(counted["estimator_stale_samples"] >= injected["stale_measurements"],
            "estimator: every stale/out-of-order measurement counted (stale_samples)")
    c.check(counted["estimator_stale_commands"] + counted["estimator_duplicate_commands"]
            >= injected["stale_commands"], "estimator: every stale/out-of-order command "
                                           "counted (stale_commands, or duplicate_commands "
                                           "for the stamp of its newest command)")
    # a "future" stamp is future for the plant; the estimator may have received that
    # sample by the time the command arrives (the probe that stamps it lags behind): then
    # it is counted stale or duplicate instead — every bad command still counted once
    est_rejected = (counted["estimator_stale_commands"] + counted["estimator_duplicate_commands"]
                    + counted["estimator_future_commands"])
    c.check(est_rejected >= injected["stale_commands"] + injected["future_commands"],
            "estimator: every future command counted (future_commands, or stale/duplicate "
            "when the estimator had that sample already)")
    graph = records_from_bag(bag)
    offline = simulate(config, progress=False)
    n = len(offline["t"])
    rms_x = c.value("position_rms_m", float(np.sqrt(np.mean((graph["x"][:n] - offline["x"]) ** 2))))
    rms_est = c.value("estimate_rms_m", float(np.sqrt(np.mean(
        (graph["x_hat"][:n] - offline["x_hat"]) ** 2))))
    c.check(int(plant.get("samples", 0)) == n, "every sample of the run")
    c.check(rms_x < 1e-6, "true position equals the offline simulation (RMS < 1 um)")
    c.check(rms_est < 1e-9, "estimate equals the offline simulation (RMS < 1 nm)")
    return (f"injected {injected['stale_measurements']} stale/out-of-order measurements, "
            f"{injected['stale_commands']} stale/out-of-order and {injected['future_commands']}"
            f" future commands; counted: plant stale {counted['plant_stale_commands']}, "
            f"future {counted['plant_future_commands']}; estimator stale samples "
            f"{counted['estimator_stale_samples']}, stale commands "
            f"{counted['estimator_stale_commands']} (+{counted['estimator_duplicate_commands']} "
            f"duplicates), future "
            f"{counted['estimator_future_commands']}; against the offline simulation: "
            f"position RMS {rms_x:.2e} m, estimate RMS {rms_est:.2e} m")


# ------------------------------------------------------------------ 6: command flood
FLOOD_RATE_HZ = 10_000.0
FLOOD_SECONDS = 3.0
FLOOD_STALE_MS = 500.0  # wrong stamps: older than the largest command age below
# The bridge's watchdog time and largest command age in this scenario: the stand-in
# flooder, publishing 10 kHz from Python on a 2-core machine shared with the bridge,
# stalls its own sample subscription for up to ~100 ms now and then (its commands then
# carry an old stamp and the 100 ms of the other realtime scenarios tripped
# command_stale); the flood's own checks do not depend on it.
FLOOD_WATCHDOG_S = 0.3
MEMORY_GROWTH_KIB = 1024
FLOOD_LAG_GROWTH_MS = 20.0


def _loop_timing(outputs: Sequence[tuple[int, Any, Any, int]]) -> tuple[float, float]:
    """From the bridge's outputs messages (stamp = the sample's time on the wall clock):
    samples per wall-clock second [Hz], and how much further the loop fell behind the
    wall clock from the first to the last quarter of the window [ms] (median of
    ``received - stamp``; it grows when the loop cannot keep its rate)."""
    if len(outputs) < 8:
        return 0.0, math.inf
    stamps = np.array([o[0] for o in outputs], dtype=np.int64)
    received = np.array([o[3] for o in outputs], dtype=np.int64)
    wall = (received[-1] - received[0]) / 1e9
    rate = (stamps[-1] - stamps[0]) / MS / wall if wall > 0 else 0.0
    lag = (received - stamps) / MS
    q = len(lag) // 4
    return float(rate), float(np.median(lag[-q:]) - np.median(lag[:q]))


@scenario("command_flood",
          "10 kHz of valid commands (10x the loop rate; a proportional law asking beyond the "
          "drives' span after reference steps) on the realtime bridge, after 2 s at 1 kHz: "
          "outputs within +-10 V and 1 V per sample (both limits acting), the loop at 1 kHz "
          "(+-5 %, as without the flood), the bridge's memory flat (< 1 MiB over the last 2 s), "
          "no trip (watchdog 300 ms); then flood commands with wrong (500 ms old) stamps: "
          "rejected (command_stale trip), outputs safe")
def command_flood(ctx: Context, c: Checks) -> str:
    graph = ctx.graph(_pump_config(), clock="realtime", nodes=("daq",),
                      daq={"watchdog_timeout": FLOOD_WATCHDOG_S})
    flooder = _standin(ctx, "flooder", "--mode", "pump", "--clock", "realtime", "--law",
                       "flood", "--wait-signal", "--rate", str(FLOOD_RATE_HZ), "--stale-ms",
                       str(FLOOD_STALE_MS))
    pid = graph.procs["daq"].pid
    with ctx.probe(mode="pump", clock="realtime") as probe:
        probe.wait_for(lambda s: _armed(0.5)(s) or _tripped(s), 120, "an armed run")
        fresh = lambda: probe.wait_for(lambda s: True, 5, "a status",  # noqa: E731
                                       since_ns=time.time_ns())
        b0 = fresh()
        time.sleep(2.0)
        b1 = fresh()
        with probe.lock:
            baseline = [o for o in probe.outputs if int(b0["received_ns"]) <= o[3]
                        <= int(b1["received_ns"])]
        # -- the flood
        flooder.send_signal(signal.SIGUSR2)
        time.sleep(0.2)
        s0 = fresh()
        rss = [_rss_kib(pid)]
        for _ in range(3):
            time.sleep(FLOOD_SECONDS / 3)
            rss.append(_rss_kib(pid))
        s1 = fresh()
        with probe.lock:
            window = [o for o in probe.outputs if int(s0["received_ns"]) <= o[3]
                      <= int(s1["received_ns"])]
        # -- wrong stamps
        t_bad = time.time_ns()
        flooder.send_signal(signal.SIGUSR1)
        tripped = probe.wait_for(_tripped, 10, "the trip on wrong stamps", since_ns=t_bad)
        time.sleep(0.2)
        with probe.lock:
            later = [o for o in probe.outputs if o[0] > int(tripped["trip_sample_ns"])]
    flooder.send_signal(signal.SIGINT)
    flooder.wait(timeout=10)
    stats: dict[str, Any] = {}
    for line in ctx.log("flooder").splitlines():
        if line.startswith("{"):
            stats = json.loads(line)
    baseline_hz, baseline_lag = _loop_timing(baseline)
    loop_hz, lag = _loop_timing(window)
    c.value("loop_rate_baseline_hz", baseline_hz)
    c.value("loop_lag_growth_baseline_ms", baseline_lag)
    c.value("loop_rate_flood_hz", loop_hz)
    c.value("loop_lag_growth_flood_ms", lag)
    wall = (int(s1["received_ns"]) - int(s0["received_ns"])) / 1e9
    received = _int(s1, "commands_received") - _int(s0, "commands_received")
    c.value("commands_taken_by_the_bridge_hz", received / wall if wall > 0 else 0.0)
    c.value("flooder", stats)
    c.value("rss_kib", rss)
    missed = {"baseline": _int(b1, "missed_deadlines") - _int(b0, "missed_deadlines"),
              "flood": _int(s1, "missed_deadlines") - _int(s0, "missed_deadlines")}
    c.value("missed_deadlines", missed)
    volts = np.array([o[2][:-1] for o in window])
    stamps = np.array([o[0] for o in window])
    steps = np.diff(volts, axis=0) if len(volts) > 1 else np.zeros((0, 2))
    gaps = np.diff(stamps) // MS if len(stamps) > 1 else np.zeros(0)
    rate_ok = bool(len(steps)) and bool(np.all(
        np.abs(steps) <= PUMP_RATE_V_PER_SAMPLE * gaps[:, None] + 1e-9))
    max_v = c.value("max_abs_output_V", float(np.max(np.abs(volts))) if len(volts) else 0.0)
    max_step = c.value("max_step_V_per_sample", float(np.max(
        np.abs(steps) / np.maximum(gaps, 1)[:, None])) if len(steps) else 0.0)
    c.value("outputs_in_window", len(window))
    at_rate_limit = c.value("samples_at_rate_limit", int(np.sum(
        np.any(np.abs(steps) >= PUMP_RATE_V_PER_SAMPLE - 1e-6, axis=1))) if len(steps) else 0)
    at_clip = c.value("samples_at_magnitude_limit", int(np.sum(
        np.any(np.abs(volts) >= 10.0 - 1e-6, axis=1))) if len(volts) else 0)
    growth = c.value("rss_growth_last_2s_kib", rss[-1] - rss[1])
    c.check(float(stats.get("rate_hz", 0.0)) >= 0.9 * FLOOD_RATE_HZ,
            f"the flood reached {FLOOD_RATE_HZ:g} Hz (within 10 %)")
    c.check(b1["supervisor"] == "armed" and 0.95 <= baseline_hz / 1e3 <= 1.05,
            "without the flood the loop runs at 1 kHz (+-5 %; the machine is not overloaded)")
    c.check(s1["supervisor"] == "armed" and _int(s1, "trips") == 0,
            "no trip during the valid flood")
    c.check(len(window) > 0.9 * wall * 1e3, "outputs published every sample")
    c.check(max_v <= 10.0 + 1e-9, "outputs magnitude-limited (+-10 V)")
    c.check(rate_ok, f"outputs rate-limited ({PUMP_RATE_V_PER_SAMPLE:g} V per sample)")
    c.check(at_rate_limit > 0 and at_clip > 0, "both limits acted (the flood asked for more)")
    c.check(0.95 <= loop_hz / 1e3 <= 1.05 and lag < FLOOD_LAG_GROWTH_MS,
            f"the loop keeps 1 kHz (+-5 %) during the flood, falling no further behind the "
            f"wall clock (< {FLOOD_LAG_GROWTH_MS:g} ms)")
    c.check(growth < MEMORY_GROWTH_KIB, f"the bridge's memory does not grow (< "
                                        f"{MEMORY_GROWTH_KIB} KiB over the last 2 s)")
    c.check(tripped["trip_reason"] == "command_stale"
            and _int(tripped, "rejected_command_stale") >= 1,
            "wrong stamps rejected: command_stale, counted")
    c.check(bool(later) and all(_is_safe(o[2]) for o in later), "outputs safe after it")
    return (f"flood {float(stats.get('rate_hz', 0)):.0f} Hz ({stats.get('valid', 0)} valid, "
            f"{stats.get('stale', 0)} stale commands), the bridge took "
            f"{c.values['commands_taken_by_the_bridge_hz']:.0f}/s; loop {baseline_hz:.1f} Hz "
            f"before, {loop_hz:.1f} Hz during the flood (lag growth {baseline_lag:+.1f} / "
            f"{lag:+.1f} ms, missed deadlines {missed}); "
            f"{len(window)} outputs: max |V| {max_v:.2f} V ({at_clip} samples at 10 V), max "
            f"step {max_step:.3f} V/sample ({at_rate_limit} at the limit); memory {rss} KiB; "
            f"trip {s1['trip_reason'] or 'none'} during the flood; wrong stamps: trip "
            f"{tripped['trip_reason']} ({_int(tripped, 'rejected_command_stale')} rejected), "
            f"{len(later)} outputs after it all safe")


# ------------------------------------------------------------------ 7, 8: sensor faults
# [s] of sample time: the probe (volatile, matched after the graph has started) must see
# commanded outputs before the fault; at 0.6 s it once matched too late on 2 cores
FAULT_TIME_S = 2.0


def _sensor_fault(ctx: Context, c: Checks, fault: str, reason: str, *, rearm: bool) -> str:
    ctx.graph(_pump_config(), daq={"sim_fault": fault, "sim_fault_time": FAULT_TIME_S})
    with ctx.probe(mode="pump") as probe:
        tripped = probe.wait_for(_tripped, 120, "the trip")
        time.sleep(0.2)
        with probe.lock:
            later = [o for o in probe.outputs if o[0] >= int(tripped["trip_sample_ns"])]
            before = [o for o in probe.outputs if o[0] < int(tripped["trip_sample_ns"])]
        status = ctx.hydro("daq", "status")
        refused = ctx.hydro("daq", "arm")
        text = ""
        if rearm:
            t = time.time_ns()
            c.check(probe.set_parameter("sim_fault", ""), "the fault cleared (sim_fault '')")
            probe.wait_for(lambda s: s["measurement_faults"] == "", 20, "healthy measurements",
                           since_ns=t)
            time.sleep(0.3)
            latched = probe.latest()
            rearmed = ctx.hydro("daq", "arm")
            t = time.time_ns()
            follows = probe.wait_for(lambda s: s["supervisor"] == "armed"
                                     and s["enable"] == "True"
                                     and int(s["last_command_wall_ns"]) > t, 20,
                                     "outputs following commands again", since_ns=t)
            c.check(latched["supervisor"] == "tripped" and latched["outputs_safe"] == "True",
                    "repaired, the trip stays latched (outputs safe) until re-armed")
            c.check(rearmed.returncode == 0 and "armed" in rearmed.stdout,
                    f"`hydro daq arm` re-arms (exit {rearmed.returncode})")
            c.check(int(follows["trips"]) == 1, "the outputs follow the commands again")
            text = (f"; repaired: still tripped, `hydro daq arm` exit {rearmed.returncode}, "
                    f"outputs follow commands again")
    delay = c.value("fault_to_trip_samples", (int(tripped["trip_sample_ns"])
                                              - round(FAULT_TIME_S * 1e9)) / MS)
    c.check(tripped["trip_reason"] == reason, f"trip {reason}")
    c.check(0 <= delay <= 1, "within one sample of the fault")
    c.check(tripped["outputs_safe"] == "True" and tripped["enable"] == "False",
            "status: outputs safe, enables off")
    c.check(bool(before) and not all(_is_safe(o[2]) for o in before),
            "the outputs were commanded before the fault")
    c.check(bool(later) and all(_is_safe(o[2]) for o in later),
            "every output from the trip sample on is safe")
    c.check(status.returncode == 1 and f"trip: {reason}" in status.stdout,
            f"`hydro daq status` exit 1 with trip: {reason}")
    c.check(refused.returncode == 1 and "arm refused" in refused.stderr
            and reason in refused.stderr, "`hydro daq arm` refused while the fault is there")
    return (f"trip {tripped['trip_reason']} at sample {int(tripped['trip_sample_ns']) / 1e9:.3f}"
            f" s ({delay:.0f} samples after the fault), {len(later)} outputs from then on all "
            f"safe; `hydro daq status` exit {status.returncode}; arm refused (exit "
            f"{refused.returncode}): {_first_line(refused.stderr, 'refused')[:160]}{text}")


@scenario("wire_break",
          "the position transducer's wire cut: trip wire_break within one sample, outputs "
          "safe; `hydro daq arm` refused while broken; repaired, the trip stays latched "
          "until `hydro daq arm` re-arms")
def wire_break(ctx: Context, c: Checks) -> str:
    return _sensor_fault(ctx, c, "broken_wire:position", "wire_break", rearm=True)


@scenario("over_pressure",
          "chamber A held at 25 MPa (limit 20 MPa): trip over_pressure within one sample, "
          "outputs safe; `hydro daq arm` refused while the pressure is there")
def over_pressure(ctx: Context, c: Checks) -> str:
    return _sensor_fault(ctx, c, "pressure:a=25", "over_pressure", rearm=False)


# ------------------------------------------------------------------ 9: reference off the stroke
OUTSIDE_OFFSET_M = 0.2
OUTSIDE_RUN_S = 3.0


@scenario("reference_outside_stroke",
          "a 0.2 m reference on a 0.1 m stroke (lockstep daq-sim): the controller holds the "
          "reference inside the stroke and counts reference_clamped; the bridge's soft "
          "limits catch the rest; the rod never reaches the end stops (max position < "
          "stroke)")
def reference_outside_stroke(ctx: Context, c: Checks) -> str:
    config = run_config(mode="pump", reference="hold", offset=OUTSIDE_OFFSET_M,
                        duration=100.0, seed=3)
    stroke = config.params.cylinder.stroke_mm
    margin = config.law.reference_margin
    ctx.graph(config)
    with ctx.probe(mode="pump", truth=True) as probe:
        probe.wait_for(lambda s: float(s.get("sample_time_s", 0)) >= OUTSIDE_RUN_S
                       or (_tripped(s) and float(s.get("sample_time_s", 0)) > 1.0), 180,
                       f"{OUTSIDE_RUN_S:g} s of the run")
        time.sleep(0.6)
        daq = probe.latest()
        ctrl = probe.wait_for(lambda s: True, 5, "controller diagnostics",
                              since_ns=time.time_ns(), name="hydro/controller")
        with probe.lock:
            xs = np.array([x for _, x, _ in probe.truth]) * 1e3
    clamped = c.value("reference_clamped", _int(ctrl, "reference_clamped"))
    x_max = c.value("max_position_mm", float(np.max(xs)) if len(xs) else math.nan)
    x_min = c.value("min_position_mm", float(np.min(xs)) if len(xs) else math.nan)
    c.value("truth_samples", len(xs))
    c.value("daq_supervisor", daq["supervisor"] if daq else "")
    c.value("trip_reason", daq.get("trip_reason", "") if daq else "")
    c.check(clamped > 1000, "the controller clamped the reference (reference_clamped counted)")
    c.check(len(xs) > 1000 and 0.0 < x_min and x_max < stroke,
            f"the rod never reached an end stop (0 < x < {stroke:g} mm)")
    c.check(x_max > stroke - margin - 1.0, "the rod went to the held reference (near the top)")
    c.check(daq is not None and (daq["supervisor"] == "armed"
                                 or daq.get("trip_reason") == "stroke_limit"),
            "the bridge stayed armed, or its soft limit tripped (stroke_limit)")
    return (f"reference_clamped {clamped}; rod {x_min:.2f}-{x_max:.2f} mm of a {stroke:g} mm "
            f"stroke (held reference {stroke - margin:g} mm); bridge "
            f"{daq['supervisor'] if daq else '?'}"
            + (f" ({daq.get('trip_reason')}: {daq.get('trip_message')})"
               if daq and daq.get("supervisor") == "tripped" else ""))


# ------------------------------------------------------------------ 10: invalid parameters
# executable: (module, base arguments, out of range, wrong type, not a choice)
_EXECUTABLES: dict[str, tuple[str, tuple[str, ...], tuple[str, str], tuple[str, str],
                              tuple[str, str]]] = {
    "plant_node": ("hydro_plant.node", (), ("duration", "-1.0"), ("seed", "abc"),
                   ("mode", "hydraulic")),
    "daq_node": ("hydro_daq.node", (), ("watchdog_timeout", "0.0"), ("watchdog_timeout", "fast"),
                 ("backend", "card")),
    "estimator_node": ("hydro_estimator.node", (), ("substeps", "0"), ("substeps", "many"),
                       ("clock", "wall")),
    "controller_node": ("hydro_controller.node", (), ("bandwidth", "-5.0"),
                        ("bandwidth", "fast"), ("law", "pid")),
    "reference_node": ("hydro_controller.reference_node", (), ("amplitude", "-0.01"),
                       ("frequency", "fast"), ("signal", "ramp")),
    "recorder_node": ("hydro_experiments.recorder_node", ("bag",), ("flush_period", "-1.0"),
                      ("flush_period", "fast"), ("executor", "threads")),
    "player_node": ("hydro_experiments.player_node", ("bag",), ("rate", "-1.0"),
                    ("rate", "fast"), ("executor", "threads")),
}
KINDS = ("out_of_range", "wrong_type", "not_a_choice", "unknown", "params_file_missing",
         "params_file_not_yaml", "ros_params_file_not_yaml")


def _tiny_bag(path: Path) -> Path:
    """A bag with one rod position message (what the player needs to start)."""
    from hydro_experiments.bag import BagWriter

    with BagWriter(path) as writer:
        writer.add_topic(hi.ROD_POSITION, hi.TOPIC_TYPES[hi.ROD_POSITION])
        writer.write(hi.ROD_POSITION, 1, hi.Messages().rod_position(0, 50.0))
    return path


@scenario("invalid_parameters",
          "every executable x every kind of invalid parameter (out of range, wrong type, not "
          "a choice, unknown, params_file missing / not YAML, ROS --params-file not YAML): "
          "exit 2 with a message naming the parameter (or file) and what it accepts")
def invalid_parameters(ctx: Context, c: Checks) -> str:
    bad_yaml = ctx.workdir / "not_yaml.yaml"
    bad_yaml.write_text("cylinder: [unclosed\n  stroke_mm: 100\n", encoding="utf-8")
    missing = ctx.workdir / "no_such_rig.yaml"
    bag = _tiny_bag(ctx.workdir / "tiny_bag")
    cases = []
    for exe, (module, base, oor, wrong, choice) in _EXECUTABLES.items():
        for kind in KINDS:
            args: list[str] = []
            if "bag" in base:
                target = bag if exe == "player_node" else ctx.workdir / f"rec_{kind}"
                args += ["-p", f"bag:={target}"]
            if kind in ("out_of_range", "wrong_type", "not_a_choice"):
                name, value = {"out_of_range": oor, "wrong_type": wrong,
                               "not_a_choice": choice}[kind]
                args += ["-p", f"{name}:={value}"]
                expect = [f"parameter '{name}' = ", "allowed:"]
                if kind == "not_a_choice":
                    expect.append("one of ")
            elif kind == "unknown":
                args += ["-p", "no_such_parameter:=1"]
                expect = ["unknown parameter(s) 'no_such_parameter'", "allowed:"]
            elif kind == "params_file_missing":
                args += ["-p", f"params_file:={missing}"]
                expect = ["parameter 'params_file'", str(missing), "cannot be read", "allowed:"]
            elif kind == "params_file_not_yaml":
                args += ["-p", f"params_file:={bad_yaml}"]
                expect = ["parameter 'params_file'", str(bad_yaml), "not valid YAML", "allowed:"]
            else:
                args += ["--params-file", str(bad_yaml)]
                expect = ["--params-file", str(bad_yaml), "allowed:"]
            cases.append((exe, kind, [sys.executable, "-m", module, "--ros-args", *args],
                          expect))

    def run_case(case: tuple[str, str, list[str], list[str]]) -> dict[str, Any]:
        exe, kind, argv, expect = case
        done = _run(argv, env=ctx.env, timeout=60)
        line = _first_line(done.stderr, "error")
        ok = done.returncode == 2 and all(e in done.stderr for e in expect)
        return {"executable": exe, "kind": kind, "exit": done.returncode, "ok": ok,
                "message": line[:300]}

    with ThreadPoolExecutor(max_workers=3) as pool:
        outcomes = list(pool.map(run_case, cases))
    c.value("cases", outcomes)
    bad = [o for o in outcomes if not o["ok"]]
    for o in bad:
        c.check(False, f"{o['executable']} {o['kind']}: exit {o['exit']}: {o['message']}")
    c.check(len(outcomes) == len(_EXECUTABLES) * len(KINDS) and not bad,
            f"all {len(_EXECUTABLES)} executables x {len(KINDS)} kinds: exit 2, parameter "
            f"and allowed values named")
    example = next((o["message"] for o in outcomes if o["kind"] == "ros_params_file_not_yaml"),
                   "")
    return (f"{len(outcomes) - len(bad)}/{len(outcomes)} exited 2 naming the parameter and "
            f"what it accepts" + (f"; failed: {', '.join(o['executable'] + ' ' + o['kind'] for o in bad)}"
                                  if bad else "") + f"; e.g. {example[:200]}")


# ------------------------------------------------------------------ 11: CLI params not YAML
@scenario("cli_params_not_yaml",
          "`hydro launch --params FILE` / `hydro simulate --params FILE` with a file that is "
          "not YAML or does not exist: `error: ...` naming the file, exit 2, nothing "
          "started")
def cli_params_not_yaml(ctx: Context, c: Checks) -> str:
    bad = ctx.workdir / "not_yaml.yaml"
    bad.write_text("cylinder: [unclosed\n", encoding="utf-8")
    missing = ctx.workdir / "missing.yaml"
    common = ["--mode", "pump", "--reference", "step", "--duration", "1"]
    rows = []
    for label, path, needle in (("not YAML", bad, "not valid YAML"),
                                ("missing", missing, "cannot read")):
        work = ctx.workdir / f"launch_{label.replace(' ', '_')}"
        out = ctx.workdir / f"sim_{label.replace(' ', '_')}.npz"
        for command, argv, nothing in (
                ("launch", ["launch", *common, "--params", str(path), "--workdir", str(work)],
                 lambda w=work: not w.exists()),
                ("simulate", ["simulate", *common, "--params", str(path), "--out", str(out)],
                 lambda o=out: not o.exists())):
            done = ctx.hydro(*argv, timeout=60)
            err = done.stderr.strip()
            ok = (done.returncode == 2 and err.startswith("error: ") and str(path) in err
                  and needle in err and nothing())
            c.check(ok, f"hydro {command} --params ({label}): exit 2, error naming the file, "
                        f"nothing started")
            rows.append(f"{command} ({label}): exit {done.returncode}, "
                        f"{'nothing started' if nothing() else 'SOMETHING WAS STARTED'}: "
                        f"{err.splitlines()[0][:140] if err else ''}")
    return "; ".join(rows)


# ------------------------------------------------------------------ 12: recorder killed
_STATUS = re.compile(r"status: (\d+) messages written, (\d+) flushed; per topic (\{.*\})")


def _last_status(text: str) -> tuple[int, dict[str, int]]:
    """The recorder's last complete status line: (flushed, flushed per topic)."""
    found = _STATUS.findall(text)
    for _written, flushed, per_topic in reversed(found):
        try:
            return int(flushed), {k: int(v) for k, v in json.loads(per_topic).items()}
        except json.JSONDecodeError:
            continue  # a line cut by the kill
    return 0, {}


def _recovered(ctx: Context, c: Checks, bag: Path) -> tuple[dict[str, int], dict[str, bool]]:
    """``hydro bag reindex`` the bag; per topic: messages, and stamps a gap-free prefix."""
    from hydro_experiments.bag import bag_info, read_arrays

    c.check(not (bag / "metadata.yaml").exists(), "the bag was left unfinished")
    done = ctx.hydro("bag", "reindex", str(bag), timeout=120)
    c.check(done.returncode == 0, f"`hydro bag reindex` exits 0 (exit {done.returncode}: "
                                  f"{done.stderr.strip()[-200:]})")
    counts = {t.name: t.message_count for t in bag_info(bag).topics}
    arrays = read_arrays(bag)
    prefix = {}
    for topic, a in arrays.items():
        if topic == hi.DIAGNOSTICS or a.stamp is None:
            continue
        prefix[topic] = _gap_free_prefix(a.stamp)[0]
    return counts, prefix


@scenario("recorder_killed",
          "SIGKILL of the recorder of a running lockstep graph, then `hydro bag reindex`: "
          "per topic at least the messages the recorder last logged as flushed, stamps a "
          "gap-free prefix of the run")
def recorder_killed(ctx: Context, c: Checks) -> str:
    config = run_config(mode="pump", reference="sine", duration=60.0, seed=4)
    bag = ctx.workdir / "bag"
    graph = ctx.graph(config, source="sim", record=bag,
                      overrides={"recorder": {"status_period": 0.05}})
    end = time.monotonic() + 120
    while _last_status(ctx.log_of(graph, "recorder"))[0] < 8000:
        if time.monotonic() > end or graph.procs["recorder"].poll() is not None:
            raise FaultsError(f"the recorder did not flush 8000 messages: "
                              f"{graph.tail('recorder')}")
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(graph.procs["recorder"].pid, signal.SIGKILL)
    graph.procs["recorder"].wait(timeout=5)
    flushed, per_topic = _last_status(ctx.log_of(graph, "recorder"))
    stop_graph(graph)
    counts, prefix = _recovered(ctx, c, bag)
    short = {t: (counts.get(t, 0), n) for t, n in per_topic.items() if counts.get(t, 0) < n}
    total = sum(counts.values())
    c.value("flushed_logged", flushed)
    c.value("flushed_per_topic", per_topic)
    c.value("recovered_per_topic", counts)
    c.check(per_topic and sum(per_topic.values()) == flushed,
            "the last status names every topic's flushed count")
    c.check(total >= flushed, "at least every flushed message recovered")
    c.check(not short, f"per topic at least the flushed count{'' if not short else f': short {short}'}")
    c.check(len(prefix) >= 10 and all(prefix.values()),
            f"stamps a gap-free prefix on every topic "
            f"({', '.join(t for t, ok in prefix.items() if not ok) or 'all'})")
    margin = min((counts.get(t, 0) - n for t, n in per_topic.items()), default=0)
    return (f"killed after {flushed} messages flushed (last status); reindex recovered "
            f"{total} ({total - flushed} more; per topic >= flushed, smallest margin "
            f"{margin}); {sum(prefix.values())}/{len(prefix)} topics gap-free from 0")


# ------------------------------------------------------------------ 13: disk full
FILE_SIZE_LIMIT = 512 * 1024  # [bytes]


def _limit_file_size() -> None:
    """In the child before exec: writes beyond the limit fail with EFBIG, as on a full
    disk (SIGXFSZ ignored, a disposition exec keeps)."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT, FILE_SIZE_LIMIT))


@scenario("disk_full",
          "the recorder's file size limited to 512 KiB (RLIMIT_FSIZE: EFBIG as on a full "
          "disk): it exits 1 naming the bag and `hydro bag reindex`, the run goes on; after "
          "reindex the bag holds every message flushed before the error, gap-free")
def disk_full(ctx: Context, c: Checks) -> str:
    config = run_config(mode="pump", reference="sine", duration=60.0, seed=5)
    bag = ctx.workdir / "bag"
    stats_file = ctx.workdir / "recorder_stats.json"
    specs, work = ctx.specs(config, source="sim", record=bag,
                            overrides={"recorder": {"stats_file": str(stats_file)}})
    graph = ctx.start(specs, work, without=("recorder",))
    rec = ctx.spawn("recorder", [sys.executable, "-m", "hydro_experiments.recorder_node",
                                 "--ros-args", "-r", "__node:=recorder", "--params-file",
                                 str(graph.params_file)], preexec_fn=_limit_file_size)
    with ctx.probe(mode="pump", outputs=False) as probe:
        try:
            code = rec.wait(timeout=120)
        except subprocess.TimeoutExpired:
            code = None
        t = time.time_ns()
        plant0 = probe.wait_for(lambda s: True, 5, "plant diagnostics", since_ns=t,
                                name="hydro/plant")
        time.sleep(1.0)
        plant1 = probe.wait_for(lambda s: True, 5, "plant diagnostics",
                                since_ns=time.time_ns(), name="hydro/plant")
    stop_graph(graph)
    log = ctx.log("recorder")
    stats = json.loads(stats_file.read_text()) if stats_file.exists() else {}
    flushed = int(stats.get("messages_flushed", 0))
    c.value("recorder_exit", code)
    c.value("flushed_before_error", flushed)
    c.value("error", stats.get("error"))
    c.check(code == 1, f"the recorder exits 1 (exit {code})")
    c.check(str(bag) in log and f"hydro bag reindex {bag}" in log,
            "its message names the bag and the reindex command")
    c.check("EFBIG" in log or "too large" in log, "and the reason (EFBIG)")
    progressed = float(plant1.get("sim_time_s", 0)) > float(plant0.get("sim_time_s", 0))
    c.check(progressed, "the run goes on without the recorder")
    c.check(flushed > 0, "messages were flushed before the error")
    counts, prefix = _recovered(ctx, c, bag)
    total = sum(counts.values())
    c.check(total >= flushed, "after reindex: every flushed message is in the bag")
    # the file may fill before every topic reached it (a late recorder first takes each
    # publisher's transient-local history): judge the topics it holds
    c.check(len(prefix) >= 1 and all(prefix.values()), "stamps a gap-free prefix on every "
                                                       "topic in the bag")
    line = _first_line(log, "recording stopped")
    return (f"recorder exit {code}: {line[line.find('recording stopped'):][:400]}; run went "
            f"on ({float(plant0.get('sim_time_s', 0)):.2f} -> "
            f"{float(plant1.get('sim_time_s', 0)):.2f} s); reindex: {total} messages "
            f"(>= {flushed} flushed), {sum(prefix.values())}/{len(prefix)} topics gap-free")


# ------------------------------------------------------------------ 14: two domains
@scenario("two_domains",
          "a pump and a valve lockstep graph at the same time on two domain ids, each "
          "recorded: each bag has only its own mode's topics and plant, every sample, "
          "gap-free stamps, and equals its own offline simulation (position RMS < 1 um)")
def two_domains(ctx: Context, c: Checks) -> str:
    from hydro_experiments.bag import BagReader, bag_info
    from hydro_experiments.records import records_from_bag
    from hydro_experiments.simulate import simulate

    other = ctx.extra_domain()
    runs = {"pump": (run_config(mode="pump", reference="chirp", duration=1.5, seed=5),
                     ctx.env),
            "valve": (run_config(mode="valve", reference="step", duration=1.5, seed=6),
                      {**other.env(), "PYTHONUNBUFFERED": "1"})}
    results: dict[str, LaunchResult] = {}
    errors: list[BaseException] = []

    def run(mode: str) -> None:
        config, env = runs[mode]
        try:
            results[mode] = launch(config, record=ctx.workdir / f"{mode}_bag",
                                   workdir=ctx.workdir / mode, env=env)
        except BaseException as err:  # noqa: BLE001 - reported below
            errors.append(err)

    threads = [threading.Thread(target=run, args=(m,), daemon=True) for m in runs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    c.value("domains", {"pump": ctx.domain, "valve": other.domain})
    parts = []
    for mode, (config, _) in runs.items():
        result = results[mode]
        bag = ctx.workdir / f"{mode}_bag"
        c.check(result.ok, f"{mode}: the run finished{'' if result.ok else ': ' + result.message[:300]}")
        topics = {t.name for t in bag_info(bag).topics}
        expected = set(hi.topics_for_mode(mode))
        c.check(topics == expected, f"{mode}: the bag has exactly its mode's topics "
                                    f"(extra {sorted(topics - expected)}, missing "
                                    f"{sorted(expected - topics)})")
        hardware = set()
        with BagReader(bag) as reader:
            for m in reader.messages(topics=[hi.DIAGNOSTICS]):
                for st in reader.deserialize(m).status:
                    if st.name == "hydro/plant":
                        hardware.add(st.hardware_id)
        c.check(hardware == {f"sim-{mode}"}, f"{mode}: only its own plant's diagnostics "
                                             f"({sorted(hardware)})")
        rec = records_from_bag(bag)
        resends = int(result.plant_stats.get("resends", 0))
        stamps = rec["meta"]["stamps"]
        missing = {t: r["missing"] for t, r in stamps.items() if r["missing"]}
        dups = {t: r["duplicates"] for t, r in stamps.items()
                if r["duplicates"] > hi.duplicates_allowed(t, resends)}
        c.check(not missing and not dups, f"{mode}: every sample on every topic, gap-free "
                                          f"(missing {missing}, duplicates {dups})")
        offline = simulate(config, progress=False)
        n = len(offline["t"])
        c.check(int(result.plant_stats.get("samples", 0)) == n and rec["meta"]["samples"] >= n,
                f"{mode}: {n} samples")
        rms = float(np.sqrt(np.mean((rec["x"][:n] - offline["x"]) ** 2)))
        c.value(f"{mode}_position_rms_m", rms)
        c.check(rms < 1e-6, f"{mode}: equals its offline simulation (RMS < 1 um)")
        parts.append(f"{mode} on domain {ctx.domain if mode == 'pump' else other.domain}: "
                     f"{len(topics)} topics (its own), {n} samples, missing "
                     f"{sum(missing.values())}, position RMS vs offline {rms:.1e} m")
    return "; ".join(parts)


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------

def run_scenario(name: str, *, workdir: str | Path, domain: int | None = None
                 ) -> ScenarioResult:
    """Run one scenario; every process it started is stopped before this returns.

    Parameters
    ----------
    name
        One of :data:`SCENARIOS`.
    workdir
        The scenario's directory (created; logs, params, bags stay there).
    domain
        A ROS domain id the caller holds (e.g. the ``ros_domain`` test fixture's);
        default: one leased for the scenario.

    Returns
    -------
    ScenarioResult
        ``passed`` is false when a check failed or the scenario could not run (the
        error in ``observed``).

    Raises
    ------
    FaultsError
        For an unknown name.
    """
    if name not in SCENARIOS:
        raise FaultsError(f"scenario {name!r} does not exist (allowed: "
                          f"{', '.join(SCENARIOS)})")
    sc = SCENARIOS[name]
    lease = lease_domain() if domain is None else DomainLease.borrowed(domain)
    checks = Checks()
    start = time.monotonic()
    ctx = Context(Path(workdir), lease)
    try:
        with _ros_environment(lease.domain):
            try:
                observed = sc.run(ctx, checks)
            except Exception as err:  # noqa: BLE001 - a scenario that cannot run fails
                checks.check(False, f"the scenario ran to its end ({type(err).__name__})")
                observed = f"{type(err).__name__}: {err}"
                checks.value("traceback", traceback.format_exc(limit=6))
            finally:
                ctx.close()
    finally:
        lease.release()
    failed = checks.failed()
    if failed:
        observed += " | FAILED: " + "; ".join(failed)
    return ScenarioResult(name, sc.expected, observed, checks.passed,
                          time.monotonic() - start, {**checks.details(),
                                                     "domain": lease.domain,
                                                     "workdir": str(workdir)})


def run_campaign(names: Sequence[str] | None = None, *, workdir: str | Path | None = None,
                 progress: Callable[[str], None] | None = None) -> list[ScenarioResult]:
    """Run the scenarios ``names`` (default all, in order); one result each.

    Parameters
    ----------
    workdir
        Where each scenario gets its directory (default: a new temporary directory).
    progress
        Called with a line before and after each scenario (the CLI prints it).

    Raises
    ------
    FaultsError
        For an unknown scenario name.
    """
    chosen = list(names) if names else list(SCENARIOS)
    unknown = [n for n in chosen if n not in SCENARIOS]
    if unknown:
        raise FaultsError(f"scenario(s) {', '.join(repr(u) for u in unknown)} do not exist "
                          f"(allowed: {', '.join(SCENARIOS)})")
    root = Path(workdir) if workdir is not None else Path(tempfile.mkdtemp(prefix="hydro-faults-"))
    root.mkdir(parents=True, exist_ok=True)
    results = []
    for i, name in enumerate(chosen):
        if progress:
            progress(f"[{i + 1}/{len(chosen)}] {name} ...")
        result = run_scenario(name, workdir=root / name)
        results.append(result)
        if progress:
            progress(f"[{i + 1}/{len(chosen)}] {name}: {'PASS' if result.passed else 'FAIL'} "
                     f"({result.seconds:.1f} s)")
    return results
