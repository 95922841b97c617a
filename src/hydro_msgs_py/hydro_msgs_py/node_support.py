"""What every hydro-servo node shares: its parameter schema and its ``main``.

Each node lists its parameters as :class:`ParamSpec` (type from the default, unit,
range or choices, read-only); :func:`declare` declares them with descriptors (so
``ros2 param describe`` shows description, unit and range), validates the values given
on the command line or in a params YAML, and refuses unknown parameters, so a bad
value stops the node at start-up with the parameter's name and what it accepts. The
rig parameter file every node takes (``params_file``) must exist and be a YAML mapping
(the nodes that use it then check its keys). :func:`run_node` is the ``main`` of every
node: init, build, spin on the chosen executor, clean shutdown on Ctrl-C/SIGTERM, exit
status (2 for a bad parameter, also for a ROS ``--params-file`` rcl cannot parse).
"""

from __future__ import annotations

import faulthandler
import gc
import json
import math
import os
import re
import signal
import sys
import threading
import time
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import rclpy
import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hydro_msgs_py import intra_process
from hydro_msgs_py.endpoints import gone_local_processes, live_process_ids
from hydro_msgs_py.errors import HydroError, ParameterError
from hydro_msgs_py.topics import CLOCK

__all__ = ["ParamSpec", "COMMON", "declare", "run_node", "make_executor", "spec",
           "check_params_file", "ros_params_file_problem", "request_stop", "run_nodes",
           "drive_executor", "create_housekeeping_timer", "run_housekeeping",
           "write_stats_file", "StringListSpec", "resolve_parameters"]

IGNORED = ("use_sim_time", "start_type_description_service")
PARAMS_FILE = "params_file"  #: the rig parameter file of COMMON
ROS_PARAMS_FILE_FORM = ("a YAML file of the form `<node name or /**>: {ros__parameters: "
                        "{<name>: <value>, ...}}`, as the params.yaml of `hydro launch --workdir DIR`")



@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: its type (that of the default), meaning, unit and range."""

    name: str
    default: Any
    description: str
    unit: str = ""
    choices: tuple[Any, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False  #: allowed values are > minimum (not >=)
    read_only: bool = True
    length: int | None = None  #: arrays: required length (None: any, incl. empty)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> type:
        d = self.default
        if isinstance(d, bool):
            return bool
        if isinstance(d, int):
            return int
        if isinstance(d, float):
            return float
        if isinstance(d, str):
            return str
        return list

    def allowed(self) -> str:
        """What the parameter accepts, in words (for descriptors and error messages)."""
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        parts = []
        if self.minimum is not None:
            parts.append(f"{'>' if self.exclusive_minimum else '>='} {self.minimum:g}")
        if self.maximum is not None:
            parts.append(f"<= {self.maximum:g}")
        kind = {bool: "true or false", int: "an integer", float: "a number", str: "a string",
                list: "a list of numbers"}[self.kind]
        if self.length is not None:
            kind = f"a list of {self.length} numbers"
        return kind + (" " + " and ".join(parts) if parts else "")

    def check(self, value: Any) -> Any:
        """The value converted to this parameter's type, or :class:`ParameterError`."""
        bad = ParameterError(f"parameter '{self.name}' = {value!r} is not allowed "
                             f"(allowed: {self.allowed()}{' ' + self.unit if self.unit else ''})")
        kind = self.kind
        if kind is bool:
            if not isinstance(value, bool):
                raise bad
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise bad
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise bad
            value = float(value)
            if not math.isfinite(value):
                raise bad
        elif kind is str:
            if not isinstance(value, str):
                raise bad
        else:
            if value is None:  # an empty list in a params YAML arrives "not set"
                value = []
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                raise bad
            try:
                value = [float(v) for v in value]
            except (TypeError, ValueError):
                raise bad from None
            if not all(math.isfinite(v) for v in value):
                raise bad
            if self.length is not None and len(value) not in (0, self.length):
                raise bad
        if self.choices and value not in self.choices:
            raise bad
        if kind in (int, float):
            if self.minimum is not None and (value < self.minimum or (
                    self.exclusive_minimum and value == self.minimum)):
                raise bad
            if self.maximum is not None and value > self.maximum:
                raise bad
        if kind is list:
            for v in value:
                if self.minimum is not None and (v < self.minimum or (
                        self.exclusive_minimum and v == self.minimum)):
                    raise bad
                if self.maximum is not None and v > self.maximum:
                    raise bad
        return value

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(
            name=self.name,
            description=self.description + (f" [{self.unit}]" if self.unit else ""),
            additional_constraints=f"allowed: {self.allowed()}",
            read_only=self.read_only, dynamic_typing=True)
        if self.kind is float and (self.minimum is not None or self.maximum is not None):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.minimum if self.minimum is not None else -1e300),
                to_value=float(self.maximum if self.maximum is not None else 1e300), step=0.0)]
        if self.kind is int and (self.minimum is not None or self.maximum is not None):
            d.integer_range = [IntegerRange(
                from_value=int(self.minimum if self.minimum is not None else -(2 ** 62)),
                to_value=int(self.maximum if self.maximum is not None else 2 ** 62), step=1)]
        return d


