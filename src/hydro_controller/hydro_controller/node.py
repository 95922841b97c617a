"""controller_node: the drive's control law between the estimator and the actuators.

Computes the actuator command of a sample from the estimate and the reference of that
sample and publishes it stamped with the sample's time: pump speeds [rad/s] for the
pump drive (:class:`~hydro_controller.laws.PumpLaw`), the spool command [V] for the
valve drive (:class:`~hydro_controller.laws.ValveLaw`).

* ``lockstep``: waits for the estimate *and* the reference of the same stamp; a
  resent estimate of the last sample (the plant resends when a message was lost at
  start-up) makes it resend the last command.
* ``realtime``: computes on every estimate with the newest reference (zero-order hold).

Open loop (``law: open_loop``): the reference is the drive voltage and the command
follows every reference sample. ``bandwidth``, ``poles``, ``design`` and
``dead_band`` may be changed while running; the gains are redesigned, and an invalid
value is rejected with the reason.

The pairing rules are :class:`~hydro_controller.pairing.Pairing`'s and a live change is
the law's ``retuned`` (both plain Python, unit-tested); the node decodes the messages,
computes the command of each pair and publishes it.
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydro_controller.laws import LawConfig, PumpLaw, ValveLaw, make_law
from hydro_controller.pairing import Pair, Pairing, Verdict
from hydro_msgs_py import interface as hi
from hydro_msgs_py import node_support as ns
from hydro_msgs_py.errors import HydroError, ParameterError
from hydro_plant.params import load_params

SPECS = ns.COMMON + (
    ns.spec("law", "state_feedback", "control law", choices=("state_feedback", "proportional",
                                                             "open_loop")),
    ns.spec("bandwidth", 5.0, "design bandwidth: dominant pole at -2 pi f (4.37)", unit="Hz",
            minimum=0.0, exclusive_minimum=True, maximum=100.0, read_only=False),
    ns.spec("poles", [], "desired closed-loop poles (real, left half plane); [] = "
            "[-2 pi bandwidth, -600, -700]", unit="rad/s", maximum=-1e-9, length=3,
            read_only=False),
    ns.spec("design", "continuous", "gains for the continuous model (thesis) or for the sampled "
            "loop", choices=("continuous", "sampled"), read_only=False),
    ns.spec("proportional_gain", 1.0, "gain of the proportional law (5.1.2)", unit="rev/(s mm) "
            "or V/mm", minimum=0.0),
    ns.spec("p_sum", 12.0, "pump drive: chamber pressure sum set point (3.26)", unit="MPa",
            minimum=0.0, maximum=40.0),
    ns.spec("static_load_compensation", True, "include the weight's static load pressure in "
            "the offsets (3.32), (3.36) and in p_L"),
    ns.spec("supply_pressure", 8.3, "valve drive: supply pressure of the linearisation",
            unit="MPa", minimum=0.0, exclusive_minimum=True, maximum=35.0),
    ns.spec("spool_position", 0.1, "valve drive: spool command of the linearisation", unit="V",
            minimum=0.0, maximum=10.0),
    ns.spec("dead_band", 0.0, "valve drive: gain switching hysteresis and zero band (5.3)",
            unit="V", minimum=0.0, maximum=1.0, read_only=False),
    ns.spec("reference_margin", 0.002, "position references are held this far inside the stroke",
            unit="m", minimum=0.0, maximum=0.02),
    ns.spec("diagnostics_period", 0.5, "diagnostics publication period", unit="s",
            minimum=0.05, maximum=60.0),
)


class ControllerNode(Node):
    """The control-law node (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("controller", cli_args=cli_args)
        p = ns.declare(self, SPECS, on_change=self.on_change)
        self.p = p
        self.mode = p["mode"]
        self.lockstep = p["clock"] == "lockstep"
        self.executor_kind = p["executor"]
        self.rig = load_params(p["params_file"] or None)
        self.law = self.build_law(p)
        self.open_loop = p["law"] == "open_loop"
        self.msgs = hi.Messages(area_a_mm2=self.rig.cylinder.area_a_mm2,
                                area_b_mm2=self.rig.cylinder.area_b_mm2)
        self.pairing = Pairing(lockstep=self.lockstep, open_loop=self.open_loop)
        self.last_msg: bytes | None = None
        self.counts: dict[str, int] = {}  # the subscriptions' (malformed messages)
        self.pub_cmd = hi.publisher(self, JointState, hi.command_topic(self.mode), hi.DATA_QOS)
        self.pub_diag = self.create_publisher(hi.DiagnosticArray, hi.DIAGNOSTICS,
                                              hi.DIAGNOSTICS_QOS)
        qos = hi.input_qos(p["clock"])
        for topic, callback in ((hi.ESTIMATE, self.on_estimate), (hi.REFERENCE, self.on_reference)):
            hi.subscribe_serialized(self, JointState, topic, callback, qos, self.counts)
        ns.create_housekeeping_timer(self, p["diagnostics_period"], self.publish_diagnostics)
        self.get_logger().info(f"{self.mode} {p['law']} law, K = {self.gains()}")

    # ------------------------------------------------------------------ law
    def build_law(self, p: dict[str, Any], *, retune: PumpLaw | ValveLaw | None = None
                  ) -> PumpLaw | ValveLaw:
        """The law of parameters ``p``: designed anew, or ``retune`` redesigned (its state
        carried on, :meth:`~hydro_controller.laws.ValveLaw.retuned`)."""
        try:
            config = LawConfig(law=p["law"], bandwidth_hz=p["bandwidth"],
                               poles=tuple(p["poles"]) or None, design=p["design"],
                               proportional_gain=p["proportional_gain"], p_sum=p["p_sum"],
                               static_load_compensation=p["static_load_compensation"],
                               supply_pressure=p["supply_pressure"],
                               spool_position=p["spool_position"], dead_band=p["dead_band"],
                               reference_margin=p["reference_margin"] * 1e3)
            if retune is not None:
                return retune.retuned(self.rig, config)
            return make_law(self.rig, self.mode, config)
        except HydroError as err:
            raise ParameterError(f"controller parameters: {err}") from None

    def gains(self) -> str:
        if self.mode == "pump":
            return f"[{', '.join(f'{k:.4f}' for k in self.law.K)}]"
        return (f"ext [{', '.join(f'{k:.4f}' for k in self.law.K_ext)}], "
                f"ret [{', '.join(f'{k:.4f}' for k in self.law.K_ret)}]")

    def on_change(self, changed: dict[str, Any]) -> str | None:
        """Live change of bandwidth/poles/design/dead band: redesign or say why not."""
        p = {**self.p, **changed}
        try:
            law = self.build_law(p, retune=self.law)
        except ParameterError as err:
            return str(err)
        self.law, self.p = law, p
        self.get_logger().info(f"gains redesigned: K = {self.gains()}")
        return None

    # ------------------------------------------------------------------ inputs
    def on_estimate(self, msg: bytes) -> None:
        ns, x, v, p_load = self.msgs.stamped_estimate(msg)
        self.act(self.pairing.on_estimate(ns, (x, v, p_load)))

    def on_reference(self, msg: bytes) -> None:
        self.act(self.pairing.on_reference(*self.msgs.stamped_reference(msg)))

    def act(self, outcome: Pair | Verdict) -> None:
        """Compute the command of a pair, or resend the last command."""
        if isinstance(outcome, Pair):
            self.compute(outcome)
        elif outcome is Verdict.RESEND and self.last_msg is not None:
            self.pub_cmd.publish(self.last_msg)  # a resend: pass it on

    def compute(self, pair: Pair) -> None:
        command = self.law.command(pair.reference, *pair.estimate)
        if self.mode == "pump":
            self.last_msg = self.msgs.pump_speeds(pair.ns, command[0], command[1])
        else:
            self.last_msg = self.msgs.spool(pair.ns, command)
        self.pub_cmd.publish(self.last_msg)

    # ------------------------------------------------------------------ health
    def publish_diagnostics(self) -> None:
        s = self.law.status
        counts = self.pairing.counts
        values = {**counts, **self.counts, "law_steps": s.steps, "saturated": s.saturated,
                  "gain_switches": s.switches, "reference_clamped": s.reference_clamped,
                  "gains": self.gains()}
        level = hi.WARN if s.saturated or counts["invalid_estimates"] else hi.OK
        self.pub_diag.publish(hi.diagnostics(
            self.get_clock().now().nanoseconds, "hydro/controller", level,
            "controlling" if counts["commands"] else "waiting for estimate and reference",
            values))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node`` (``ros2 run hydro_controller controller_node``)."""
    return ns.run_node(ControllerNode, args, name="controller_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
