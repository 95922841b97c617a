"""``hydro topic list|echo|hz`` against a publisher process, and the message formatter.

The publisher child publishes a JointState and a FluidPressure at 1 kHz (stamps
``k * 1 ms``) on the test's ``ROS_DOMAIN_ID`` until the ``publisher`` fixture stops it by
pid; the ``hydro`` commands run as child processes, like a user runs them.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from hydro_experiments.commands.topic import hz_stats, message_to_plain, message_to_yaml

RATE_HZ = 1000.0

PUBLISHER = r'''
"""Publish /hydro/valve/spool (JointState) and /hydro/chamber_a/pressure at 1 kHz, forever."""
import time
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from hydro_msgs_py import interface as hi

rclpy.init()
node = Node("test_publisher")
msgs = hi.Messages()
spool = node.create_publisher(JointState, hi.SPOOL_POSITION, hi.DATA_QOS)
pressure = node.create_publisher(FluidPressure, hi.PRESSURE_A, hi.DATA_QOS)
print("ready", flush=True)
t0 = time.monotonic_ns()
k = 0
try:
    while True:
        wait = t0 + k * 1_000_000 - time.monotonic_ns()
        if wait > 0:
            time.sleep(wait * 1e-9)
        spool.publish(msgs.spool(k * hi.SAMPLE_PERIOD_NS, 2.5))
        pressure.publish(msgs.pressure(k * hi.SAMPLE_PERIOD_NS, 3.0))
        k += 1
except KeyboardInterrupt:
    pass
'''


@pytest.fixture
def publisher(tmp_path: Path, ros_domain: int) -> Iterator[subprocess.Popen[bytes]]:
    """The publisher process (once its publishers exist), stopped by pid at the end."""
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    out = tmp_path / "publisher.out"
    with open(out, "wb") as f:
        proc = subprocess.Popen([sys.executable, str(script)], stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while b"ready" not in out.read_bytes():
            assert proc.poll() is None and time.monotonic() < deadline, out.read_bytes()
            time.sleep(0.02)
        yield proc
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def _hydro(*argv: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hydro_experiments.cli", *argv],
                          capture_output=True, text=True, timeout=timeout)


# ------------------------------------------------------------------ graph (processes)

@pytest.mark.graph
def test_list_shows_the_topics_with_types(publisher: subprocess.Popen[bytes]) -> None:
    # Discovery usually takes 0.1 s, now and then up to ~3 s: spin long enough.
    result = _hydro("topic", "list", "-t", "--spin-time", "3.5")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "/hydro/valve/spool [sensor_msgs/msg/JointState]" in lines
    assert "/hydro/chamber_a/pressure [sensor_msgs/msg/FluidPressure]" in lines


@pytest.mark.graph
def test_list_verbose_counts_publishers(publisher: subprocess.Popen[bytes]) -> None:
    result = _hydro("topic", "list", "-v", "--spin-time", "3.5")
    assert result.returncode == 0, result.stderr
    line = next(x for x in result.stdout.splitlines() if x.startswith("/hydro/valve/spool "))
    assert "1 publisher, 0 subscribers" in line


@pytest.mark.graph
def test_echo_once_prints_one_message_as_yaml(publisher: subprocess.Popen[bytes]) -> None:
    result = _hydro("topic", "echo", "/hydro/valve/spool", "--once")
    assert result.returncode == 0, result.stderr
    docs = [d for d in result.stdout.split("---") if d.strip()]
    assert len(docs) == 1
    msg = yaml.safe_load(docs[0])
    assert msg["header"]["frame_id"] == "cylinder"
    assert msg["header"]["stamp"]["nanosec"] % 1_000_000 == 0  # on the 1 kHz grid
    assert (msg["name"], msg["position"], msg["velocity"]) == (["servo_valve"], [2.5], [])


@pytest.mark.graph
def test_echo_count_stops_after_n_messages(publisher: subprocess.Popen[bytes]) -> None:
    result = _hydro("topic", "echo", "/hydro/chamber_a/pressure", "--count", "3")
    assert result.returncode == 0, result.stderr
    docs = [yaml.safe_load(d) for d in result.stdout.split("---") if d.strip()]
    assert len(docs) == 3
    np.testing.assert_allclose([d["fluid_pressure"] for d in docs], 3.0e6 + 101325.0,
                               rtol=1e-12)


@pytest.mark.graph
def test_hz_reports_the_rate_of_a_live_topic(publisher: subprocess.Popen[bytes]) -> None:
    # what arrives is reported; the rate a loaded machine delivers is not asserted (the
    # computation is test_hz_stats_of_a_regular_series, on known stamps)
    result = _hydro("topic", "hz", "/hydro/valve/spool", "--duration", "2", "--window",
                    "1000")
    assert result.returncode == 0, result.stderr
    rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", result.stdout)]
    assert rates, result.stdout
    assert all(0 < r for r in rates)
    assert re.search(r"min: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: \d+",
                     result.stdout)


@pytest.mark.graph
@pytest.mark.parametrize("action", ["echo", "hz"])
def test_a_topic_without_publisher_is_an_error(ros_domain: int, action: str) -> None:
    result = _hydro("topic", action, "/hydro/nothing", "--timeout", "1")
    assert result.returncode == 2
    assert "error: topic '/hydro/nothing' does not exist" in result.stderr


# ------------------------------------------------------------------ formatting (pure)

def test_message_to_plain_keeps_field_order_and_converts_arrays() -> None:
    msg = JointState(name=["rod"], position=[0.25], velocity=[], effort=[1.0, 2.0])
    msg.header.frame_id = "cylinder"
    plain = message_to_plain(msg)
    assert list(plain) == ["header", "name", "position", "velocity", "effort"]
    assert plain["effort"] == [1.0, 2.0] and plain["velocity"] == []


def test_message_to_yaml_renders_byte_fields_as_numbers() -> None:
    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name="hydro/plant", message="ok",
                              values=[KeyValue(key="k", value="1")])
    text = message_to_yaml(DiagnosticArray(status=[status]))
    back = yaml.safe_load(text)
    assert back["status"][0]["level"] == 1
    assert back["status"][0]["values"] == [{"key": "k", "value": "1"}]


def test_hz_stats_of_a_regular_series() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(1_000_000 + rng.integers(-1000, 1000, size=501))
    stats = hz_stats(t)
    assert stats is not None and stats["window"] == 500
    np.testing.assert_allclose(stats["rate"], 1000.0, rtol=1e-3)
    assert stats["min"] >= 0.000999 and stats["max"] <= 0.001001
    assert hz_stats(t[:1]) is None
