"""foxglove_node: the graph's topics live in Foxglove, over its WebSocket protocol.

For rig tests: the user inspects topics and the rig engineer watches plots while the
loop runs. The node serves every ``/hydro/...`` topic and ``/diagnostics``
(:func:`hydro_experiments.live_view.served`) with ``foxglove-sdk``'s WebSocket server
(subprotocol ``foxglove.sdk.v1``; Foxglove: *Open connection*, ``ws://127.0.0.1:8765``):

* **Pass-through.** Each topic is subscribed with ``raw=True`` and every message goes
  out as the CDR bytes the graph published, on a channel whose schema is the full ROS 2
  message definition (encoding ``ros2msg``,
  :func:`~hydro_experiments.live_view.message_definition`), so Foxglove decodes the
  standard sensor_msgs / diagnostic_msgs types itself. The log time of a message is its
  receive time on the node clock (``/clock`` time with ``use_sim_time``).
* **Never slows the loop.** Its own process; best-effort, keep-last (``depth``)
  subscriptions, so no publisher waits for it, and a slow client only loses messages
  (the server drops the oldest of a full per-client queue). With no client connected a
  message costs the callback and one look-up; the graph's results are the same.
* **Topics.** The mode's topics (:func:`hydro_msgs_py.topics.topics_for_mode`) are
  subscribed at start, so the plant counts the node among the subscribers it waits for
  (``expected_subscribers``); the graph is checked every 0.5 s and any other served
  topic that appears is subscribed and advertised then. A topic is advertised when the
  graph shows a publisher of it or its first message arrives.
* **Where it listens.** ``host`` (default ``127.0.0.1``: this machine only) and
  ``port`` (default 8765; 0: any free port). The port listened on is logged and, with
  ``port_file``, written there.

Parameters are listed in :data:`SPECS`. Exit status: 0 after Ctrl-C/SIGTERM, 2 for a
bad parameter or a port that cannot be listened on.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import foxglove
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from hydro_bag.qos import message_class
from hydro_experiments.live_view import (
    DEFAULT_HOST,
    DEFAULT_PORT,
    MESSAGE_ENCODING,
    SCHEMA_ENCODING,
    LiveViewError,
    message_definition,
    served,
)
from hydro_msgs_py.errors import HydroError
from hydro_msgs_py.node_support import COMMON, ParamSpec, declare, run_node, spec
from hydro_msgs_py.topics import TOPIC_TYPES, topics_for_mode

__all__ = ["SPECS", "DISCOVERY_PERIOD_S", "FoxgloveNode", "main"]

DISCOVERY_PERIOD_S = 0.5
"""Period of the graph check for new topics [s]."""

SPECS: tuple[ParamSpec, ...] = COMMON + (
    spec("host", DEFAULT_HOST, "address the WebSocket server listens on (127.0.0.1: this "
         "machine only; 0.0.0.0: every interface)"),
    spec("port", DEFAULT_PORT, "WebSocket port; 0: any free port (logged, and written to "
         "port_file)", minimum=0, maximum=65535),
    spec("port_file", "", "write the port listened on here (text); empty: none"),
    spec("depth", 10, "keep-last depth of each best-effort subscription", unit="messages",
         minimum=1, maximum=5000),
)


class FoxgloveNode(Node):
    """The live view (see the module docstring).

    Attributes
    ----------
    server : foxglove.WebSocketServer
        The running server; ``server.port`` is the port listened on.
    types : dict of str to str
        Type of every subscribed topic.
    channels : dict of str to foxglove.Channel
        The advertised channels, by topic.
    received : dict of str to int
        Messages received (and logged to the channel) per topic; logged at the end.
    """

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("foxglove", cli_args=cli_args)
        p = declare(self, SPECS)
        self.executor_kind: str = p["executor"]
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p["depth"],
                              reliability=ReliabilityPolicy.BEST_EFFORT,
                              durability=DurabilityPolicy.VOLATILE)
        self.types: dict[str, str] = {}
        self.channels: dict[str, foxglove.Channel] = {}
        self.received: dict[str, int] = {}
        self._subs: dict[str, Subscription] = {}
        clock = self.get_clock()
        self._now_ns: Callable[[], int] = (
            (lambda: clock.now().nanoseconds)
            if self.get_parameter("use_sim_time").value else time.time_ns)
        try:
            self.server = foxglove.start_server(name="hydro-servo", host=p["host"],
                                                port=p["port"])
        except Exception as err:  # the SDK's error type is not public: show its text
            raise LiveViewError(f"cannot listen on {p['host']}:{p['port']}: {err} (allowed: "
                                f"a free port, or port 0 for any)") from None
        if p["port_file"]:
            with open(p["port_file"], "w", encoding="utf-8") as f:
                f.write(f"{self.server.port}\n")
        for topic in topics_for_mode(p["mode"]):
            self._subscribe(topic, TOPIC_TYPES[topic])
        self._timer = self.create_timer(DISCOVERY_PERIOD_S, self._check_graph)
        self.get_logger().info(f"serving {len(self._subs)} topics (more as they appear) on "
                               f"ws://{p['host']}:{self.server.port}")

    def _subscribe(self, topic: str, msgtype: str) -> None:
        try:
            cls = message_class(msgtype)
            message_definition(msgtype)
        except HydroError as err:
            self.get_logger().warning(f"not serving {topic}: {err}")
            return
        self.types[topic] = msgtype
        self.received[topic] = 0
        self._subs[topic] = self.create_subscription(cls, topic, self._callback(topic),
                                                     self.qos, raw=True)

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        channels = self.channels
        received = self.received
        now = self._now_ns

        def on_message(raw: bytes) -> None:
            channel = channels.get(topic) or self._advertise(topic)
            channel.log(raw, log_time=now())
            received[topic] += 1

        return on_message

    def _advertise(self, topic: str) -> foxglove.Channel:
        """The topic's channel, made (and so advertised to every client) once."""
        channel = self.channels.get(topic)
        if channel is None:
            msgtype = self.types[topic]
            schema = foxglove.Schema(name=msgtype, encoding=SCHEMA_ENCODING,
                                     data=message_definition(msgtype).encode())
            channel = foxglove.Channel(topic, schema=schema, message_encoding=MESSAGE_ENCODING)
            self.channels[topic] = channel
        return channel

    def _check_graph(self) -> None:
        """Subscribe to served topics that appeared; advertise those with publishers."""
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._subs and served(topic) and types:
                self._subscribe(topic, types[0])
                if topic in self._subs:
                    self.get_logger().info(f"discovered {topic} [{types[0]}]")
        for topic in self._subs:
            if topic not in self.channels and self.count_publishers(topic) > 0:
                self._advertise(topic)

    def close(self) -> None:
        """Log the messages received per topic; unadvertise the channels, stop the
        server."""
        self._timer.cancel()
        counts = ", ".join(f"{t} {n}" for t, n in sorted(self.received.items()))
        self.get_logger().info(f"received {sum(self.received.values())} messages: {counts}")
        for channel in self.channels.values():
            channel.close()
        self.server.stop()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``foxglove_node`` (``ros2 run hydro_experiments foxglove_node``)."""
    return run_node(FoxgloveNode, args, name="foxglove_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
