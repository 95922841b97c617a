"""recorder_node: record the graph's topics into a rosbag2 bag (MCAP, version 9).

What ``ros2 bag record`` does, for machines with only pip-installed ROS, on top of
:class:`hydro_experiments.bag.BagWriter` (rosbags):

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

The helpers :func:`message_class`, :func:`offered_qos`, :func:`matching_qos` and
:class:`StringListSpec` are shared with ``player_node`` and ``hydro topic``.
"""

from __future__ import annotations

import importlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.timer import Timer
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Qos

from hydro_experiments.bag import BagError, BagWriter, qos_profile
from hydro_msgs_py import interface as hi
from hydro_msgs_py.errors import ParameterError
from hydro_msgs_py.node_support import (
    COMMON,
    ParamSpec,
    declare,
    request_stop,
    run_node,
    spec,
    write_stats_file,
)

__all__ = ["SPECS", "DISCOVERY_PERIOD_S", "StringListSpec", "RecorderNode", "message_class",
           "offered_qos", "matching_qos", "main"]

DISCOVERY_PERIOD_S = 0.5
"""Period of the graph check (new /hydro topics, publishers of unregistered topics) [s]."""
DRAIN_TIMEOUT_S = 0.5
"""At close: longest time spent taking messages DDS had already delivered [s]."""
_DISCOVER_PREFIX = "/hydro/"


@dataclass(frozen=True)
class StringListSpec(ParamSpec):
    """A parameter that is a list of strings (``-p topics:="[/a, /b]"``).

    :class:`~hydro_msgs_py.node_support.ParamSpec` types a list default as a list of
    numbers; this one keeps strings. An empty list given on the command line arrives as
    an unset value and is read as ``[]``.
    """

    def allowed(self) -> str:
        return "a list of strings, e.g. [/hydro/rod/position, /diagnostics]"

    def check(self, value: Any) -> Any:
        if value is None:
            return []
        if (isinstance(value, (str, bytes)) or not isinstance(value, Sequence)
                or not all(isinstance(v, str) for v in value)):
            raise ParameterError(f"parameter '{self.name}' = {value!r} is not allowed "
                                 f"(allowed: {self.allowed()})")
        return list(value)


SPECS: tuple[ParamSpec, ...] = COMMON + (
    spec("bag", "", "output bag directory (created; it must not exist); required"),
    StringListSpec("topics", [], "topics to record; empty: every /hydro topic of the mode "
                   "and /diagnostics (interface.topics_for_mode)"),
    spec("discover", True, "also record any other /hydro/... topic that appears (graph "
         f"checked every {DISCOVERY_PERIOD_S:g} s)"),
    spec("include_clock", False, "also record /clock"),
    spec("flush_period", 0.1, "longest time between two flushes to the operating system "
         "(what a SIGKILL can lose)", unit="s", minimum=0.0, maximum=10.0),
    spec("stats_file", "", "write the message counts per topic (JSON) here at the end; "
         "empty: none"),
    spec("status_period", 0.0, "log the written and flushed message counts this often; "
         "0: never", unit="s", minimum=0.0, maximum=3600.0),
)


# --------------------------------------------------------------------------------------
# Helpers shared with player_node and `hydro topic`
# --------------------------------------------------------------------------------------

def message_class(msgtype: str) -> Any:
    """The rosidl Python class of a ROS 2 type name such as ``sensor_msgs/msg/JointState``.

    Raises
    ------
    ParameterError
        The name is not ``package/msg/Type`` or the package is not installed.
    """
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ParameterError(f"message type {msgtype!r} is not of the form package/msg/Type")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise ParameterError(f"message type {msgtype!r} is not installed (no Python module "
                             f"{parts[0]}.msg with {parts[2]})") from None


def offered_qos(node: Node, topic: str, msgtype: str | None = None) -> list[Qos]:
    """The offered QoS of the publishers of ``topic`` the graph knows, as bags store them.

    Parameters
    ----------
    node : Node
    topic : str
    msgtype : str, optional
        Only publishers of this type.
    """
    out = []
    for info in node.get_publishers_info_by_topic(topic):
        if msgtype is not None and info.topic_type != msgtype:
            continue
        p = info.qos_profile
        out.append(qos_profile(
            history=int(p.history), depth=p.depth, reliability=int(p.reliability),
            durability=int(p.durability), deadline_ns=p.deadline.nanoseconds,
            lifespan_ns=p.lifespan.nanoseconds, liveliness=int(p.liveliness),
            liveliness_lease_duration_ns=p.liveliness_lease_duration.nanoseconds,
            avoid_ros_namespace_conventions=p.avoid_ros_namespace_conventions))
    return out


def matching_qos(node: Node, topic: str, *, depth: int) -> QoSProfile:
    """A subscription QoS that matches every publisher of ``topic`` the graph knows.

    Best effort if any publisher is best effort (a reliable subscription would not match
    it), else reliable; transient-local if every publisher is (late-joiner data), else
    volatile; keep_last ``depth``.
    """
    infos = node.get_publishers_info_by_topic(topic)
    best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos)
    latched = bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _interface_qos(topic: str) -> QoSProfile:
    if topic == hi.CLOCK:
        return hi.CLOCK_QOS
    if topic == hi.DIAGNOSTICS:
        return hi.DIAGNOSTICS_QOS
    return hi.DATA_QOS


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
        p = declare(self, SPECS)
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
            custom_data={"recorder": "hydro_experiments.recorder_node", "mode": p["mode"]})
        self.writer.open()  # BagError (a HydroError: exit 2) if it exists or cannot be made
        try:
            for t in topics:
                msgtype = hi.TOPIC_TYPES.get(t)
                if msgtype is None:
                    self._pending.append(t)
                else:
                    self._subscribe(t, msgtype, _interface_qos(t))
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
        request_stop()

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
        write_stats_file(self.stats_file, self.stats())


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder_node`` (``ros2 run hydro_experiments recorder_node``)."""
    return run_node(RecorderNode, args, name="recorder_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
