"""A test-side ROS node for the DAQ bridge tests: diagnostics, outputs, commands, parameters.

:class:`Probe` runs a node in its own rclpy context with an executor thread; it keeps
every ``hydro/daq`` diagnostics status and every ``/hydro/daq/outputs`` message,
optionally answers each sample with a command (a stand-in controller), and sets
parameters of the daq node (``/daq/set_parameters``). Always used as a context manager,
so the node and its thread are gone when the test ends.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from hydro_msgs_py import interface as hi

#: ``responder(k_stamp_ns) -> [(stamp_ns, message), ...]`` commands to send for a sample.
Responder = Callable[[int], list[tuple[int, JointState]]]


class Probe:
    """The test's node (see the module docstring)."""

    def __init__(self, mode: str = "pump", *, node: str = "/daq",
                 responder: Responder | None = None, clock: str = "lockstep",
                 outputs: bool = True) -> None:
        self.mode = mode
        self.node_name = node
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"test_probe_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self.statuses: list[dict[str, Any]] = []
        self.outputs: list[tuple[int, tuple[str, ...], tuple[float, ...], int]] = []
        self.samples: list[int] = []
        self.node.create_subscription(DiagnosticArray, hi.DIAGNOSTICS, self._on_diag,
                                      hi.DIAGNOSTICS_QOS)
        if outputs:
            self.node.create_subscription(JointState, hi.DAQ_OUTPUTS, self._on_outputs,
                                          hi.DATA_QOS)
        self.responder = responder
        self.pub_cmd = None
        if responder is not None:
            self.pub_cmd = self.node.create_publisher(JointState, hi.command_topic(mode),
                                                      hi.DATA_QOS)
            self.node.create_subscription(JointState, hi.ROD_POSITION, self._on_sample,
                                          hi.input_qos(clock))
        self.params = self.node.create_client(SetParameters, f"{node}/set_parameters")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    # ------------------------------------------------------------------ callbacks
    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == f"hydro{self.node_name}":
                values = {kv.key: kv.value for kv in st.values}
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                with self.lock:
                    self.statuses.append({"level": level, "message": st.message,
                                          "received_ns": time.time_ns(), **values})

    def _on_outputs(self, msg: JointState) -> None:
        with self.lock:
            self.outputs.append((hi.stamp_ns(msg.header.stamp), tuple(msg.name),
                                 tuple(msg.position), time.time_ns()))

    def _on_sample(self, msg: JointState) -> None:
        ns = hi.stamp_ns(msg.header.stamp)
        with self.lock:
            if self.samples and ns <= self.samples[-1]:
                return  # a resend: the commands of that sample went out already
            self.samples.append(ns)
        assert self.responder is not None and self.pub_cmd is not None
        for _, command in self.responder(ns):
            self.pub_cmd.publish(command)

    # ------------------------------------------------------------------ queries
    def latest(self) -> dict[str, Any] | None:
        with self.lock:
            return dict(self.statuses[-1]) if self.statuses else None

    def wait_for(self, predicate: Callable[[dict[str, Any]], bool], timeout: float,
                 what: str, *, since_ns: int = 0) -> dict[str, Any]:
        """The first daq status received at or after ``since_ns`` (``time.time_ns()``)
        that satisfies ``predicate``; AssertionError after ``timeout`` [s]."""
        end = time.monotonic() + timeout
        checked = 0
        while True:
            with self.lock:
                fresh = self.statuses[checked:]
                checked = len(self.statuses)
            for st in fresh:
                if st["received_ns"] >= since_ns and predicate(st):
                    return dict(st)
            if time.monotonic() >= end:
                raise AssertionError(f"timed out after {timeout:g} s waiting for {what}; "
                                     f"latest daq status: {self.latest()}")
            time.sleep(0.02)

    def set_parameter(self, name: str, value: str, timeout: float = 10.0) -> bool:
        """Set a string parameter of the daq node; True when accepted."""
        if not self.params.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"{self.node_name}/set_parameters not available")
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
        raise AssertionError(f"no answer from {self.node_name}/set_parameters")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def pump_command(ns: int, n1_rev_s: float, n2_rev_s: float) -> JointState:
    """A pump speed command message [rev/s] stamped ``ns``."""
    m = hi.Messages()
    msg = m.pump_speeds(ns, n1_rev_s, n2_rev_s)
    out = JointState()
    out.header.stamp, out.header.frame_id = hi.to_stamp(ns), msg.header.frame_id
    out.name, out.velocity = list(msg.name), list(msg.velocity)
    return out
