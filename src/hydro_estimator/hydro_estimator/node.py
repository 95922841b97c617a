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

These rules are :class:`~hydro_estimator.assembler.SampleAssembler`'s (plain Python,
unit-tested); the node decodes the messages, feeds them to it, filters the samples it
releases and publishes the estimates.

With ``identify: true`` every filtered sample also goes through the online identifier
(:class:`~hydro_estimator.identify.ParameterIdentifier`, the augmented UKF that
``hydro experiment identify`` runs after the fact), started from the rig parameter
file's values. The controller keeps the plain filter's estimate. Every
``identify_period`` the estimates go out on ``/hydro/identified`` as a
``sensor_msgs/JointState`` — stamped with the last filtered sample's time, ``name`` the
parameters with their SI unit (``c_i_m3_per_s_Pa``, ``b_N_s_per_m``, ...), ``position``
the estimates and ``velocity`` their standard deviations (SI, REP 103) — chosen over
``diagnostic_msgs`` because it is numeric, stamped and recorded and plotted like the
other /hydro topics; /diagnostics carries the same values as text. The identifier
costs about 0.5 ms per sample (17 model integrations): lockstep runs wait for it; a
realtime loop needs a core that keeps up.

Consistency (``nis_window`` > 0): every update's innovation goes through the windowed
NIS test of :class:`~hydro_estimator.consistency.NisMonitor`. Once it flags (a model
wrong in a gain, a transducer with an offset) the estimator is *diverged*, latched
until the node restarts: it publishes no estimate from that sample on (nor resends),
so the controller has nothing to command from and stops, and the DAQ bridge's command
watchdog makes the outputs safe; /diagnostics says ``diverged`` (level ERROR) with the
sample time and the test's figures. Off by default: the valve UKF with Q of (4.117)
exceeds the bound in a step (NIS 8.8 per degree of freedom in the thesis' step) and the
pump KF in an open-loop sweep (2.5), by the model's own inconsistency there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState

from hydro_estimator import EstimatorConfig, make_estimator
from hydro_estimator.assembler import Sample, SampleAssembler, Verdict
from hydro_estimator.common import FILTER_BACKENDS, PUMP_Q, VALVE_Q
from hydro_estimator.consistency import (
    NisConfig,
    NisMonitor,
    checked_step,
    resolution_covariance,
)
from hydro_estimator.identify import SI, UNITS, IdentifierConfig, ParameterIdentifier
from hydro_msgs_py import interface as hi
from hydro_msgs_py import node_support as ns
from hydro_msgs_py.errors import ParameterError
from hydro_msgs_py.topics import IDENTIFIED
from hydro_plant.params import load_params

SPECS = ns.COMMON + (
    ns.spec("supply_pressure", 8.3, "valve drive: supply pressure of the UKF's model",
            unit="MPa", minimum=0.0, exclusive_minimum=True, maximum=35.0),
    ns.spec("q_diagonal", [], "diagonal of Q [mm^2, (mm/s)^2, MPa^2, MPa^2]; [] = (4.115) "
            "pump / (4.117) valve", minimum=0.0, exclusive_minimum=True, length=4),
    ns.spec("r_diagonal", [], "diagonal of R [mm^2, MPa^2, MPa^2]; [] = the sensor variances "
            "(4.114)", minimum=0.0, exclusive_minimum=True, length=3),
    ns.spec("substeps", 4, "valve drive: RK4 sub-steps per sample of the UKF's model (4.5.4)",
            minimum=1, maximum=100),
    ns.spec("filter_backend", "compiled", "how a sample is filtered: one compiled kernel, or "
            "filterpy's predict/update (the reference)", choices=FILTER_BACKENDS),
    ns.spec("max_pending", 1000, "samples kept while waiting for their channels", minimum=2),
    ns.spec("nis_window", 0, "samples of the windowed NIS consistency test; 0 = no test; "
            "once it flags, no estimate is published (the controller stops)", minimum=0,
            maximum=10000),
    ns.spec("nis_false_alarm", 1e-9, "probability that one NIS test of a consistent filter "
            "flags (the chi-square bound's)", minimum=0.0, exclusive_minimum=True, maximum=0.5),
    ns.spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
            minimum=0.05, maximum=60.0),
    ns.spec("identify", False, "also run the online identifier (hydro_estimator.identify) on "
            "every sample and publish its estimates on /hydro/identified", read_only=True),
    ns.spec("identify_period", 0.1, "/hydro/identified publication period", unit="s",
            minimum=0.01, maximum=60.0),
)


