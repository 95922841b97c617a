"""A stand-in controller process: answers every rod-position sample with a zero command.

``python tests/support/responder.py --mode pump --clock realtime`` — small and fast (one
subscription, EventsExecutor), so that a realtime DAQ bridge test does not depend on the
estimator and controller keeping up with 1 kHz on a busy machine, and so that a test
can SIGKILL "the controller".
"""

from __future__ import annotations

import argparse

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState

from hydro_msgs_py import interface as hi


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--mode", default="pump", choices=("pump", "valve"))
    parser.add_argument("--clock", default="realtime", choices=("lockstep", "realtime"))
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("responder")
    msgs = hi.Messages()
    pub = node.create_publisher(JointState, hi.command_topic(args.mode), hi.DATA_QOS)

    def on_sample(msg: JointState) -> None:
        ns = hi.stamp_ns(msg.header.stamp)
        pub.publish(msgs.pump_speeds(ns, 0.0, 0.0) if args.mode == "pump" else msgs.spool(ns, 0.0))

    node.create_subscription(JointState, hi.ROD_POSITION, on_sample, hi.input_qos(args.clock))
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
