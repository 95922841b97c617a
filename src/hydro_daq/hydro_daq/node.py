"""daq_node: the DAQ bridge — the rig's card (or its simulation) as the graph's sample source.

The sibling of ``plant_node`` (:mod:`hydro_plant.node`): the same measurement topics
(:class:`~hydro_msgs_py.sample_source.MeasurementPublisher`), the same lockstep /
realtime protocol (:class:`~hydro_msgs_py.sample_source.SampleLoop`) and the same
parameters where they mean the same thing. Each sample the node reads the backend
(volts), converts to engineering units, publishes the measurements (the sim backend
also the truth on ``/hydro/sim/state``), passes the newest command through the safety
supervisor and writes the volts (:class:`hydro_daq.bridge.Bridge`); what it wrote is
published on ``/hydro/daq/outputs`` (volts per output, ``enable`` 1/0). This module is
the adapter from parameters, topics, timers and threads to the plain-Python rules:
:mod:`~hydro_daq.bridge_config` (limits), :mod:`~hydro_daq.lockstep` (which command
for which sample), :mod:`~hydro_daq.watchdog` (the lockstep wall-clock watchdog),
:mod:`~hydro_daq.arming` (activation and ``autostart``), :mod:`~hydro_daq.health`
(counters and diagnostics), :mod:`~hydro_daq.cycle` (the per-sample loop). The lifecycle
(configure, arm, disarm, trips and re-arming; ``hydro daq arm|disarm|status``) is
described in :mod:`hydro_daq.node_lifecycle`, the parameters are :mod:`hydro_daq.node_params`.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState

from hydro_daq.arming import activation, autostart_ready
from hydro_daq.bridge import Bridge, parse_sim_faults
from hydro_daq.bridge_config import ALL_INPUTS, check_node_parameters, limits_summary, make_bridge
from hydro_daq.cycle import BridgeCycle, Hooks, LateSamples, command_values, measurement_vector
from hydro_daq.direct import DirectLoop
from hydro_daq.errors import DaqError, SafetyError
from hydro_daq.health import RunRecord, node_diagnostics, node_stats
from hydro_daq.node_lifecycle import SUCCESS, TransitionReports
from hydro_daq.node_params import SPECS
from hydro_daq.safety import State
from hydro_daq.sources import Source, node_name
from hydro_daq.watchdog import IDLE_WAIT_NS, LockstepWatchdog, run_watchdog
from hydro_msgs_py import interface as hi
from hydro_msgs_py import intra_process
from hydro_msgs_py import node_support as support
from hydro_msgs_py.sample_source import (
    RECENT_LATENCIES,
    MeasurementPublisher,
    SampleLoop,
    set_timer_slack_ns,
)

__all__ = ["SPECS", "DaqNode", "main"]

PERIOD_NS = hi.SAMPLE_PERIOD_NS
LEVELS = {"ok": hi.OK, "warn": hi.WARN, "error": hi.ERROR}


class DaqNode(TransitionReports, DirectLoop, LifecycleNode):
    """The DAQ bridge (see the module docstring)."""

    housekeeping = staticmethod(support.run_housekeeping)  # the fast path's slack (DirectLoop)

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("daq", cli_args=cli_args)
        p = support.declare(self, SPECS, on_change=self.on_change)
        check_node_parameters(p)
        self.p = p
        self.mode: str = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        self.hardware = p["backend"] == "nidaqmx"
        self.fast_path = intra_process.current() is not None  # composed, direct calls
        self.watchdog = LockstepWatchdog.from_seconds(p["watchdog_timeout"],
                                                      p["lockstep_trip_timeout"])
        self.timeout_ns = self.watchdog.timeout_ns
        self.duration_ns = int(round(p["duration"] * 1e9))
        self.stats_file: str = p["stats_file"]
        self.exit_code = 0
        self._lock = threading.RLock()  # the cycle (backend, supervisor), message builders
        self.cycle: BridgeCycle | None = None
        self.loop: SampleLoop | None = None
        self.out: MeasurementPublisher | None = None
        self.msgs = hi.Messages()
        self.pub_outputs: Any = None
        self.sub_cmd: Any = None
        self._thread: threading.Thread | None = None
        self._wd_thread: threading.Thread | None = None
        self._wd_stop = threading.Event()
        self._output_names: tuple[str, ...] = ()
        self.record = RunRecord()  # of the current (or last) configuration
        self.last_error = ""
        self.last_transition = ""
        self.transition_count = 0
        self._publish_soon = False
        self._finished = False
        self._autostart = bool(p["autostart"])
        self._input_counts: dict[str, int] = {}  # the command input's (malformed messages)
        self._sources_k = 0  # fast path, realtime: the sample the graph was last counted at
        self.late = LateSamples()  # fast path, realtime: the samples the chain skips
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        if self.fast_path:  # before the bus is wired: one set of topics for every configuration
            self._create_topics()
        self._guard_change_state()
        self.started = time.monotonic()
        support.create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        self.create_timer(0.01, self.tick)
        self.get_logger().info(f"{self.mode} DAQ bridge, {p['backend']} backend, {p['clock']} "
                               f"clock, watchdog {p['watchdog_timeout'] * 1e3:g} ms; "
                               f"unconfigured")
        if self._autostart:
            self._trigger("configure", self.trigger_configure)
            if self.cycle is None:
                raise DaqError(f"autostart: configure failed: {self.last_error}", code="config")

    @property
    def bridge(self) -> Bridge | None:
        """The bridge of the current configuration (``None``: unconfigured)."""
        return self.cycle.bridge if self.cycle is not None else None

    # ------------------------------------------------------------------ lifecycle
    def _on_configure(self) -> TransitionCallbackReturn:
        with self._lock:
            self._configure()
        self._done("configure", "configured, disarmed: outputs safe, enables off")
        return SUCCESS

    def _configure(self) -> None:
        p = self.p
        bridge, rig, faults = make_bridge(p)
        cmap = bridge.config.channel_map
        self.msgs = hi.Messages(area_a_mm2=rig.cylinder.area_a_mm2,
                                area_b_mm2=rig.cylinder.area_b_mm2,
                                pressure_variance_mpa2=rig.sensors.pressure_a_noise_variance_MPa2)
        self._output_names = (*cmap.output_names, "enable")
        if self.out is None:
            self._create_topics()
        self.out.msgs, self.late = self.msgs, LateSamples()
        self.loop = SampleLoop(lockstep=self.lockstep, send=self._send,
                               apply=self._apply if self.lockstep else _ignore,
                               finish=self.finish, duration_ns=0,
                               resend_ns=int(p["resend_timeout"] * 1e9),
                               defer_next=self.fast_path)
        cycle = BridgeCycle(bridge, lockstep=self.lockstep, watchdog=self.watchdog,
                            sim_faults=faults,
                            sim_fault_ns=int(round(p["sim_fault_time"] * 1e9)),
                            hooks=self._hooks(), command_topic=hi.command_topic(self.mode))
        self.record = cycle.record
        self._input_counts.clear()  # the command input counts into this run's record
        self._input_counts.update(cycle.record.counts)
        cycle.record.counts = self._input_counts
        # last: the card's AI task samples from open() on, and the loop must keep up
        bridge.open()  # outputs safe, enables off (raises DaqError without the driver)
        self.cycle = cycle
        cycle.start()
        if self.lockstep or self.fast_path:  # the loop can stall on its own
            self._wd_stop.clear()
            self._wd_thread = threading.Thread(target=self._watchdog_loop,
                                               name="daq-watchdog", daemon=True)
            self._wd_thread.start()
        if self.hardware:  # the AI task samples from now on: read every sample
            self._start_realtime(paced=True)
        self.get_logger().info(f"configured: {limits_summary(bridge.config)}")

    def _create_topics(self) -> None:
        """The topics (at configure; on the fast path at construction, before the bus is
        wired, and kept through cleanup). The outputs go to DDS directly, not through the
        bus' outbox: the watchdog's safe outputs go out while the loop is stalled."""
        p = self.p
        self.out = MeasurementPublisher(self, self.mode, self.msgs, clock=self.lockstep,
                                        truth=p["publish_truth"] and not self.hardware)
        self.pub_outputs = self.create_publisher(JointState, hi.DAQ_OUTPUTS, hi.DATA_QOS)
        self.sub_cmd = hi.subscribe_serialized(self, JointState, hi.command_topic(self.mode),
                                               self._on_command, hi.input_qos(p["clock"]),
                                               self._input_counts)

    def _hooks(self) -> Hooks:
        """The node's side of the cycle: topics, log, diagnostics soon, errors, stop."""
        return Hooks(publish_measurements=self._publish_measurements,
                     publish_outputs=self._publish_outputs, log=self._log,
                     new_trip=self._diagnostics_soon,
                     error=lambda text: setattr(self, "last_error", text),
                     stop=lambda: self.loop is not None and self.loop.stop_event.set(),
                     command_publishers=self._command_publishers,
                     matched_publishers=lambda: self.sub_cmd.get_publisher_count())

    def _command_publishers(self) -> list[Source]:
        """The command topic's publishers in the ROS graph (endpoint GID, node)."""
        return [Source(bytes(i.endpoint_gid).hex(), node_name(i.node_namespace, i.node_name))
                for i in self.get_publishers_info_by_topic(hi.command_topic(self.mode))]

    def _on_activate(self) -> TransitionCallbackReturn:
        with self._lock:
            cycle, loop = self.cycle, self.loop
            if cycle is None or loop is None:
                return self._refused("activate", "not configured")
            was, now = cycle.bridge.supervisor.trip_reason, self._now_ns()
            source, refusal = activation(
                self._command_publishers(), self.sub_cmd.get_publisher_count(),
                topic=self.command_topic(), env=os.environ if self.hardware else None,
                allow_network=self.p["allow_network"], now_ns=now,
                newest_ns=cycle.newest_stamp_ns, timeout_ns=None if self.lockstep else
                self.timeout_ns)
            if refusal is not None:
                return self._refused("activate", refusal)
            first = not cycle.armed_once
            try:
                cycle.arm(now, source)
            except (SafetyError, DaqError) as err:
                return self._refused("activate", str(err))
            if first and self.duration_ns:
                loop.duration_ns = loop.k * PERIOD_NS + self.duration_ns
        self._done("activate", "armed" + (f" (trip {was.value} acknowledged)" if was else ""))
        return SUCCESS

    def _on_deactivate(self) -> TransitionCallbackReturn:
        with self._lock:
            if self.cycle is not None:
                self.cycle.disarm(self._now_ns())
        tripped = self.bridge is not None and self.bridge.supervisor.state == State.TRIPPED
        self._done("deactivate", "disarmed: outputs safe, enables off"
                   + (" (the trip stays until arm)" if tripped else ""))
        return SUCCESS

    def _on_close(self, label: str) -> TransitionCallbackReturn:
        """Cleanup and shutdown."""
        self._release()
        self._done(label, "backend closed (outputs safe first)")
        return SUCCESS

    def _release(self) -> None:
        """Stop the threads, write the safe values, close the backend, drop the topics."""
        loop = self.loop
        if loop is not None:
            loop.stop_event.set()
        self._wd_stop.set()
        for t in (self._thread, self._wd_thread):
            if t is not None and t is not threading.current_thread():
                t.join(timeout=2.0)
        self._thread = self._wd_thread = None
        with self._lock:
            if self.cycle is not None:
                self.cycle.bridge.close()  # safe values first, then released
                self.write_stats()
            self.cycle = None
            self.loop = None
            if self.fast_path:  # the topics stay (wired to the process' other nodes)
                return
            try:  # best effort: at process exit the context may be down already
                for pub in (self.pub_outputs, *(self.out.publishers() if self.out else ())):
                    if pub is not None:
                        self.destroy_publisher(pub)
                if self.sub_cmd is not None:
                    self.destroy_subscription(self.sub_cmd)
            except Exception:  # noqa: BLE001
                pass
            self.out = self.pub_outputs = self.sub_cmd = None

    # ------------------------------------------------------------------ parameters
    def on_change(self, changed: dict[str, Any]) -> str | None:
        """``sim_fault`` at run time: injected at the next sample (empty: cleared)."""
        if "sim_fault" not in changed:
            return None
        text = changed["sim_fault"]
        if self.hardware:
            return "parameter 'sim_fault' needs backend: sim"
        with self._lock:
            cycle = self.cycle
            inputs = cycle.bridge.config.channel_map.input_names if cycle else ALL_INPUTS
            try:
                faults = parse_sim_faults(text, inputs=inputs)
            except SafetyError as err:
                return str(err)
            if cycle is not None:
                cycle.set_sim_faults(faults)
        self.get_logger().warning(f"sim faults: {text or 'cleared'}")
        return None

    # ------------------------------------------------------------------ the loop
    def tick(self) -> None:
        """10 ms: autostart, start the run once the graph is connected, lockstep resends."""
        if self._publish_soon:
            self._publish_soon = False
            self.publish_diagnostics()
        loop, cycle = self.loop, self.cycle
        if loop is None or cycle is None or self._finished:
            return
        with self._lock:
            cycle.graph_check(time.monotonic_ns())  # 10 Hz: the command sources
        if self._autostart and self._autostart_ready(loop):
            self._autostart = False
            if not self._trigger("activate", self.trigger_activate):
                self.get_logger().error(f"autostart: arming refused ({self.last_transition}); "
                                        f"the run ends")
                self.finish(exit_code=1)
                return
        elif (self._autostart and loop.running_since is not None
              and time.monotonic() - loop.running_since > self.p["start_timeout"]):
            self.get_logger().error(f"autostart: not armed within start_timeout = "
                                    f"{self.p['start_timeout']:g} s of the first sample (the "
                                    f"controller's commands did not come steadily)")
            self.finish(exit_code=1)
            return
        if loop.state == "waiting" and not self.hardware:
            if (self.sub_cmd.get_publisher_count() >= 1
                    and self.out is not None
                    and self.out.subscribers() >= self.p["expected_subscribers"]):
                if self.lockstep:
                    with self._lock:
                        cycle.sample_sent()
                    if self.fast_path:
                        support.drive_executor(self._drive_lockstep)  # begins at the next spin
                    loop.start()  # sample 0 (on the fast path: the chain, without the lock)
                else:
                    self._start_realtime(paced=False)
            elif time.monotonic() - self.started > self.p["start_timeout"]:
                self.get_logger().error(
                    f"graph not connected within {self.p['start_timeout']:g} s (command "
                    f"publishers {self.sub_cmd.get_publisher_count()}, measurement "
                    f"subscribers {self.out.subscribers() if self.out else 0} of "
                    f"{self.p['expected_subscribers']})")
                self.finish(exit_code=1)
        elif self.lockstep and loop.state == "running":
            loop.resend_if_quiet()  # _send takes the lock

    def _autostart_ready(self, loop: SampleLoop) -> bool:
        steady = self.cycle is not None and self.cycle.steady.steady(self._now_ns())
        return autostart_ready(inactive=self.lifecycle_state() == "inactive",
                               publishers=self.sub_cmd.get_publisher_count(),
                               lockstep=self.lockstep, running=loop.state == "running",
                               steady=steady)

    def _start_realtime(self, *, paced: bool) -> None:
        loop = self.loop
        if loop is None:
            return
        loop.state = "starting"
        if self.fast_path:  # the loop in the executor's thread: it calls the other nodes
            support.drive_executor(lambda spin_once, stopped: self._drive_realtime(
                loop, spin_once, stopped, paced=paced))  # begins at the next spin
            return
        self._thread = threading.Thread(
            target=lambda: loop.run_realtime(delay_s=0.0 if paced else 0.2, paced=paced),
            name="daq-1kHz", daemon=True)
        self._thread.start()

    def _now_ns(self) -> int:
        """Stamp of the newest sample (the supervisor's time line)."""
        loop = self.loop
        return 0 if loop is None else loop.t0 + loop.k * PERIOD_NS

    def _send(self, k: int, ns: int) -> None:
        """SampleLoop's ``send``: lockstep publishes the current sample; realtime reads,
        publishes, steps and writes one sample (:class:`BridgeCycle`; on the fast path
        :meth:`DirectLoop._send_direct`)."""
        if self.fast_path:
            self._send_direct(ns)
            return
        with self._lock:
            cycle, loop = self.cycle, self.loop
            if cycle is None or loop is None:
                return
            if self.lockstep:
                cycle.lockstep_send(ns)
            else:
                cycle.realtime_sample(ns, ns - loop.t0)

    def command_topic(self) -> str:
        return hi.command_topic(self.mode)

    def _apply(self, _: np.ndarray) -> None:
        """Lockstep: the command of the current sample arrived: step, write, advance."""
        cycle, loop = self.cycle, self.loop
        if cycle is not None and loop is not None:
            cycle.lockstep_apply(loop.k * PERIOD_NS)

    def _on_command(self, msg: bytes) -> None:
        ns, _names, position, velocity, _effort = hi.stamped_joint_arrays(msg)  # decoded once
        arrived = time.monotonic_ns()
        cycle, loop = self.cycle, self.loop
        if cycle is None or loop is None:
            return
        values, pair = command_values(self.mode, position, velocity)
        array = np.array(pair)
        if not self.lockstep:
            cycle.offer(cycle.receive(ns, values))
            loop.on_command(ns, array)
            return
        with self._lock:
            command = cycle.receive(ns, values)
            pending_ns = loop.k * PERIOD_NS
            match = cycle.lockstep_command(command, pending_ns, running=loop.state == "running",
                                           arrived_ns=arrived)
            loop.on_command(ns, array)  # current: -> _apply, _send of the next; else counted
            cycle.judge(pending_ns, command, match)  # stale, future: refused at the pending

    def _publish_measurements(self, ns: int, units: Mapping[str, float]) -> None:
        plant = getattr(self.bridge.backend, "plant", None) if self.bridge else None
        if self.out is not None:
            self.out.publish(ns, measurement_vector(self.mode, units),
                             plant.state if plant is not None else None)

    def _publish_outputs(self, ns: int, values: list[float]) -> None:
        if self.pub_outputs is not None:
            self.pub_outputs.publish(self.msgs.daq_outputs(ns, self._output_names, values))

    def _diagnostics_soon(self) -> None:
        self._publish_soon = True  # by the 10 ms tick, not from the 1 kHz loop

    # ------------------------------------------------------------------ lockstep watchdog
    def _watchdog_loop(self) -> None:
        """The wall-clock watchdog thread (:mod:`hydro_daq.watchdog`)."""
        set_timer_slack_ns(10_000)
        run_watchdog(self._watchdog_step, self._wd_stop, warn=self.get_logger().warning,
                     watched=lambda: self.cycle is not None and self.cycle.watched)

    def _watchdog_step(self) -> int:
        with self._lock:
            cycle, loop = self.cycle, self.loop
            if cycle is None or loop is None:
                return min(IDLE_WAIT_NS, self.timeout_ns)
            return cycle.watchdog_step(loop.k, running=loop.state == "running", t0_ns=loop.t0)

    # ------------------------------------------------------------------ health
    def stats(self, recent: int = 0) -> dict[str, Any]:
        """:func:`~hydro_daq.health.node_stats` (``recent``: latency of the newest commands
        only)."""
        late = {"samples_past_deadline": self.late.skipped} if self.fast_path else {}
        return node_stats({"mode": self.mode, "backend": self.p["backend"], **late},
                          None if self.loop is None else self.loop.stats(recent), self.record,
                          self.bridge)

    def publish_diagnostics(self) -> None:
        """Lifecycle and supervisor state, trip, counters, loop timing, backend health
        (the keys: :mod:`hydro_daq.health`)."""
        bridge, p = self.bridge, self.p
        values: dict[str, Any] = {"lifecycle": self.lifecycle_state(), "backend": p["backend"],
                                  "clock": p["clock"], "mode": self.mode}
        if bridge is not None:
            values.update(self.stats(recent=RECENT_LATENCIES))
            if self.loop is not None:
                values["sample_time_s"] = f"{self.loop.k * PERIOD_NS * 1e-9:.3f}"
        level, message, values, hw = node_diagnostics(
            values, bridge, self.record, hardware=self.hardware, last_error=self.last_error,
            last_transition=self.last_transition, transition_count=self.transition_count,
            hardware_id=f"{p['backend']}-{self.mode}")
        self.pub_diag.publish(hi.diagnostics(
            time.time_ns(), f"hydro{self.get_fully_qualified_name()}", LEVELS[level], message,
            values, hardware_id=hw))
        self.write_stats()  # the launch's progress reads the sample count from it

    def finish(self, *, exit_code: int = 0) -> None:
        """End of the run: outputs safe, last diagnostics, statistics file, stop spinning."""
        if self._finished:
            return
        self._finished = True
        with self._lock:
            if self.loop is not None:
                self.loop.end()
                if exit_code:
                    self.loop.state = "failed"
            if self.cycle is not None:
                self.cycle.disarm(self._now_ns())
        self.exit_code = exit_code
        self.publish_diagnostics()
        self.write_stats()
        k = self.loop.k if self.loop is not None else 0
        self.get_logger().info(f"run ended at sample {k}: outputs safe")
        support.request_stop()

    def write_stats(self) -> None:
        support.write_stats_file(self.stats_file, self.stats())

    def close(self) -> None:
        """Process exit (end of run, Ctrl-C, SIGTERM): safe values, then released."""
        self._release()


def _ignore(_: np.ndarray) -> None:
    """Realtime: ``send`` does the whole cycle; SampleLoop's ``apply`` has nothing to do."""


def main(args: list[str] | None = None) -> int:
    """Entry point of ``daq_node`` (``ros2 run hydro_daq daq_node``)."""
    return support.run_node(DaqNode, args, name="daq_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
