"""Repair of a bag whose recorder was killed: the job of ``ros2 bag reindex``."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.records import Schema as McapSchema
from rosbags.interfaces import (
    Connection,
)
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from hydro_bag import recovery
from hydro_bag.format import BAG_VERSION, BagError, io_reason, jazzy_typestore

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
    :mod:`hydro_bag.recovery`) and written, with rosbags, into a complete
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
        scan = recovery.scan_frames(src)
    except ValueError as err:
        raise BagError(f"cannot reindex {str(src_dir)!r}: {err}") from None
    except OSError as err:
        raise BagError(f"cannot read {str(src)!r}: {io_reason(err)}") from err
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

    stats = recovery.RecoveryStats()
    counts: Counter[str] = Counter()
    orphans = 0
    try:
        with Writer(dst, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP) as w:
            schemas: dict[int, McapSchema] = {}
            conns: dict[int, Connection | None] = {}
            keyed: dict[tuple[Any, ...], Connection] = {}
            for rec in recovery.iter_records(src, scan, stats):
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
        reason = io_reason(err) if isinstance(err, OSError) else str(err)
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
                           f"{io_reason(err)}") from err
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        bag = src_dir
    return ReindexReport(
        bag=bag, source=src, in_place=tmp is not None, was_complete=scan.complete,
        messages=dict(counts), message_count=sum(counts.values()),
        salvaged_messages=stats.salvaged_messages, bytes_total=scan.size,
        bytes_dropped=0 if scan.complete else scan.size - max(stats.recovered_end,
                                                              len(recovery.MAGIC)),
        problems=tuple(stats.problems), original=original)


def _reindex_connection(w: Writer, ch: McapChannel, schemas: Mapping[int, McapSchema],
                        keyed: dict[tuple[Any, ...], Connection],
                        stats: recovery.RecoveryStats) -> Connection | None:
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
