"""recorder_node against a real publisher process: completeness, SIGINT, SIGKILL, disk full.

Every process runs on the test's private ``ROS_DOMAIN_ID`` (``ros_domain``) and is
stopped by pid in the ``spawn`` fixture, also when the test fails. The publisher child
waits until the recorder's subscriptions are matched, publishes ``n`` samples at 1 kHz
(stamps ``k * 1 ms``) and then stays alive (so reliable delivery can finish) until the
fixture stops it. The recorder logs its written/flushed counts (``status_period``), which
is how a test knows what it holds.
"""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hydro_bag import bag_info, check_stamps, read_arrays
from hydro_experiments.cli import main as hydro
from hydro_experiments.launch import stop_processes
from hydro_msgs_py import interface as hi

pytestmark = pytest.mark.graph

PERIOD = 1_000_000  # [ns]
TOPICS = {"/hydro/rod/position": "JointState", "/hydro/chamber_a/pressure": "FluidPressure",
          "/hydro/pump/speed": "JointState"}

PUBLISHER = r'''
"""Publish cfg["n"] samples at 1 kHz (stamps k * 1 ms) once cfg["wait_for"] are subscribed."""
import json, sys, time
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, JointState
from hydro_msgs_py import interface as hi

cfg = json.loads(sys.argv[1])
rclpy.init()
node = Node("test_publisher")
msgs = hi.Messages()
pubs = {topic: (kind, node.create_publisher(
            FluidPressure if kind == "FluidPressure" else JointState, topic, hi.DATA_QOS))
        for topic, kind in cfg["topics"].items()}
deadline = time.monotonic() + 20
while any(pubs[t][1].get_subscription_count() < 1 for t in cfg["wait_for"]):
    if time.monotonic() > deadline:
        sys.exit("publisher: no subscribers")
    time.sleep(0.005)
t0 = time.monotonic_ns()
for k in range(cfg["n"]):
    wait = t0 + k * 1_000_000 - time.monotonic_ns()
    if wait > 0:
        time.sleep(wait * 1e-9)
    ns = k * hi.SAMPLE_PERIOD_NS
    for kind, p in pubs.values():
        p.publish(msgs.pressure(ns, 1.0 + 1e-3 * k) if kind == "FluidPressure"
                  else msgs.spool(ns, 1e-3 * k))
print("published", flush=True)
try:
    while True:
        time.sleep(0.1)
except KeyboardInterrupt:
    pass
'''


@pytest.fixture
def spawn(tmp_path: Path, ros_domain: int) -> Iterator[Callable[..., subprocess.Popen[bytes]]]:
    """Start child processes (output to files); every one still running is stopped by pid.

    ``start(name, *argv)`` writes stdout/stderr to ``tmp_path / name.out|err``.
    """
    procs: list[subprocess.Popen[bytes]] = []

    def start(name: str, *argv: str, **kwargs: Any) -> subprocess.Popen[bytes]:
        with open(tmp_path / f"{name}.out", "wb") as out, \
                open(tmp_path / f"{name}.err", "wb") as err:
            proc = subprocess.Popen(argv, stdout=out, stderr=err, start_new_session=True,
                                    **kwargs)
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        stop_processes(procs, timeout=10.0)


def _publisher(spawn: Callable[..., subprocess.Popen[bytes]], tmp_path: Path, n: int,
               topics: dict[str, str] = TOPICS, *, wait_for: list[str] | None = None
               ) -> subprocess.Popen[bytes]:
    """Publish ``n`` samples on ``topics`` once ``wait_for`` (default all) are subscribed."""
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    cfg = {"n": n, "topics": topics, "wait_for": list(topics) if wait_for is None
           else wait_for}
    return spawn("publisher", sys.executable, str(script), json.dumps(cfg))


def _recorder(spawn: Callable[..., subprocess.Popen[bytes]], bag: Path, *params: str,
              **kwargs: Any) -> subprocess.Popen[bytes]:
    return spawn("recorder", sys.executable, "-m", "hydro_bag.recorder_node",
                 "--ros-args", "-p", f"bag:={bag}", "-p", "status_period:=0.05", *params,
                 **kwargs)


_STATUS = re.compile(rb"status: (\d+) messages written, (\d+) flushed")


def _status(err: Path) -> tuple[int, int]:
    """The recorder's last logged (written, flushed) counts; (0, 0) before the first."""
    found = _STATUS.findall(err.read_bytes()) if err.exists() else []
    return (int(found[-1][0]), int(found[-1][1])) if found else (0, 0)


