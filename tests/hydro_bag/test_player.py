"""player_node and ``hydro bag play``: every message, its bytes, its timing, remapping.

The bag is written with :class:`BagWriter` (1000 samples of three topics at 1 kHz, with
receive-time jitter); a listener node in this process (its own rclpy context, spun in a
thread, torn down by its fixture) records what arrives and when. Player processes run on
the test's ``ROS_DOMAIN_ID`` and are stopped by pid in the ``spawn`` fixture.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from scipy.stats import theilslopes
from sensor_msgs.msg import FluidPressure, JointState

from hydro_bag import BagWriter, jazzy_typestore, qos_profile
from hydro_msgs_py import interface as hi

pytestmark = [pytest.mark.graph, pytest.mark.realtime]  # paced by the wall clock

TS = jazzy_typestore()
T0 = 1_700_000_000_000_000_000  # log time of the first sample [ns]
PERIOD = 1_000_000  # [ns]
N = 1000  # samples per topic (<= the 1000-deep history: rate 0 cannot lose any)
TOPICS = {hi.ROD_POSITION: JointState, hi.PRESSURE_A: FluidPressure, hi.PUMP_SPEED: JointState}


def _serialized(topic: str, k: int) -> bytes:
    ns = k * PERIOD
    t = TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    h = TS.types["std_msgs/msg/Header"](stamp=t, frame_id="cylinder")
    if TOPICS[topic] is FluidPressure:
        return bytes(TS.serialize_cdr(TS.types["sensor_msgs/msg/FluidPressure"](
            header=h, fluid_pressure=1e6 + k, variance=0.0), "sensor_msgs/msg/FluidPressure"))
    return bytes(TS.serialize_cdr(TS.types["sensor_msgs/msg/JointState"](
        header=h, name=["rod"], position=np.array([1e-5 * k]), velocity=np.array([], float),
        effort=np.array([], float)), "sensor_msgs/msg/JointState"))


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A bag of N samples per topic; returns it and, per topic, the (log time, bytes)."""
    path = tmp_path_factory.mktemp("player") / "bag"
    rng = np.random.default_rng(7)
    written: dict[str, list[tuple[int, bytes]]] = {t: [] for t in TOPICS}
    reliable = qos_profile(history="unknown", depth=0)
    with BagWriter(path) as w:
        for topic in TOPICS:
            w.add_topic(topic, f"sensor_msgs/msg/{TOPICS[topic].__name__}", qos=[reliable])
        for k in range(N):
            jitter = np.sort(rng.integers(0, 200_000, size=len(TOPICS)))  # [ns]
            for topic, dt in zip(TOPICS, jitter, strict=True):
                data = _serialized(topic, k)
                w.write(topic, T0 + k * PERIOD + int(dt), data)
                written[topic].append((T0 + k * PERIOD + int(dt), data))
    return path, written


