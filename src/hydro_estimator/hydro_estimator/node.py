"""estimator_node: the drive's Kalman filter between the transducers and the controller.

Collects the three measured channels of a sample (rod position, chamber pressures A
and B) by their header stamp, predicts with the actuator command of the previous
sample (pump speeds, or spool command) and updates with the sample; publishes the
estimate (position, velocity, load force) and the filtered pressures, stamped with the
sample's time.

* ``lockstep``: a sample is filtered once all three channels and the command of the
  previous sample have arrived, in stamp order; nothing is guessed.
* ``realtime``: a sample is filtered once its three channels have arrived, with the
  newest command (zero-order hold); a sample still incomplete when a newer one is
  complete is filtered with its missing channels as NaN (a partial update).

Samples older than the last filtered one, duplicates and non-finite channels never
reach the filter's state (NaN channels are left out of the update and counted). Nor do
commands with a stamp the filter cannot use: older than the last filtered sample or
than the newest command (stale), for a sample not received yet (future), or a second
command for a stamp (the first one wins, as for the channels); they are counted. When
the plant resends the last sample (lockstep, a message lost at start-up) the last
estimate is published again, so the resend reaches the controller.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from hydro_estimator import EstimatorConfig, make_estimator
from hydro_estimator.common import PUMP_Q, VALVE_Q
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import ParameterError
from hydro_msgs_py.node_support import (
    COMMON,
    create_housekeeping_timer,
    declare,
    run_node,
    spec,
)
from hydro_plant.params import load_params

SPECS = COMMON + (
    spec("supply_pressure", 8.3, "valve drive: supply pressure of the UKF's model",
         unit="MPa", minimum=0.0, exclusive_minimum=True, maximum=35.0),
    spec("q_diagonal", [], "diagonal of Q [mm^2, (mm/s)^2, MPa^2, MPa^2]; [] = (4.115) "
         "pump / (4.117) valve", minimum=0.0, exclusive_minimum=True, length=4),
    spec("r_diagonal", [], "diagonal of R [mm^2, MPa^2, MPa^2]; [] = the sensor variances "
         "(4.114)", minimum=0.0, exclusive_minimum=True, length=3),
    spec("substeps", 4, "valve drive: RK4 sub-steps per sample of the UKF's model (4.5.4)",
         minimum=1, maximum=100),
    spec("max_pending", 1000, "samples kept while waiting for their channels", minimum=2),
    spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
         minimum=0.05, maximum=60.0),
)
CHANNELS = 3  # x, p_A, p_B
ALL_CHANNELS = (1 << CHANNELS) - 1


class EstimatorNode(Node):
    """The filter node (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("estimator", cli_args=cli_args)
        p = declare(self, SPECS)
        self.mode = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        rig = load_params(p["params_file"] or None)
        try:
            config = EstimatorConfig(
                q_diagonal=tuple(p["q_diagonal"]) or None,
                r_diagonal=tuple(p["r_diagonal"]) or None,
                supply_pressure=p["supply_pressure"], substeps=p["substeps"])
        except ParameterError as err:
            raise ParameterError(f"estimator parameters: {err}") from None
        self.filter = make_estimator(rig, self.mode, config)
        self.msgs = hi.Messages(area_a_mm2=rig.cylinder.area_a_mm2,
                                area_b_mm2=rig.cylinder.area_b_mm2)
        self.max_pending = p["max_pending"]
        # stamp -> [x, p_a, p_b, bit mask of the channels received]
        self.pending: dict[int, list[Any]] = {}
        self.commands: dict[int, Any] = {}  # lockstep: stamp -> command
        self.latest_command: Any = np.zeros(2) if self.mode == "pump" else 0.0
        self.last_ns: int | None = None  # stamp of the last filtered sample
        self.newest_sample_ns: int | None = None  # newest stamp of any channel received
        self.newest_command_ns: int | None = None  # newest command stamp accepted
        self.last_output: tuple[Any, Any, Any] | None = None
        self.counts = {"samples": 0, "stale_samples": 0, "duplicate_channels": 0,
                       "incomplete_samples": 0, "invalid_commands": 0, "dropped_pending": 0,
                       "stale_commands": 0, "future_commands": 0, "duplicate_commands": 0}

        self.pub_est = self.create_publisher(JointState, hi.ESTIMATE, hi.DATA_QOS)
        self.pub_pa = self.create_publisher(FluidPressure, hi.ESTIMATE_PRESSURE_A, hi.DATA_QOS)
        self.pub_pb = self.create_publisher(FluidPressure, hi.ESTIMATE_PRESSURE_B, hi.DATA_QOS)
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        read = self.msgs
        qos = hi.input_qos(p["clock"])
        inputs = ((JointState, hi.ROD_POSITION, lambda m: self.on_channel(
                       m, 0, read.read_rod_position(m))),
                  (FluidPressure, hi.PRESSURE_A, lambda m: self.on_channel(
                      m, 1, read.read_pressure(m))),
                  (FluidPressure, hi.PRESSURE_B, lambda m: self.on_channel(
                      m, 2, read.read_pressure(m))),
                  (JointState, hi.command_topic(self.mode), self.on_command))
        for msg_type, topic, callback in inputs:
            hi.subscribe_serialized(self, msg_type, topic, callback, qos, self.counts)
        create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        kind = "Kalman filter" if self.mode == "pump" else "unscented Kalman filter"
        self.get_logger().info(f"{self.mode} {kind}, Q diag "
                               f"{list(p['q_diagonal']) or list(PUMP_Q if self.mode == 'pump' else VALVE_Q)}")

    # ------------------------------------------------------------------ inputs
    def on_channel(self, msg: bytes, channel: int, value: float) -> None:
        ns = hi.message_stamp_ns(msg)
        if self.last_ns is not None and ns <= self.last_ns:
            if ns == self.last_ns and channel == 0 and self.last_output is not None:
                self.republish()  # the plant resent its sample: pass the resend on
            else:
                self.counts["stale_samples"] += 1
            return
        if self.newest_sample_ns is None or ns > self.newest_sample_ns:
            self.newest_sample_ns = ns
        row = self.pending.get(ns)
        if row is None:
            if len(self.pending) >= self.max_pending:
                self.pending.pop(min(self.pending))
                self.counts["dropped_pending"] += 1
            row = self.pending[ns] = [math.nan, math.nan, math.nan, 0]  # values, received
        if row[CHANNELS] & (1 << channel):
            self.counts["duplicate_channels"] += 1  # a resent sample
            return
        row[channel] = value if math.isfinite(value) else math.nan
        row[CHANNELS] |= 1 << channel
        self.process()

    def on_command(self, msg: bytes) -> None:
        ns = hi.message_stamp_ns(msg)
        if self.mode == "pump":
            command: Any = np.array(self.msgs.read_pump_speeds(msg))
            ok = bool(np.all(np.isfinite(command)))
        else:
            command = self.msgs.read_spool(msg)
            ok = math.isfinite(command)
        if not ok:  # a command the drive cannot execute is not a model input
            self.counts["invalid_commands"] += 1
            return
        # a controller computes the command of a sample from that sample's estimate:
        # its stamp is a sample received, newer than the previous command's
        if self.newest_sample_ns is None or ns > self.newest_sample_ns:
            self.counts["future_commands"] += 1
            return
        newest = self.newest_command_ns
        if newest is not None and ns <= newest:
            self.counts["duplicate_commands" if ns == newest else "stale_commands"] += 1
            return
        if self.last_ns is not None and ns < self.last_ns:
            self.counts["stale_commands"] += 1
            return
        self.newest_command_ns = ns
        self.latest_command = command
        if self.lockstep:
            self.commands[ns] = command
            if len(self.commands) > self.max_pending:
                self.commands.pop(min(self.commands))
            self.process()

    # ------------------------------------------------------------------ filter
    def process(self) -> None:
        """Filter every sample that is ready, in stamp order."""
        while self.pending:
            ns = min(self.pending)
            row = self.pending[ns]
            complete = row[CHANNELS] == ALL_CHANNELS
            if self.lockstep:
                if not complete:
                    return
                if self.last_ns is None:
                    command = self.latest_command
                elif self.last_ns in self.commands:
                    command = self.commands.pop(self.last_ns)
                else:
                    return  # the previous sample's command is still on its way
            else:
                newer_complete = any(r[CHANNELS] == ALL_CHANNELS
                                     for t, r in self.pending.items() if t > ns)
                if not complete and not newer_complete:
                    return
                if not complete:
                    self.counts["incomplete_samples"] += 1
                command = self.latest_command
            del self.pending[ns]
            self.filter_sample(ns, np.array(row[:CHANNELS]), command)

    def filter_sample(self, ns: int, z: np.ndarray, command: Any) -> None:
        est = self.filter.step(z, command)
        self.last_ns = ns
        self.counts["samples"] += 1
        for t in [t for t in self.commands if t < ns]:
            del self.commands[t]
        m = self.msgs
        self.last_output = (m.estimate(ns, est.x, est.v, est.p_load),
                            m.pressure(ns, est.p_a, key="chamber_a"),
                            m.pressure(ns, est.p_b, key="chamber_b"))
        self.republish()

    def republish(self) -> None:
        """Publish the last estimate (again, when the plant resends its sample)."""
        est, pa, pb = self.last_output  # type: ignore[misc]
        self.pub_est.publish(est)
        self.pub_pa.publish(pa)
        self.pub_pb.publish(pb)

    # ------------------------------------------------------------------ health
    def publish_diagnostics(self) -> None:
        h = self.filter.health
        values = {**self.counts, "filter_steps": h.steps, "skipped_updates": h.skipped_updates,
                  "partial_updates": h.partial_updates, "covariance_repairs": h.covariance_repairs,
                  "covariance_resets": h.covariance_resets, "last_event": h.last_event,
                  "pending": len(self.pending)}
        bad = h.covariance_resets or self.counts["dropped_pending"]
        level = hi.WARN if bad or h.skipped_updates else hi.OK
        self.pub_diag.publish(hi.diagnostics(
            self.get_clock().now().nanoseconds, "hydro/estimator", level,
            "filtering" if self.counts["samples"] else "waiting for samples", values))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``estimator_node`` (``ros2 run hydro_estimator estimator_node``)."""
    return run_node(EstimatorNode, args, name="estimator_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