@dataclass(frozen=True)
class StringListSpec(ParamSpec):
    """A parameter that is a list of strings (``-p topics:="[/a, /b]"``).

    :class:`~hydro_msgs_py.node_support.ParamSpec` types a list default as a list of
    numbers; this one keeps strings. An empty list given on the command line arrives as
    an unset value and is read as ``[]``.
    """

    def allowed(self) -> str:
        return "a list of strings, e.g. [/hydro/rod/position, /diagnostics]"

    def check(self, value: Any) -> Any:
        if value is None:
            return []
        if (isinstance(value, (str, bytes)) or not isinstance(value, Sequence)
                or not all(isinstance(v, str) for v in value)):
            raise ParameterError(f"parameter '{self.name}' = {value!r} is not allowed "
                                 f"(allowed: {self.allowed()})")
        return list(value)


def spec(name: str, default: Any, description: str, **kw: Any) -> ParamSpec:
    """Shorthand for :class:`ParamSpec`."""
    return ParamSpec(name, default, description, **kw)


# Parameters every node shares (those that differ by mode or clock).
COMMON = (
    spec("mode", "pump", "drive: two variable-speed pumps or a zero-lapped servo valve",
         choices=("pump", "valve")),
    spec("clock", "lockstep", "lockstep: the plant publishes /clock and steps when the "
         "command arrives; realtime: 1 kHz wall clock", choices=("lockstep", "realtime")),
    spec("params_file", "", "rig parameter file (YAML, `hydro params show`); empty: defaults"),
    spec("executor", "events", "rclpy executor: events (rclpy.experimental.EventsExecutor) "
         "or single (SingleThreadedExecutor)", choices=("events", "single")),
)


def resolve_parameters(specs: Sequence[ParamSpec], overrides: dict[str, Any], *,
                       node_name: str) -> dict[str, Any]:
    """The values of ``specs`` given ``overrides`` (``{name: value}`` from ``-p`` or a
    params file): each checked by its spec, the default where none is given.

    Raises
    ------
    ParameterError
        For a value out of range or of the wrong type, or a name the node does not
        have, naming the parameter and what it takes.
    """
    by_name = {s.name: s for s in specs}
    unknown = sorted(n for n in overrides if n not in by_name and n not in IGNORED
                     and not n.startswith("qos_overrides."))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(repr(u) for u in unknown)} for "
                             f"node {node_name} (allowed: {', '.join(sorted(by_name))})")
    return {s.name: s.check(overrides[s.name]) if s.name in overrides else s.default
            for s in specs}


