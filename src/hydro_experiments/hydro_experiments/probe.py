"""A watching (and meddling) ROS node for fault campaigns and graph tests.

:class:`Probe` runs one node in its own rclpy context, with its executor in a thread of
the calling process, and keeps what a fault scenario needs to judge a run:

* every ``/diagnostics`` status, by status name (``hydro/daq``, ``hydro/controller``,
  ...), with the wall time it was received; :attr:`Probe.statuses` is the DAQ bridge's
  list (``hydro<node>``);
* optionally every ``/hydro/daq/outputs`` message (what the bridge wrote), the true rod
  position of ``/hydro/sim/state``, the estimates (``/hydro/estimate`` and the filtered
  pressures), every command on the mode's command topic (whoever sent it), and the
  newest sample stamp of ``/hydro/rod/position``;
* optionally a stand-in controller (``responder``) answering each new sample with
  commands;
* publishers for injecting messages on any topic (:meth:`Probe.publisher`) and the
  DAQ bridge's ``set_parameters`` service (:meth:`Probe.set_parameter`).

Always used as a context manager, so the node and its thread are gone afterwards.
rclpy is imported here: this is a node module (conventions: only node and launch
modules import it).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError

__all__ = ["Probe", "ProbeTimeout", "Responder", "pump_command", "spool_command"]

#: ``responder(k_stamp_ns) -> [(stamp_ns, message), ...]`` commands to send for a sample.
Responder = Callable[[int], list[tuple[int, JointState]]]

_PROBE_COUNT = [0]


class ProbeTimeout(HydroError):
    """What a probe waited for did not happen in time."""


def pump_command(ns: int, n1_rev_s: float, n2_rev_s: float) -> JointState:
    """A new pump speed command message [rev/s] stamped ``ns`` (a fresh object)."""
    return deserialize_message(hi.Messages().pump_speeds(ns, n1_rev_s, n2_rev_s), JointState)


def spool_command(ns: int, volts: float) -> JointState:
    """A new spool command message [V] stamped ``ns`` (a fresh object)."""
    return deserialize_message(hi.Messages().spool(ns, volts), JointState)


class Probe:
    """The watching node (see the module docstring).

    Parameters
    ----------
    mode
        ``pump`` or ``valve`` (the command topic).
    node
        Fully qualified name of the DAQ bridge (its status and ``set_parameters``).
    responder
        Stand-in controller: called for every new rod-position sample.
    clock
        The graph's clock (QoS of the sample subscription).
    outputs, truth, estimates, commands, samples
        Keep ``/hydro/daq/outputs`` messages, the true rod position, the estimates, the
        commands of every publisher of the command topic, the newest sample stamp.
    clock_samples
        Lockstep: take the newest sample stamp from ``/clock`` (every 10 ms of sample
        time) instead of subscribing to the rod position (a subscriber the source would
        count among those it waits for).
    domain_id
        ``ROS_DOMAIN_ID`` of the node (default: the environment's).

    Attributes
    ----------
    statuses : list of dict
        The DAQ bridge's statuses: ``level``, ``message``, ``received_ns`` and every
        key/value of the status.
    outputs : list of (stamp_ns, names, volts, received_ns)
    truth : list of (stamp_ns, x_m, received_ns)
    estimates : list of (stamp_ns, values)
        ``values``: position, velocity, effort of the estimate, or the filtered pressure.
    commands : list of (stamp_ns, values, received_ns, sequence)
        ``values``: the command's position, velocity and effort (pump speeds [rad/s] or
        the spool command [V]);
        ``sequence``: its publisher's sequence number (DDS: one count per publisher,
        from 1, which tells two publishers' commands apart).
    newest_sample_ns : int or None
    lock : threading.Lock
        Guards the lists (copy them under it).
    """

    def __init__(self, mode: str = "pump", *, node: str = "/daq",
                 responder: Responder | None = None, clock: str = "lockstep",
                 outputs: bool = True, truth: bool = False, estimates: bool = False,
                 commands: bool = False, samples: bool = False, clock_samples: bool = False,
                 domain_id: int | None = None) -> None:
        self.mode = mode
        self.node_name = node if node.startswith("/") else "/" + node
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        _PROBE_COUNT[0] += 1
        self.node = rclpy.create_node(f"hydro_probe_{id(self):x}_{_PROBE_COUNT[0]}",
                                      context=self.context)
        self.executor = EventsExecutor(context=self.context)  # the cheapest per message
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.by_name: dict[str, list[dict[str, Any]]] = {}
        self.statuses = self.by_name.setdefault(f"hydro{self.node_name}", [])
        self.outputs: list[tuple[int, tuple[str, ...], tuple[float, ...], int]] = []
        self.truth: list[tuple[int, float, int]] = []
        self.estimates: list[tuple[int, tuple[float, ...]]] = []
        self.commands: list[tuple[int, tuple[float, ...], int, int]] = []
        self.samples: list[int] = []
        self.newest_sample_ns: int | None = None
        self._publishers: dict[str, Any] = {}
        n = self.node
        n.create_subscription(DiagnosticArray, hi.DIAGNOSTICS, self._on_diag, hi.DIAGNOSTICS_QOS)
        if outputs:
            n.create_subscription(JointState, hi.DAQ_OUTPUTS, self._on_outputs, hi.SUBSCRIBE_QOS)
        if truth:  # the writer's history too: a probe that joins a lockstep run after
            # its start (it does not wait for the probe) still sees it from the first sample
            n.create_subscription(JointState, hi.SIM_STATE, self._on_truth, hi.DATA_QOS)
        if estimates:
            n.create_subscription(JointState, hi.ESTIMATE, self._on_estimate, hi.SUBSCRIBE_QOS)
            for topic in (hi.ESTIMATE_PRESSURE_A, hi.ESTIMATE_PRESSURE_B):
                n.create_subscription(FluidPressure, topic, self._on_pressure, hi.SUBSCRIBE_QOS)
        self._command_executor = None
        if commands:  # the events executor passes no message info: a node of their own
            self._command_node = rclpy.create_node(
                f"hydro_probe_commands_{id(self):x}_{_PROBE_COUNT[0]}", context=self.context)
            self._command_node.create_subscription(JointState, hi.command_topic(mode),
                                                   self._on_command, hi.SUBSCRIBE_QOS)
            self._command_executor = SingleThreadedExecutor(context=self.context)
            self._command_executor.add_node(self._command_node)
        self.responder = responder
        self.pub_cmd = None
        if responder is not None:
            self.pub_cmd = self.publisher(hi.command_topic(mode), JointState)
        if responder is not None or samples:
            n.create_subscription(JointState, hi.ROD_POSITION, self._on_sample,
                                  hi.input_qos(clock))
        if clock_samples:
            from rosgraph_msgs.msg import Clock

            n.create_subscription(Clock, hi.CLOCK, self._on_clock, hi.CLOCK_QOS)
        self.params = n.create_client(SetParameters, f"{self.node_name}/set_parameters")
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._spin, args=(executor,),
                                          name="hydro-probe", daemon=True)
                         for executor in (self.executor, self._command_executor)
                         if executor is not None]
        for thread in self._threads:
            thread.start()

    def _spin(self, executor: Any) -> None:
        while not self._stop.is_set() and self.context.ok():
            try:
                executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context went down while closing
                if self._stop.is_set() or not self.context.ok():
                    return
                raise

    # ------------------------------------------------------------------ callbacks
    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.time_ns()
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            with self.lock:
                self.by_name.setdefault(st.name, []).append(
                    {"level": level, "message": st.message, "received_ns": now, **values})

    def _on_outputs(self, msg: JointState) -> None:
        with self.lock:
            self.outputs.append((hi.stamp_ns(msg.header.stamp), tuple(msg.name),
                                 tuple(msg.position), time.time_ns()))

    def _on_truth(self, msg: JointState) -> None:
        x = msg.position[0] if len(msg.position) else math.nan
        with self.lock:
            self.truth.append((hi.stamp_ns(msg.header.stamp), float(x), time.time_ns()))

    def _on_estimate(self, msg: JointState) -> None:
        values = (*msg.position, *msg.velocity, *msg.effort)
        with self.lock:
            self.estimates.append((hi.stamp_ns(msg.header.stamp), tuple(values)))

    def _on_pressure(self, msg: FluidPressure) -> None:
        with self.lock:
            self.estimates.append((hi.stamp_ns(msg.header.stamp), (msg.fluid_pressure,)))

    def _on_command(self, msg: JointState, info: Any) -> None:
        with self.lock:
            self.commands.append((hi.stamp_ns(msg.header.stamp),
                                  (*msg.position, *msg.velocity, *msg.effort),
                                  time.time_ns(), int(info["publication_sequence_number"])))

    def _on_clock(self, msg: Any) -> None:
        ns = hi.stamp_ns(msg.clock)
        with self.lock:
            if self.newest_sample_ns is None or ns > self.newest_sample_ns:
                self.newest_sample_ns = ns

    def _on_sample(self, msg: JointState) -> None:
        ns = hi.stamp_ns(msg.header.stamp)
        with self.lock:
            if self.newest_sample_ns is not None and ns <= self.newest_sample_ns:
                return  # a resend: the commands of that sample went out already
            self.newest_sample_ns = ns
            if self.responder is not None:
                self.samples.append(ns)
        if self.responder is not None and self.pub_cmd is not None:
            for _, command in self.responder(ns):
                self.pub_cmd.publish(command)

    # ------------------------------------------------------------------ injection
    def publisher(self, topic: str, msg_type: Any, qos: QoSProfile | None = None) -> Any:
        """A publisher of this node on ``topic`` (one per topic, made on first use)."""
        pub = self._publishers.get(topic)
        if pub is None:
            pub = self._publishers[topic] = self.node.create_publisher(
                msg_type, topic, qos if qos is not None else hi.DATA_QOS)
        return pub

    def drop_publisher(self, topic: str) -> None:
        """Destroy this node's publisher of ``topic`` (made by :meth:`publisher`), if any."""
        pub = self._publishers.pop(topic, None)
        if pub is not None:
            self.node.destroy_publisher(pub)

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        """Wait until the publisher of ``topic`` has ``count`` subscribers.

        Raises
        ------
        ProbeTimeout
        """
        pub = self._publishers[topic]
        end = time.monotonic() + timeout
        while pub.get_subscription_count() < count:
            if time.monotonic() > end:
                raise ProbeTimeout(f"{topic}: {pub.get_subscription_count()} subscribers "
                                   f"after {timeout:g} s (expected: {count})")
            time.sleep(0.01)

    # ------------------------------------------------------------------ queries
    def latest(self, name: str | None = None) -> dict[str, Any] | None:
        """The newest status of ``name`` (default: the DAQ bridge), or ``None``."""
        with self.lock:
            items = self.statuses if name is None else self.by_name.get(name, [])
            return dict(items[-1]) if items else None

    def wait_for(self, predicate: Callable[[dict[str, Any]], bool], timeout: float,
                 what: str, *, since_ns: int = 0, name: str | None = None) -> dict[str, Any]:
        """The first status of ``name`` (default: the DAQ bridge) received at or after
        ``since_ns`` (``time.time_ns()``) that satisfies ``predicate``.

        Raises
        ------
        ProbeTimeout
            After ``timeout`` [s], with the newest status in the message.
        """
        end = time.monotonic() + timeout
        checked = 0
        key = f"hydro{self.node_name}" if name is None else name
        while True:
            with self.lock:
                items = self.by_name.get(key, [])
                fresh = items[checked:]
                checked = len(items)
            for st in fresh:
                if st["received_ns"] >= since_ns and predicate(st):
                    return dict(st)
            if time.monotonic() >= end:
                latest = self.latest(name)
                brief = {k: latest[k] for k in ("supervisor", "trip_reason", "trip_message",
                                                "sample_time_s", "lifecycle", "message")
                         if latest and k in latest}
                raise ProbeTimeout(f"timed out after {timeout:g} s waiting for {what}; latest "
                                   f"{key} status: {brief or latest}")
            time.sleep(0.02)

    def set_parameter(self, name: str, value: str, timeout: float = 10.0) -> bool:
        """Set a string parameter of the DAQ bridge; ``True`` when accepted.

        Raises
        ------
        ProbeTimeout
            No answer within ``timeout`` [s].
        """
        if not self.params.wait_for_service(timeout_sec=timeout):
            raise ProbeTimeout(f"{self.node_name}/set_parameters not available")
        request = SetParameters.Request(parameters=[Parameter(
            name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                            string_value=value))])
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            future = self.params.call_async(request)
            deadline = time.monotonic() + 2.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if future.done() and future.result() is not None:
                return bool(future.result().results[0].successful)
            self.params.remove_pending_request(future)
        raise ProbeTimeout(f"no answer from {self.node_name}/set_parameters")

    def close(self) -> None:
        """Stop the executor thread, destroy the node, shut the context down."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            if self._command_executor is not None:
                self._command_executor.shutdown(timeout_sec=1.0)
                self._command_node.destroy_node()
        finally:
            self.context.try_shutdown()

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
