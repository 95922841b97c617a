"""The kill-safe bag writer: rosbag2 bags (version 9, MCAP) through rosbags.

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

import operator
import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Literal, SupportsIndex

from rosbags.interfaces import (
    Connection,
    Qos,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_mcap import McapWriter

from hydro_bag.format import (
    _MAX_TIME_NS,
    BAG_VERSION,
    DEFAULT_FLUSH_EVERY,
    DEFAULT_FLUSH_PERIOD_NS,
    BagError,
    io_reason,
    jazzy_typestore,
)
from hydro_plant.errors import ParameterError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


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
                               f"{io_reason(err)}") from err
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
                               f"{io_reason(err)}") from err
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
            f"{io_reason(err)}; the {self.messages_flushed} messages flushed before the error "
            f"are recoverable with `hydro bag reindex {self.path}`")
        return self.error