def declare(node: Node, specs: Sequence[ParamSpec], *,
            on_change: Callable[[dict[str, Any]], str | None] | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their validated values.

    Raises
    ------
    ParameterError
        For a value out of range or of the wrong type, or a parameter the node does
        not have (from a params file or ``-p``), naming the parameter and what it takes.
    on_change
        Called with ``{name: new value}`` (already type/range checked) when writable
        parameters are set at run time; it returns ``None`` to accept or a reason to
        reject.
    """
    by_name = {s.name: s for s in specs}
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    values = resolve_parameters(specs, {n: p.value for n, p in overrides.items()},
                                node_name=node.get_name())
    for s in specs:
        node.declare_parameter(s.name, values[s.name], s.descriptor())
    if values.get(PARAMS_FILE):
        check_params_file(values[PARAMS_FILE])

    def _validate(params: list[Any]) -> SetParametersResult:
        changed = {}
        for p in params:
            s = by_name.get(p.name)
            if s is None:
                continue
            try:
                changed[p.name] = s.check(p.value)
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
        if changed and on_change is not None:
            reason = on_change(changed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(_validate)
    return values


def check_params_file(path: str) -> None:
    """A non-empty ``params_file`` must be a readable YAML mapping.

    Every node checks it, also those that do not read the rig parameters (reference,
    recorder, player), so that a wrong path given to the whole graph stops every node
    with the same message; the nodes that load the file then check its keys.

    Raises
    ------
    ParameterError
        Naming the parameter, the file, why, and what is allowed.
    """
    allowed = ("allowed: a rig parameter file, a YAML mapping as `hydro params show` "
               "writes it; empty: the defaults")
    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
    except OSError as err:
        raise ParameterError(f"parameter '{PARAMS_FILE}' = {path!r} cannot be read: "
                             f"{err.strerror} ({allowed})") from None
    except yaml.YAMLError as err:
        raise ParameterError(f"parameter '{PARAMS_FILE}' = {path!r} is not valid YAML: "
                             f"{str(err).splitlines()[0]} ({allowed})") from None
    except UnicodeDecodeError:
        raise ParameterError(f"parameter '{PARAMS_FILE}' = {path!r} is not a text file "
                             f"({allowed})") from None
    if data is not None and not isinstance(data, dict):
        raise ParameterError(f"parameter '{PARAMS_FILE}' = {path!r} holds a "
                             f"{type(data).__name__}, not a mapping ({allowed})")


_RCL_PARAMS_FILE = re.compile(r"Couldn't parse params file: '--params-file (?P<path>.*?)'\. "
                              r"Error: (?P<why>.*?)(?:, at |\n|$)", re.S)


def ros_params_file_problem(message: str) -> str | None:
    """The reason, in words, why rcl refused a ``--params-file`` (from rcl's error
    message), or ``None`` when the error is about something else."""
    m = _RCL_PARAMS_FILE.search(message)
    if m is None:
        return None
    path, why = m.group("path"), " ".join(m.group("why").split())
    if not os.path.isfile(path):
        what = "cannot be read (no such file)" if not os.path.exists(path) else \
            "cannot be read (not a file)"
    elif why.startswith("Error opening YAML file"):
        what = "cannot be read"
    else:
        what = f"is not a ROS 2 parameter file: {why}"
    return f"--params-file {path!r} {what} (allowed: {ROS_PARAMS_FILE_FORM})"


_DEFERRED: list[Callable[[], Any]] = []  # housekeeping due while a driver runs the loop
_DEFER = threading.Event()  # set while a driver (drive_executor) runs the loop


def create_housekeeping_timer(node: Node, period_s: float, callback: Callable[[], Any]
                              ) -> None:
    """Periodic work off the control path (a node's diagnostics) every ``period_s``.

    The phase follows from the node's name, so the nodes of a composed graph do not all
    do it in the same millisecond (four diagnostics at once held the 1 kHz loop up for
    a sample or two, twice a second). While a driver runs the loop
    (:func:`drive_executor`), a due callback is only queued, and the driver runs it in
    its slack (:func:`run_housekeeping`): a diagnostics message costs 0.2-0.8 ms, most of
    a sample period.
    """
    phase = (zlib.crc32(node.get_name().encode()) % 1000 + 1) / 1000 * period_s

    def due() -> None:
        if not _DEFER.is_set():
            callback()
        elif callback not in _DEFERRED:
            _DEFERRED.append(callback)

    first: list[Any] = []

    def start() -> None:
        first[0].cancel()
        due()
        node.create_timer(period_s, due)

    first.append(node.create_timer(phase, start))


def run_housekeeping() -> bool:
    """For a driver with time to spare: run the oldest queued housekeeping callback;
    False when none was queued."""
    if not _DEFERRED:
        return False
    _DEFERRED.pop(0)()
    return True


def make_executor(kind: str) -> Any:
    """``events`` -> :class:`rclpy.experimental.EventsExecutor`, ``single`` -> stock."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


_STOP = threading.Event()
# How long a stopping node waits for its last messages to be acknowledged [s]. Fast DDS'
# default writer heartbeat period is 3 s, and a sample lost on the way (shared memory
# under load) is repaired only after a heartbeat: the wait outlasts two periods, or a
# recorder loses the run's last samples (seen at 2 s on a loaded machine). It costs
# nothing when every reader is up to date.
FLUSH_TIMEOUT_S = 7.0
# SIGUSR1 prints every thread's Python stack to stderr (the node's log), also while the
# main thread is blocked in C code, where a Python signal handler cannot run: a launch
# sends it to a node that did not stop after SIGINT, before SIGKILL.
STACK_DUMP_SIGNAL = signal.SIGUSR1


_DRIVERS: list[Callable[[Callable[[float], None], Callable[[], bool]], None]] = []


def drive_executor(driver: Callable[[Callable[[float], None], Callable[[], bool]], None]) -> None:
    """Ask :func:`run_nodes` to hand its main loop to ``driver(spin_once, stopped)``
    (call from a callback): ``driver`` runs in the spinning thread and must call
    ``spin_once(timeout_s)`` whenever it waits, and return once ``stopped()`` is true
    or its work is done (then the ordinary spinning resumes). A node's own loop thus
    runs in the executor's thread, with no second Python thread to wake or to share
    the interpreter lock with (the plant's realtime loop in a composed graph)."""
    _DRIVERS.append(driver)


def request_stop() -> None:
    """Ask :func:`run_node` to end the node (a run that finished, a fatal error): it
    stops spinning, lets every publisher deliver what it published, then shuts down."""
    _STOP.set()


def _on_signal(signum: int, _frame: Any) -> None:
    if _STOP.is_set():  # a second Ctrl-C: do not wait any longer
        raise KeyboardInterrupt
    _STOP.set()


def write_stats_file(path: str, stats: dict[str, Any]) -> None:
    """A node's statistics as JSON (its ``stats_file`` parameter; "" = none), replaced
    whole (written beside it, then renamed), so a reader never sees half a file."""
    if path:
        part = f"{path}.part"
        with open(part, "w", encoding="utf-8") as f:
            json.dump(stats, f, indent=1)
        os.replace(part, path)


def _flush(node: Any, timeout_s: float) -> None:
    """Wait (bounded) until every reliable publisher's samples are acknowledged, so a
    recorder still receives the last samples of a node that exits; not for a topic one of
    whose readers is in a process of this host that is gone (killed: it never
    acknowledges, and stays matched until its lease runs out)."""
    deadline = time.monotonic() + timeout_s
    live: set[int] | None = None  # this host's processes, read once, when first needed
    for pub in list(getattr(node, "publishers", [])):
        left = deadline - time.monotonic()
        if left <= 0:
            return
        try:
            own = [i.endpoint_gid for i in node.get_publishers_info_by_topic(pub.topic_name)
                   if i.node_name == node.get_name()
                   and i.node_namespace == node.get_namespace()]
            readers = [i.endpoint_gid
                       for i in node.get_subscriptions_info_by_topic(pub.topic_name)]
            if own and readers and live is None:
                live = live_process_ids()
            gone = gone_local_processes(readers, own[0], live) if own else []
            if gone:
                node.get_logger().info(f"exit: {pub.topic_name}: not waiting for "
                                       f"acknowledgements, the process of a reader is gone "
                                       f"(pid {', '.join(map(str, gone))} modulo 65536)")
                continue
            acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # noqa: BLE001 - the context may already be gone
            return
        if not acked:  # a subscriber (a recorder) may miss this topic's last samples
            node.get_logger().warning(f"exit: {pub.topic_name}: not every sample was "
                                      f"acknowledged within {timeout_s:g} s")


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None, *,
             name: str) -> int:
    """The ``main`` of a node: build it, spin it, shut down cleanly; the exit status.

    ``factory`` builds the node (after :func:`rclpy.init`); it raises
    :class:`HydroError` for bad parameters (exit status 2, message on stderr). The node
    may define ``executor_kind`` (default ``events``), ``close()`` (called on every
    way out) and ``exit_code`` (returned after a normal end, default 0); it ends itself
    with :func:`request_stop`. SIGINT and SIGTERM stop the node the same way: the
    executor stops, ``close()`` runs, every publisher gets up to ``FLUSH_TIMEOUT_S`` to
    have its last samples acknowledged (a recorder must not lose a node's last
    samples), then the node is destroyed. A second signal does not wait.
    """
    return run_nodes([factory], args, name=name)


DRAIN_S = 0.1  # a composed graph: how long it handles what was queued when it stopped


def _drain(spin_once: Callable[[float], None]) -> None:
    """Composed graph: handle the samples already on their way (the plant ends the run
    right after it sent the last sample; in separate processes the other nodes still
    filter and answer it before they are stopped)."""
    end = time.monotonic() + DRAIN_S
    while time.monotonic() < end:
        spin_once(0.01)


def _sim_clock_by_direct_calls(bus: intra_process.LocalBus, node: Any) -> None:
    """Fast path: a node on sim time whose process publishes ``/clock`` takes it by a
    direct call too, not through its time source's DDS subscription (at thousands of
    lockstep samples per second, ``/clock`` to every node's time source was most of the
    executor's events, and the executor, spun between samples, fell behind them:
    diagnostics stopped). Uses rclpy's ``TimeSource`` (``clock_callback`` and the
    subscription it keeps); a node without them keeps its subscription."""
    source = getattr(node, "_time_source", None)
    sub = getattr(source, "_clock_sub", None)
    if sub is None or CLOCK not in bus.publishers:
        return
    node.destroy_subscription(sub)
    source._clock_sub = None
    bus.subscribe(CLOCK, source.clock_callback, lambda: None)


def run_nodes(factories: Sequence[Callable[[], Any]], args: Sequence[str] | None = None, *,
              name: str, fast_path: bool = False) -> int:
    """:func:`run_node` for several nodes in one process on one executor (a composed
    graph): built in order, spun together, stopped together when any of them calls
    :func:`request_stop` (or on a signal), closed and flushed in reverse order. The
    executor is the first node's. Exit status: the first non-zero ``exit_code`` of the
    nodes, 2 when a node refuses its parameters.

    ``fast_path``: the nodes hand each other their messages by direct calls
    (:mod:`hydro_msgs_py.intra_process`: wired once every node is built); what they
    publish goes to DDS whenever the loop waits (``spin_once``, before the executor
    runs), off the sample's critical path."""
    try:
        rclpy.init(args=list(args) if args is not None else None,
                   signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as err:  # rclpy's RCLError: rcl refused the ROS arguments
        problem = ros_params_file_problem(str(err))
        if problem is None:
            raise
        print(f"{name}: error: {problem}", file=sys.stderr, flush=True)
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _on_signal)
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    nodes: list[Any] = []
    interrupted = False
    bus = intra_process.activate() if fast_path else None
    try:
        for factory in factories:
            nodes.append(factory())
        if bus is not None:
            for node in nodes:
                _sim_clock_by_direct_calls(bus, node)
            bus.wire()
        executor = make_executor(getattr(nodes[0], "executor_kind", "events"))
        for node in nodes:
            executor.add_node(node)
        # EventsExecutor.spin() does not return on shutdown (seen with rclpy 7.1.6);
        # spin_once with a timeout lets the loop see a stop request.
        # Everything built so far lives until the end: out of the collector's sight, a
        # full collection no longer walks the modules' objects (15-70 ms each, measured
        # in a composed graph, a pause of the 1 kHz loop).
        gc.collect()
        gc.freeze()
        # the stop request is the loop's only per-event check (rclpy.ok() takes locks;
        # a context shut down under the loop shows as an exception of spin_once)
        stopped = _STOP.is_set

        def spin_once(timeout_s: float) -> None:
            if bus is not None:
                bus.flush()  # the fast path's publications, once the sample is through
            executor.spin_once(timeout_sec=timeout_s)

        while not stopped():
            try:
                if _DRIVERS:
                    _DEFER.set()
                    try:
                        _DRIVERS.pop(0)(spin_once, stopped)
                    finally:
                        _DEFER.clear()
                        while run_housekeeping():
                            pass
                else:
                    spin_once(0.1)
            except RuntimeError:
                if rclpy.ok():
                    raise
                break  # the context went down under a callback
        if len(nodes) > 1 and rclpy.ok():
            _drain(spin_once)
    except HydroError as err:
        print(f"{name}: error: {err}", file=sys.stderr, flush=True)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    finally:
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
        if bus is not None:
            if not interrupted and rclpy.ok():
                bus.flush()
            intra_process.deactivate()
        for node in reversed(nodes):
            if not interrupted and rclpy.ok():
                _flush(node, FLUSH_TIMEOUT_S)
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        rclpy.try_shutdown()
    codes = [int(getattr(node, "exit_code", 0) or 0) for node in nodes]
    return next((c for c in codes if c), 0)
