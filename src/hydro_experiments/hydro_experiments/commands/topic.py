"""``hydro topic list|echo|hz``: what ``ros2 topic`` does, for machines with only pip ROS.

Built on rclpy's graph API (``Node.get_topic_names_and_types``,
``get_publishers_info_by_topic``); no daemon, so every call discovers the graph afresh
(on this host and ``ROS_DOMAIN_ID``, like every process of the project):

* ``list`` discovers for at least ``--spin-time`` (default 1 s) and then until the
  topic set has been stable for :data:`SETTLE_S`, at most ``--timeout`` (default 4 s;
  with no other process found it waits that long), then prints the topics, with ``-t``
  their types, with ``-v`` also their publisher and subscriber counts. This command's
  own node is left out of the counts and the list. Fast DDS discovers a process on this
  host in ~0.1 s, but now and then only at its next announcement (up to ~3 s later): a
  process missing from the list may just not be discovered yet (raise ``--spin-time``).
* ``echo TOPIC`` waits (up to ``--timeout``) for a publisher of the topic, subscribes with
  a QoS that matches its publishers (best effort if any is, transient-local if all are)
  and prints each message as YAML (``---`` between messages), until ``--count``
  messages (``--once``: one) or Ctrl-C.
* ``hz TOPIC`` subscribes without deserialising (``raw=True``), takes the arrival time
  of each message as the middleware stamped it on reception
  (``MessageInfo.received_timestamp``, system clock; so a busy moment of this process
  does not bunch the arrivals up) and prints, every second, the average rate and the
  minimum, maximum and standard deviation of the period over the last ``--window``
  messages, like ``ros2 topic hz``; ``--duration`` stops after that long.

A topic that has no publisher within ``--timeout`` is an error (``error: ...``, exit
status 2). rclpy is imported only when one of these commands runs.
"""

from __future__ import annotations

import argparse
import array
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from hydro_msgs_py.errors import HydroError

if TYPE_CHECKING:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

__all__ = ["SETTLE_S", "add_parser", "message_to_plain", "message_to_yaml", "hz_stats",
           "run_list", "run_echo", "run_hz"]

SETTLE_S = 0.5
"""``list``: the topic set must not have changed for this long [s]."""
_POLL_S = 0.05


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("topic", help="list topics, print their messages, measure their rate "
                                     "(ros2 topic list/echo/hz)")
    psub = p.add_subparsers(dest="topic_command", required=True, metavar="ACTION")

    ls = psub.add_parser("list", help="topics of the graph")
    ls.add_argument("-t", "--show-types", action="store_true", help="also the types")
    ls.add_argument("-v", "--verbose", action="store_true",
                    help="also the types and the publisher/subscriber counts")
    ls.add_argument("--spin-time", type=float, default=1.0, metavar="S",
                    help="shortest discovery time (default 1 s)")
    ls.add_argument("--timeout", type=float, default=4.0, metavar="S",
                    help="longest discovery time (default 4 s)")
    ls.set_defaults(run=run_list)

    echo = _topic_action(psub, "echo", "print the messages of a topic (YAML)", run_echo)
    echo.add_argument("--count", type=int, default=0, metavar="N",
                      help="stop after N messages (default: until Ctrl-C)")
    echo.add_argument("--once", action="store_true", help="print one message and stop")

    hz = _topic_action(psub, "hz", "rate of a topic (average, period min/max/std)", run_hz)
    hz.add_argument("--window", type=int, default=10000, metavar="N",
                    help="statistics over the last N messages (default 10000)")
    hz.add_argument("--duration", type=float, default=0.0, metavar="S",
                    help="stop after S seconds of measuring (default: until Ctrl-C)")


