"""Bag I/O of hydro-servo: rosbag2 bags (version 9, MCAP) written and read through rosbags.

The project has no ``ros2 bag``; this module does its work for the recorder, the player
and the analysis, in plain Python (no rclpy):

* :class:`BagWriter` records already-serialized CDR messages (what a subscription with
  ``raw=True`` delivers) with an integer-nanosecond log time, on top of
  :class:`rosbags.rosbag2.Writer` (``version=9``, MCAP storage, the Jazzy typestore).
* :func:`reindex` repairs a bag whose recorder was killed (SIGKILL, power, disk full):
  the job of ``ros2 bag reindex``.
* :class:`BagReader`, :func:`bag_info`, :func:`read_arrays` read a bag back: messages in
  log-time order with their serialized bytes (for a player), deserialized messages, and
  per-topic numpy arrays for analysis.
* :func:`check_stamps` finds samples missing from the 1 kHz grid of header stamps
  (dropped by DDS or by the recorder), duplicates and out-of-order samples.

Durability of a recording
-------------------------
rosbags' MCAP writer keeps the current chunk in memory and writes it out only when it
exceeds 1 MiB (a fixed size, ``McapWriter.write``) or at close; the summary (schemas,
channels, chunk indexes, statistics) and the footer are written only at close, and
``metadata.yaml`` after that. A recorder killed before ``close`` would therefore lose up
to 1 MiB of messages and leave no index at all. :class:`BagWriter` bounds the loss:

* It *flushes* after every ``flush_every`` messages, and whenever a write (or a call of
  :meth:`BagWriter.flush_if_due`) finds that ``flush_period_ns`` have passed since the
  last flush. A flush closes the pending chunk (``McapWriter.close_chunk``, the method
  rosbags itself calls), writes the chunk and its message indexes to the file and
  flushes Python's buffer to the operating system (``write(2)``); with ``fsync=True`` it
  also calls ``fsync(2)``.
* **What survives a SIGKILL** of the recording process: every message written before the
  last completed flush, i.e. the first :attr:`BagWriter.messages_flushed` messages, because
  after ``write(2)`` the bytes belong to the kernel's page cache. The loss is at most
  ``flush_every - 1`` messages and at most ``flush_period_ns`` of traffic, provided the
  recorder calls :meth:`BagWriter.flush_if_due` from a timer so that a quiet spell cannot
  hold messages back. **What survives a power loss or kernel crash**: the same with
  ``fsync=True``; without it, whatever the kernel had written back.
* After a kill there is no ``metadata.yaml`` and no summary; :func:`reindex` recovers
  every complete record (and the complete messages at the start of a chunk that was cut
  short) and writes a complete bag.
* A write error (``ENOSPC`` disk full, ``EFBIG`` file size limit) raises :class:`BagError`
  naming the path and the reason; the writer refuses further writes, closes the file
  without summary, and everything flushed before the error is recoverable by
  :func:`reindex`.
* A normal :meth:`BagWriter.close` (also when the ``with`` block is left by an exception
  other than a write error, e.g. ``KeyboardInterrupt``) writes the summary, the footer and
  a ``metadata.yaml`` with counts per topic, start, duration, storage ``mcap`` and
  version 9.

Library code: raises :class:`BagError` (a :class:`~hydro_plant.errors.HydroError`) or
:class:`~hydro_plant.errors.ParameterError`, never prints.
"""

from __future__ import annotations

import errno
import functools
import operator
import os
import shutil
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, SupportsIndex

import numpy as np
import numpy.typing as npt
import yaml
from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.records import Schema as McapSchema
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinitionFormat,
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from hydro_experiments import _mcap_recovery
from hydro_plant.errors import HydroError, ParameterError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "BAG_VERSION",
    "DEFAULT_FLUSH_EVERY",
    "DEFAULT_FLUSH_PERIOD_NS",
    "SAMPLE_PERIOD_NS",
    "BagError",
    "BagInfo",
    "BagMessage",
    "BagReader",
    "BagWriter",
    "Gap",
    "ReindexReport",
    "StampReport",
    "TopicArrays",
    "TopicSummary",
    "bag_info",
    "check_stamps",
    "jazzy_typestore",
    "qos_fields",
    "qos_profile",
    "qos_text",
    "read_arrays",
    "reindex",
]

BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (Jazzy)."""
DEFAULT_FLUSH_EVERY = 1000
"""Messages between two flushes of :class:`BagWriter` (at most this many lost on SIGKILL)."""
DEFAULT_FLUSH_PERIOD_NS = 100_000_000
"""Longest time between two flushes of :class:`BagWriter` [ns] (100 ms)."""
SAMPLE_PERIOD_NS = 1_000_000
"""Period of the sample grid of header stamps [ns] (1 kHz)."""

_NS_PER_S = 1_000_000_000
_MAX_TIME_NS = 2**63


class BagError(HydroError):
    """A bag cannot be written, read or repaired; the message names the path and the reason."""


@functools.cache
def jazzy_typestore() -> Typestore:
    """The shared ROS 2 Jazzy typestore of rosbags (do not register types into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------------------
# QoS profiles as rosbag2 stores them
# --------------------------------------------------------------------------------------

def _policy(enum: Any, value: int | str, what: str) -> Any:
    try:
        if isinstance(value, str):
            return enum.__members__[value.upper()]
        return enum(int(value))
    except (KeyError, ValueError):
        allowed = ", ".join(f"{m.name.lower()}={m.value}" for m in enum)
        raise ParameterError(f"QoS {what} {value!r} is not one of: {allowed}") from None


def _qos_time(ns: int, what: str) -> QosTime:
    ns = int(ns)
    if not 0 <= ns < _MAX_TIME_NS:
        raise ParameterError(f"QoS {what} {ns!r} ns is outside [0, 2**63) ns")
    return QosTime(ns // _NS_PER_S, ns % _NS_PER_S)


def qos_profile(
    *,
    history: int | str = "keep_last",
    depth: int = 10,
    reliability: int | str = "reliable",
    durability: int | str = "volatile",
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: int | str = "system_default",
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> Qos:
    """One offered QoS profile, as ``offered_qos_profiles`` in rosbag2 metadata holds it.

    Policies are given as the rmw enum values (the integer values of rclpy's
    ``HistoryPolicy``, ``ReliabilityPolicy``, ``DurabilityPolicy``, ``LivelinessPolicy``,
    which are the same as rosbags') or their names (``"best_effort"``), durations in
    integer nanoseconds (``rclpy.duration.Duration.nanoseconds``; ``2**63 - 1`` is
    rmw's "infinite", stored as ``sec: 9223372036, nsec: 854775807`` like rosbag2 does).

    Returns
    -------
    rosbags.interfaces.Qos
        Pass a list of these to :meth:`BagWriter.add_topic`.

    Raises
    ------
    ParameterError
        An unknown policy, a negative depth or duration.
    """
    if int(depth) < 0:
        raise ParameterError(f"QoS depth {depth!r} must be >= 0")
    return Qos(
        _policy(QosHistory, history, "history"),
        int(depth),
        _policy(QosReliability, reliability, "reliability"),
        _policy(QosDurability, durability, "durability"),
        _qos_time(deadline_ns, "deadline"),
        _qos_time(lifespan_ns, "lifespan"),
        _policy(QosLiveliness, liveliness, "liveliness"),
        _qos_time(liveliness_lease_duration_ns, "liveliness_lease_duration"),
        bool(avoid_ros_namespace_conventions),
    )


def qos_fields(qos: Qos) -> dict[str, int | bool]:
    """The inverse of :func:`qos_profile`: policies as rmw integers, durations in ns.

    A player builds ``rclpy.qos.QoSProfile(history=d["history"], depth=d["depth"], ...,
    deadline=Duration(nanoseconds=d["deadline_ns"]), ...)`` from it.
    """
    def ns(t: QosTime) -> int:
        return t.sec * _NS_PER_S + t.nsec

    return {
        "history": qos.history.value,
        "depth": qos.depth,
        "reliability": qos.reliability.value,
        "durability": qos.durability.value,
        "deadline_ns": ns(qos.deadline),
        "lifespan_ns": ns(qos.lifespan),
        "liveliness": qos.liveliness.value,
        "liveliness_lease_duration_ns": ns(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


def qos_text(qos: Qos) -> str:
    """``reliable/volatile/keep_last(10)``: a QoS profile in one short line."""
    depth = f"({qos.depth})" if qos.history == QosHistory.KEEP_LAST else ""
    return (f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}/"
            f"{qos.history.name.lower()}{depth}")


def _io_reason(err: OSError) -> str:
    code = errno.errorcode.get(err.errno, str(err.errno)) if err.errno is not None else "?"
    hint = {errno.ENOSPC: " (disk full)", errno.EFBIG: " (file size limit reached)"}
    return f"{err.strerror or err} [{code}]{hint.get(err.errno or 0, '')}"


# --------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------

class BagWriter:
    """Record serialized messages into a new rosbag2 bag (version 9, MCAP), kill-safe.

    Use it as a context manager; see the module docstring for what survives a SIGKILL.

    Parameters
    ----------
    path : str or Path
        The bag directory to create (must not exist). The MCAP file is
        ``path / (path.name + ".mcap")``.
    flush_every : int
        Flush after this many messages (>= 1).
    flush_period_ns : int
        Flush when this long has passed since the last flush, checked on every
        :meth:`write` and :meth:`flush_if_due` [ns] (>= 0; 0 flushes on every write).
    fsync : bool
        Also ``fsync`` the file on every flush and at close (survives power loss; a flush
        then costs a disk round trip).
    typestore : Typestore, optional
        Where message definitions and type hashes come from (default: Jazzy).
    custom_data : mapping of str to str, optional
        Written to ``custom_data`` in ``metadata.yaml``.
    clock : callable returning int, optional
        Monotonic time [ns] used for ``flush_period_ns`` (default ``time.monotonic_ns``).

    Attributes
    ----------
    messages_written : int
        Messages handed to :meth:`write` and accepted.
    messages_flushed : int
        The first ``messages_flushed`` written messages are in the operating system's
        hands: they survive a SIGKILL (and, with ``fsync``, a power loss).
    flushes : int
        Chunks closed by flushes of this class.
    error : BagError or None
        The write error that made the bag read-only, if any.

    Notes
    -----
    Thread-safe: every method takes an internal lock, so subscription callbacks and a
    flush timer may run in different threads of a multi-threaded executor.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        flush_every: int = DEFAULT_FLUSH_EVERY,
        flush_period_ns: int = DEFAULT_FLUSH_PERIOD_NS,
        fsync: bool = False,
        typestore: Typestore | None = None,
        custom_data: Mapping[str, str] | None = None,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if isinstance(flush_every, bool) or int(flush_every) != flush_every or flush_every < 1:
            raise ParameterError(f"flush_every {flush_every!r} must be an integer >= 1")
        if int(flush_period_ns) != flush_period_ns or flush_period_ns < 0:
            raise ParameterError(f"flush_period_ns {flush_period_ns!r} must be an integer >= 0")
        self.path = Path(path)
        self.flush_every = int(flush_every)
        self.flush_period_ns = int(flush_period_ns)
        self.fsync = bool(fsync)
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        self._custom_data = dict(custom_data or {})
        for key, value in self._custom_data.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise ParameterError(f"custom_data {key!r}: {value!r} must map str to str")
        self._clock = clock
        self._lock = threading.Lock()
        self._writer: Writer | None = None
        self._storage: McapWriter | None = None
        self._connections: dict[str, Connection] = {}
        self._written: Counter[str] = Counter()
        self._flushed: dict[str, int] = {}
        self._pending = 0
        self._last_flush_ns = 0
        self._closed = False
        self.messages_written = 0
        self.messages_flushed = 0
        self.flushes = 0
        self.error: BagError | None = None

    # -- life cycle -----------------------------------------------------------------
    @property
    def file_path(self) -> Path:
        """The MCAP file of the bag."""
        return self.path / f"{self.path.name}.mcap"

    def open(self) -> None:
        """Create the bag directory and the MCAP file (header written, nothing flushed yet).

        Raises
        ------
        BagError
            The path exists, or it cannot be created.
        """
        with self._lock:
            if self._writer is not None or self._closed:
                raise BagError(f"bag {str(self.path)!r} was already opened")
            try:
                writer = Writer(self.path, version=BAG_VERSION,
                                storage_plugin=StoragePlugin.MCAP)
                writer.open()
            except WriterError as err:
                raise BagError(f"cannot create bag {str(self.path)!r}: {err}") from None
            except OSError as err:
                raise BagError(f"cannot create bag {str(self.path)!r}: "
                               f"{_io_reason(err)}") from err
            storage = writer.storage
            # The chunk control below relies on rosbags' McapWriter (rosbags 0.11.9).
            if not (isinstance(storage, McapWriter) and callable(getattr(storage, "close_chunk",
                                                                         None))
                    and hasattr(storage, "bio") and hasattr(storage, "chunk")):
                writer.abort()
                raise BagError(f"rosbags' MCAP writer {type(storage).__name__} has no "
                               f"close_chunk/bio/chunk: this rosbags version is not supported")
            for key, value in self._custom_data.items():
                writer.set_custom_data(key, value)
            try:
                storage.bio.flush()  # the magic and header: never an empty file after a kill
            except OSError as err:
                writer.abort()
                raise BagError(f"cannot write bag {str(self.path)!r}: "
                               f"{_io_reason(err)}") from err
            self._writer, self._storage = writer, storage
            self._last_flush_ns = self._clock()

    def __enter__(self) -> BagWriter:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        if exc_type is None:
            self.close()
        else:
            # Whatever ended the block, the data written so far is good: close properly
            # (after a write error close() only releases the file). The original
            # exception is the one to report; a close error is kept in ``self.error``.
            try:
                self.close()
            except BagError:
                pass
        return False

    def close(self) -> None:
        """Write the remaining messages, the summary, the footer and ``metadata.yaml``.

        Idempotent. After a write error it only releases the file (the error was raised
        by the failing call and is kept in :attr:`error`).

        Raises
        ------
        BagError
            Writing the rest of the bag failed (the bag is then left for :func:`reindex`).
        """
        with self._lock:
            if self._closed:
                return
            self._closed = True
            writer, self._writer, self._storage = self._writer, None, None
            if writer is None or self.error is not None:
                return
            try:
                writer.close()
                if self.fsync:
                    for p in (self.file_path, self.path / "metadata.yaml"):
                        fd = os.open(p, os.O_RDONLY)
                        try:
                            os.fsync(fd)
                        finally:
                            os.close(fd)
            except OSError as err:
                self._abort(writer)
                raise self._fail(err, "closing") from err
            self.messages_flushed = self.messages_written
            self._flushed = dict(self._written)

    # -- topics and messages ---------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str, *, qos: Sequence[Qos] = ()) -> Connection:
        """Register a topic (one connection) before writing its messages.

        Parameters
        ----------
        topic : str
            Topic name, e.g. ``/joint_states``.
        msgtype : str
            ROS 2 type name, e.g. ``sensor_msgs/msg/JointState``; its definition and RIHS01
            hash come from the typestore.
        qos : sequence of Qos
            The publishers' offered QoS profiles (:func:`qos_profile`); written to the MCAP
            channel metadata (YAML string) and ``metadata.yaml`` (list, version 9).

        Raises
        ------
        BagError
            Bag not open, topic already added, or unknown message type.
        """
        with self._lock:
            writer = self._writable()
            if topic in self._connections:
                raise BagError(f"topic {topic!r} was already added to bag {str(self.path)!r}")
            if msgtype not in self.typestore.fielddefs:
                raise BagError(f"message type {msgtype!r} of topic {topic!r} is not in the "
                               f"typestore (Jazzy types, e.g. sensor_msgs/msg/JointState)")
            try:
                conn = writer.add_connection(topic, msgtype, typestore=self.typestore,
                                             offered_qos_profiles=list(qos))
            except (WriterError, TypeError, AttributeError) as err:
                raise BagError(f"cannot add topic {topic!r} ({msgtype}) to bag "
                               f"{str(self.path)!r}: {err}") from None
            self._connections[topic] = conn
            self._written[topic] = 0
            return conn

    @property
    def topics(self) -> dict[str, Connection]:
        """The registered connections by topic."""
        return dict(self._connections)

    def write(self, topic: str, log_time_ns: SupportsIndex,
              data: bytes | memoryview) -> None:
        """Write one serialized (CDR) message, as received, with its log time.

        Parameters
        ----------
        topic : str
            A topic registered with :meth:`add_topic`.
        log_time_ns : int
            Receive time [ns since the epoch] (``node.get_clock().now().nanoseconds``);
            any integer type (``int``, ``numpy.int64``), not a float.
        data : bytes
            The CDR bytes, including the 4-byte encapsulation header.

        Raises
        ------
        BagError
            Unknown topic, bad log time, bag closed, or a write error (the path and the
            reason, e.g. ENOSPC); after a write error every call raises.
        """
        with self._lock:
            writer = self._writable()
            conn = self._connections.get(topic)
            if conn is None:
                raise BagError(f"topic {topic!r} was not added to bag {str(self.path)!r} "
                               f"(added: {sorted(self._connections)})")
            try:
                t = operator.index(log_time_ns)
            except TypeError:
                raise BagError(f"log time {log_time_ns!r} of {topic!r} must be an integer "
                               f"[ns]") from None
            if not 0 <= t < _MAX_TIME_NS:
                raise BagError(f"log time {t} ns of {topic!r} is outside [0, 2**63) ns")
            if not isinstance(data, bytes | bytearray | memoryview):
                raise BagError(f"data of {topic!r} must be the serialized bytes, got "
                               f"{type(data).__name__}")
            try:
                writer.write(conn, t, data)
            except OSError as err:  # rosbags closes a full (1 MiB) chunk inside write()
                self._abort(writer)
                raise self._fail(err, "writing") from err
            self.messages_written += 1
            self._written[topic] += 1
            self._pending += 1
            if (self._pending >= self.flush_every
                    or self._clock() - self._last_flush_ns >= self.flush_period_ns):
                self._flush_locked()

    def flush(self) -> None:
        """Hand every written message to the operating system now (closes the chunk).

        Raises
        ------
        BagError
            Bag closed, or a write error (path and reason).
        """
        with self._lock:
            self._writable()
            self._flush_locked()

    def flush_if_due(self) -> bool:
        """Flush if messages are pending and ``flush_period_ns`` has passed; call from a timer.

        Returns
        -------
        bool
            Whether a flush was done.
        """
        with self._lock:
            self._writable()
            if self._pending and self._clock() - self._last_flush_ns >= self.flush_period_ns:
                self._flush_locked()
                return True
            return False

    def written_per_topic(self) -> dict[str, int]:
        """Messages written, by topic."""
        with self._lock:
            return dict(self._written)

    def flushed_per_topic(self) -> dict[str, int]:
        """Messages flushed (safe from SIGKILL), by topic."""
        with self._lock:
            return {t: self._flushed.get(t, 0) for t in self._written}

    # -- internals ---------------------------------------------------------------
    def _writable(self) -> Writer:
        if self.error is not None:
            raise BagError(f"bag {str(self.path)!r} is read-only after an earlier error: "
                           f"{self.error}")
        if self._writer is None:
            state = "closed" if self._closed else "not open"
            raise BagError(f"bag {str(self.path)!r} is {state}")
        return self._writer

    def _flush_locked(self) -> None:
        storage, writer = self._storage, self._writer
        if storage is None or writer is None:
            raise BagError(f"bag {str(self.path)!r} is not open")
        # Close the chunk only if it holds messages: rosbags may just have closed a full
        # one inside write(), and a chunk of only schema/channel records can wait.
        closing = bool(storage.chunk.msgs)
        try:
            if closing:
                storage.close_chunk()
            storage.bio.flush()
            if self.fsync:
                os.fsync(storage.bio.fileno())
        except OSError as err:
            self._abort(writer)
            raise self._fail(err, "flushing") from err
        self.messages_flushed = self.messages_written
        self._flushed = dict(self._written)
        self._pending = 0
        self.flushes += closing
        self._last_flush_ns = self._clock()

    def _abort(self, writer: Writer) -> None:
        """Release the file after an I/O error (its buffer cannot be written either)."""
        self._writer, self._storage = None, None
        try:
            writer.abort()
        except OSError:
            pass

    def _fail(self, err: OSError, action: str) -> BagError:
        self.error = BagError(
            f"cannot write bag {str(self.path)!r} ({action} {str(self.file_path)!r}): "
            f"{_io_reason(err)}; the {self.messages_flushed} messages flushed before the error "
            f"are recoverable with `hydro bag reindex {self.path}`")
        return self.error


# --------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------

class BagMessage(NamedTuple):
    """One recorded message, as a player needs it.

    Attributes
    ----------
    connection : rosbags.interfaces.Connection
        ``.topic``, ``.msgtype``, ``.msgdef``, ``.digest`` (RIHS01) and
        ``.ext.offered_qos_profiles`` (list of Qos, see :func:`qos_fields`).
    log_time : int
        Log (receive) time [ns since the epoch].
    data : bytes
        The serialized CDR message, as it was received.
    """

    connection: Connection
    log_time: int
    data: bytes

    @property
    def topic(self) -> str:
        """Topic name."""
        return self.connection.topic

    @property
    def msgtype(self) -> str:
        """ROS 2 type name."""
        return self.connection.msgtype


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag.

    Attributes
    ----------
    name, msgtype, serialization_format : str
        Topic, ROS 2 type, ``cdr``.
    message_count : int
        Messages recorded on the topic.
    qos : tuple of Qos
        Offered QoS profiles of the recorded publishers.
    """

    name: str
    msgtype: str
    message_count: int
    serialization_format: str
    qos: tuple[Qos, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {"name": self.name, "type": self.msgtype, "message_count": self.message_count,
                "serialization_format": self.serialization_format,
                "offered_qos_profiles": [qos_fields(q) for q in self.qos]}


@dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows.

    Attributes
    ----------
    path : Path
        Bag directory.
    storage : str
        Storage identifier (``mcap``).
    version : int
        rosbag2 metadata version.
    ros_distro : str or None
        Writer's distribution field (``rosbags`` for bags written here).
    files : tuple of str
        Storage files, relative to ``path``.
    size_bytes : int
        Size of the bag directory's files [bytes].
    message_count : int
        All messages.
    start_ns, end_ns : int or None
        Log time of the first and last message [ns]; ``None`` if empty.
    duration_ns : int
        ``end_ns - start_ns`` [ns] (0 if empty).
    topics : tuple of TopicSummary
    """

    path: Path
    storage: str
    version: int
    ros_distro: str | None
    files: tuple[str, ...]
    size_bytes: int
    message_count: int
    start_ns: int | None
    end_ns: int | None
    duration_ns: int
    topics: tuple[TopicSummary, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {"path": str(self.path), "storage": self.storage, "version": self.version,
                "ros_distro": self.ros_distro, "files": list(self.files),
                "size_bytes": self.size_bytes, "message_count": self.message_count,
                "start_ns": self.start_ns, "end_ns": self.end_ns,
                "duration_ns": self.duration_ns, "topics": [t.to_dict() for t in self.topics]}


def _register_missing_types(store: Typestore, connections: Iterable[Connection]) -> Typestore:
    """``store``, or a fresh Jazzy store that also knows the bag's own type definitions."""
    missing = [c for c in connections if c.msgtype not in store.fielddefs]
    if not missing:
        return store
    fresh = get_typestore(Stores.ROS2_JAZZY)
    for conn in missing:
        if conn.msgtype in fresh.fielddefs:
            continue
        try:
            if conn.msgdef.format == MessageDefinitionFormat.IDL:
                fresh.register(get_types_from_idl(conn.msgdef.data))
            elif conn.msgdef.format == MessageDefinitionFormat.MSG:
                fresh.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        except Exception as err:  # rosbags' parsers raise several error types
            raise BagError(f"cannot parse the definition of {conn.msgtype!r} (topic "
                           f"{conn.topic!r}) stored in the bag: {err}") from None
    return fresh


class BagReader:
    """Read a rosbag2 bag through :class:`rosbags.rosbag2.Reader`; a context manager.

    Parameters
    ----------
    path : str or Path
        The bag directory (with ``metadata.yaml``).

    Attributes
    ----------
    typestore : Typestore
        Jazzy, plus any message type the bag defines that Jazzy lacks.

    Notes
    -----
    For a player: :meth:`messages` yields :class:`BagMessage` (connection with topic,
    type, definition, RIHS01 and offered QoS; log time; the CDR bytes as recorded) in
    log-time order across topics, lazily, chunk by chunk; :attr:`info` gives the start
    time. Not thread-safe: iterate from one thread, while the reader is open.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._reader: Reader | None = None
        self._meta: dict[str, Any] = {}
        self.typestore: Typestore = jazzy_typestore()

    def open(self) -> None:
        """Open the bag.

        Raises
        ------
        BagError
            Not a directory, no ``metadata.yaml`` (an interrupted recording: run
            :func:`reindex`), or unreadable.
        """
        p = self.path
        if not p.is_dir():
            raise BagError(f"{str(p)!r} is not a bag directory"
                           + (" (it does not exist)" if not p.exists() else ""))
        meta_path = p / "metadata.yaml"
        if not meta_path.exists():
            if any(p.glob("*.mcap")):
                raise BagError(f"bag {str(p)!r} has no metadata.yaml: the recording did not "
                               f"finish (killed?); repair it with `hydro bag reindex {p}`")
            raise BagError(f"{str(p)!r} is not a bag: no metadata.yaml and no .mcap file")
        try:
            doc = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
            self._meta = dict(doc["rosbag2_bagfile_information"])
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
            raise BagError(f"cannot read {str(meta_path)!r}: {err}") from None
        reader = Reader(p)
        try:
            reader.open()
        except (ReaderError, OSError, KeyError, ValueError) as err:
            hint = (f"; if the recording was interrupted, repair it with `hydro bag reindex {p}`"
                    if "magic" in str(err) or "footer" in str(err).lower() else "")
            raise BagError(f"cannot read bag {str(p)!r}: {err}{hint}") from None
        self._reader = reader
        self.typestore = _register_missing_types(jazzy_typestore(), reader.connections)

    def close(self) -> None:
        """Close the bag (idempotent)."""
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()

    def __enter__(self) -> BagReader:
        self.open()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> Literal[False]:
        self.close()
        return False

    def _open_reader(self) -> Reader:
        if self._reader is None:
            raise BagError(f"bag {str(self.path)!r} is not open")
        return self._reader

    @property
    def connections(self) -> list[Connection]:
        """The bag's connections (topic, type, definition, RIHS01, offered QoS)."""
        return list(self._open_reader().connections)

    @property
    def info(self) -> BagInfo:
        """Summary of the bag (see :class:`BagInfo`)."""
        reader = self._open_reader()
        topics: dict[tuple[str, str], list[Connection]] = {}
        for c in reader.connections:
            topics.setdefault((c.topic, c.msgtype), []).append(c)
        summaries = tuple(
            TopicSummary(
                name=topic, msgtype=msgtype, message_count=sum(c.msgcount for c in conns),
                serialization_format=conns[0].ext.serialization_format
                if isinstance(conns[0].ext, ConnectionExtRosbag2) else "cdr",
                qos=tuple(q for c in conns if isinstance(c.ext, ConnectionExtRosbag2)
                          for q in c.ext.offered_qos_profiles))
            for (topic, msgtype), conns in topics.items())
        count = reader.message_count
        start: int | None = None
        end: int | None = None
        if count:
            # rosbags reports end_time as one past the last message.
            start, end = reader.start_time, reader.end_time - 1
        files = tuple(str(f) for f in self._meta.get("relative_file_paths", []))
        size = sum(f.stat().st_size for f in self.path.iterdir() if f.is_file())
        return BagInfo(path=self.path, storage=str(self._meta.get("storage_identifier", "")),
                       version=int(self._meta.get("version", 0)), ros_distro=reader.ros_distro,
                       files=files, size_bytes=size, message_count=count, start_ns=start,
                       end_ns=end, duration_ns=end - start if start is not None
                       and end is not None else 0, topics=summaries)

    def messages(self, *, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order with their serialized bytes.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics (default all).
        start_ns, stop_ns : int, optional
            Only log times in ``[start_ns, stop_ns)`` [ns].

        Raises
        ------
        BagError
            A topic is not in the bag, or the bag is unreadable.
        """
        reader = self._open_reader()
        conns = reader.connections
        if topics is not None:
            wanted = set(topics)
            unknown = wanted - {c.topic for c in conns}
            if unknown:
                raise BagError(f"topics {sorted(unknown)} are not in bag {str(self.path)!r} "
                               f"(it has {sorted({c.topic for c in conns})})")
            conns = [c for c in conns if c.topic in wanted]
            if not conns:
                return
        try:
            for conn, t, data in reader.messages(connections=conns, start=start_ns,
                                                 stop=stop_ns):
                yield BagMessage(conn, t, data)
        except (ReaderError, OSError) as err:
            raise BagError(f"cannot read messages of bag {str(self.path)!r}: {err}") from None

    def deserialize(self, message: BagMessage) -> Any:
        """The message object (rosbags dataclass of the Jazzy typestore).

        Raises
        ------
        BagError
            The bytes do not deserialize as the connection's type.
        """
        try:
            return self.typestore.deserialize_cdr(message.data, message.connection.msgtype)
        except Exception as err:  # rosbags raises struct/index/value errors on bad data
            raise BagError(f"cannot deserialize a {message.connection.msgtype} message on "
                           f"{message.connection.topic!r} at log time {message.log_time} ns "
                           f"in bag {str(self.path)!r}: {err}") from None


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Topics, types, counts, start, end, duration, storage and size of a bag.

    Raises
    ------
    BagError
        Not a bag, interrupted recording (no metadata.yaml), or unreadable.
    """
    with BagReader(path) as bag:
        return bag.info


# --------------------------------------------------------------------------------------
# Arrays for analysis
# --------------------------------------------------------------------------------------

_NUMERIC = {
    "bool": np.bool_, "byte": np.uint8, "octet": np.uint8, "char": np.uint8,
    "uint8": np.uint8, "int8": np.int8, "int16": np.int16, "uint16": np.uint16,
    "int32": np.int32, "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
    "float32": np.float32, "float64": np.float64,
}
_TIME_TYPES = {"builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration"}
_HEADER = "std_msgs/msg/Header"


@dataclass(frozen=True, eq=False)
class TopicArrays:
    """The messages of one topic as numpy arrays, in log-time order.

    Attributes
    ----------
    topic, msgtype : str
    log_time : ndarray of int64, shape (N,)
        Log (receive) time [ns].
    stamp : ndarray of int64, shape (N,), or None
        ``header.stamp`` [ns] if the type has a top-level ``std_msgs/Header``; the sample
        time on the 1 kHz grid for hydro-servo topics (see :func:`check_stamps`).
    fields : dict of str to ndarray
        Numeric fields by path (``/`` between nesting levels): scalars shape (N,),
        fixed arrays and constant-length sequences (N, k), variable-length float
        sequences NaN-padded (N, max k); ``builtin_interfaces`` times as int64 [ns].
        Parallel sequences of a message with a ``name`` string sequence (JointState) are
        split per name: ``"<name>/position"``, ``"<name>/velocity"``, ``"<name>/effort"``,
        shape (N,), NaN where a message lacks that name. Units are the topic's (SI).
    skipped : tuple of str
        Field paths not turned into arrays (strings, sequences of messages, empty
        sequences).
    """

    topic: str
    msgtype: str
    log_time: npt.NDArray[np.int64]
    stamp: npt.NDArray[np.int64] | None
    fields: dict[str, npt.NDArray[Any]]
    skipped: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.log_time.shape[0])


@dataclass
class _Plan:
    scalars: list[tuple[str, str, Any]] = field(default_factory=list)  # key, attr, dtype
    times: list[tuple[str, str]] = field(default_factory=list)
    arrays: list[tuple[str, str, Any]] = field(default_factory=list)   # fixed + sequences
    named: list[tuple[str, str, list[tuple[str, str, Any]]]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    header: bool = False


def _plan(store: Typestore, msgtype: str) -> _Plan:
    """How to turn messages of ``msgtype`` into arrays (walks the type's field tree)."""
    plan = _Plan()
    _plan_into(store, msgtype, "", "", plan, top=True)
    return plan


def _plan_into(store: Typestore, msgtype: str, key: str, attr: str, plan: _Plan,
               *, top: bool = False) -> None:
    _, fields = store.fielddefs[msgtype]
    names_attr: str | None = None
    detail: Any
    parallel: list[tuple[str, str, Any]] = []
    for name, (node, detail) in fields:
        k, a = f"{key}{name}", f"{attr}{name}"
        if node == Nodetype.BASE:
            if detail[0] in _NUMERIC:
                plan.scalars.append((k, a, _NUMERIC[detail[0]]))
            else:
                plan.skipped.append(k)
        elif node == Nodetype.NAME:
            if top and name == "header" and detail == _HEADER:
                plan.header = True
            elif detail in _TIME_TYPES:
                plan.times.append((k, a))
            else:
                _plan_into(store, detail, f"{k}/", f"{a}.", plan)
        elif node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (sub_node, sub_detail), _ = detail
            if sub_node == Nodetype.BASE and sub_detail[0] in _NUMERIC:
                entry = (k, a, _NUMERIC[sub_detail[0]])
                (parallel if node == Nodetype.SEQUENCE else plan.arrays).append(entry)
            elif (node == Nodetype.SEQUENCE and name == "name" and sub_node == Nodetype.BASE
                  and sub_detail[0] == "string"):
                names_attr = a
            else:
                plan.skipped.append(k)
        else:
            plan.skipped.append(k)
    if names_attr is not None and parallel:
        plan.named.append((key, names_attr, parallel))
    else:
        plan.arrays.extend(parallel)


def _stack(values: list[Any], dtype: Any) -> npt.NDArray[Any] | None:
    """(N, k) array of equal-length sequences, NaN-padded float64 if lengths differ."""
    n = len(values)
    lengths = np.fromiter(map(len, values), dtype=np.int64, count=n)
    if n == 0 or lengths.max() == 0:
        return None
    if (lengths == lengths[0]).all():
        return np.stack(values).astype(dtype, copy=False)
    out = np.full((n, int(lengths.max())), np.nan)
    for i, v in enumerate(values):
        out[i, : len(v)] = v
    return out


def _named_columns(msgs: list[Any], prefix: str, names_attr: str,
                   parallel: list[tuple[str, str, Any]], out: dict[str, npt.NDArray[Any]],
                   skipped: list[str]) -> None:
    """Split JointState-like parallel sequences into one (N,) column per name."""
    get_names = attrgetter(names_attr)
    names = [tuple(get_names(m)) for m in msgs]
    uniform = len(set(names)) == 1
    for key, attr, _ in parallel:
        field_name = key[len(prefix):]
        values = [attrgetter(attr)(m) for m in msgs]
        if uniform:
            stacked = _stack(values, np.float64)
            if stacked is not None and stacked.shape[1] == len(names[0]):
                for j, joint in enumerate(names[0]):
                    out[f"{prefix}{joint}/{field_name}"] = np.ascontiguousarray(stacked[:, j])
                continue
        columns: dict[str, npt.NDArray[np.float64]] = {}
        for i, (nm, v) in enumerate(zip(names, values, strict=True)):
            for j, joint in enumerate(nm[: len(v)]):
                if joint not in columns:
                    columns[joint] = np.full(len(msgs), np.nan)
                columns[joint][i] = v[j]
        if not columns:
            skipped.append(key)
        for joint, col in columns.items():
            out[f"{prefix}{joint}/{field_name}"] = col


def _to_arrays(topic: str, msgtype: str, store: Typestore, log_time: list[int],
               msgs: list[Any]) -> TopicArrays:
    plan = _plan(store, msgtype)
    n = len(msgs)
    out: dict[str, npt.NDArray[Any]] = {}
    skipped = list(plan.skipped)

    def times(attr: str) -> npt.NDArray[np.int64]:
        sec = np.fromiter((attrgetter(attr + ".sec")(m) for m in msgs), np.int64, count=n)
        nsec = np.fromiter((attrgetter(attr + ".nanosec")(m) for m in msgs), np.int64, count=n)
        return sec * _NS_PER_S + nsec

    stamp = times("header.stamp") if plan.header else None
    for key, attr in plan.times:
        out[key] = times(attr)
    for key, attr, dtype in plan.scalars:
        get = attrgetter(attr)
        out[key] = np.fromiter((get(m) for m in msgs), dtype, count=n)
    for key, attr, dtype in plan.arrays:
        stacked = _stack([attrgetter(attr)(m) for m in msgs], dtype)
        if stacked is None:
            skipped.append(key)
        else:
            out[key] = stacked
    for prefix, names_attr, parallel in plan.named:
        _named_columns(msgs, prefix, names_attr, parallel, out, skipped)
    return TopicArrays(topic=topic, msgtype=msgtype,
                       log_time=np.asarray(log_time, dtype=np.int64), stamp=stamp,
                       fields=out, skipped=tuple(skipped))


def read_arrays(path: str | os.PathLike[str], topics: Iterable[str] | None = None, *,
                start_ns: int | None = None, stop_ns: int | None = None
                ) -> dict[str, TopicArrays]:
    """Load topics of a bag as numpy arrays (one pass over the bag).

    Parameters
    ----------
    path : str or Path
        Bag directory.
    topics : iterable of str, optional
        Topics to load (default all).
    start_ns, stop_ns : int, optional
        Only log times in ``[start_ns, stop_ns)`` [ns].

    Returns
    -------
    dict of str to TopicArrays
        By topic. A topic with two message types is an error.

    Raises
    ------
    BagError
        Not a bag, unknown topic, or undecodable messages.
    """
    wanted = None if topics is None else list(topics)
    with BagReader(path) as bag:
        types: dict[str, str] = {}
        for c in bag.connections:
            if wanted is None or c.topic in wanted:
                if types.setdefault(c.topic, c.msgtype) != c.msgtype:
                    raise BagError(f"topic {c.topic!r} of bag {str(path)!r} has two types "
                                   f"({types[c.topic]}, {c.msgtype}); load it with BagReader")
        log: dict[str, list[int]] = {t: [] for t in types}
        msgs: dict[str, list[Any]] = {t: [] for t in types}
        for m in bag.messages(topics=wanted, start_ns=start_ns, stop_ns=stop_ns):
            msgs[m.connection.topic].append(bag.deserialize(m))
            log[m.connection.topic].append(m.log_time)
        return {t: _to_arrays(t, types[t], bag.typestore, log[t], msgs[t]) for t in types}


# --------------------------------------------------------------------------------------
# Dropped samples
# --------------------------------------------------------------------------------------

class Gap(NamedTuple):
    """A run of missing samples: ``missing`` grid points from ``first_ns`` on [ns]."""

    first_ns: int
    missing: int


@dataclass(frozen=True, eq=False)
class StampReport:
    """Result of :func:`check_stamps` on the header stamps of one topic.

    Grid slots are ``round(stamp / period_ns)``; indices refer to the stamps array.

    Attributes
    ----------
    n_samples : int
        Stamps given.
    period_ns : int
        Grid period [ns].
    first_ns, last_ns : int or None
        First and last grid time examined [ns] (the given range, or the stamps' extent).
    expected : int
        Grid slots in ``[first_ns, last_ns]``.
    missing : int
        Slots in that range without a sample (dropped samples).
    gaps : tuple of Gap
        Where the missing samples are, in time order.
    duplicates : int
        Samples whose slot an earlier sample already had.
    duplicate_indices : ndarray of int64
    out_of_order : int
        Samples (not duplicates) whose slot is below the previous sample's: the stamp
        stepped back.
    out_of_order_indices : ndarray of int64
    off_grid : int
        Samples farther than ``tolerance_ns`` from their grid point.
    off_grid_indices : ndarray of int64
    out_of_range : int
        Samples outside a given ``[first_ns, last_ns]``.
    """

    n_samples: int
    period_ns: int
    first_ns: int | None
    last_ns: int | None
    expected: int
    missing: int
    gaps: tuple[Gap, ...]
    duplicates: int
    duplicate_indices: npt.NDArray[np.int64]
    out_of_order: int
    out_of_order_indices: npt.NDArray[np.int64]
    off_grid: int
    off_grid_indices: npt.NDArray[np.int64]
    out_of_range: int

    @property
    def ok(self) -> bool:
        """No missing, duplicate, out-of-order, off-grid or out-of-range sample."""
        return not (self.missing or self.duplicates or self.out_of_order or self.off_grid
                    or self.out_of_range)

    def to_dict(self, *, max_gaps: int = 100) -> dict[str, Any]:
        """JSON-ready dictionary (the first ``max_gaps`` gaps)."""
        return {"n_samples": self.n_samples, "period_ns": self.period_ns,
                "first_ns": self.first_ns, "last_ns": self.last_ns,
                "expected": self.expected, "missing": self.missing,
                "gaps": [[g.first_ns, g.missing] for g in self.gaps[:max_gaps]],
                "n_gaps": len(self.gaps), "duplicates": self.duplicates,
                "out_of_order": self.out_of_order, "off_grid": self.off_grid,
                "out_of_range": self.out_of_range, "ok": self.ok}


def check_stamps(stamps: npt.ArrayLike, *, period_ns: int = SAMPLE_PERIOD_NS,
                 first_ns: int | None = None, last_ns: int | None = None,
                 tolerance_ns: int = 0) -> StampReport:
    """Find dropped, duplicate, out-of-order and off-grid samples in header stamps.

    Every sample's stamp is its sample time on a fixed grid ``k * period_ns``. A missing
    grid point between the first and the last examined slot is a dropped sample.

    Parameters
    ----------
    stamps : array_like of int, shape (N,)
        Header stamps [ns] in recorded (log-time) order.
    period_ns : int
        Grid period [ns] (> 0; 1 kHz by default).
    first_ns, last_ns : int, optional
        Expected first and last sample time [ns], if known (e.g. the experiment's start
        and end): samples missing at the ends are then counted too. Default: the
        stamps' extent.
    tolerance_ns : int
        Largest distance from the grid point that is still on the grid [ns] (>= 0).

    Returns
    -------
    StampReport

    Raises
    ------
    ParameterError
        Stamps not a 1-D integer array, bad period, tolerance or range.
    """
    s = np.asarray(stamps)
    if s.ndim != 1 or not (np.issubdtype(s.dtype, np.integer) or s.size == 0):
        raise ParameterError(f"stamps must be a 1-D array of integer ns, got shape {s.shape} "
                             f"dtype {s.dtype}")
    s = s.astype(np.int64, copy=False)
    if int(period_ns) != period_ns or period_ns <= 0:
        raise ParameterError(f"period_ns {period_ns!r} must be an integer > 0")
    if not 0 <= tolerance_ns < period_ns / 2:
        raise ParameterError(f"tolerance_ns {tolerance_ns!r} must be in [0, period_ns/2)")
    period = int(period_ns)
    k = np.floor_divide(s + period // 2, period)  # nearest grid slot
    off_grid_idx = np.flatnonzero(np.abs(s - k * period) > tolerance_ns).astype(np.int64)

    # Duplicates: a stable sort keeps arrival order among equal slots; all but the first
    # of each run are duplicates.
    order = np.argsort(k, kind="stable")
    ks = k[order]
    dup_idx = np.sort(order[1:][ks[1:] == ks[:-1]]).astype(np.int64)
    is_dup = np.zeros(s.size, dtype=bool)
    is_dup[dup_idx] = True
    back = np.zeros(s.size, dtype=bool)
    back[1:] = k[1:] < k[:-1]
    ooo_idx = np.flatnonzero(back & ~is_dup).astype(np.int64)

    slots = ks[np.r_[True, ks[1:] != ks[:-1]]] if s.size else ks  # unique, sorted
    lo = (int(np.floor_divide(first_ns + period // 2, period)) if first_ns is not None
          else int(slots[0]) if slots.size else None)
    hi = (int(np.floor_divide(last_ns + period // 2, period)) if last_ns is not None
          else int(slots[-1]) if slots.size else None)
    if lo is None or hi is None:
        return StampReport(s.size, period, None, None, 0, 0, (), int(dup_idx.size), dup_idx,
                           int(ooo_idx.size), ooo_idx, int(off_grid_idx.size), off_grid_idx, 0)
    if hi < lo:
        raise ParameterError(f"last_ns {last_ns!r} is before first_ns {first_ns!r}")
    out_of_range = int(np.count_nonzero((k < lo) | (k > hi)))
    inside = slots[(slots >= lo) & (slots <= hi)]
    # Gaps: steps of more than one slot between neighbours, with the range ends as
    # sentinels one slot outside.
    ext = np.concatenate(([lo - 1], inside, [hi + 1]))
    step = np.diff(ext)
    at = np.flatnonzero(step > 1)
    gaps = tuple(Gap(int(ext[j] + 1) * period, int(step[j] - 1)) for j in at)
    expected = hi - lo + 1
    return StampReport(
        n_samples=int(s.size), period_ns=period, first_ns=lo * period, last_ns=hi * period,
        expected=expected, missing=expected - int(inside.size), gaps=gaps,
        duplicates=int(dup_idx.size), duplicate_indices=dup_idx,
        out_of_order=int(ooo_idx.size), out_of_order_indices=ooo_idx,
        off_grid=int(off_grid_idx.size), off_grid_indices=off_grid_idx,
        out_of_range=out_of_range)


# --------------------------------------------------------------------------------------
# Reindex
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ReindexReport:
    """What :func:`reindex` recovered.

    Attributes
    ----------
    bag : Path
        The repaired bag directory.
    source : Path
        The MCAP file read.
    in_place : bool
        Whether ``bag`` is the source's directory (the MCAP file was replaced).
    was_complete : bool
        The source had its footer (it was closed normally; only metadata was rebuilt).
    messages : dict of str to int
        Messages recovered per topic.
    message_count : int
        All messages recovered.
    salvaged_messages : int
        Of those, taken from the chunk that was cut short.
    bytes_total, bytes_dropped : int
        Source file size, and bytes after the last recovered record [bytes].
    problems : tuple of str
        Records skipped and why.
    original : Path or None
        Where the original MCAP file was kept (``keep_original``).
    """

    bag: Path
    source: Path
    in_place: bool
    was_complete: bool
    messages: dict[str, int]
    message_count: int
    salvaged_messages: int
    bytes_total: int
    bytes_dropped: int
    problems: tuple[str, ...]
    original: Path | None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        return {"bag": str(self.bag), "source": str(self.source), "in_place": self.in_place,
                "was_complete": self.was_complete, "messages": dict(self.messages),
                "message_count": self.message_count,
                "salvaged_messages": self.salvaged_messages, "bytes_total": self.bytes_total,
                "bytes_dropped": self.bytes_dropped, "problems": list(self.problems),
                "original": str(self.original) if self.original else None}


def _hash_rihs01(msgtype: str, schema: McapSchema) -> str:
    """RIHS01 hash of the schema's own definition (falls back to Jazzy's)."""
    try:
        store = get_typestore(Stores.EMPTY)
        text = schema.data.decode()
        if schema.encoding == "ros2idl":
            store.register(get_types_from_idl(text))
        else:
            store.register(get_types_from_msg(text, msgtype))
        return store.hash_rihs01(msgtype)
    except Exception:  # rosbags' parsers raise several error types
        jazzy = jazzy_typestore()
        if msgtype in jazzy.fielddefs:
            return jazzy.hash_rihs01(msgtype)
        raise BagError(f"cannot parse the stored definition of {msgtype!r}") from None


def _find_mcap(bag_dir: Path) -> Path:
    if not bag_dir.is_dir():
        raise BagError(f"{str(bag_dir)!r} is not a bag directory"
                       + (" (it does not exist)" if not bag_dir.exists() else ""))
    files = sorted(bag_dir.glob("*.mcap"))
    if not files:
        other = "; sqlite3 bags are not supported" if any(bag_dir.glob("*.db3")) else ""
        raise BagError(f"{str(bag_dir)!r} is not an MCAP bag: no .mcap file{other}")
    if len(files) > 1:
        raise BagError(f"bag {str(bag_dir)!r} has {len(files)} .mcap files "
                       f"({[f.name for f in files]}); split bags are not supported")
    return files[0]


def _fsync_path(p: Path) -> None:
    fd = os.open(p, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def reindex(bag_dir: str | os.PathLike[str], *, out: str | os.PathLike[str] | None = None,
            keep_original: bool = False) -> ReindexReport:
    """Repair a bag after its recorder died: the job of ``ros2 bag reindex``.

    Every complete record of the bag's MCAP file is recovered (see
    :mod:`hydro_experiments._mcap_recovery`) and written, with rosbags, into a complete
    MCAP file (summary, footer) plus ``metadata.yaml``. Messages keep their bytes, log
    times and order; channels keep topic, type, definition and offered QoS.

    Parameters
    ----------
    bag_dir : str or Path
        The bag directory (one ``.mcap`` file; ``metadata.yaml`` may be missing).
    out : str or Path, optional
        Write the repaired bag here (must not exist) and leave ``bag_dir`` untouched.
        Default: repair in place (the MCAP file is replaced atomically by the rebuilt
        one, then ``metadata.yaml`` is written).
    keep_original : bool
        In place: keep the original file as ``<name>.mcap.orig``.

    Returns
    -------
    ReindexReport

    Raises
    ------
    BagError
        Not a directory, no or several ``.mcap`` files, not MCAP, ``out`` exists, or a
        write error (the source is then unchanged).
    """
    src_dir = Path(bag_dir)
    src = _find_mcap(src_dir)
    try:
        scan = _mcap_recovery.scan_frames(src)
    except ValueError as err:
        raise BagError(f"cannot reindex {str(src_dir)!r}: {err}") from None
    except OSError as err:
        raise BagError(f"cannot read {str(src)!r}: {_io_reason(err)}") from err
    original = src.with_name(src.name + ".orig") if keep_original and out is None else None
    if original is not None and original.exists():
        raise BagError(f"{str(original)!r} exists already; move it away first")

    tmp: Path | None = None
    if out is None:
        tmp = Path(tempfile.mkdtemp(prefix=".reindex-", dir=src_dir))
        dst = tmp / src.stem  # rosbags names the file <dir>.mcap == src.name
    else:
        dst = Path(out)
        if dst.exists():
            raise BagError(f"output {str(dst)!r} exists already, not overwriting")

    stats = _mcap_recovery.RecoveryStats()
    counts: Counter[str] = Counter()
    orphans = 0
    try:
        with Writer(dst, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as w:
            schemas: dict[int, McapSchema] = {}
            conns: dict[int, Connection | None] = {}
            keyed: dict[tuple[Any, ...], Connection] = {}
            for rec in _mcap_recovery.iter_records(src, scan, stats):
                if isinstance(rec, McapMessage):
                    conn = conns.get(rec.channel_id)
                    if conn is None:
                        orphans += 1
                        continue
                    w.write(conn, rec.log_time, rec.data)
                    counts[conn.topic] += 1
                elif isinstance(rec, McapSchema):
                    schemas.setdefault(rec.id, rec)
                elif isinstance(rec, McapChannel) and rec.id not in conns:
                    conns[rec.id] = _reindex_connection(w, rec, schemas, keyed, stats)
    except (WriterError, OSError) as err:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        reason = _io_reason(err) if isinstance(err, OSError) else str(err)
        raise BagError(f"cannot write the repaired bag {str(dst)!r}: {reason}; "
                       f"{str(src)!r} is unchanged") from None
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    if orphans:
        stats.problems.append(f"{orphans} messages of channels without a channel record "
                              f"dropped")

    bag = dst
    if tmp is not None:
        new_file = dst / src.name
        try:
            _fsync_path(new_file)
            _fsync_path(dst / "metadata.yaml")
            if original is not None:
                try:
                    os.link(src, original)
                except OSError:  # no hard links (FAT, exFAT): copy instead
                    shutil.copy2(src, original)
            os.replace(new_file, src)
            os.replace(dst / "metadata.yaml", src_dir / "metadata.yaml")
            _fsync_path(src_dir)
        except OSError as err:
            raise BagError(f"cannot put the repaired files into {str(src_dir)!r}: "
                           f"{_io_reason(err)}") from err
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        bag = src_dir
    return ReindexReport(
        bag=bag, source=src, in_place=tmp is not None, was_complete=scan.complete,
        messages=dict(counts), message_count=sum(counts.values()),
        salvaged_messages=stats.salvaged_messages, bytes_total=scan.size,
        bytes_dropped=0 if scan.complete else scan.size - max(stats.recovered_end,
                                                              len(_mcap_recovery.MAGIC)),
        problems=tuple(stats.problems), original=original)


def _reindex_connection(w: Writer, ch: McapChannel, schemas: Mapping[int, McapSchema],
                        keyed: dict[tuple[Any, ...], Connection],
                        stats: _mcap_recovery.RecoveryStats) -> Connection | None:
    """The rosbags connection for an MCAP channel (``None``: channel unusable, reported)."""
    schema = schemas.get(ch.schema_id)
    if schema is None:
        stats.problems.append(f"channel {ch.id} ({ch.topic}) has no schema; its messages "
                              f"are dropped")
        return None
    msgtype = schema.name
    qos_text = ch.metadata.get("offered_qos_profiles", "")
    try:
        qos = parse_qos(qos_text)
    except (ReaderError, KeyError, TypeError) as err:
        stats.problems.append(f"offered_qos_profiles of {ch.topic} unreadable ({err}); "
                              f"written without QoS")
        qos = []
    key = (ch.topic, msgtype, ch.message_encoding, tuple(qos))
    if key in keyed:
        return keyed[key]
    try:
        rihs01 = ch.metadata.get("topic_type_hash") or _hash_rihs01(msgtype, schema)
    except BagError as err:
        stats.problems.append(f"channel {ch.id} ({ch.topic}): {err}; its messages are dropped")
        return None
    conn = w.add_connection(ch.topic, msgtype, msgdef=schema.data.decode(), rihs01=rihs01,
                            serialization_format=ch.message_encoding,
                            offered_qos_profiles=qos)
    keyed[key] = conn
    return conn
