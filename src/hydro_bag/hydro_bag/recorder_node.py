"""recorder_node: record the graph's topics into a rosbag2 bag (MCAP, version 9).

What ``ros2 bag record`` does, for machines with only pip-installed ROS, on top of
:class:`hydro_bag.BagWriter` (rosbags):

* **Subscriptions at start.** Every topic of ``topics`` (default: every /hydro topic of
  the run and ``/diagnostics``, :func:`hydro_msgs_py.interface.topics_for_mode`) is
  subscribed in the constructor, with ``raw=True`` (no deserialisation) and the
  interface's QoS (``DATA_QOS``: reliable, transient-local, keep_last 5000; ``DIAGNOSTICS_QOS``,
  ``CLOCK_QOS``), before the node spins. The plant waits for ``expected_subscribers``
  subscribers of ``/hydro/rod/position`` before its first sample; the recorder is one
  of them, so it never misses the start of a run.
* **Discovery.** With ``discover`` (default) the graph is checked every 0.5 s and any
  other ``/hydro/...`` topic that appears is subscribed too (reliable or best effort and
  volatile or transient-local as its publishers offer, depth 5000). Topics given in
  ``topics`` whose type is not in :data:`~hydro_msgs_py.interface.TOPIC_TYPES` are
  subscribed as soon as the graph shows their type.
* **Connections and offered QoS.** A topic is registered in the bag (one connection per
  topic) when its first message arrives or, earlier, when the graph check sees a
  publisher of it, whichever comes first; the connection stores the offered QoS of the
  publishers known at that moment (``get_publishers_info_by_topic``). Publishers that
  appear later are recorded on the same connection without their QoS. A topic that never
  had a publisher is not in the bag.
* **Per message** the callback does one dictionary look-up and one
  :meth:`BagWriter.write` with the receive time: the node clock (ROS time, which is the
  system clock unless ``use_sim_time`` is set; then ``/clock`` time).
* **Durability.** The writer flushes every 1000 messages and every ``flush_period``; a
  timer calls :meth:`BagWriter.flush_if_due` so a quiet spell cannot hold messages back.
  A SIGKILL loses at most the messages after the last flush (``hydro bag reindex``
  recovers the rest); SIGINT/SIGTERM first take whatever DDS has already delivered to
  the recorder's subscriptions, then close the bag completely (summary, footer,
  ``metadata.yaml``). With ``status_period`` the node logs its written and flushed
  counts, the flushed ones also per topic as JSON (the flushed count is what survives a
  kill): ``status: N messages written, M flushed; per topic {"/hydro/...": m, ...}``.
* **Write errors** (disk full, file size limit): the error is logged with the number of
  recoverable messages and the ``hydro bag reindex`` command, recording stops, the file
  is released and the node exits with status 1.

Parameters are listed in :data:`SPECS`; ``bag`` is required. Exit status: 0 after a
normal end (Ctrl-C, SIGTERM), 1 after a write error, 2 for a bad parameter or a bag
that cannot be created (e.g. it exists).

The QoS helpers it shares with ``player_node`` and ``hydro topic`` are in
:mod:`hydro_bag.qos`.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rclpy.validate_full_topic_name import validate_full_topic_name

from hydro_bag.format import BagError
from hydro_bag.qos import interface_qos, matching_qos, message_class, offered_qos
from hydro_bag.writer import BagWriter
from hydro_msgs_py import interface as hi
from hydro_msgs_py import node_support as ns
from hydro_msgs_py.errors import ParameterError

__all__ = ["SPECS", "DISCOVERY_PERIOD_S", "RecorderNode", "main"]

DISCOVERY_PERIOD_S = 0.5
"""Period of the graph check (new /hydro topics, publishers of unregistered topics) [s]."""
DRAIN_TIMEOUT_S = 5.0
"""At close: longest time spent taking messages DDS had already delivered [s]. A writer
counts a sample acknowledged once it is in this reader's history, so everything still
queued there at SIGINT is the recorder's to write: on a loaded machine that was over a
second of samples (0.5 s lost a run's tail). The drain ends as soon as the queues are
empty; a launch waits 10 s before SIGKILL."""
_DISCOVER_PREFIX = "/hydro/"


SPECS: tuple[ns.ParamSpec, ...] = ns.COMMON + (
    ns.spec("bag", "", "output bag directory (created; it must not exist); required"),
    ns.StringListSpec("topics", [], "topics to record; empty: every /hydro topic of the mode "
                      "and /diagnostics (interface.topics_for_mode)"),
    ns.spec("discover", True, "also record any other /hydro/... topic that appears (graph "
            f"checked every {DISCOVERY_PERIOD_S:g} s)"),
    ns.spec("include_clock", False, "also record /clock"),
    ns.spec("flush_period", 0.1, "longest time between two flushes to the operating system "
            "(what a SIGKILL can lose)", unit="s", minimum=0.0, maximum=10.0),
    ns.spec("stats_file", "", "write the message counts per topic (JSON) here at the end; "
            "empty: none"),
    ns.spec("status_period", 0.0, "log the written and flushed message counts this often; "
            "0: never", unit="s", minimum=0.0, maximum=3600.0),
)


# --------------------------------------------------------------------------------------
# Node
# --------------------------------------------------------------------------------------

class RecorderNode(Node):
    """The recorder (see the module docstring).

    Attributes
    ----------
    writer : BagWriter
        The open bag.
    types : dict of str to str
        Type of every subscribed topic.
    exit_code : int
        0, or 1 after a write error (returned by :func:`main`).
    """

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("recorder", cli_args=cli_args)
        p = ns.declare(self, SPECS)
        if not p["bag"]:
            raise ParameterError("parameter 'bag' is required: the output bag directory "
                                 "(it must not exist), e.g. -p bag:=runs/step_01")
        self.executor_kind: str = p["executor"]
        self.bag_path: str = p["bag"]
        self.discover: bool = p["discover"]
        self.stats_file: str = p["stats_file"]
        topics = list(dict.fromkeys(p["topics"] or hi.topics_for_mode(p["mode"])))
        if p["include_clock"] and hi.CLOCK not in topics:
            topics.append(hi.CLOCK)
        for t in topics:
            try:
                validate_full_topic_name(t)
            except Exception:  # rclpy's InvalidTopicNameException, with the reason
                raise ParameterError(f"parameter 'topics': {t!r} is not an absolute topic "
                                     f"name (allowed: names like /hydro/rod/position)"
                                     ) from None
        self.exit_code = 0
        self.types: dict[str, str] = {}
        self.error: BagError | None = None
        self._subs: dict[str, Subscription] = {}
        self._registered: set[str] = set()
        self._pending: list[str] = []  # topics given without a known type
        self._closed = False
        use_sim_time = bool(self.get_parameter("use_sim_time").value)
        # With the system clock, ROS time is time.time_ns(); read it directly (cheaper).
        clock = self.get_clock()
        self._now_ns: Callable[[], int] = (
            (lambda: clock.now().nanoseconds) if use_sim_time else time.time_ns)

        self.writer = BagWriter(
            self.bag_path, flush_period_ns=int(round(p["flush_period"] * 1e9)),
            custom_data={"recorder": "hydro_bag.recorder_node", "mode": p["mode"]})
        self.writer.open()  # BagError (a HydroError: exit 2) if it exists or cannot be made
        try:
            for t in topics:
                msgtype = hi.TOPIC_TYPES.get(t)
                if msgtype is None:
                    self._pending.append(t)
                else:
                    self._subscribe(t, msgtype, interface_qos(t))
            self._timers: list[Timer] = [
                self.create_timer(min(0.1, max(0.01, p["flush_period"] / 2)), self._flush),
                self.create_timer(DISCOVERY_PERIOD_S, self._check_graph)]
            if p["status_period"] > 0:
                self._timers.append(self.create_timer(p["status_period"], self._log_status))
        except BaseException:
            self.writer.close()
            raise
        self.get_logger().info(
            f"recording {len(self._subs)} topics into {self.bag_path}"
            + (f" ({len(self._pending)} more when their type is known)" if self._pending
               else "") + (", discovering /hydro topics" if self.discover else ""))

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self, topic: str, msgtype: str, qos: QoSProfile) -> bool:
        try:
            cls = message_class(msgtype)
        except ParameterError as err:
            self.get_logger().warning(f"not recording {topic}: {err}")
            return False
        self.types[topic] = msgtype
        self._subs[topic] = self.create_subscription(cls, topic, self._callback(topic), qos,
                                                     raw=True)
        return True

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        write = self.writer.write
        now = self._now_ns
        registered = self._registered

        def on_message(raw: bytes) -> None:
            if topic not in registered:
                if not self._register(topic):
                    return
            try:
                write(topic, now(), raw)
            except BagError as err:
                self._write_failed(err)

        return on_message

    def _register(self, topic: str) -> bool:
        """Add the topic's connection with its publishers' offered QoS (once)."""
        if self.error is not None or self._closed:
            return False
        msgtype = self.types[topic]
        qos = offered_qos(self, topic, msgtype)
        try:
            self.writer.add_topic(topic, msgtype, qos=qos)
        except BagError as err:
            self._write_failed(err)
            return False
        self._registered.add(topic)
        self.get_logger().debug(f"recording {topic} [{msgtype}], {len(qos)} publisher(s)")
        return True

    # ------------------------------------------------------------------ timers
    def _flush(self) -> None:
        if self.error is not None or self._closed:
            return
        try:
            self.writer.flush_if_due()
        except BagError as err:
            self._write_failed(err)

    def _check_graph(self) -> None:
        """New /hydro topics, topics waiting for their type, publishers to register."""
        if self.error is not None or self._closed:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in list(self._pending):
            types = graph.get(topic)
            if types:
                self._pending.remove(topic)
                self._subscribe(topic, types[0],
                                matching_qos(self, topic, depth=hi.HISTORY_DEPTH))
        if self.discover:
            for topic, types in graph.items():
                if (topic.startswith(_DISCOVER_PREFIX) and topic not in self._subs
                        and types and self.count_publishers(topic) > 0):
                    if len(types) > 1:
                        self.get_logger().warning(f"{topic} has several types {types}; "
                                                  f"recording {types[0]}")
                    if self._subscribe(topic, types[0],
                                       matching_qos(self, topic, depth=hi.HISTORY_DEPTH)):
                        self.get_logger().info(f"discovered {topic} [{types[0]}]")
        for topic in self._subs:
            if topic not in self._registered and self.count_publishers(topic) > 0:
                self._register(topic)

    def _log_status(self) -> None:
        w = self.writer
        self.get_logger().info(f"status: {w.messages_written} messages written, "
                               f"{w.messages_flushed} flushed; per topic "
                               f"{json.dumps(w.flushed_per_topic(), sort_keys=True)}")

    # ------------------------------------------------------------------ end
    def _write_failed(self, err: BagError) -> None:
        """A write error: log it, stop recording, release the file, exit status 1."""
        if self.error is not None:
            return
        self.error = err
        self.exit_code = 1
        hint = ("" if "reindex" in str(err) else
                f"; run `hydro bag reindex {self.bag_path}` to recover the "
                f"{self.writer.messages_flushed} messages flushed before the error")
        self.get_logger().error(f"recording stopped: {err}{hint}")
        self._stop_timers()
        self.writer.close()  # after an error: only releases the file; later writes raise
        ns.request_stop()

    def _stop_timers(self) -> None:
        for timer in getattr(self, "_timers", []):
            timer.cancel()
            self.destroy_timer(timer)
        self._timers = []

    def _drain(self) -> int:
        """Write the messages DDS has delivered but the executor has not taken yet."""
        taken = 0
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        for sub in self._subs.values():
            on_message = sub.callback
            while time.monotonic() < deadline and self.error is None:
                try:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception:  # noqa: BLE001 - the context may be gone: nothing to take
                    break
                if got is None:
                    break
                on_message(got[0])
                taken += 1
            if self.error is not None:
                break
        return taken

    def _say(self, text: str, *, error: bool = False) -> None:
        """Log, also after shutdown (when the logger can no longer reach /rosout)."""
        if self.context.ok():
            (self.get_logger().error if error else self.get_logger().info)(text)
        else:
            print(f"[{'ERROR' if error else 'INFO'}] [{self.get_name()}]: {text}",
                  file=sys.stderr, flush=True)

    def stats(self) -> dict[str, Any]:
        """Counts for ``stats_file``: per topic, written and flushed, and the error."""
        w = self.writer
        written = w.written_per_topic()
        return {"bag": self.bag_path, "messages_written": w.messages_written,
                "messages_flushed": w.messages_flushed,
                "topics": {t: {"type": self.types.get(t, ""), "messages": n}
                           for t, n in sorted(written.items())},
                "subscribed_without_messages": sorted(set(self.types) - set(written)),
                "error": str(self.error) if self.error is not None else None}

    def close(self) -> None:
        """Take what DDS delivered, close the bag (complete), write ``stats_file``."""
        if self._closed:
            return
        self._stop_timers()
        drained = 0
        if self.error is None:
            drained = self._drain()
        self._closed = True
        try:
            self.writer.close()
        except BagError as err:
            self.error = err
            self.exit_code = 1
            self._say(f"{err}. Run `hydro bag reindex {self.bag_path}` to recover the "
                      f"messages flushed before the error.", error=True)
        if self.error is None:
            self._say(f"closed {self.bag_path}: {self.writer.messages_written} messages "
                      f"({drained} taken at close)")
        ns.write_stats_file(self.stats_file, self.stats())


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder_node`` (``ros2 run hydro_bag recorder_node``)."""
    return ns.run_node(RecorderNode, args, name="recorder_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
