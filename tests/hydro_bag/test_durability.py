"""What survives a killed recorder or a full disk, and what reindex recovers.

The recorder stand-ins run as child processes (``sys.executable -c``); the ``spawn``
fixture kills every one it started, by pid, also when a test fails.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import Reader

from hydro_bag import BagWriter, check_stamps, jazzy_typestore, reindex

TS = jazzy_typestore()
JS, FP = "sensor_msgs/msg/JointState", "sensor_msgs/msg/FluidPressure"
T0 = 1_700_000_000_000_000_000  # [ns]
PERIOD = 1_000_000  # [ns]

# The messages every writer below sends, in order: message i is (topic, log time, bytes).
MESSAGES = """
import numpy as np
from hydro_bag import jazzy_typestore
TS = jazzy_typestore()
T0, PERIOD = 1_700_000_000_000_000_000, 1_000_000

def _header(ns, frame):
    t = TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return TS.types["std_msgs/msg/Header"](stamp=t, frame_id=frame)

def message(i):
    k = i // 2
    if i % 2 == 0:
        m = TS.types["sensor_msgs/msg/JointState"](
            header=_header(T0 + k * PERIOD, ""), name=["cylinder"],
            position=np.array([1e-6 * k]), velocity=np.array([0.0]),
            effort=np.array([], dtype=np.float64))
        return "/joint_states", T0 + k * PERIOD, bytes(TS.serialize_cdr(
            m, "sensor_msgs/msg/JointState"))
    m = TS.types["sensor_msgs/msg/FluidPressure"](
        header=_header(T0 + k * PERIOD, "a"), fluid_pressure=1e5 + k, variance=0.0)
    return "/pressure_a", T0 + k * PERIOD + 1, bytes(TS.serialize_cdr(
        m, "sensor_msgs/msg/FluidPressure"))
"""
_ns: dict[str, Any] = {}
exec(MESSAGES, _ns)  # noqa: S102 - the same definition the children run
message: Callable[[int], tuple[str, int, bytes]] = _ns["message"]

RECORDER = MESSAGES + """
import sys, time
from hydro_bag import BagWriter
path, flush_every, progress = sys.argv[1], int(sys.argv[2]), sys.argv[3]
with open(progress, "a") as out, BagWriter(path, flush_every=flush_every,
                                           flush_period_ns=10**15) as w:
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    w.add_topic("/pressure_a", "sensor_msgs/msg/FluidPressure")
    reported = 0
    for i in range(2_000_000):
        w.write(*message(i))
        if w.messages_flushed != reported:
            reported = w.messages_flushed
            out.write(f"{reported}\\n")
            out.flush()
    time.sleep(3600)  # never reached in the test: it is killed long before
"""

FULL_DISK = MESSAGES + """
import json, resource, signal, sys
from hydro_bag import BagError, BagWriter
path, flush_every, limit = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # write() then fails with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
w = BagWriter(path, flush_every=flush_every, flush_period_ns=10**15)
result = {"error": None}
try:
    with w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        w.add_topic("/pressure_a", "sensor_msgs/msg/FluidPressure")
        for i in range(1_000_000):
            w.write(*message(i))
except BagError as err:
    result["error"] = str(err)
