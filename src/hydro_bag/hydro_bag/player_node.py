"""player_node: replay a rosbag2 bag (MCAP) with its original timing, as recorded.

What ``ros2 bag play`` does, for machines with only pip-installed ROS. The player
republishes each message's recorded CDR bytes unchanged (``Publisher.publish(bytes)``),
so the header stamps (the sample times on the 1 kHz grid) are those of the run.

* **Timing.** Message ``i`` is due ``(log_time_i - log_time_0) / rate`` after the start
  of the playback (``log_time_0``: the first message played, after ``start_offset``).
  Everything is precomputed when the node starts: the bag's selected messages are loaded
  into memory (about their size plus ~100 bytes each; ~200,000 messages/s) and grouped
  into *batches* of messages due within :data:`BATCH_NS` of each other (at 1 kHz: the
  messages of one sample). The playback thread sleeps until a batch is due (monotonic
  clock) and publishes it; a late batch goes out at once, so lateness does not
  accumulate. Measured at rate 1 with 10 topics at 1 kHz on a loaded 2-core machine:
  median arrival-time error 0.15 ms, 99 % within 3 ms, 10 s played in 10.000 s.
  Batch lateness is reported in ``stats_file``.
* **rate = 0** plays as fast as possible (e.g. to run the estimator over a recording):
  messages back to back, ~70,000 messages/s with one subscriber on a 2-core machine.
  DDS has no end-to-end flow control: a subscriber whose callbacks are slower than that
  falls behind, and once it is more than its history depth behind (1000 messages per
  topic with ``DATA_QOS``) it loses the oldest ones. A bag of at most 1000 messages per
  topic reaches a matched ``DATA_QOS`` subscriber complete (lost packets are resent
  while the player waits for acknowledgements, see *End*); for a longer bag and a slow
  consumer use a finite rate (e.g. 10) instead. (``Publisher.wait_for_all_acked``
  cannot pace the player: with Fast DDS' default heartbeat period one acknowledgement
  takes 50-300 ms.)
* **QoS.** Each topic is published with its recorded offered QoS where sensible:
  reliability and durability as recorded (reliable if any recorded publisher was;
  transient-local if all were), always reliable for /hydro data topics, keep_last with
  depth ``max(recorded depth, 1000)``; the deadline, lifespan and liveliness policies
  are not copied (they describe the original timing). Topics recorded without QoS use
  the interface's (``DATA_QOS``, ``DIAGNOSTICS_QOS``, ``CLOCK_QOS``).
* **remap_prefix** (e.g. ``/replay``) publishes ``/hydro/x`` as ``/replay/hydro/x``, so a
  replay can run next to a live graph.
* **wait_for_subscribers**: before playing, wait until every data topic (every /hydro
  topic played, or every topic if none is) has that many subscribers; give up after
  ``start_timeout`` (exit status 1).
* **End.** With ``exit_when_done`` (default) the node waits (up to ``ack_timeout``,
  10 s) until reliable subscribers have acknowledged everything, then exits with status
  0; otherwise it keeps its publishers until stopped. The wait matters: a message
  dropped on the way (e.g. a full shared-memory queue of a busy subscriber after a
  rate-0 burst) is resent only on a NACK, which Fast DDS' heartbeat (every 3 s by
  default) brings about; exiting before would lose it. The acknowledgement of the last
  messages typically takes 0.1-3 s; ``ack_timeout:=0`` exits at once. ``loop`` plays the
  bag again and again. Ctrl-C/SIGTERM stop the playback at once.

Parameters are listed in :data:`SPECS`; ``bag`` is required. Exit status 2 for a bad
parameter, a missing or unreadable bag, an unknown topic or a message type that is not
installed.
"""

from __future__ import annotations

import gc
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Connection, ConnectionExtRosbag2, QosDurability, QosReliability

from hydro_bag import BagError, BagReader
from hydro_bag.qos import message_class
from hydro_msgs_py import interface as hi
from hydro_msgs_py import node_support as ns
from hydro_msgs_py.errors import ParameterError

__all__ = ["SPECS", "BATCH_NS", "Schedule", "load_schedule", "PlayerNode", "main"]

BATCH_NS = 250_000
"""Messages due within this long after a batch's first one go out with it [ns]: a
quarter of the 1 kHz sample period, so the messages of one sample (received within a few
hundred microseconds of each other) go out together and the sample period is kept."""
_CHUNK = 500  # rate = 0: messages between two checks for a stop request
MIN_DEPTH = 1000
"""Smallest history depth of the player's publishers."""
_MAX_SLEEP_S = 0.1  # sleep in slices of at most this, to notice a stop request

