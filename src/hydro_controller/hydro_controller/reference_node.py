"""reference_node: the test signal of a run, one sample per control period.

Publishes the reference (position [m], or the drive voltage [V] for open-loop tests)
of :class:`~hydro_controller.references.Reference`: square-wave steps, sine, chirp,
the decaying open-loop sweep, one message per 1 ms sample stamped with that sample's
time. ``lockstep``: the signal is a known function of sample time, so on every tick of
``/clock`` (every 10 ms of sim time) the samples up to ``REFERENCE_LEAD_NS`` (200 ms)
ahead go out — the reference is ready before the controller needs it, off the loop's
critical path; a repeated tick (the plant resending a sample) sends the samples from
that tick on again. ``realtime``: the samples pace the signal: for each rod position
sample (stamp t_k, newer than the last) the reference of t_k goes out with that stamp,
time counted from the first sample (the controller holds the newest). A sample
subscription costs the executor far less than a 1 kHz ROS timer (about 90 us of
wake-up and dispatch per tick on this machine, and it fires 0.3 ms after its period on
the median), and the reference lands on the samples' grid. Position amplitude and
offset are in metres (SI), voltages in volts.
"""

from __future__ import annotations

import math

from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydro_controller.references import KINDS, Reference, SampledReference
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import HydroError, ParameterError
from hydro_msgs_py.node_support import COMMON, declare, run_node, spec
from hydro_msgs_py.units import M_PER_MM, NS_PER_S

SPECS = COMMON + (
    spec("signal", "step", "signal kind", choices=KINDS),
    spec("unit", "m", "unit of the signal: m (position reference) or V (open-loop drive "
         "voltage)", choices=("m", "V")),
    spec("amplitude", 0.010, "amplitude", unit="m or V", minimum=0.0),
    spec("offset", 0.050, "offset", unit="m or V"),
    spec("frequency", 0.5, "step/sine frequency", unit="Hz", minimum=0.0,
         exclusive_minimum=True),
    spec("f0", 0.1, "sweep start frequency", unit="Hz", minimum=0.0, exclusive_minimum=True),
    spec("f1", 10.0, "sweep end frequency", unit="Hz", minimum=0.0, exclusive_minimum=True),
    spec("sweep_duration", 100.0, "sweep time", unit="s", minimum=0.0, exclusive_minimum=True),
    spec("tau", 0.0, "decaying sweep: amplitude time constant; 0 = no decay", unit="s",
         minimum=0.0),
)


def reference_from(p: dict) -> Reference:
    """The :class:`Reference` of the node's parameters (SI -> mm for positions)."""
    scale = 1.0 if p["unit"] == "V" else 1.0 / M_PER_MM
    try:
        return Reference(p["signal"], p["amplitude"] * scale, p["offset"] * scale,
                         "V" if p["unit"] == "V" else "mm", frequency=p["frequency"],
                         f0=p["f0"], f1=p["f1"], duration=p["sweep_duration"],
                         tau=p["tau"] if p["tau"] > 0 else math.inf)
    except HydroError as err:
        raise ParameterError(f"reference parameters: {err}") from None


class ReferenceNode(Node):
    """The signal generator (see the module docstring)."""

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("reference", cli_args=cli_args)
        p = declare(self, SPECS)
        self.executor_kind = p["executor"]
        self.reference = reference_from(p)
        self.grid = SampledReference(self.reference, hi.SAMPLE_PERIOD_NS / NS_PER_S)
        self.msgs = hi.Messages()
        self.last_ns = -hi.SAMPLE_PERIOD_NS  # stamp of the newest sample sent
        self.clock_ns = -1  # newest /clock tick
        self.start_ns: int | None = None
        self.pub = hi.publisher(self, JointState, hi.REFERENCE, hi.DATA_QOS)
        if p["clock"] == "lockstep":
            hi.subscribe(self, Clock, hi.CLOCK, self.on_clock, hi.CLOCK_QOS)
        else:
            self.counts: dict[str, int] = {}
            hi.subscribe_serialized(self, JointState, hi.ROD_POSITION, self.on_sample,
                                    hi.LATEST_QOS, self.counts)
        self.get_logger().info(f"reference {self.reference}")

    def publish_at(self, ns: int, value: float) -> None:
        self.pub.publish(self.msgs.reference(ns, value, self.reference.unit))

    def on_clock(self, msg: Clock) -> None:
        ns = hi.stamp_ns(msg.clock)
        period = hi.SAMPLE_PERIOD_NS
        first = ns if ns <= self.clock_ns else self.last_ns + period  # repeated tick: again
        self.clock_ns = ns
        last = ns + hi.REFERENCE_LEAD_NS
        for stamp in range(max(first, 0), last + 1, period):
            self.publish_at(stamp, self.grid.at(stamp // period))  # t_k = k dt, as offline
        self.last_ns = max(self.last_ns, last)

    def on_sample(self, msg: bytes) -> None:
        """Realtime: the reference of a new sample's time, with its stamp."""
        ns = hi.message_stamp_ns(msg)
        if self.start_ns is None:
            self.start_ns = ns
        if ns <= self.last_ns:
            return
        self.last_ns = ns
        k, off_grid = divmod(ns - self.start_ns, hi.SAMPLE_PERIOD_NS)
        self.publish_at(ns, self.reference.sample((ns - self.start_ns) / NS_PER_S) if off_grid
                        else self.grid.at(k))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``reference_node`` (``ros2 run hydro_controller reference_node``)."""
    return run_node(ReferenceNode, args, name="reference_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
