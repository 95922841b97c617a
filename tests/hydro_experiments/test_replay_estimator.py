"""A recorded bag, replayed into a fresh estimator, gives the live run's estimates.

A lockstep run of each drive is recorded; a new ``estimator_node`` process with the run's own
parameters file is then fed the bag's recorded bytes — each sample's rod position and
chamber pressures, then, once the estimate of that sample is out, the command the live
controller sent for it (the causal order of the live graph: across topics, DDS keeps no
order, so a timed replay could hand the estimator a command before its sample). Every
replayed estimate must equal the recorded one byte for byte. The player's own replay
(every message, its bytes and timing) is tested in ``test_player.py``.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import FluidPressure, JointState
from support.graph import node_command, processes

from hydro_analysis.runconfig import run_config
from hydro_bag import BagReader
from hydro_experiments.launch import launch
from hydro_msgs_py import interface as hi

INPUTS = {hi.ROD_POSITION: JointState, hi.PRESSURE_A: FluidPressure,
          hi.PRESSURE_B: FluidPressure}


def _recorded(bag: Path, topics: dict[str, type]) -> dict[str, dict[int, bytes]]:
    """Per topic: header stamp [ns] -> the first recorded bytes of that stamp."""
    out: dict[str, dict[int, bytes]] = {t: {} for t in topics}
    with BagReader(bag) as reader:
        for m in reader.messages(topics=list(topics)):
            topic = m.connection.topic
            ns = hi.stamp_ns(deserialize_message(m.data, topics[topic]).header.stamp)
            out[topic].setdefault(ns, m.data)
    return out


class Driver:
    """Publishes recorded bytes and collects the estimator's raw estimates."""

    def __init__(self, command_topic: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("replay_driver", context=self.context)
        self.pubs = {t: self.node.create_publisher(cls, t, hi.DATA_QOS)
                     for t, cls in {**INPUTS, command_topic: JointState}.items()}
        self.estimates: dict[int, bytes] = {}
        self.arrived = threading.Condition()
        self.node.create_subscription(JointState, hi.ESTIMATE, self._on_estimate,
                                      hi.SUBSCRIBE_QOS, raw=True)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_estimate(self, raw: bytes) -> None:
        ns = hi.stamp_ns(deserialize_message(raw, JointState).header.stamp)
        with self.arrived:
            self.estimates.setdefault(ns, raw)
            self.arrived.notify_all()

    def wait_connected(self, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (all(p.get_subscription_count() >= 1 for p in self.pubs.values())
                    and self.node.count_publishers(hi.ESTIMATE) >= 1):
                return
            time.sleep(0.05)
        raise AssertionError("the estimator did not connect to the replay")

    def wait_estimate(self, ns: int, timeout: float = 10.0) -> None:
        with self.arrived:
            if not self.arrived.wait_for(lambda: ns in self.estimates, timeout):
                raise AssertionError(f"no estimate for the sample at {ns} ns")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=5)


@pytest.mark.graph
@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_a_replayed_bag_drives_the_estimator_to_the_live_estimates(tmp_path: Path,
                                                                   ros_domain: int,
                                                                   mode: str) -> None:
    command = hi.command_topic(mode)
    bag, work = tmp_path / "bag", tmp_path / "live"
    # 2 s, not 0.5: a run of 0.4 s wall ended once before the recorder had matched the
    # estimator's and controller's writers (nothing of theirs in the bag)
    result = launch(run_config(mode=mode, reference="step", duration=2.0, seed=2),
                    clock="lockstep", record=bag, workdir=work)
    assert result.ok, result.message
    recorded = _recorded(bag, {**INPUTS, command: JointState, hi.ESTIMATE: JointState})
    stamps = sorted(recorded[hi.ROD_POSITION])
    assert len(stamps) >= 2000 and stamps == sorted(recorded[hi.ESTIMATE])
    params = work / "params.yaml"
    assert params.is_file()

    driver = Driver(command)
    try:
        with processes(node_command("hydro_estimator.node", "-r", "__node:=estimator",
                                    "--params-file", str(params))) as procs:
            driver.wait_connected()
            for ns in stamps:
                for topic in INPUTS:
                    driver.pubs[topic].publish(recorded[topic][ns])
                driver.wait_estimate(ns)
                if ns in recorded[command]:  # the live controller's answer to this sample
                    driver.pubs[command].publish(recorded[command][ns])
            assert procs[0].poll() is None  # still running: it was not the one that stopped
    finally:
        driver.close()
    replayed: dict[int, Any] = driver.estimates
    assert sorted(replayed) == stamps
    differ = [ns for ns in stamps if replayed[ns] != recorded[hi.ESTIMATE][ns]]
    assert not differ, f"{len(differ)} of {len(stamps)} estimates differ, first at {differ[0]}"