SPECS: tuple[ns.ParamSpec, ...] = ns.COMMON + (
    ns.spec("bag", "", "bag directory to play; required"),
    ns.spec("rate", 1.0, "playback speed factor on the recorded log times; 0: as fast as "
            "possible", minimum=0.0, maximum=1000.0),
    ns.StringListSpec("topics", [], "topics to play; empty: every topic of the bag"),
    ns.spec("start_offset", 0.0, "skip this much of the beginning of the bag", unit="s",
            minimum=0.0),
    ns.spec("loop", False, "play the bag again from its start after its end, until stopped"),
    ns.spec("remap_prefix", "", "publish /hydro/x as <remap_prefix>/hydro/x (e.g. /replay); "
            "empty: the recorded names"),
    ns.spec("wait_for_subscribers", 0, "wait until every data topic has this many "
            "subscribers before playing", minimum=0, maximum=100),
    ns.spec("start_timeout", 60.0, "give up (exit status 1) when the subscribers are not "
            "there within", unit="s", minimum=0.1),
    ns.spec("exit_when_done", True, "exit when the playback ends; false: keep the publishers "
            "until stopped"),
    ns.spec("ack_timeout", 10.0, "at the end, wait up to this long (in all) for reliable "
            "subscribers to acknowledge every message; 0: do not wait", unit="s", minimum=0.0,
            maximum=60.0),
    ns.spec("stats_file", "", "write the playback statistics (JSON) here at the end; empty: "
            "none"),
)


@dataclass
class Schedule:
    """The precomputed playback of one bag.

    Attributes
    ----------
    topics : list of str
        Recorded topic names, indexed by ``topic_index``.
    connections : list of Connection
        One recorded connection per topic (type, offered QoS).
    topic_index : list of int, length N
        Topic of each message.
    data : list of bytes, length N
        Serialized messages in log-time order.
    offset_ns : ndarray of int64, shape (N,)
        Log time minus the first message's [ns].
    counts : dict of str to int
        Messages per topic.
    """

    topics: list[str]
    connections: list[Connection]
    topic_index: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)
    offset_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    counts: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.data)

    def batches(self, rate: float) -> tuple[list[int], list[int]]:
        """Due time [ns after start] and end index of each batch at ``rate`` (0: all at 0).

        Batch ``b`` holds messages ``ends[b-1]:ends[b]``; a batch is the run of messages
        due within :data:`BATCH_NS` of its first one.
        """
        n = len(self.data)
        if n == 0:
            return [], []
        if rate == 0:
            return [0], [n]
        due = np.floor(self.offset_ns / rate).astype(np.int64)
        starts = [0]
        first = int(due[0])
        for i in range(1, n):  # O(N) once at start
            d = int(due[i])
            if d - first > BATCH_NS:
                starts.append(i)
                first = d
        dues = [int(due[s]) for s in starts]
        ends = starts[1:] + [n]
        return dues, ends


def load_schedule(path: str, *, topics: list[str] | None = None,
                  start_offset_ns: int = 0) -> Schedule:
    """Load the messages of a bag to play.

    Parameters
    ----------
    path : str
        Bag directory.
    topics : list of str, optional
        Only these (default all).
    start_offset_ns : int
        Skip the messages logged less than this after the bag's first one [ns].

    Raises
    ------
    BagError
        Not a bag, unknown topic, a topic with two types.
    """
    with BagReader(path) as bag:
        conns: dict[str, Connection] = {}
        for c in bag.connections:
            if topics and c.topic not in topics:
                continue
            known = conns.setdefault(c.topic, c)
            if known.msgtype != c.msgtype:
                raise BagError(f"topic {c.topic!r} of bag {path!r} has two types "
                               f"({known.msgtype}, {c.msgtype}); play one with `topics`")
        if topics:
            missing = sorted(set(topics) - set(conns))
            if missing:
                raise BagError(f"topics {missing} are not in bag {path!r} (it has "
                               f"{sorted({c.topic for c in bag.connections})})")
        names = list(conns)
        sched = Schedule(topics=names, connections=[conns[t] for t in names])
        start = bag.info.start_ns
        if start is None:
            return sched
        index = {t: i for i, t in enumerate(names)}
        log: list[int] = []
        idx, data = sched.topic_index, sched.data
        for m in bag.messages(topics=names, start_ns=start + start_offset_ns):
            idx.append(index[m.connection.topic])
            data.append(bytes(m.data))
            log.append(m.log_time)
        if log:
            t = np.asarray(log, dtype=np.int64)
            sched.offset_ns = t - t[0]
        sched.counts = {t: 0 for t in names}
        for i in idx:
            sched.counts[names[i]] += 1
        return sched


