"""Reading a bag back: messages in log-time order with their serialized bytes, and a summary."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinitionFormat,
    Qos,
)
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from hydro_bag.format import BagError, jazzy_typestore
from hydro_bag.qos import qos_fields

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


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