result.update(written=w.messages_written, flushed=w.messages_flushed)
print(json.dumps(result))
"""


@pytest.fixture
def spawn() -> Iterator[Callable[..., subprocess.Popen[bytes]]]:
    """Start child processes; every one still running at the end is killed by pid."""
    procs: list[subprocess.Popen[bytes]] = []

    def start(*args: str, **kwargs: Any) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(args, **kwargs)
        procs.append(proc)
        return proc

    try:
        yield start
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)


def _wait_for_flushed(progress: Path, target: int, proc: subprocess.Popen[bytes],
                      timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"recorder exited early with {proc.returncode}")
        lines = progress.read_text().split("\n")[:-1] if progress.exists() else []
        if lines and int(lines[-1]) >= target:
            return
        time.sleep(0.005)
    pytest.fail(f"recorder did not flush {target} messages in {timeout} s")


def _read_rosbags(bag: Path) -> list[tuple[str, int, bytes]]:
    with Reader(bag) as r:
        return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]


def _read_mcap(bag: Path) -> list[tuple[str, int, bytes]]:
    (path,) = bag.glob("*.mcap")
    with path.open("rb") as f:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]


def _killed_bag(tmp_path: Path, spawn: Callable[..., subprocess.Popen[bytes]],
                flush_every: int, target: int) -> tuple[Path, int]:
    """Run the recorder, SIGKILL it after ``target`` flushed messages; (bag, flushed)."""
    bag, progress = tmp_path / "run", tmp_path / "progress.txt"
    proc = spawn(sys.executable, "-c", RECORDER, str(bag), str(flush_every), str(progress))
    _wait_for_flushed(progress, target, proc)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == -signal.SIGKILL
    flushed = max(int(x) for x in progress.read_text().split())
    return bag, flushed


def test_sigkill_loses_nothing_that_was_flushed(tmp_path: Path, spawn: Any) -> None:
    bag, flushed = _killed_bag(tmp_path, spawn, flush_every=100, target=3000)
    assert not (bag / "metadata.yaml").exists()
    report = reindex(bag)
    got = _read_rosbags(bag)
    assert len(got) >= flushed
    assert got == [message(i) for i in range(len(got))]
    # Only whole flushes reach the file (plus what is salvaged from a cut chunk).
    assert (len(got) - report.salvaged_messages) % 100 == 0
    assert report.message_count == len(got)


def test_sigkilled_bag_opens_in_mcap_after_reindex(tmp_path: Path, spawn: Any) -> None:
    bag, flushed = _killed_bag(tmp_path, spawn, flush_every=64, target=1000)
    reindex(bag)
    got = _read_mcap(bag)
    assert len(got) >= flushed
    assert got == [message(i) for i in range(len(got))]


def test_stamps_of_a_sigkilled_bag_have_no_gap_after_reindex(tmp_path: Path,
                                                             spawn: Any) -> None:
    bag, flushed = _killed_bag(tmp_path, spawn, flush_every=50, target=2000)
    reindex(bag)
    with Reader(bag) as r:
        conns = [c for c in r.connections if c.topic == "/joint_states"]
        stamps = np.array([t for _, t, _ in r.messages(connections=conns)])
    report = check_stamps(stamps)
    assert report.ok
    assert report.n_samples >= flushed // 2


def test_full_disk_gives_a_clear_error_and_a_recoverable_bag(tmp_path: Path,
                                                            spawn: Any) -> None:
    bag, limit = tmp_path / "run", 150_000
    proc = spawn(sys.executable, "-c", FULL_DISK, str(bag), "50", str(limit),
                 stdout=subprocess.PIPE)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0
    result = json.loads(out)
    assert result["error"] is not None
    assert f"'{bag}'" in result["error"]
    assert "EFBIG" in result["error"] and "hydro bag reindex" in result["error"]
    assert (bag / "run.mcap").stat().st_size <= limit
    assert result["flushed"] > 0
    reindex(bag)
    got = _read_rosbags(bag)
    assert result["flushed"] <= len(got) <= result["written"]
    assert got == [message(i) for i in range(len(got))]
    assert _read_mcap(bag) == got


def _complete_bag(tmp_path: Path, n: int, flush_every: int) -> tuple[Path, bytes]:
    src = tmp_path / "src"
    with BagWriter(src, flush_every=flush_every, flush_period_ns=10**15) as w:
        w.add_topic("/joint_states", JS)
        w.add_topic("/pressure_a", FP)
        for i in range(n):
            w.write(*message(i))
    return src, (src / "src.mcap").read_bytes()


@pytest.mark.parametrize("fraction", [0.05, 0.33, 0.5, 0.77, 0.999])
def test_reindex_of_a_file_cut_anywhere_recovers_a_prefix(tmp_path: Path,
                                                          fraction: float) -> None:
    _, data = _complete_bag(tmp_path, 400, flush_every=40)
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: int(len(data) * fraction)])
    report = reindex(cut)
    got = _read_rosbags(cut)
    assert got == [message(i) for i in range(len(got))]
    assert report.bytes_dropped < len(data) * 0.1
    assert report.bytes_total == int(len(data) * fraction)


def test_every_complete_chunk_before_the_cut_is_recovered(tmp_path: Path) -> None:
    src, data = _complete_bag(tmp_path, 400, flush_every=40)
    with (src / "src.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    # Cut the file just inside the 5th chunk's compressed data length field.
    fifth = chunks[4]
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: fifth.chunk_start_offset + 9 + 40])
    report = reindex(cut)
    assert report.message_count == 4 * 40
    assert report.salvaged_messages == 0


def test_messages_of_a_cut_chunk_are_salvaged(tmp_path: Path) -> None:
    _, data = _complete_bag(tmp_path, 400, flush_every=1000)  # one 40 kB chunk
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 2])
    report = reindex(cut)
    got = _read_rosbags(cut)
    assert report.salvaged_messages == len(got) > 100
    assert got == [message(i) for i in range(len(got))]


def test_reindex_of_a_closed_bag_changes_no_message(tmp_path: Path) -> None:
    src, _ = _complete_bag(tmp_path, 120, flush_every=25)
    before = _read_rosbags(src)
    report = reindex(src, out=tmp_path / "copy")
    assert report.was_complete and report.bytes_dropped == 0
    assert _read_rosbags(tmp_path / "copy") == before
    assert _read_rosbags(src) == before


def test_reindex_keeps_the_original_file_when_asked(tmp_path: Path) -> None:
    _, data = _complete_bag(tmp_path, 50, flush_every=10)
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[:-300])
    report = reindex(cut, keep_original=True)
    assert report.original == cut / "cut.mcap.orig"
    assert (cut / "cut.mcap.orig").read_bytes() == data[:-300]
    assert not list(cut.glob(".reindex-*"))


def test_zero_filled_tail_is_dropped(tmp_path: Path) -> None:
    _, data = _complete_bag(tmp_path, 100, flush_every=10)
    src = tmp_path / "src"
    with (src / "src.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    end_of_data = max(c.chunk_start_offset + c.chunk_length + c.message_index_length
                      for c in summary.chunk_indexes)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad.mcap").write_bytes(data[:end_of_data] + bytes(8192))
    report = reindex(bad)
    assert report.message_count == 100
    assert report.bytes_dropped == 8192


def test_reindex_reads_lz4_chunks_of_another_mcap_writer(tmp_path: Path) -> None:
    # What `ros2 bag record -s mcap` writes with chunk compression: lz4 chunks with CRCs,
    # schemas and channels in the ros2 profile, QoS as a YAML string.
    qos_yaml = ("- history: keep_last\n  depth: 10\n  reliability: best_effort\n"
                "  durability: volatile\n  deadline: {sec: 0, nsec: 0}\n"
                "  lifespan: {sec: 0, nsec: 0}\n  liveliness: automatic\n"
                "  liveliness_lease_duration: {sec: 0, nsec: 0}\n"
                "  avoid_ros_namespace_conventions: false")
    bag = tmp_path / "foreign"
    bag.mkdir()
    path = bag / "foreign_0.mcap"
    with path.open("wb") as f:
        mw = McapWriter(f, chunk_size=4096, compression=CompressionType.LZ4)
        mw.start(profile="ros2", library="test")
        schema = mw.register_schema(FP, "ros2msg",
                                    TS.generate_msgdef(FP, ros_version=2)[0].encode())
        channel = mw.register_channel("/pressure_a", "cdr", schema,
                                      {"offered_qos_profiles": qos_yaml})
        sent = [message(2 * k + 1) for k in range(300)]
        for _, t, data in sent:
            mw.add_message(channel, t, data, t)
        mw.finish()
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    # Cut inside the 4th chunk: the first three (messages before its start time) survive.
    path.write_bytes(path.read_bytes()[: chunks[3].chunk_start_offset + 100])
    report = reindex(bag)
    got = _read_rosbags(bag)
    assert got == [m for m in sent if m[1] < chunks[3].message_start_time]
    assert report.message_count == len(got) > 0
    assert any("compressed (lz4)" in p for p in report.problems)
    with Reader(bag) as r:
        (conn,) = r.connections
    assert isinstance(conn.ext, ConnectionExtRosbag2)
    assert conn.ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
    assert conn.digest == TS.hash_rihs01(FP)


def test_recorder_killed_before_its_first_flush_leaves_an_empty_valid_bag(
        tmp_path: Path, spawn: Any) -> None:
    bag = tmp_path / "run"
    script = ("import os, signal, sys\n"
              "from hydro_bag import BagWriter\n"
              "w = BagWriter(sys.argv[1]); w.open()\n"
              "w.add_topic('/pressure_a', 'sensor_msgs/msg/FluidPressure')\n"
              "os.kill(os.getpid(), signal.SIGKILL)\n")
    proc = spawn(sys.executable, "-c", script, str(bag))
    assert proc.wait(timeout=60) == -signal.SIGKILL
    report = reindex(bag)
    assert report.message_count == 0
    assert _read_rosbags(bag) == [] and _read_mcap(bag) == []