class EstimatorNode(Node):
    """The filter node (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("estimator", cli_args=cli_args)
        p = ns.declare(self, SPECS)
        self.mode = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        rig = load_params(p["params_file"] or None)
        try:
            config = EstimatorConfig(
                q_diagonal=tuple(p["q_diagonal"]) or None,
                r_diagonal=tuple(p["r_diagonal"]) or None,
                supply_pressure=p["supply_pressure"], substeps=p["substeps"],
                filter_backend=p["filter_backend"])
        except ParameterError as err:
            raise ParameterError(f"estimator parameters: {err}") from None
        self.filter = make_estimator(rig, self.mode, config)
        self.identifier = (ParameterIdentifier(rig, self.mode, IdentifierConfig(
            supply_pressure=p["supply_pressure"], substeps=p["substeps"]))
            if p["identify"] else None)
        self.last_ns = 0
        self.monitor: NisMonitor | None = None
        self.divergence_reported = False
        if p["nis_window"]:
            try:
                nis = NisConfig(window=p["nis_window"], false_alarm=p["nis_false_alarm"])
            except ParameterError as err:
                raise ParameterError(f"estimator parameters: {err}") from None
            self.monitor = NisMonitor(nis, extra_covariance=resolution_covariance(rig))
        self.msgs = hi.Messages(area_a_mm2=rig.cylinder.area_a_mm2,
                                area_b_mm2=rig.cylinder.area_b_mm2)
        self.assembler = SampleAssembler(
            lockstep=self.lockstep, max_pending=p["max_pending"],
            initial_command=np.zeros(2) if self.mode == "pump" else 0.0)
        self.last_output: tuple[Any, Any, Any] | None = None  # None once diverged
        self.counts: dict[str, int] = {}  # the subscriptions' (malformed messages)

        self.pub_est = hi.publisher(self, JointState, hi.ESTIMATE, hi.DATA_QOS)
        self.pub_pa = hi.publisher(self, FluidPressure, hi.ESTIMATE_PRESSURE_A,
                                   hi.DATA_QOS)
        self.pub_pb = hi.publisher(self, FluidPressure, hi.ESTIMATE_PRESSURE_B,
                                   hi.DATA_QOS)
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        read = self.msgs
        qos = hi.input_qos(p["clock"])
        inputs = ((JointState, hi.ROD_POSITION, lambda m: self.on_channel(
                       0, *read.stamped_rod_position(m))),
                  (FluidPressure, hi.PRESSURE_A, lambda m: self.on_channel(
                      1, *read.stamped_pressure(m))),
                  (FluidPressure, hi.PRESSURE_B, lambda m: self.on_channel(
                      2, *read.stamped_pressure(m))),
                  (JointState, hi.command_topic(self.mode), self.on_command))
        for msg_type, topic, callback in inputs:
            hi.subscribe_serialized(self, msg_type, topic, callback, qos, self.counts)
        ns.create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        if self.identifier is not None:
            self.pub_ident = self.create_publisher(JointState, IDENTIFIED, hi.DATA_QOS)
            ns.create_housekeeping_timer(self, p["identify_period"], self.publish_identified)
        kind = "Kalman filter" if self.mode == "pump" else "unscented Kalman filter"
        q = list(p["q_diagonal"]) or list(PUMP_Q if self.mode == "pump" else VALVE_Q)
        self.get_logger().info(f"{self.mode} {kind}, Q diag {q}")

    # ------------------------------------------------------------------ inputs
    def on_channel(self, channel: int, ns: int, value: float) -> None:
        verdict = self.assembler.add_channel(ns, channel, value)
        if verdict is Verdict.RESEND:
            self.republish()  # the plant resent its sample: pass the resend on
        elif verdict is Verdict.ACCEPTED:
            self.process()

    def on_command(self, msg: bytes) -> None:
        if self.mode == "pump":
            ns, n1, n2 = self.msgs.stamped_pump_speeds(msg)
            command: Any = np.array((n1, n2))
        else:
            ns, command = self.msgs.stamped_spool(msg)
        if self.assembler.add_command(ns, command) is Verdict.ACCEPTED and self.lockstep:
            self.process()

    # ------------------------------------------------------------------ filter
    def process(self) -> None:
        """Filter every sample that is ready, in stamp order."""
        while (sample := self.assembler.pop_ready()) is not None:
            self.filter_sample(sample)

    def filter_sample(self, sample: Sample) -> None:
        monitor = self.monitor
        if monitor is None:
            est = self.filter.step(sample.z, sample.command)
        else:
            est = checked_step(self.filter, monitor, sample.ns, sample.z, sample.command)
            if monitor.diverged:
                self.diverged(monitor)
                return
        if self.identifier is not None:
            self.identifier.step(sample.z, sample.command)
            self.last_ns = sample.ns
        ns, m = sample.ns, self.msgs
        self.last_output = (m.estimate(ns, est.x, est.v, est.p_load),
                            m.pressure(ns, est.p_a, key="chamber_a"),
                            m.pressure(ns, est.p_b, key="chamber_b"))
        self.republish()

    def diverged(self, monitor: NisMonitor) -> None:
        """The NIS test flagged: no estimate from now on; said once, on /diagnostics too."""
        self.last_output = None
        if not self.divergence_reported:
            self.divergence_reported = True
            self.get_logger().error(
                f"estimator diverged at sample {(monitor.flagged_at or 0) / 1e9:.3f} s: "
                f"{monitor.message}; no estimates are published from now on")
            self.publish_diagnostics()

    def republish(self) -> None:
        """Publish the last estimate (again, when the plant resends its sample)."""
        if self.last_output is None:
            return  # diverged
        est, pa, pb = self.last_output  # type: ignore[misc]
        self.pub_est.publish(est)
        self.pub_pa.publish(pa)
        self.pub_pb.publish(pb)

    def publish_identified(self) -> None:
        """The identifier's estimates and standard deviations, SI (see the module
        docstring)."""
        ident = self.identifier
        if ident is None or not ident.initialised:
            return
        msg = JointState()
        msg.header.stamp = hi.to_stamp(self.last_ns)
        msg.header.frame_id = hi.FRAME_ID
        names, values, std = ident.names, ident.parameters, ident.parameter_std
        msg.name = [SI[n][0] for n in names]
        msg.position = [values[n] * SI[n][1] for n in names]
        msg.velocity = [std[n] * SI[n][1] for n in names]
        self.pub_ident.publish(msg)

    # ------------------------------------------------------------------ health
    def publish_diagnostics(self) -> None:
        h = self.filter.health
        a = self.assembler
        values = {**a.counts, **self.counts, "filter_steps": h.steps,
                  "skipped_updates": h.skipped_updates, "partial_updates": h.partial_updates,
                  "covariance_repairs": h.covariance_repairs,
                  "covariance_resets": h.covariance_resets, "last_event": h.last_event,
                  "pending": a.pending, **self.consistency()}
        if self.identifier is not None and self.identifier.initialised:
            std = self.identifier.parameter_std
            values.update({f"identified_{k}": f"{v:.5g} +- {std[k]:.2g} {UNITS[k]}"
                           for k, v in self.identifier.parameters.items()})
            values["identified_changes_detected"] = len(self.identifier.changes_detected)
        bad = h.covariance_resets or a.counts["dropped_pending"]
        level = hi.WARN if bad or h.skipped_updates else hi.OK
        message = "filtering" if a.counts["samples"] else "waiting for samples"
        if self.monitor is not None and self.monitor.diverged:
            level, message = hi.ERROR, f"diverged: {self.monitor.message}"
        self.pub_diag.publish(hi.diagnostics(
            self.get_clock().now().nanoseconds, "hydro/estimator", level, message, values))

    def consistency(self) -> dict[str, Any]:
        """The NIS test's figures for /diagnostics (``consistency``: off, ok, diverged)."""
        mon = self.monitor
        if mon is None:
            return {"consistency": "off"}
        return {"consistency": "diverged" if mon.diverged else "ok", "nis_tests": mon.tests,
                "nis_mean": f"{mon.last_mean:.4g}", "nis_peak": f"{mon.peak_mean:.4g}",
                "diverged_at_ns": -1 if mon.flagged_at is None else mon.flagged_at}


def main(args: list[str] | None = None) -> int:
    """Entry point of ``estimator_node`` (``ros2 run hydro_estimator estimator_node``)."""
    return ns.run_node(EstimatorNode, args, name="estimator_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
