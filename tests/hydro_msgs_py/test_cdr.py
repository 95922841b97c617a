"""The serialized hot messages: what rclpy deserializes to the same message, and rclpy's
serialized messages read back exactly. (Bytes are not compared whole: CDR padding is
not initialised by rmw and differs from one serialization to the next; rosbags, which
refuses a message with spare bytes at its end, reads them too.)"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import FluidPressure, JointState

from hydro_msgs_py import cdr
from hydro_msgs_py import interface as hi

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)  # what bag readers use: exact message size
stamps = st.integers(min_value=0, max_value=2**31 * 10**9 - 1)
floats = st.floats(allow_nan=False, width=64)
names = st.lists(st.text(st.characters(codec="utf-8", exclude_characters="\x00"),
                         max_size=12), min_size=0, max_size=5)
frames = st.text(st.characters(codec="ascii", exclude_characters="\x00"), max_size=20)


def _typed_joint_state(ns, joint_names, frame, position, velocity, effort) -> JointState:
    msg = JointState(name=list(joint_names), position=list(position),
                     velocity=list(velocity), effort=list(effort))
    msg.header.frame_id = frame
    msg.header.stamp = hi.to_stamp(ns)
    return msg


@settings(max_examples=200, deadline=None)
@given(ns=stamps, joint_names=names, frame=frames, data=st.data(),
       present=st.tuples(st.booleans(), st.booleans(), st.booleans()))
def test_joint_state_encoder_and_decoder_agree_with_rclpy(ns, joint_names, frame, data,
                                                         present) -> None:
    n = len(joint_names)
    arrays = [data.draw(st.lists(floats, min_size=n, max_size=n)) if p else []
              for p in present]
    enc = cdr.JointStateEncoder(joint_names, frame, n_position=len(arrays[0]),
                                n_velocity=len(arrays[1]), n_effort=len(arrays[2]))
    typed = _typed_joint_state(ns, joint_names, frame, *arrays)
    raw = enc.encode(ns, *arrays)
    again = cdr.JointStateEncoder(joint_names, frame, n_position=len(arrays[0]),
                                  n_velocity=len(arrays[1]), n_effort=len(arrays[2]))
    assert again.encode(ns, *arrays) == raw  # zero padding: equal content, equal bytes
    assert deserialize_message(raw, JointState) == typed
    assert TYPESTORE.deserialize_cdr(raw, "sensor_msgs/msg/JointState").name == joint_names
    for buf in (raw, serialize_message(typed)):
        stamp, got_names, p, v, e = cdr.decode_joint_state(buf)
        assert (stamp, got_names, list(p), list(v), list(e)) == (ns, joint_names, *arrays)


@settings(max_examples=200, deadline=None)
@given(ns=stamps, frame=frames, pressure=floats, variance=floats)
def test_fluid_pressure_round_trip(ns, frame, pressure, variance) -> None:
    raw = cdr.FluidPressureEncoder(frame, variance).encode(ns, pressure)
    msg = FluidPressure(fluid_pressure=pressure, variance=variance)
    msg.header.frame_id, msg.header.stamp = frame, hi.to_stamp(ns)
    assert deserialize_message(raw, FluidPressure) == msg
    assert TYPESTORE.deserialize_cdr(raw, "sensor_msgs/msg/FluidPressure").variance == variance
    for buf in (raw, serialize_message(msg)):
        assert cdr.decode_fluid_pressure(buf) == (ns, pressure, variance)
        assert cdr.stamp_ns(buf) == ns


def test_layouts_of_equal_length_are_told_apart() -> None:
    """Two JointStates of the same length whose velocity and effort counts differ (the
    decoder caches layouts by length)."""
    a = serialize_message(JointState(name=["a", "b"], position=[1.0, 2.0], effort=[3.0, 4.0]))
    b = serialize_message(JointState(name=["a", "b"], position=[1.0, 2.0],
                                     velocity=[3.0, 4.0]))
    assert len(a) == len(b)
    assert cdr.decode_joint_state(a)[2:] == ((1.0, 2.0), (), (3.0, 4.0))
    assert cdr.decode_joint_state(b)[2:] == ((1.0, 2.0), (3.0, 4.0), ())
    assert cdr.decode_joint_state(a)[2:] == ((1.0, 2.0), (), (3.0, 4.0))


def test_messages_builders_give_the_typed_messages_readers_read_both() -> None:
    msgs = hi.Messages(area_a_mm2=1963.5, area_b_mm2=1001.4, pressure_variance_mpa2=0.01)
    raw = msgs.estimate(7_000_000, 50.0, -3.0, 2.5)
    typed = deserialize_message(raw, JointState)
    assert hi.message_stamp_ns(raw) == hi.message_stamp_ns(typed) == 7_000_000
    assert typed.name == ["rod"] and typed.header.frame_id == hi.FRAME_ID
    assert typed.position[0] == pytest.approx(0.050) and typed.velocity[0] == pytest.approx(-3e-3)
    assert msgs.stamped_estimate(raw) == msgs.stamped_estimate(typed)
    assert msgs.stamped_estimate(raw)[1:] == pytest.approx((50.0, -3.0, 2.5))
    p = msgs.pressure(1_000_000, 4.0, key="chamber_a")
    assert deserialize_message(p, FluidPressure).header.frame_id == "chamber_a"
    assert msgs.stamped_pressure(p)[1] == pytest.approx(4.0)
    assert (msgs.stamped_pump_speeds(msgs.pump_speeds(0, 10.0, -5.0))[1:]
            == pytest.approx((10.0, -5.0)))
    assert msgs.stamped_reference(msgs.reference(0, 1.5, "V"))[1:] == (1.5, "V")
    truth = deserialize_message(msgs.sim_state(0, "pump", [50.0, 1.0, 4.0, 5.0, 0.0, 3.0, 2.0]),
                                JointState)
    assert truth.name == list(hi.STATE_JOINTS_PUMP) and math.isnan(truth.position[1])


def test_bad_bytes_are_refused_with_a_clear_error() -> None:
    raw = hi.Messages().rod_position(0, 50.0)
    with pytest.raises(cdr.CdrError, match="little-endian"):
        cdr.decode_joint_state(b"\x00\x00\x00\x00" + raw[4:])
    with pytest.raises(cdr.CdrError, match="past the end"):
        cdr.decode_joint_state(raw[:20])


def test_a_raw_callback_drops_and_counts_bytes_that_are_not_a_message() -> None:
    counts: dict[str, int] = {}
    seen = []
    call = hi.dropping_malformed(lambda m: seen.append(hi.Messages.stamped_spool(m)[1]), counts)
    call(hi.Messages().spool(0, 2.5))
    for junk in (b"", b"\x00\x01\x00\x00", b"\x00\x01\x00\x00" + b"\xff" * 40):
        call(junk)
    assert seen == [2.5] and counts == {"malformed_messages": 3}
