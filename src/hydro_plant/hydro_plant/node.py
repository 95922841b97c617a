"""plant_node: the simulated rig — the nonlinear model behind its transducers, at 1 kHz.

Publishes what the rig's transducers and drives report (rod position, chamber and
supply pressures, pump speeds or spool position; noisy and quantised by
:class:`hydro_plant.sensors.SensorModel`), and the simulation's true state; takes the
actuator command (pump speeds or spool command) with a zero-order hold.

Two clocks (parameter ``clock``), the protocol of
:class:`hydro_msgs_py.sample_source.SampleLoop`:

* ``lockstep``: the plant publishes ``/clock``. Sample k (stamp ``k * 1 ms``) goes
  out once every expected subscriber is connected; the plant advances to sample k+1
  only when the command stamped ``k`` arrives — as fast as the graph computes, and
  the same seed gives the same run. A sample is sent again if no command comes within
  ``resend_timeout`` (receivers pass the resend on and drop duplicate stamps).
* ``realtime``: a 1 kHz wall-clock loop; each tick applies the command that arrived for
  the previous sample (or holds the last one: a missed deadline) and publishes the new
  sample. Latency (sensor stamp to command arrival) and missed deadlines are counted
  and published on ``/diagnostics`` and, at the end, in ``stats_file``. The loop runs
  in its own thread (``realtime_loop: thread``), or in the executor's thread
  (``executor``, ``poll``: for a composed graph, where the estimator and controller
  callbacks run on the same executor between samples).

On the fast path of a composed graph (:mod:`hydro_msgs_py.intra_process`) the plant's
loop is the graph's: sending a sample calls the estimator, the estimator the
controller, the controller the plant's command input, in order, and the loop publishes
the sample's topics to DDS once it waits. In lockstep the loop runs in the executor's
thread too (:meth:`PlantNode._drive_lockstep`): the next sample goes out from the loop,
not from within the command's delivery; in realtime the loop always runs in the
executor's thread (``realtime_loop: thread`` acts as ``executor``), since the nodes'
callbacks it calls must not run in two threads.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_msgs_py import interface as hi
from hydro_msgs_py import intra_process
from hydro_msgs_py.node_support import (
    COMMON,
    StringListSpec,
    create_housekeeping_timer,
    declare,
    drive_executor,
    request_stop,
    run_housekeeping,
    run_node,
    spec,
    write_stats_file,
)
from hydro_msgs_py.sample_source import RECENT_LATENCIES, MeasurementPublisher, SampleLoop
from hydro_plant.changes import parse_changes
from hydro_plant.params import load_params
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

SPECS = COMMON + (
    spec("seed", 0, "noise seed of the transducers", minimum=0),
    spec("p_sum", 12.0, "pump drive: chamber pressure sum of the initial state", unit="MPa",
         minimum=0.0, maximum=40.0),
    spec("supply_pressure", 8.3, "valve drive: relief valve set pressure", unit="MPa",
         minimum=0.0, exclusive_minimum=True, maximum=35.0),
    spec("duration", 0.0, "stop after this much time; 0 = run until stopped", unit="s",
         minimum=0.0),
    spec("publish_truth", True, "publish the true state on /hydro/sim/state"),
    spec("expected_subscribers", 1, "subscribers of the rod position to wait for before the "
         "first sample", minimum=0, maximum=100),
    spec("realtime_loop", "thread", "realtime: thread = the 1 kHz loop in its own thread; "
         "executor = the loop runs in the executor's thread and spins it between samples "
         "(one Python thread: for a composed graph); poll = executor, polling without "
         "blocking (keeps one core busy, and awake)", choices=("thread", "executor", "poll")),
    spec("resend_timeout", 0.5, "lockstep: send a sample again when no command came within",
         unit="s", minimum=0.01, maximum=60.0),
    spec("start_timeout", 60.0, "give up when the graph is not connected within", unit="s",
         minimum=0.1),
    spec("stats_file", "", "write loop statistics (JSON) here with every "
         "diagnostics and when the run ends"),
    spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
         minimum=0.05, maximum=60.0),
    StringListSpec("changes", [], "rig parameter changes during the run, each "
                   "T:SECTION.KEY=VALUE (from sample time T [s] on; hydro_plant.changes), "
                   "e.g. 30:pump_circuit.internal_leakage_mm3_per_s_MPa=2194"),
)


def _nothing() -> None:
    """A flush with nothing to flush (no bus)."""


def parse_command(msgs: hi.Messages, mode: str, msg: JointState | bytes
                  ) -> tuple[int, np.ndarray | None]:
    """(stamp [ns], a command message in model units: [n1, n2] rev/s or [u V, 0]; None if
    unusable)."""
    if mode == "pump":
        ns, n1, n2 = msgs.stamped_pump_speeds(msg)
        return ns, (np.array([n1, n2]) if math.isfinite(n1) and math.isfinite(n2) else None)
    ns, u = msgs.stamped_spool(msg)
    return ns, (np.array([u, 0.0]) if math.isfinite(u) else None)


class PlantNode(Node):
    """The simulated rig (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("plant", cli_args=cli_args)
        p = declare(self, SPECS)
        self.mode: str = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        rig = load_params(p["params_file"] or None)
        self.fast_path = intra_process.current() is not None
        if self.mode == "valve":
            rig = rig.with_values({"valve_circuit": {"relief_pressure_MPa": p["supply_pressure"]}})
        changes = parse_changes(p["changes"], rig)
        self.plant = Plant(rig, self.mode, p_sum=p["p_sum"], changes=changes)
        self.sensors = SensorModel(rig, seed=p["seed"])
        self.msgs = hi.Messages(area_a_mm2=rig.cylinder.area_a_mm2,
                                area_b_mm2=rig.cylinder.area_b_mm2,
                                pressure_variance_mpa2=rig.sensors.pressure_a_noise_variance_MPa2)
        self._z = np.zeros(6)
        self._measured_k = -1
        self.past_deadline = 0  # fast path, realtime: samples the chain skipped
        self.expected_subscribers = p["expected_subscribers"]
        self.start_timeout = p["start_timeout"]
        self.stats_file = p["stats_file"]
        self.exit_code = 0
        self.out = MeasurementPublisher(self, self.mode, self.msgs, clock=self.lockstep,
                                        truth=p["publish_truth"])
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        self.loop = SampleLoop(lockstep=self.lockstep, send=self.send, apply=self.plant.step,
                               finish=self.finish, duration_ns=int(round(p["duration"] * 1e9)),
                               resend_ns=int(p["resend_timeout"] * 1e9),
                               defer_next=self.fast_path)
        self.sub_cmd = hi.subscribe_serialized(
            self, JointState, hi.command_topic(self.mode),
            lambda m: self.loop.on_command(*parse_command(self.msgs, self.mode, m)),
            hi.input_qos(p["clock"]), self.loop.counts)
        self.started = time.monotonic()
        self._thread: threading.Thread | None = None
        self.realtime_loop = p["realtime_loop"]
        create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        self._start_timer = self.create_timer(0.01, self.tick)
        self.get_logger().info(f"{self.mode} plant, {p['clock']} clock, "
                               f"{self.plant.substeps} RK4 sub-steps per sample"
                               + "".join(f", {c.name} = {c.value:g} from {c.time:g} s"
                                         for c in changes))

    def send(self, k: int, ns: int) -> None:
        """Publish the transducer readings (and the truth) of sample k.

        A resend of the same sample publishes the same readings: the noise generator
        advances once per sample, so a run does not depend on how often it resent. On
        the fast path in realtime a sample that goes out after its deadline (its stamp
        + 1 ms: the loop fell behind) goes to DDS only (``samples_past_deadline``), so
        the loop catches up instead of working every late sample through the chain.
        """
        state = self.plant.state
        if k != self._measured_k:
            self._z[:] = self.sensors.measure(state)
            self._measured_k = k
        bus = intra_process.current() if self.fast_path and not self.lockstep else None
        if bus is not None and time.time_ns() - ns > hi.SAMPLE_PERIOD_NS:
            # realtime, the loop fell behind: this sample's deadline passed before it went
            # out; the chain skips it (its command could only be late) and catches up
            self.past_deadline += 1
            with bus.remote_only():
                self.out.publish(ns, self._z, state)
            return
        self.out.publish(ns, self._z, state)

    def tick(self) -> None:
        """10 ms: start once the graph is connected; lockstep: resend on silence."""
        loop = self.loop
        if loop.state == "waiting":
            if (self.sub_cmd.get_publisher_count() >= 1
                    and self.out.subscribers() >= self.expected_subscribers):
                if self.lockstep:
                    if loop.defer_next:
                        drive_executor(self._drive_lockstep)  # begins at the next spin
                    loop.start()
                    return
                loop.state = "starting"
                if self.realtime_loop in ("executor", "poll") or self.fast_path:
                    drive_executor(self._drive_realtime)  # begins at the next spin
                else:
                    self._thread = threading.Thread(target=loop.run_realtime,
                                                    name="plant-1kHz", daemon=True)
                    self._thread.start()
            elif time.monotonic() - self.started > self.start_timeout:
                self.get_logger().error(
                    f"graph not connected within {self.start_timeout:g} s (command publishers "
                    f"{self.sub_cmd.get_publisher_count()}, measurement subscribers "
                    f"{self.out.subscribers()} of {self.expected_subscribers})")
                self.finish(exit_code=1)
        elif self.lockstep:
            loop.resend_if_quiet()

    def _drive_lockstep(self, spin_once: Any, stopped: Any) -> None:
        """Lockstep on the fast path: :meth:`SampleLoop.drive_lockstep` (the 10 ms timer is
        cancelled: the loop resends itself, one executor event fewer per spin)."""
        bus = intra_process.current()
        self._start_timer.cancel()
        self.loop.drive_lockstep(spin_once, stopped, flush=bus.flush if bus else _nothing,
                                 housekeeping=run_housekeeping)

    def _drive_realtime(self, spin_once: Any, stopped: Any) -> None:
        """``realtime_loop: executor`` or ``poll``: the 1 kHz loop in the executor's
        thread; the graph's callbacks run while it waits for the next sample
        (:meth:`SampleLoop.spinning_wait`)."""
        loop, bus = self.loop, intra_process.current()
        loop.run_realtime(wait_until=loop.spinning_wait(
            spin_once, stopped, housekeeping=run_housekeeping,
            flush=bus.flush if bus is not None else _nothing, poll=self.realtime_loop == "poll",
            quiet=bus is not None and not bus.dds_inputs()))

    def stats(self, recent: int = 0) -> dict[str, Any]:
        out = {"mode": self.mode, **self.loop.stats(recent)}
        if self.fast_path and not self.lockstep:
            out["samples_past_deadline"] = self.past_deadline
        return out

    def publish_diagnostics(self) -> None:
        state = self.loop.state
        level = hi.OK if state in ("running", "done") else hi.WARN
        values = self.stats(recent=RECENT_LATENCIES)
        values["sim_time_s"] = self.loop.k * hi.SAMPLE_PERIOD_NS * 1e-9
        self.pub_diag.publish(hi.diagnostics(
            self.get_clock().now().nanoseconds, "hydro/plant", level, state, values,
            hardware_id=f"sim-{self.mode}"))
        self.write_stats()  # the launch's progress reads the sample count from it

    def finish(self, *, exit_code: int = 0) -> None:
        """End of the run: last diagnostics, statistics file, stop spinning."""
        self.loop.end()
        if exit_code:
            self.loop.state = "failed"
        self.exit_code = exit_code
        self.publish_diagnostics()
        self.write_stats()
        self.get_logger().info(f"run ended at sample {self.loop.k}: {self.loop.state}")
        request_stop()

    def write_stats(self) -> None:
        write_stats_file(self.stats_file, self.stats())

    def close(self) -> None:
        self.loop.stop_event.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)
        self.write_stats()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``plant_node`` (``ros2 run hydro_plant plant_node``)."""
    return run_node(PlantNode, args, name="plant_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