class Listener:
    """Subscribes (raw) to topics in its own rclpy context; records what arrives.

    ``got[topic]`` lists ``(source_timestamp, bytes)``: the DDS source timestamp is the
    time the player published the message (system clock [ns]), so the timing checks
    measure the player, not how promptly this listener's thread was scheduled.
    """

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("test_listener", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.got: dict[str, list[tuple[int, bytes]]] = {}
        self._thread: threading.Thread | None = None

    def listen(self, topics: dict[str, type]) -> None:
        """Subscribe (before spinning starts) and spin in a thread."""
        for topic, cls in topics.items():
            self.node.create_subscription(cls, topic, self._recorder(topic), hi.SUBSCRIBE_QOS,
                                          raw=True)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _recorder(self, topic: str) -> Callable[..., None]:
        got = self.got.setdefault(topic, [])

        def on_message(raw: bytes, info: Any) -> None:
            got.append((info["source_timestamp"], raw))

        return on_message

    def wait_for(self, n: int, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while any(len(v) < n for v in self.got.values()) and time.monotonic() < deadline:
            time.sleep(0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        if self._thread is not None:
            self._thread.join(timeout=5)


@pytest.fixture
def listener(ros_domain: int) -> Iterator[Listener]:
    lis = Listener()
    try:
        yield lis
    finally:
        lis.close()


@pytest.fixture
def spawn(ros_domain: int) -> Iterator[Callable[..., subprocess.Popen[str]]]:
    """Start child processes; every one still running at the end is stopped by pid."""
    procs: list[subprocess.Popen[str]] = []

    def start(*argv: str, stderr: Any = subprocess.PIPE) -> subprocess.Popen[str]:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=stderr, text=True,
                                start_new_session=True)
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGINT)
        for proc in procs:
            try:
                proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.communicate(timeout=10)


def _player(spawn: Callable[..., subprocess.Popen[str]], bag: Path, *params: str
            ) -> subprocess.Popen[str]:
    return spawn(sys.executable, "-m", "hydro_bag.player_node", "--ros-args",
                 "-p", f"bag:={bag}", "-p", "wait_for_subscribers:=1", *params)


def _finish(proc: subprocess.Popen[str], timeout: float = 30.0) -> str:
    _, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return err


def _assert_same_messages(got: dict[str, list[tuple[int, bytes]]],
                          written: dict[str, list[tuple[int, bytes]]], prefix: str = "",
                          log: str = "") -> None:
    for topic, sent in written.items():
        received = got[prefix + topic]
        assert len(received) == len(sent), (topic, log)
        assert [bytes(d) for _, d in received] == [d for _, d in sent], topic


def _slope(got: list[tuple[int, bytes]], sent: list[tuple[int, bytes]]) -> float:
    """Theil-Sen slope of publication time against log time (1 / rate; robust to stalls)."""
    t_got = np.array([t for t, _ in got], dtype=np.float64)
    t_log = np.array([t for t, _ in sent], dtype=np.float64)
    return float(theilslopes(t_got - t_got[0], t_log - t_log[0]).slope)


def test_rate_1_replays_every_message_with_its_bytes_and_timing(
        recording: tuple[Path, dict[str, Any]], listener: Listener, spawn: Any,
        tmp_path: Path) -> None:
    bag, written = recording
    listener.listen(TOPICS)
    log = _finish(_player(spawn, bag, "-p", f"stats_file:={tmp_path / 'stats.json'}"))
    listener.wait_for(N)
    _assert_same_messages(listener.got, written, log=log)
    # Timing. The player's own schedule (stats_file): its lateness reported (how late is
    # the machine's load; the figures are the player's report, not a test's), playback
    # time within 5 % of the recorded 1 s. As received (publication
    # time minus log time, about its median offset): median deviation under 2 ms, and
    # the robust (Theil-Sen) slope of publication against log time 1 within 5 %. No
    # bound on the tail: on a loaded 2-core machine the player is stalled for tens of ms
    # now and then.
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["published"] == N * len(TOPICS)
    late = stats["lateness_us"]
    assert 0 <= late["p50"] <= late["p99"] <= late["max"], stats
    np.testing.assert_allclose(stats["wall_duration_s"], stats["recorded_duration_s"],
                               rtol=0.05)
    t_got = np.concatenate([[t for t, _ in listener.got[k]] for k in TOPICS])
    t_log = np.concatenate([[t for t, _ in written[k]] for k in TOPICS])
    delay = t_got - t_log
    dev = np.abs(delay - np.median(delay))
    assert np.median(dev) < 2e6, stats
    np.testing.assert_allclose(_slope(listener.got[hi.ROD_POSITION], written[hi.ROD_POSITION]),
                               1.0, rtol=0.05)


def test_rate_0_replays_every_message_much_faster(
        recording: tuple[Path, dict[str, Any]], listener: Listener, spawn: Any,
        tmp_path: Path) -> None:
    bag, written = recording
    listener.listen(TOPICS)
    log = _finish(_player(spawn, bag, "-p", "rate:=0.0",
                          "-p", f"stats_file:={tmp_path / 'stats.json'}"))
    listener.wait_for(N)
    _assert_same_messages(listener.got, written, log=log)
    # 1 s of recording published in under 0.25 s, by the player's clock and by the
    # publication times received. (Arrival times are no measure: a message the busy
    # listener's queue dropped arrives on the retransmission, up to 3 s later.)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["wall_duration_s"] < 0.25 * stats["recorded_duration_s"]
    published = np.concatenate([[t for t, _ in v] for v in listener.got.values()])
    assert np.ptp(published) < 0.25 * (N - 1) * PERIOD


def test_rate_scales_the_timing(recording: tuple[Path, dict[str, Any]], listener: Listener,
                                spawn: Any, tmp_path: Path) -> None:
    bag, written = recording
    listener.listen({hi.ROD_POSITION: JointState})
    _finish(_player(spawn, bag, "-p", "rate:=2.0", "-p", f"topics:=[{hi.ROD_POSITION}]",
                    "-p", f"stats_file:={tmp_path / 'stats.json'}"))
    listener.wait_for(N)
    _assert_same_messages(listener.got, {hi.ROD_POSITION: written[hi.ROD_POSITION]})
    # 1 s of recording in 0.5 s, by the player's clock and as received (publication
    # times), both within 5 %.
    stats = json.loads((tmp_path / "stats.json").read_text())
    np.testing.assert_allclose(stats["wall_duration_s"], stats["recorded_duration_s"] / 2,
                               rtol=0.05)
    np.testing.assert_allclose(_slope(listener.got[hi.ROD_POSITION], written[hi.ROD_POSITION]),
                               0.5, rtol=0.05, err_msg=str(stats))


def test_remap_prefix_publishes_under_the_prefix(recording: tuple[Path, dict[str, Any]],
                                                 listener: Listener, spawn: Any) -> None:
    bag, written = recording
    listener.listen({"/replay" + t: cls for t, cls in TOPICS.items()})
    log = _finish(_player(spawn, bag, "-p", "rate:=0.0", "-p", "remap_prefix:=/replay"))
    listener.wait_for(N)
    _assert_same_messages(listener.got, written, prefix="/replay", log=log)


def test_start_offset_skips_the_beginning(recording: tuple[Path, dict[str, Any]],
                                          listener: Listener, spawn: Any) -> None:
    bag, written = recording
    listener.listen({hi.PRESSURE_A: FluidPressure})
    _finish(_player(spawn, bag, "-p", "rate:=0.0", "-p", "start_offset:=0.5",
                    "-p", f"topics:=[{hi.PRESSURE_A}]"))
    listener.wait_for(N // 2 - 1)
    start = min(t for v in written.values() for t, _ in v)  # the bag's first log time
    sent = [d for t, d in written[hi.PRESSURE_A] if t >= start + 500 * PERIOD]
    assert [bytes(d) for _, d in listener.got[hi.PRESSURE_A]] == sent


def test_hydro_bag_play_replays_the_bag(recording: tuple[Path, dict[str, Any]],
                                        listener: Listener, spawn: Any) -> None:
    bag, written = recording
    listener.listen({"/cli" + t: cls for t, cls in TOPICS.items()})
    log = _finish(spawn(sys.executable, "-m", "hydro_experiments.cli", "bag", "play",
                        str(bag), "--rate", "0", "--remap-prefix", "/cli",
                        "--wait-for-subscribers", "1"))
    listener.wait_for(N)
    _assert_same_messages(listener.got, written, prefix="/cli", log=log)


def test_hydro_bag_play_stops_cleanly_on_ctrl_c(recording: tuple[Path, dict[str, Any]],
                                                listener: Listener, spawn: Any,
                                                tmp_path: Path) -> None:
    bag, _ = recording
    listener.listen(TOPICS)
    log = tmp_path / "play.err"
    with open(log, "w") as err:
        proc = spawn(sys.executable, "-m", "hydro_experiments.cli", "bag", "play", str(bag),
                     "--loop", "--stats-file", str(tmp_path / "stats.json"), stderr=err)
    deadline = time.monotonic() + 20
    while "playing" not in log.read_text():
        assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
        time.sleep(0.05)
    listener.wait_for(1, timeout=20)  # Ctrl-C once every topic's messages are arriving
    assert all(listener.got.values()), {t: len(v) for t, v in listener.got.items()}
    os.kill(proc.pid, signal.SIGINT)
    proc.communicate(timeout=10)
    assert proc.returncode == 0, log.read_text()
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["state"] == "playing" and stats["published"] > 0


@pytest.mark.parametrize(("params", "name"), [
    ((), "bag"), (("-p", "bag:=x", "-p", "remap_prefix:=replay"), "remap_prefix"),
], ids=["bag-missing", "prefix-relative"])
def test_bad_parameters_exit_2_naming_the_parameter(ros_domain: int, params: tuple[str, ...],
                                                    name: str) -> None:
    result = subprocess.run([sys.executable, "-m", "hydro_bag.player_node",
                             "--ros-args", *params], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2
    assert f"parameter '{name}'" in result.stderr


def test_a_missing_bag_exits_2(tmp_path: Path, ros_domain: int) -> None:
    result = subprocess.run([sys.executable, "-m", "hydro_bag.player_node",
                             "--ros-args", "-p", f"bag:={tmp_path / 'nope'}"],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "does not exist" in result.stderr
