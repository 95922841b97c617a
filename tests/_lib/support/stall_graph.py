"""A composed fast-path graph whose loop stalls: the DAQ bridge (daq-sim, realtime) and a
stand-in controller in one process, the samples by direct calls.

``python tests/_lib/support/stall_graph.py MARKER --ros-args --params-file FILE``
(the bridge's parameters under ``daq:``). The controller answers every sample with the
pump drive's offset speeds (the outputs are commanded, not at their safe 0 V) until the
bridge has been armed for ``STALL_AFTER`` applied commands and ``MARKER.go`` exists (the
test hears the bridge's outputs: a safe one it missed would not come again); then, within
the delivery
of a sample, i.e. inside the bridge's loop, it writes the wall time [ns] to ``MARKER``
and blocks until ``MARKER.release`` exists (at most ``STALL_MAX_S``): the loop is
stalled, the process and the bridge's watchdog thread are not.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

STALL_AFTER = 300  # commands applied while armed before the stall
STALL_MAX_S = 60.0  # [s] the longest stall (the test releases it earlier)


def main(argv: list[str]) -> int:
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from hydro_daq.node import DaqNode
    from hydro_daq.safety import State
    from hydro_msgs_py import interface as hi
    from hydro_msgs_py.node_support import run_nodes
    from hydro_plant.linear import pump_offset_speeds
    from hydro_plant.params import RigParams

    marker = Path(argv[0])
    ros_args = argv[argv.index("--ros-args"):]
    rig = RigParams()
    n1o, n2o = pump_offset_speeds(rig, 12.0, p_static=rig.static_load_pressure_MPa)
    built: list[DaqNode] = []

    def bridge() -> DaqNode:
        built.append(DaqNode(cli_args=["--ros-args", "-r", "__node:=daq"]))
        return built[0]

    class Stalling(Node):
        def __init__(self) -> None:
            super().__init__("controller")
            self.msgs = hi.Messages()
            self.pub = hi.publisher(self, JointState, hi.PUMP_COMMAND, hi.DATA_QOS)
            self.sub = hi.subscribe_serialized(self, JointState, hi.ROD_POSITION,
                                               self.on_sample, hi.input_qos("realtime"), {})

        def on_sample(self, msg: bytes) -> None:
            daq = built[0]
            armed = daq.bridge is not None and daq.bridge.supervisor.state == State.ARMED
            if armed and daq.record.counts["commands_applied"] >= STALL_AFTER \
                    and marker.with_suffix(".go").exists() and not marker.exists():
                marker.write_text(str(time.time_ns()))
                release = marker.with_suffix(".release")
                end = time.monotonic() + STALL_MAX_S
                while not release.exists() and time.monotonic() < end:
                    time.sleep(0.005)  # the stall itself (the loop's thread blocked here)
            self.pub.publish(self.msgs.pump_speeds(hi.message_stamp_ns(msg), n1o, n2o))

    return run_nodes([bridge, Stalling], ["stall_graph", *ros_args], name="stall_graph",
                     fast_path=True)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