def _wait_until(done: Callable[[], bool], what: str, proc: subprocess.Popen[bytes],
                timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        if proc.poll() is not None:
            pytest.fail(f"{what}: the process exited with {proc.returncode}")
        if time.monotonic() > deadline:
            pytest.fail(f"{what}: not within {timeout} s")
        time.sleep(0.02)


def _assert_complete_grid(bag: Path, topics: dict[str, str], n: int) -> None:
    arrays = read_arrays(bag, list(topics))
    for topic in topics:
        stamps = arrays[topic].stamp
        assert stamps is not None
        report = check_stamps(stamps, first_ns=0, last_ns=(n - 1) * PERIOD)
        assert report.ok and report.n_samples == n, (topic, report.to_dict())


@pytest.mark.parametrize("executor", ["events", "single"])
def test_every_message_is_in_the_bag_after_sigint(tmp_path: Path, spawn: Any,
                                                  executor: str) -> None:
    n = 600
    bag = tmp_path / "bag"
    rec = _recorder(spawn, bag, "-p", f"executor:={executor}",
                    "-p", f"stats_file:={tmp_path / 'stats.json'}")
    _publisher(spawn, tmp_path, n)
    _wait_until(lambda: _status(tmp_path / "recorder.err")[0] >= n * len(TOPICS),
                "recorder receiving every message", rec)
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=10) == 0
    info = bag_info(bag)  # metadata.yaml is complete: the reader needs it
    assert info.message_count == n * len(TOPICS)
    assert {t.name: t.message_count for t in info.topics} == {t: n for t in TOPICS}
    _assert_complete_grid(bag, TOPICS, n)
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert {t: s["messages"] for t, s in stats["topics"].items()} == {t: n for t in TOPICS}


def test_the_bag_keeps_the_offered_qos(tmp_path: Path, spawn: Any) -> None:
    bag = tmp_path / "bag"
    rec = _recorder(spawn, bag)
    _publisher(spawn, tmp_path, 50)
    _wait_until(lambda: _status(tmp_path / "recorder.err")[0] >= 50 * len(TOPICS),
                "recorder receiving every message", rec)
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=10) == 0
    # Discovery carries reliability and durability; history and depth stay "unknown".
    offered = (hi.DATA_QOS.reliability.name, hi.DATA_QOS.durability.name)
    for topic in bag_info(bag).topics:
        assert [(q.reliability.name, q.durability.name) for q in topic.qos] == [offered], \
            topic.name


def test_discovers_other_hydro_topics_only(tmp_path: Path, spawn: Any) -> None:
    n = 200
    topics = {"/hydro/test/extra": "JointState"}
    bag = tmp_path / "bag"
    rec = _recorder(spawn, bag)
    _publisher(spawn, tmp_path, n, {**topics, "/elsewhere/extra": "JointState"},
               wait_for=list(topics))
    _wait_until(lambda: _status(tmp_path / "recorder.err")[0] >= n,
                "recorder receiving the discovered topic", rec)
    rec.send_signal(signal.SIGINT)
    assert rec.wait(timeout=10) == 0
    assert {t.name for t in bag_info(bag).topics} == set(topics)
    _assert_complete_grid(bag, topics, n)


def test_sigkill_keeps_everything_flushed_for_reindex(tmp_path: Path, spawn: Any) -> None:
    bag = tmp_path / "bag"
    rec = _recorder(spawn, bag, "-p", "flush_period:=0.05")
    _publisher(spawn, tmp_path, 4000)
    _wait_until(lambda: _status(tmp_path / "recorder.err")[1] >= 1500,
                "recorder flushing 1500 messages", rec)
    flushed = _status(tmp_path / "recorder.err")[1]
    os.kill(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    assert not (bag / "metadata.yaml").exists()
    assert hydro(["bag", "reindex", str(bag)]) == 0
    info = bag_info(bag)
    assert info.message_count >= flushed
    arrays = read_arrays(bag)
    for topic, a in arrays.items():  # what survives is a gap-free start of each topic
        assert a.stamp is not None
        np.testing.assert_array_equal(a.stamp, np.arange(len(a)) * PERIOD, err_msg=topic)


def _limit_file_size() -> None:
    # Python ignores SIGXFSZ, so a write beyond the limit fails with EFBIG: a full disk.
    resource.setrlimit(resource.RLIMIT_FSIZE, (256 * 1024, 256 * 1024))


def test_write_error_stops_recording_and_leaves_a_recoverable_bag(tmp_path: Path,
                                                                  spawn: Any) -> None:
    bag = tmp_path / "bag"
    rec = _recorder(spawn, bag, "-p", f"stats_file:={tmp_path / 'stats.json'}",
                    preexec_fn=_limit_file_size)
    _publisher(spawn, tmp_path, 5000)
    assert rec.wait(timeout=20) == 1
    err = (tmp_path / "recorder.err").read_text()
    assert "EFBIG" in err and f"hydro bag reindex {bag}" in err
    flushed = json.loads((tmp_path / "stats.json").read_text())["messages_flushed"]
    assert flushed > 0
    assert hydro(["bag", "reindex", str(bag)]) == 0
    assert bag_info(bag).message_count >= flushed


@pytest.mark.parametrize("params", [("-p", "bag:=''")], ids=["empty"])
def test_bag_is_required(ros_domain: int, params: tuple[str, ...]) -> None:
    result = subprocess.run([sys.executable, "-m", "hydro_bag.recorder_node",
                             "--ros-args", *params], capture_output=True, text=True,
                            timeout=30)
    assert result.returncode == 2
    assert "parameter 'bag'" in result.stderr


def test_an_existing_bag_is_not_overwritten(tmp_path: Path, ros_domain: int) -> None:
    (tmp_path / "bag").mkdir()
    result = subprocess.run([sys.executable, "-m", "hydro_bag.recorder_node",
                             "--ros-args", "-p", f"bag:={tmp_path / 'bag'}"],
                            capture_output=True, text=True, timeout=30)
    assert result.returncode == 2
    assert "exists" in result.stderr