def _topic_action(psub: argparse._SubParsersAction, name: str, text: str,
                  run: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """The parser of an action on one topic: ``TOPIC`` and the ``--timeout`` [s] for its
    publisher; ``run`` runs it."""
    p = psub.add_parser(name, help=text)
    p.add_argument("topic", metavar="TOPIC")
    p.add_argument("--timeout", type=float, default=5.0, metavar="S",
                   help="wait this long for a publisher (default 5 s)")
    p.set_defaults(run=run)
    return p


# --------------------------------------------------------------------------------------
# Formatting (pure)
# --------------------------------------------------------------------------------------

def message_to_plain(value: Any) -> Any:
    """A rosidl message as plain dicts, lists and scalars (for YAML or JSON).

    Messages (anything with ``get_fields_and_field_types``) become dicts in field order;
    ``array.array``, numpy arrays and sequences become lists; a ``byte`` field (``bytes``
    of length 1) becomes its integer value, longer ``bytes`` a list of integers.
    """
    if hasattr(value, "get_fields_and_field_types"):
        return {name: message_to_plain(getattr(value, name))
                for name in value.get_fields_and_field_types()}
    if isinstance(value, (bytes, bytearray)):
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, (array.array, np.ndarray)):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [message_to_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def message_to_yaml(msg: Any) -> str:
    """One message as YAML text (field order kept), like ``ros2 topic echo`` prints it."""
    return yaml.safe_dump(message_to_plain(msg), sort_keys=False, default_flow_style=False,
                          allow_unicode=True, width=100)


def hz_stats(arrivals_ns: Any) -> dict[str, float] | None:
    """Rate statistics of arrival times.

    Parameters
    ----------
    arrivals_ns : array_like of int, shape (N,)
        Arrival times [ns], increasing.

    Returns
    -------
    dict or None
        ``rate`` (1 / mean period) [Hz], ``min``, ``max``, ``std`` of the period [s],
        ``window`` (periods used); ``None`` with fewer than two arrivals.
    """
    t = np.asarray(arrivals_ns, dtype=np.int64)
    if t.size < 2:
        return None
    period = np.diff(t) * 1e-9
    mean = float(period.mean())
    return {"rate": 1.0 / mean if mean > 0 else float("inf"), "min": float(period.min()),
            "max": float(period.max()), "std": float(period.std()),
            "window": int(period.size)}


# --------------------------------------------------------------------------------------
# rclpy side
# --------------------------------------------------------------------------------------

@contextmanager
def _graph_node() -> Iterator[tuple[Node, SingleThreadedExecutor]]:
    """An rclpy context with one anonymous node (no /rosout, no parameter services)."""
    import os

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = Node(f"hydro_topic_{os.getpid()}", context=context, enable_rosout=False,
                start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _foreign(node: Node, infos: list[Any]) -> list[Any]:
    """Endpoints not belonging to this command's own node."""
    me, ns = node.get_name(), node.get_namespace()
    return [i for i in infos if not (i.node_name == me and i.node_namespace == ns)]


def _spin_for(executor: Any, seconds: float) -> None:
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin_once(timeout_sec=seconds)
    except ExternalShutdownException:
        raise KeyboardInterrupt from None


def _wait_for_publisher(node: Node, executor: Any, topic: str, timeout: float) -> list[str]:
    """Types of ``topic`` once it has a publisher; :class:`HydroError` after ``timeout``."""
    if not topic.startswith("/"):
        topic = "/" + topic
    deadline = time.monotonic() + timeout
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types and _foreign(node, node.get_publishers_info_by_topic(topic)):
            return types
        if time.monotonic() > deadline:
            known = sorted(t for t, _ in node.get_topic_names_and_types()
                           if _foreign(node, node.get_publishers_info_by_topic(t)))
            raise HydroError(f"topic {topic!r} does not exist: no publisher within "
                             f"{timeout:g} s on ROS_DOMAIN_ID "
                             f"{node.context.get_domain_id()} (topics seen: "
                             f"{', '.join(known) or 'none'})")
        _spin_for(executor, _POLL_S)


def _subscribe(node: Node, topic: str, types: list[str], callback: Any, *, raw: bool,
               depth: int) -> Any:
    from hydro_bag.qos import matching_qos, message_class

    cls = message_class(types[0])
    return node.create_subscription(cls, topic, callback,
                                    matching_qos(node, topic, depth=depth), raw=raw)


def run_list(args: argparse.Namespace) -> int:
    with _graph_node() as (node, executor):
        start = time.monotonic()
        deadline = start + max(args.timeout, args.spin_time)
        seen: list[tuple[str, list[str]]] = []
        stable_since = start
        while time.monotonic() < deadline:
            _spin_for(executor, _POLL_S)
            now = node.get_topic_names_and_types()
            t = time.monotonic()
            if now != seen:
                seen, stable_since = now, t
            elif (t - start >= args.spin_time and t - stable_since >= SETTLE_S
                  and any(_foreign(node, node.get_publishers_info_by_topic(name))
                          for name, _ in seen)):
                break
        rows = []
        for topic, types in sorted(seen):
            pubs = _foreign(node, node.get_publishers_info_by_topic(topic))
            subs = _foreign(node, node.get_subscriptions_info_by_topic(topic))
            if pubs or subs:
                rows.append((topic, ", ".join(types), len(pubs), len(subs)))
    if args.verbose:
        wn = max((len(r[0]) for r in rows), default=0)
        wt = max((len(r[1]) for r in rows), default=0)
        for name, type_text, npub, nsub in rows:
            print(f"{name:<{wn}}  [{type_text}]{'':<{wt - len(type_text)}}  "
                  f"{npub} publisher{'' if npub == 1 else 's'}, "
                  f"{nsub} subscriber{'' if nsub == 1 else 's'}")
    elif args.show_types:
        for name, type_text, _, _ in rows:
            print(f"{name} [{type_text}]")
    else:
        for name, *_ in rows:
            print(name)
    return 0


def run_echo(args: argparse.Namespace) -> int:
    count = 1 if args.once else args.count
    if count < 0:
        raise HydroError(f"--count {count} must be >= 0 (0: until Ctrl-C)")
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    printed = 0
    try:
        with _graph_node() as (node, executor):
            types = _wait_for_publisher(node, executor, topic, args.timeout)

            def on_message(msg: Any) -> None:
                nonlocal printed
                if count and printed >= count:
                    return
                print(message_to_yaml(msg) + "---", flush=True)
                printed += 1

            _subscribe(node, topic, types, on_message, raw=False, depth=100)
            while not count or printed < count:
                _spin_for(executor, 0.1)
    except KeyboardInterrupt:
        pass
    return 0


def _print_hz(stats: dict[str, float] | None) -> None:
    if stats is None:
        print("no new messages", flush=True)
        return
    print(f"average rate: {stats['rate']:.3f}\n"
          f"\tmin: {stats['min']:.6f}s max: {stats['max']:.6f}s "
          f"std dev: {stats['std']:.6f}s window: {stats['window']}", flush=True)


def run_hz(args: argparse.Namespace) -> int:
    if args.window < 1:
        raise HydroError(f"--window {args.window} must be >= 1")
    if args.duration < 0:
        raise HydroError(f"--duration {args.duration} must be >= 0 (0: until Ctrl-C)")
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    arrivals: deque[int] = deque(maxlen=args.window + 1)
    try:
        with _graph_node() as (node, executor):
            types = _wait_for_publisher(node, executor, topic, args.timeout)
            clock = time.time_ns
            append = arrivals.append

            def on_message(_raw: bytes, info: Any) -> None:
                append(info.get("received_timestamp") or clock())

            _subscribe(node, topic, types, on_message, raw=True, depth=1000)
            start = time.monotonic()
            next_print = start + 1.0
            last_seen: int | None = None
            while not args.duration or time.monotonic() - start < args.duration:
                _spin_for(executor, 0.01)
                if time.monotonic() >= next_print:
                    next_print += 1.0
                    newest = arrivals[-1] if arrivals else None
                    _print_hz(hz_stats(arrivals) if newest != last_seen else None)
                    last_seen = newest
            if args.duration:
                if len(arrivals) < 2:
                    raise HydroError(f"fewer than two messages on {topic} in "
                                     f"{args.duration:g} s: no rate")
                _print_hz(hz_stats(arrivals))
    except KeyboardInterrupt:
        pass
    return 0
