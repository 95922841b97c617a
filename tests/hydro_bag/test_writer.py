"""BagWriter: round trip through rosbags and mcap, metadata.yaml, flushing, write errors."""

from __future__ import annotations

import errno
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from hydro_bag import (
    BagError,
    BagWriter,
    jazzy_typestore,
    qos_fields,
    qos_profile,
)
from hydro_plant.errors import HydroError, ParameterError

TS = jazzy_typestore()
JS, FP = "sensor_msgs/msg/JointState", "sensor_msgs/msg/FluidPressure"
T0 = 1_700_000_000_000_000_000  # [ns]
PERIOD = 1_000_000  # [ns]


def _header(ns: int, frame: str = "") -> Any:
    t = TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return TS.types["std_msgs/msg/Header"](stamp=t, frame_id=frame)


def joint_state(k: int) -> bytes:
    msg = TS.types[JS](header=_header(T0 + k * PERIOD), name=["cylinder", "pump_2"],
                       position=np.array([1e-3 * k, 0.5]), velocity=np.array([0.1, -0.2 * k]),
                       effort=np.array([], dtype=np.float64))
    return bytes(TS.serialize_cdr(msg, JS))


def fluid_pressure(k: int) -> bytes:
    msg = TS.types[FP](header=_header(T0 + k * PERIOD, "chamber_a"),
                       fluid_pressure=101325.0 + 1e3 * k, variance=0.0)
    return bytes(TS.serialize_cdr(msg, FP))


def write_bag(path: Path, n: int, **options: Any) -> list[tuple[str, int, bytes]]:
    """Write n JointState and n FluidPressure messages; return (topic, log time, bytes)."""
    sent = []
    with BagWriter(path, **options) as w:
        w.add_topic("/joint_states", JS, qos=[qos_profile(reliability="best_effort", depth=5)])
        w.add_topic("/pressure_a", FP)
        for k in range(n):
            for topic, data in (("/joint_states", joint_state(k)),
                                ("/pressure_a", fluid_pressure(k))):
                t = T0 + k * PERIOD + 20_000
                w.write(topic, t, data)
                sent.append((topic, t, data))
    return sent


def test_rosbags_reads_back_every_message_byte_for_byte(tmp_path: Path) -> None:
    sent = write_bag(tmp_path / "b", 300, flush_every=64)
    with Reader(tmp_path / "b") as r:
        got = [(c.topic, t, bytes(d)) for c, t, d in r.messages()]
    assert got == sent