def _publisher_qos(topic: str, conn: Connection) -> QoSProfile:
    """The QoS to replay ``topic`` with (see the module docstring)."""
    recorded = (conn.ext.offered_qos_profiles if isinstance(conn.ext, ConnectionExtRosbag2)
                else [])
    if not recorded:
        base = (hi.CLOCK_QOS if topic == hi.CLOCK else hi.DIAGNOSTICS_QOS
                if topic == hi.DIAGNOSTICS else hi.DATA_QOS)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=max(base.depth, MIN_DEPTH),
                          reliability=base.reliability, durability=base.durability)
    reliable = (topic.startswith("/hydro/")
                or any(q.reliability == QosReliability.RELIABLE for q in recorded))
    # /hydro data is offered transient-local, as the graph's own publishers do: then the
    # graph's lockstep inputs (transient-local) match a replay of any bag
    latched = (topic.startswith("/hydro/")
               or all(q.durability == QosDurability.TRANSIENT_LOCAL for q in recorded))
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max([MIN_DEPTH, *(q.depth for q in recorded)]),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _remapped(prefix: str, topic: str) -> str:
    if not prefix:
        return topic
    name = prefix.rstrip("/") + topic
    try:
        validate_full_topic_name(name)
    except Exception:  # rclpy raises InvalidTopicNameException with the reason
        raise ParameterError(f"parameter 'remap_prefix' = {prefix!r} is not allowed "
                             f"(allowed: an absolute name such as /replay; {name!r} is not "
                             f"a valid topic name)") from None
    return name


