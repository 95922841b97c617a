"""BagReader, bag_info and read_arrays: what a player and the analysis get from a bag."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rosbags.interfaces import ConnectionExtRosbag2

import hydro_bag.arrays as arrays_module
from hydro_bag import (
    BagError,
    BagReader,
    BagWriter,
    bag_info,
    jazzy_typestore,
    qos_profile,
    read_arrays,
)

TS = jazzy_typestore()
JS, FP, F64 = "sensor_msgs/msg/JointState", "sensor_msgs/msg/FluidPressure", \
    "std_msgs/msg/Float64"
T0 = 1_700_000_000_000_000_000  # [ns]
PERIOD = 1_000_000  # [ns]


def _header(ns: int, frame: str = "") -> Any:
    t = TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return TS.types["std_msgs/msg/Header"](stamp=t, frame_id=frame)


def _js(ns: int, names: list[str], pos: list[float], vel: list[float]) -> bytes:
    # float64 arrays: rosbags serializes an int64 array's bytes as they are
    msg = TS.types[JS](header=_header(ns), name=names, position=np.array(pos, np.float64),
                       velocity=np.array(vel, np.float64),
                       effort=np.array([], dtype=np.float64))
    return bytes(TS.serialize_cdr(msg, JS))


def _fp(ns: int, p: float) -> bytes:
    msg = TS.types[FP](header=_header(ns, "a"), fluid_pressure=p, variance=2.0)
    return bytes(TS.serialize_cdr(msg, FP))


@pytest.fixture
def bag(tmp_path: Path) -> dict[str, Any]:
    """200 samples of three topics with seeded random values; log time 30 us after stamp."""
    rng = np.random.default_rng(7)
    n = 200
    x = rng.normal(size=(n, 2))
    p = rng.uniform(1e5, 2e7, size=n)
    cmd = rng.normal(size=n)
    path = tmp_path / "b"
    with BagWriter(path, flush_every=33) as w:
        w.add_topic("/joint_states", JS, qos=[qos_profile(reliability="best_effort")])
        w.add_topic("/pressure_a", FP)
        w.add_topic("/command", F64)
        for k in range(n):
            ns = T0 + k * PERIOD
            w.write("/joint_states", ns + 30_000,
                    _js(ns, ["cylinder", "pump_2"], list(x[k]), [k, -k]))
            w.write("/pressure_a", ns + 20_000, _fp(ns, float(p[k])))
            w.write("/command", ns + 10_000,
                    bytes(TS.serialize_cdr(TS.types[F64](data=float(cmd[k])), F64)))
    return {"path": path, "n": n, "x": x, "p": p, "cmd": cmd}


def test_bag_info_counts_types_times_and_storage(bag: dict[str, Any]) -> None:
    info = bag_info(bag["path"])
    assert (info.storage, info.version, info.files) == ("mcap", 9, ("b.mcap",))
    assert info.message_count == 600
    assert info.start_ns == T0 + 10_000
    assert info.end_ns == T0 + 199 * PERIOD + 30_000
    assert info.duration_ns == info.end_ns - info.start_ns
    assert {(t.name, t.msgtype, t.message_count) for t in info.topics} == {
        ("/joint_states", JS, 200), ("/pressure_a", FP, 200), ("/command", F64, 200)}
    assert info.size_bytes > (bag["path"] / "b.mcap").stat().st_size


def test_messages_come_in_log_time_order_with_connection_info(bag: dict[str, Any]) -> None:
    with BagReader(bag["path"]) as r:
        msgs = list(r.messages())
    times = [m.log_time for m in msgs]
    assert times == sorted(times)
    assert [m.topic for m in msgs[:3]] == ["/command", "/pressure_a", "/joint_states"]
    js = next(m for m in msgs if m.topic == "/joint_states")
    assert js.msgtype == JS
    assert isinstance(js.connection.ext, ConnectionExtRosbag2)
    assert js.connection.ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
    assert js.connection.digest == TS.hash_rihs01(JS)


def test_messages_filter_by_topic_and_time(bag: dict[str, Any]) -> None:
    with BagReader(bag["path"]) as r:
        msgs = list(r.messages(topics=["/pressure_a"], start_ns=T0 + 10 * PERIOD,
                               stop_ns=T0 + 20 * PERIOD))
    assert [m.log_time for m in msgs] == [T0 + k * PERIOD + 20_000 for k in range(10, 20)]


def test_unknown_topic_is_an_error(bag: dict[str, Any]) -> None:
    with BagReader(bag["path"]) as r, pytest.raises(BagError, match="'/nope'.*not in bag"):
        list(r.messages(topics=["/nope"]))


def test_deserialize_gives_the_message_that_was_written(bag: dict[str, Any]) -> None:
    with BagReader(bag["path"]) as r:
        m = next(iter(r.messages(topics=["/pressure_a"])))
        msg = r.deserialize(m)
    assert msg.header.frame_id == "a"
    assert msg.fluid_pressure == bag["p"][0]


def test_joint_state_arrays_per_joint_name(bag: dict[str, Any]) -> None:
    a = read_arrays(bag["path"], ["/joint_states"])["/joint_states"]
    assert len(a) == bag["n"]
    assert a.stamp is not None
    assert_array_equal(a.stamp, T0 + np.arange(bag["n"]) * PERIOD)
    assert_array_equal(a.log_time, a.stamp + 30_000)
    assert_allclose(a.fields["cylinder/position"], bag["x"][:, 0], rtol=0, atol=0)
    assert_allclose(a.fields["pump_2/position"], bag["x"][:, 1], rtol=0, atol=0)
    assert_allclose(a.fields["pump_2/velocity"], -np.arange(bag["n"]), rtol=0, atol=0)
    assert "effort" in a.skipped
    assert not any(k.endswith("/effort") for k in a.fields)


def test_fluid_pressure_and_scalar_arrays(bag: dict[str, Any]) -> None:
    arrays = read_arrays(bag["path"])
    p = arrays["/pressure_a"]
    assert_allclose(p.fields["fluid_pressure"], bag["p"], rtol=0, atol=0)
    assert_allclose(p.fields["variance"], 2.0, rtol=0, atol=0)
    c = arrays["/command"]
    assert c.stamp is None
    assert_allclose(c.fields["data"], bag["cmd"], rtol=0, atol=0)
    assert c.fields["data"].dtype == np.float64


def test_joint_names_that_change_give_nan_where_absent(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/joint_states", JS)
        w.write("/joint_states", T0, _js(T0, ["a", "b"], [1.0, 2.0], [0.0, 0.0]))
        w.write("/joint_states", T0 + 1, _js(T0 + 1, ["b", "c"], [3.0, 4.0], [0.0, 0.0]))
    a = read_arrays(tmp_path / "b")["/joint_states"]
    assert_array_equal(a.fields["a/position"], [1.0, np.nan])
    assert_array_equal(a.fields["b/position"], [2.0, 3.0])
    assert_array_equal(a.fields["c/position"], [np.nan, 4.0])


def _arrays_both_ways(path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[dict, dict]:
    fast = read_arrays(path)
    with monkeypatch.context() as m:
        m.setattr(arrays_module, "_DECODERS", {})  # every message through rosbags
        slow = read_arrays(path)
    return fast, slow


def test_the_graphs_types_decode_as_rosbags_decodes_them(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """JointState and FluidPressure go through hydro_msgs_py.cdr's decoders: the same
    arrays, dtypes and skipped fields as rosbags' deserializer gives, also for joint names
    that change from message to message."""
    rng = np.random.default_rng(3)
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/joint_states", JS)
        w.add_topic("/pressure_a", FP)
        for k in range(50):
            names = ["cylinder", "pump_2"] if k % 7 else ["pump_2", "valve"]
            w.write("/joint_states", T0 + k, _js(T0 + k * PERIOD, names, list(rng.normal(size=2)),
                                                 list(rng.normal(size=2))))
            w.write("/pressure_a", T0 + k, _fp(T0 + k * PERIOD + 999, float(rng.normal())))
    fast, slow = _arrays_both_ways(tmp_path / "b", monkeypatch)
    assert fast.keys() == slow.keys() == {"/joint_states", "/pressure_a"}
    for topic, a in fast.items():
        b = slow[topic]
        assert a.skipped == b.skipped and a.fields.keys() == b.fields.keys()
        assert_array_equal(a.stamp, b.stamp)
        assert_array_equal(a.log_time, b.log_time)
        for key, values in a.fields.items():
            assert values.dtype == b.fields[key].dtype, key
            assert_array_equal(values, b.fields[key])
    assert np.isnan(fast["/joint_states"].fields["valve/position"]).sum() == 42


def test_bytes_the_fast_decoder_refuses_go_to_rosbags(tmp_path: Path) -> None:
    """A message in big-endian CDR is not for hydro_msgs_py.cdr: rosbags reads it."""
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/pressure_a", FP)
        msg = TS.types[FP](header=_header(T0, "a"), fluid_pressure=3.5e6, variance=2.0)
        w.write("/pressure_a", T0, bytes(TS.serialize_cdr(msg, FP, little_endian=False)))
    a = read_arrays(tmp_path / "b")["/pressure_a"]
    assert_array_equal(a.fields["fluid_pressure"], [3.5e6])
    assert_array_equal(a.stamp, [T0])


def test_nested_and_fixed_array_fields_are_flattened(tmp_path: Path) -> None:
    imu = "sensor_msgs/msg/Imu"
    q = TS.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)
    v = TS.types["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0)
    cov = np.arange(9, dtype=np.float64)
    msg = TS.types[imu](header=_header(T0), orientation=q, orientation_covariance=cov,
                        angular_velocity=v, angular_velocity_covariance=cov,
                        linear_acceleration=v, linear_acceleration_covariance=cov)
    with BagWriter(tmp_path / "b") as w:
        w.add_topic("/imu", imu)
        w.write("/imu", T0, bytes(TS.serialize_cdr(msg, imu)))
    a = read_arrays(tmp_path / "b")["/imu"]
    assert_allclose(a.fields["orientation/z"], [0.6], rtol=0, atol=0)
    assert a.fields["orientation_covariance"].shape == (1, 9)
    assert_allclose(a.fields["linear_acceleration/y"], [2.0], rtol=0, atol=0)


def test_a_killed_recording_asks_for_reindex(tmp_path: Path) -> None:
    w = BagWriter(tmp_path / "b")
    w.open()
    w.add_topic("/pressure_a", FP)
    w.write("/pressure_a", T0, _fp(T0, 1e5))
    w.flush()
    with pytest.raises(BagError, match="no metadata.yaml.*hydro bag reindex"):
        bag_info(tmp_path / "b")
    w.close()


@pytest.mark.parametrize("make, text", [
    (lambda p: None, "does not exist"),
    (lambda p: p.mkdir(), "not a bag: no metadata.yaml and no .mcap"),
    (lambda p: p.write_text("x"), "not a bag directory"),
])
def test_not_a_bag_is_an_error(tmp_path: Path, make: Any, text: str) -> None:
    make(tmp_path / "x")
    with pytest.raises(BagError, match=text):
        bag_info(tmp_path / "x")