def test_mcap_seeking_reader_reads_back_every_message_byte_for_byte(tmp_path: Path) -> None:
    sent = write_bag(tmp_path / "b", 300, flush_every=64)
    with (tmp_path / "b" / "b.mcap").open("rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        got = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages()]
    assert got == sent


def test_metadata_yaml_has_counts_times_storage_and_version(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", 50)
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["b.mcap"]
    assert info["message_count"] == 100
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0 + 20_000
    assert info["duration"]["nanoseconds"] == 49 * PERIOD
    counts = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
              for t in info["topics_with_message_count"]}
    assert counts == {"/joint_states": (JS, 50), "/pressure_a": (FP, 50)}
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes["/joint_states"] == TS.hash_rihs01(JS)


def test_offered_qos_is_in_metadata_yaml_and_in_the_mcap_channel(tmp_path: Path) -> None:
    write_bag(tmp_path / "b", 3)
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    topic = meta["rosbag2_bagfile_information"]["topics_with_message_count"][0]
    (profile,) = topic["topic_metadata"]["offered_qos_profiles"]
    assert (profile["reliability"], profile["history"], profile["depth"]) == (
        "best_effort", "keep_last", 5)
    with (tmp_path / "b" / "b.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    channel = next(c for c in summary.channels.values() if c.topic == "/joint_states")
    (stored,) = yaml.safe_load(channel.metadata["offered_qos_profiles"])
    assert (stored["reliability"], stored["depth"]) == ("best_effort", 5)


@pytest.mark.parametrize("n, flush_every, chunks", [(100, 10, 10), (100, 30, 4), (5, 1000, 1)])
def test_one_chunk_per_flush(tmp_path: Path, n: int, flush_every: int, chunks: int) -> None:
    with BagWriter(tmp_path / "b", flush_every=flush_every, flush_period_ns=10**15) as w:
        w.add_topic("/joint_states", JS)
        for k in range(n):
            w.write("/joint_states", T0 + k * PERIOD, joint_state(k))
    with (tmp_path / "b" / "b.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) == chunks


def test_messages_larger_than_a_rosbags_chunk_give_no_empty_chunk(tmp_path: Path) -> None:
    # rosbags closes a chunk itself once it exceeds 1 MiB; the flush after it must not
    # write an empty chunk (start time 2**63-1 > end time 0) into the index.
    big = bytes(TS.serialize_cdr(TS.types["std_msgs/msg/String"](data="x" * 1_200_000),
                                 "std_msgs/msg/String"))
    with BagWriter(tmp_path / "b", flush_every=1) as w:
        w.add_topic("/big", "std_msgs/msg/String")
        for k in range(3):
            w.write("/big", T0 + k * PERIOD, big)
    with (tmp_path / "b" / "b.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) == 3
    assert all(c.message_start_time <= c.message_end_time for c in summary.chunk_indexes)


def test_flushed_counter_lags_written_by_less_than_flush_every(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b", flush_every=7, flush_period_ns=10**15) as w:
        w.add_topic("/joint_states", JS)
        for k in range(50):
            w.write("/joint_states", T0 + k * PERIOD, joint_state(k))
            assert w.messages_flushed == (k + 1) // 7 * 7
        assert w.messages_written == 50
        assert w.flushed_per_topic() == {"/joint_states": 49}
    assert w.messages_flushed == 50


def test_flush_period_flushes_on_write_and_on_flush_if_due(tmp_path: Path) -> None:
    now = [0]
    with BagWriter(tmp_path / "b", flush_every=10**6, flush_period_ns=100,
                   clock=lambda: now[0]) as w:
        w.add_topic("/joint_states", JS)
        w.write("/joint_states", T0, joint_state(0))
        assert w.messages_flushed == 0
        now[0] = 99
        assert not w.flush_if_due()
        now[0] = 100
        assert w.flush_if_due()
        assert w.messages_flushed == 1
        w.write("/joint_states", T0 + PERIOD, joint_state(1))
        now[0] = 250
        w.write("/joint_states", T0 + 2 * PERIOD, joint_state(2))
        assert w.messages_flushed == 3


def test_writes_from_two_threads_are_all_recorded(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b", flush_every=13) as w:
        w.add_topic("/joint_states", JS)
        w.add_topic("/pressure_a", FP)

        def pump(topic: str, make: Any) -> None:
            for k in range(500):
                w.write(topic, T0 + k * PERIOD, make(k))

        threads = [threading.Thread(target=pump, args=("/joint_states", joint_state)),
                   threading.Thread(target=pump, args=("/pressure_a", fluid_pressure))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    with Reader(tmp_path / "b") as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts == {"/joint_states": 500, "/pressure_a": 500}


def test_leaving_the_block_by_an_exception_still_closes_the_bag(tmp_path: Path) -> None:
    with pytest.raises(KeyboardInterrupt), BagWriter(tmp_path / "b") as w:
        w.add_topic("/joint_states", JS)
        w.write("/joint_states", T0, joint_state(0))
        raise KeyboardInterrupt
    with Reader(tmp_path / "b") as r:
        assert r.message_count == 1


class _FailingFile:
    """A file object that fails with ``err`` once ``budget`` bytes have been written."""

    def __init__(self, f: Any, budget: int, err: int) -> None:
        self._f, self._left, self._err = f, budget, err

    def write(self, data: Any) -> int:
        n = len(memoryview(data).cast("B"))
        if n > self._left:
            raise OSError(self._err, "injected")
        self._left -= n
        return self._f.write(data)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


@pytest.mark.parametrize("err, text", [(errno.ENOSPC, "ENOSPC.*disk full"),
                                       (errno.EFBIG, "EFBIG.*file size limit")])
def test_write_error_raises_bag_error_with_path_and_reason(tmp_path: Path, err: int,
                                                           text: str) -> None:
    w = BagWriter(tmp_path / "b", flush_every=10)
    w.open()
    w.add_topic("/joint_states", JS)
    storage = w._storage  # white box: make the MCAP file fail after 5 kB
    assert storage is not None
    storage.bio = _FailingFile(storage.bio, 5_000, err)  # type: ignore[assignment]
    with pytest.raises(BagError, match=f"'{tmp_path / 'b'}'.*{text}.*hydro bag reindex"):
        for k in range(10_000):
            w.write("/joint_states", T0 + k * PERIOD, joint_state(k))
    assert isinstance(w.error, HydroError)
    with pytest.raises(BagError, match="read-only after an earlier error"):
        w.write("/joint_states", T0, joint_state(0))
    w.close()
    assert not (tmp_path / "b" / "metadata.yaml").exists()


def test_unknown_topic_is_refused(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/joint_states", JS)
        with pytest.raises(BagError, match=r"'/pressure_b' was not added.*\['/joint_states'\]"):
            w.write("/pressure_b", T0, fluid_pressure(0))


@pytest.mark.parametrize("t", [1.5e18, -1, 2**63])
def test_log_time_must_be_a_non_negative_int64(tmp_path: Path, t: Any) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/joint_states", JS)
        with pytest.raises(BagError, match="log time"):
            w.write("/joint_states", t, joint_state(0))
        w.write("/joint_states", np.int64(T0), joint_state(0))
        assert w.messages_written == 1


def test_unknown_message_type_is_refused(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w, pytest.raises(BagError, match="hydro_msgs/msg/Nope"):
        w.add_topic("/x", "hydro_msgs/msg/Nope")


def test_existing_bag_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "b").mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "b").open()


@pytest.mark.parametrize("option", [{"flush_every": 0}, {"flush_every": 1.5},
                                    {"flush_period_ns": -1}])
def test_flush_options_are_validated(tmp_path: Path, option: dict[str, Any]) -> None:
    with pytest.raises(ParameterError, match=next(iter(option))):
        BagWriter(tmp_path / "b", **option)


def test_qos_profile_round_trips_through_qos_fields() -> None:
    infinite = 2**63 - 1
    q = qos_profile(history=1, depth=7, reliability=2, durability="transient_local",
                    deadline_ns=infinite, lifespan_ns=1_500_000_000, liveliness=1,
                    liveliness_lease_duration_ns=infinite)
    assert (q.deadline.sec, q.deadline.nsec) == (9223372036, 854775807)
    assert qos_fields(q) == {
        "history": 1, "depth": 7, "reliability": 2, "durability": 1,
        "deadline_ns": infinite, "lifespan_ns": 1_500_000_000, "liveliness": 1,
        "liveliness_lease_duration_ns": infinite, "avoid_ros_namespace_conventions": False}


def test_qos_policy_values_are_rclpy_enum_values() -> None:
    qos = pytest.importorskip("rclpy.qos")
    for name, enum in (("history", qos.HistoryPolicy), ("reliability", qos.ReliabilityPolicy),
                       ("durability", qos.DurabilityPolicy),
                       ("liveliness", qos.LivelinessPolicy)):
        for member in enum:
            q = qos_profile(**{name: member})
            assert getattr(q, name).name == member.name
            assert qos_fields(q)[name] == int(member)


def test_unknown_qos_policy_lists_the_allowed_ones() -> None:
    with pytest.raises(ParameterError, match="reliability 'sometimes'.*best_effort=2"):
        qos_profile(reliability="sometimes")
