"""Intra-process delivery: the fast path of a composed graph (plain Python, no rclpy).

Within one process the nodes of a composed graph hand each other their messages by
direct calls, the way ros2_control's controller manager calls each controller's update
in one loop and rclcpp's intra-process communication passes a message to a subscriber
in the same process: a sample goes from its source (the plant) through the estimator
and the controller to the applied command without DDS, serialization or an executor
wake-up. The messages are the same objects (the serialized CDR ``bytes`` the nodes
build) as those published.

Every topic is still published for the other processes (a recorder, observers, a node
run separately), but off the critical path: a publication is queued in the *outbox*
and goes to DDS when the loop calls :meth:`LocalBus.flush` (once the sample's command
is in, in the loop's slack), so a slow observer never delays a sample.

An edge is a direct call only when both ends are in the process: a node's input
subscription is *wired* (:meth:`LocalBus.wire`, after every node of the process is
built) to the process' publishers of that topic when there are any, and then no DDS
subscription is created for it (the node does not take the same sample twice);
otherwise it becomes an ordinary DDS subscription (a node of another process publishes
that topic).

Delivery is in order and never recursive: a message published while another is being
delivered is queued behind it (FIFO) and delivered by the same dispatch, so a chain
plant -> estimator -> controller -> plant is a loop, not a growing stack. The bus is
not thread-safe: the nodes on it run in one thread (the executor's, which the plant's
loop drives, :func:`hydro_msgs_py.node_support.drive_executor`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["LocalBus", "LocalPublisher", "LocalSubscription", "activate", "deactivate",
           "current"]

Callback = Callable[[Any], None]


class LocalPublisher:
    """A publisher whose messages go to the process' subscribers of the topic by direct
    calls, and to DDS (``dds``, an rclpy publisher) from the bus' outbox."""

    def __init__(self, bus: LocalBus, topic: str, dds: Any) -> None:
        self.bus = bus
        self.topic = topic
        self.dds = dds
        self.local: list[Callback] = []  #: the wired subscribers in this process
        # a serialized message straight to rclpy's C publisher (the ``handle`` of an rclpy
        # Publisher): what Publisher.publish does for bytes, without its per-call type
        # checks and use count (1.0 of its 2.7 us); the nodes on the bus are destroyed by
        # the thread that flushes it, never during a flush
        handle = getattr(dds, "handle", None)
        self._publish_raw = getattr(handle, "publish_raw", None) or dds.publish

    def publish(self, msg: Any) -> None:
        """Deliver ``msg`` to the local subscribers (in order, see the module docstring)
        and queue it for DDS."""
        self.bus.outbox.append(
            (self._publish_raw if type(msg) is bytes else self.dds.publish, msg))
        if self.local and self.bus.direct:
            self.bus.deliver(self.local, msg)

    def get_subscription_count(self) -> int:
        """Subscribers in this process plus those DDS matched (other processes)."""
        return len(self.local) + self.dds.get_subscription_count()

    @property
    def topic_name(self) -> str:
        return str(self.dds.topic_name)


class LocalSubscription:
    """A node's input: fed by direct calls when the topic is published in the process,
    else by a DDS subscription (built by ``create_dds`` at :meth:`LocalBus.wire`)."""

    def __init__(self, topic: str, callback: Callback, create_dds: Callable[[], Any]) -> None:
        self.topic = topic
        self.callback = callback
        self.create_dds = create_dds
        self.publishers: list[LocalPublisher] = []
        self.dds: Any = None

    def get_publisher_count(self) -> int:
        """Publishers in this process, or (a DDS input) those DDS matched."""
        if self.dds is not None:
            return int(self.dds.get_publisher_count())
        return len(self.publishers)


class LocalBus:
    """The publishers and inputs of one process' nodes, and the delivery between them."""

    def __init__(self) -> None:
        self.publishers: dict[str, list[LocalPublisher]] = {}
        self.subscriptions: list[LocalSubscription] = []
        self.outbox: list[tuple[Callback, Any]] = []  #: (DDS publish, message), in order
        self.wired = False
        self.direct = True  #: False within :meth:`remote_only`
        self._queue: deque[tuple[list[Callback], Any]] = deque()
        self._dispatching = False
        self.delivered = 0  #: messages delivered by direct calls

    def publisher(self, topic: str, dds: Any) -> LocalPublisher:
        """A :class:`LocalPublisher` of ``topic`` over the DDS publisher ``dds``."""
        if self.wired:
            raise RuntimeError(f"{topic}: publishers are created before the bus is wired")
        pub = LocalPublisher(self, topic, dds)
        self.publishers.setdefault(topic, []).append(pub)
        return pub

    def subscribe(self, topic: str, callback: Callback, create_dds: Callable[[], Any]
                  ) -> LocalSubscription:
        """An input of ``topic``; how it is fed is decided at :meth:`wire`."""
        if self.wired:
            raise RuntimeError(f"{topic}: inputs are created before the bus is wired")
        sub = LocalSubscription(topic, callback, create_dds)
        self.subscriptions.append(sub)
        return sub

    def wire(self) -> None:
        """Connect every input to the process' publishers of its topic (direct calls, in
        the order the inputs were created), or give it its DDS subscription."""
        for sub in self.subscriptions:
            pubs = self.publishers.get(sub.topic, [])
            if pubs:
                sub.publishers = list(pubs)
                for pub in pubs:
                    pub.local.append(sub.callback)
            else:
                sub.dds = sub.create_dds()
        self.wired = True

    def direct_topics(self) -> list[str]:
        """The topics delivered by direct calls."""
        return sorted(t for t, pubs in self.publishers.items() if any(p.local for p in pubs))

    def dds_inputs(self) -> list[str]:
        """The topics of the inputs fed by DDS (published in another process)."""
        return sorted(sub.topic for sub in self.subscriptions if sub.dds is not None)

    def deliver(self, callbacks: list[Callback], msg: Any) -> None:
        """Call ``callbacks`` with ``msg``, after what is already queued (FIFO)."""
        self._queue.append((callbacks, msg))
        if self._dispatching:
            return
        self._dispatching = True
        try:
            while self._queue:
                targets, m = self._queue.popleft()
                for callback in targets:
                    callback(m)
                self.delivered += 1
        finally:
            self._dispatching = False
            self._queue.clear()  # a callback raised: drop the rest, as an executor would

    @contextmanager
    def remote_only(self) -> Iterator[None]:
        """What is published within goes to DDS only, not to the process' subscribers: a
        realtime sample already past its deadline when it goes out (the loop fell
        behind) is not worked through the chain, as a subscription that keeps only the
        newest sample skips it (:data:`hydro_msgs_py.interface.LATEST_QOS`)."""
        self.direct = False
        try:
            yield
        finally:
            self.direct = True

    def flush(self) -> int:
        """Publish the outbox to DDS, in the order published; how many messages."""
        if not self.outbox:
            return 0
        out, self.outbox = self.outbox, []
        for publish, msg in out:
            publish(msg)
        return len(out)


_BUS: list[LocalBus] = []


def activate() -> LocalBus:
    """Start collecting this process' publishers and inputs on a new bus."""
    _BUS[:] = [LocalBus()]
    return _BUS[0]


def deactivate() -> None:
    """Back to plain DDS for the nodes built from now on."""
    _BUS.clear()


def current() -> LocalBus | None:
    """The process' bus while nodes are being built for the fast path, else None."""
    return _BUS[0] if _BUS else None