class PlayerNode(Node):
    """The player (see the module docstring).

    Attributes
    ----------
    schedule : Schedule
        The messages to play.
    published : int
        Messages published so far.
    exit_code : int
        0, or 1 when the subscribers did not come within ``start_timeout``.
    """

    def __init__(self, *, cli_args: list[str] | None = None) -> None:
        super().__init__("player", cli_args=cli_args)
        p = ns.declare(self, SPECS)
        if not p["bag"]:
            raise ParameterError("parameter 'bag' is required: the bag directory to play, "
                                 "e.g. -p bag:=runs/step_01")
        prefix: str = p["remap_prefix"]
        if prefix and not prefix.startswith("/"):
            raise ParameterError(f"parameter 'remap_prefix' = {prefix!r} is not allowed "
                                 f"(allowed: empty or an absolute name such as /replay)")
        self.executor_kind: str = p["executor"]
        self.bag_path: str = p["bag"]
        self.rate: float = p["rate"]
        self.loop: bool = p["loop"]
        self.wait_for: int = p["wait_for_subscribers"]
        self.start_timeout: float = p["start_timeout"]
        self.exit_when_done: bool = p["exit_when_done"]
        self.ack_timeout: float = p["ack_timeout"]
        self.stats_file: str = p["stats_file"]
        self.exit_code = 0
        self.published = 0
        self.passes = 0
        self.state = "loading"

        sched = load_schedule(self.bag_path, topics=p["topics"] or None,
                              start_offset_ns=int(round(p["start_offset"] * 1e9)))
        self.schedule = sched
        self.names = [_remapped(prefix, t) for t in sched.topics]
        classes = [message_class(c.msgtype) for c in sched.connections]  # before publishers
        self.topic_publishers: list[Publisher] = [
            self.create_publisher(cls, name, _publisher_qos(t, c))
            for cls, name, t, c in zip(classes, self.names, sched.topics, sched.connections,
                                       strict=True)]
        data_topics = [i for i, t in enumerate(sched.topics) if t.startswith("/hydro/")]
        self._data_publishers = ([self.topic_publishers[i] for i in data_topics]
                                 or self.topic_publishers)
        self._dues, self._ends = sched.batches(self.rate)
        # The loaded messages live until the end: keep the collector from scanning them.
        gc.collect()
        gc.freeze()
        self._lateness: list[int] = []
        self._wall_ns = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._start_timer = self.create_timer(0.001, self._start)
        self.get_logger().info(
            f"playing {len(sched)} messages of {len(sched.topics)} topics from "
            f"{self.bag_path} at rate {self.rate:g}" + (" (as fast as possible)"
                                                         if self.rate == 0 else "")
            + (f" under {prefix}" if prefix else "") + (", looping" if self.loop else ""))

    # ------------------------------------------------------------------ playback
    def _start(self) -> None:
        """First spin: start the playback thread (the executor is running now)."""
        self._start_timer.cancel()
        self.destroy_timer(self._start_timer)
        self._thread = threading.Thread(target=self._run, name="player", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            if not self._wait_for_subscribers():
                return
            self.state = "playing"
            start = time.monotonic_ns()
            while not self._stop.is_set():
                if not self._play_once():
                    break
                self.passes += 1
                if not self.loop or not len(self.schedule):
                    break
            self._wall_ns = time.monotonic_ns() - start
            if self._stop.is_set():
                return
            self.state = "done"
            self._wait_for_acks()
            self.get_logger().info(
                f"played {self.published} messages in {self._wall_ns * 1e-9:.3f} s")
            if self.exit_when_done:
                self.write_stats()
                ns.request_stop()
        except Exception as err:  # noqa: BLE001 - a stop during publish: context gone
            if not self._stop.is_set():
                self.state = "failed"
                self.exit_code = 1
                self.get_logger().error(f"playback failed: {err!r}")
                ns.request_stop()

    def _wait_for_acks(self) -> None:
        """Give reliable subscribers up to ``ack_timeout`` (in all) to acknowledge."""
        if self.ack_timeout <= 0:
            return
        deadline = time.monotonic() + self.ack_timeout
        pending = []
        for pub in self.topic_publishers:
            left = max(0.0, deadline - time.monotonic())
            if self._stop.is_set():
                return
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                pending.append(pub.topic_name)
        if pending:
            self.get_logger().warning(
                f"not every message was acknowledged within {self.ack_timeout:g} s on "
                f"{pending}: a subscriber may have missed some")

    def _wait_for_subscribers(self) -> bool:
        if self.wait_for <= 0:
            return True
        self.state = "waiting"
        deadline = time.monotonic() + self.start_timeout
        while not self._stop.is_set():
            if all(p.get_subscription_count() >= self.wait_for for p in self._data_publishers):
                return True
            if time.monotonic() > deadline:
                counts = {p.topic_name: p.get_subscription_count()
                          for p in self._data_publishers}
                self.get_logger().error(
                    f"not playing: fewer than {self.wait_for} subscribers within "
                    f"{self.start_timeout:g} s (subscribers per topic: {counts})")
                self.state = "failed"
                self.exit_code = 1
                ns.request_stop()
                return False
            time.sleep(0.01)
        return False

    def _play_once(self) -> bool:
        """One pass over the bag; False if stopped."""
        pubs = [p.publish for p in self.topic_publishers]
        idx, data = self.schedule.topic_index, self.schedule.data
        stop = self._stop
        monotonic_ns, sleep = time.monotonic_ns, time.sleep
        if self.rate == 0:
            return self._play_fast(pubs, idx, data)
        late = self._lateness = []  # statistics of the last pass
        t0 = monotonic_ns()
        i = 0
        for due, end in zip(self._dues, self._ends, strict=True):
            due += t0
            while True:
                now = monotonic_ns()
                wait = due - now
                if wait <= 0:
                    break
                sleep(min(wait * 1e-9, _MAX_SLEEP_S))
            if stop.is_set():
                return False
            late.append(now - due)
            self.published += end - i
            while i < end:
                pubs[idx[i]](data[i])
                i += 1
        return True

    def _play_fast(self, pubs: list[Any], idx: list[int], data: list[bytes]) -> bool:
        """rate = 0: publish back to back."""
        n = len(data)
        for start in range(0, n, _CHUNK):
            if self._stop.is_set():
                return False
            for i in range(start, min(start + _CHUNK, n)):
                pubs[idx[i]](data[i])
            self.published += min(_CHUNK, n - start)
        return True

    # ------------------------------------------------------------------ end
    def stats(self) -> dict[str, Any]:
        """Playback statistics: messages, passes, wall time, batch lateness [us].

        ``lateness_us``: how late batches went out relative to their due time, over the
        last pass (p50, p99, max, mean) [us].
        """
        late = np.asarray(self._lateness, dtype=np.float64) * 1e-3
        recorded = (int(self.schedule.offset_ns[-1]) if len(self.schedule) else 0) * 1e-9
        out: dict[str, Any] = {
            "bag": self.bag_path, "state": self.state, "rate": self.rate,
            "messages": len(self.schedule), "published": self.published,
            "passes": self.passes, "batches": len(self._dues),
            "recorded_duration_s": recorded, "wall_duration_s": self._wall_ns * 1e-9,
            "topics": {n: self.schedule.counts.get(t, 0)
                       for n, t in zip(self.names, self.schedule.topics, strict=True)}}
        if late.size:
            out["lateness_us"] = {"p50": float(np.percentile(late, 50)),
                                  "p99": float(np.percentile(late, 99)),
                                  "max": float(late.max()), "mean": float(late.mean())}
        return out

    def write_stats(self) -> None:
        ns.write_stats_file(self.stats_file, self.stats())

    def close(self) -> None:
        """Stop the playback thread and write ``stats_file``."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self.write_stats()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``player_node`` (``ros2 run hydro_bag player_node``)."""
    return ns.run_node(PlayerNode, args, name="player_node")


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
