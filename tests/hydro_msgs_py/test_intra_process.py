"""The fast path's delivery rules (plain Python: the DDS ends are stand-ins)."""

from __future__ import annotations

from typing import Any

import pytest

from hydro_msgs_py.intra_process import LocalBus


class FakeDds:
    """Stands in for an rclpy publisher or subscription."""

    def __init__(self, matched: int = 0) -> None:
        self.sent: list[Any] = []
        self.matched = matched
        self.topic_name = "/t"

    def publish(self, msg: Any) -> None:
        self.sent.append(msg)

    def get_subscription_count(self) -> int:
        return self.matched

    def get_publisher_count(self) -> int:
        return self.matched


def test_an_input_published_in_the_process_is_fed_by_direct_calls_and_has_no_dds_subscription(
        ) -> None:
    bus = LocalBus()
    created = []
    got: list[bytes] = []
    sub = bus.subscribe("/cmd", got.append, lambda: created.append("dds") or FakeDds())
    pub = bus.publisher("/cmd", FakeDds())
    bus.wire()
    pub.publish(b"m1")
    assert got == [b"m1"]
    assert created == []
    assert sub.get_publisher_count() == 1


def test_an_input_no_node_of_the_process_publishes_gets_its_dds_subscription() -> None:
    bus = LocalBus()
    dds = FakeDds(matched=2)
    sub = bus.subscribe("/estimate", lambda m: None, lambda: dds)
    bus.publisher("/other", FakeDds())
    bus.wire()
    assert sub.dds is dds
    assert sub.get_publisher_count() == 2
    assert bus.direct_topics() == []


def test_every_publication_goes_to_dds_only_when_flushed_in_order() -> None:
    bus = LocalBus()
    a, b = FakeDds(), FakeDds()
    pa, pb = bus.publisher("/a", a), bus.publisher("/b", b)
    bus.subscribe("/a", lambda m: pb.publish(m + b"'"), FakeDds)
    bus.wire()
    pa.publish(b"x")
    assert a.sent == [] and b.sent == []
    assert bus.flush() == 2
    assert a.sent == [b"x"] and b.sent == [b"x'"]
    assert bus.flush() == 0


def test_a_chain_back_to_its_source_is_delivered_in_order_not_recursively() -> None:
    """source -> filter -> law -> source: what the law publishes while the source's
    message is being delivered is delivered after it, by the same dispatch."""
    bus = LocalBus()
    log: list[str] = []
    depth = [0]
    p_sample = bus.publisher("/sample", FakeDds())
    p_est = bus.publisher("/estimate", FakeDds())
    p_cmd = bus.publisher("/command", FakeDds())

    def on_sample(m: str) -> None:
        depth[0] += 1
        log.append(f"filter {m} depth {depth[0]}")
        p_est.publish(m)
        depth[0] -= 1

    def on_estimate(m: str) -> None:
        depth[0] += 1
        log.append(f"law {m} depth {depth[0]}")
        p_cmd.publish(m)
        depth[0] -= 1

    def on_command(m: str) -> None:
        log.append(f"source {m} depth {depth[0] + 1}")
        if m == "k0":
            p_sample.publish("k1")

    bus.subscribe("/sample", on_sample, FakeDds)
    bus.subscribe("/estimate", on_estimate, FakeDds)
    bus.subscribe("/command", on_command, FakeDds)
    bus.wire()
    p_sample.publish("k0")
    assert log == ["filter k0 depth 1", "law k0 depth 1", "source k0 depth 1",
                   "filter k1 depth 1", "law k1 depth 1", "source k1 depth 1"]


def test_subscribers_of_a_topic_are_called_in_the_order_their_inputs_were_created() -> None:
    bus = LocalBus()
    order: list[str] = []
    pub = bus.publisher("/command", FakeDds())
    bus.subscribe("/command", lambda m: order.append("plant"), FakeDds)
    bus.subscribe("/command", lambda m: order.append("estimator"), FakeDds)
    bus.wire()
    pub.publish(b"c")
    assert order == ["plant", "estimator"]


def test_subscription_count_holds_the_local_inputs_and_the_matched_readers() -> None:
    bus = LocalBus()
    pub = bus.publisher("/x", FakeDds(matched=1))  # a recorder in another process
    bus.subscribe("/x", lambda m: None, FakeDds)
    bus.subscribe("/x", lambda m: None, FakeDds)
    bus.wire()
    assert pub.get_subscription_count() == 3


def test_a_raising_subscriber_leaves_the_bus_usable() -> None:
    bus = LocalBus()
    got: list[str] = []
    pub = bus.publisher("/x", FakeDds())

    def boom(m: str) -> None:
        if m == "bad":
            raise RuntimeError("boom")
        got.append(m)

    bus.subscribe("/x", boom, FakeDds)
    bus.wire()
    with pytest.raises(RuntimeError, match="boom"):
        pub.publish("bad")
    pub.publish("good")
    assert got == ["good"]


def test_nothing_joins_the_bus_once_it_is_wired() -> None:
    bus = LocalBus()
    bus.wire()
    with pytest.raises(RuntimeError, match="before the bus is wired"):
        bus.publisher("/x", FakeDds())
    with pytest.raises(RuntimeError, match="before the bus is wired"):
        bus.subscribe("/x", lambda m: None, FakeDds)


def test_within_remote_only_a_publication_goes_to_dds_and_not_to_the_process() -> None:
    bus = LocalBus()
    dds = FakeDds()
    got: list[str] = []
    pub = bus.publisher("/x", dds)
    bus.subscribe("/x", got.append, FakeDds)
    bus.wire()
    with bus.remote_only():
        pub.publish("late")
    pub.publish("on time")
    bus.flush()
    assert got == ["on time"]
    assert dds.sent == ["late", "on time"]
