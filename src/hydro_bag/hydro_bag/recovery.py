"""Recovering the complete records of a damaged MCAP file (the core of ``reindex``).

A recorder killed with SIGKILL, or stopped by a full disk, leaves an MCAP file without
summary and footer whose last record may be cut anywhere. This module finds every
complete record without trusting anything after the first damage:

1. :func:`scan_frames` walks the record framing (``opcode u8, length u64, body``) from
   the leading magic and stops at the first record that is cut short, has the reserved
   opcode 0 (zero-filled blocks left by a crash) or runs past the end of the file. It
   reads 9 bytes per record and seeks over bodies, so it is cheap even for large files.
2. :func:`iter_records` hands the part of the file that holds only complete records to
   :class:`mcap.stream_reader.StreamReader` (``emit_chunks=True``) and catches the
   :class:`mcap.exceptions.EndOfFile` it raises at the end of a file without footer. Chunks
   are decompressed and checked (size, CRC when non-zero) with rosbags' own
   ``decompress`` and split with :func:`mcap.stream_reader.breakup_chunk`.
3. If the cut record is an *uncompressed* chunk (what rosbags writes), the complete
   records at its start are salvaged too: they were written in full before the cut.

Behaviour of ``mcap`` 1.6 on a truncated stream (checked for every cut position of a
test file): ``StreamReader`` never yields a partly read record. A record cut inside its
body raises ``EndOfFile`` (the reader reads the record's padding and gets no bytes), a
cut inside a length field raises :class:`struct.error`; both are caught here.

Library code: raises :class:`~hydro_bag.BagError` via the caller; no rclpy.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, McapRecord, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.rosbag2.errors import ReaderError
from rosbags.rosbag2.storage_mcap import decompress

__all__ = ["MAGIC", "FrameScan", "RecoveryStats", "iter_records", "scan_frames"]

MAGIC = b"\x89MCAP0\r\n"
_FRAME = struct.Struct("<BQ")
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
# Chunk record body: start u64, end u64, uncompressed size u64, crc u32, compression string.
_CHUNK_HEAD = struct.Struct("<QQQII")


@dataclass(frozen=True)
class FrameScan:
    """Where the complete records of an MCAP file end.

    Attributes
    ----------
    size : int
        File size [bytes].
    good_end : int
        Offset just after the last complete top-level record [bytes].
    complete : bool
        A footer and the closing magic were found: the file was closed normally.
    cut_offset, cut_opcode : int or None
        Offset and opcode of the record that is cut short, if any.
    stop_reason : str
        Why the walk stopped (``"footer"``, ``"end of file"``, ``"record cut short"``, ...).
    """

    size: int
    good_end: int
    complete: bool
    cut_offset: int | None
    cut_opcode: int | None
    stop_reason: str


@dataclass
class RecoveryStats:
    """What :func:`iter_records` found, filled in while it runs.

    Attributes
    ----------
    recovered_end : int
        Offset after the last byte that went into a recovered record [bytes].
    salvaged_messages : int
        Messages taken from the chunk that was cut short.
    bad_chunks : int
        Complete chunks that could not be decompressed or failed their CRC (skipped).
    problems : list of str
        One line per thing skipped or given up on.
    """

    recovered_end: int = 0
    salvaged_messages: int = 0
    bad_chunks: int = 0
    problems: list[str] = field(default_factory=list)


def scan_frames(path: Path) -> FrameScan:
    """Walk the record framing of the MCAP file ``path`` up to the first damage.

    Raises
    ------
    OSError
        The file cannot be read.
    ValueError
        The file does not start with the MCAP magic.
    """
    with path.open("rb") as f:
        size = f.seek(0, 2)
        f.seek(0)
        if size == 0:
            raise ValueError(f"{str(path)!r} is empty: nothing was flushed before the "
                             f"recorder stopped; there is nothing to recover")
        if f.read(len(MAGIC)) != MAGIC:
            raise ValueError(f"{str(path)!r} does not start with the MCAP magic")
        pos = len(MAGIC)
        while True:
            head = f.read(_FRAME.size)
            if not head:
                return FrameScan(size, pos, False, None, None, "end of file")
            if len(head) < _FRAME.size:
                return FrameScan(size, pos, False, pos, head[0], "record header cut short")
            opcode, length = _FRAME.unpack(head)
            if opcode == 0 or (opcode not in _KNOWN_OPCODES and opcode < 0x80):
                return FrameScan(size, pos, False, None, None,
                                 f"invalid opcode 0x{opcode:02x} at offset {pos}")
            end = pos + _FRAME.size + length
            if end > size:
                return FrameScan(size, pos, False, pos, opcode, "record cut short")
            f.seek(end)
            pos = end
            if opcode == Opcode.FOOTER:
                complete = f.read(len(MAGIC)) == MAGIC
                return FrameScan(size, pos + (len(MAGIC) if complete else 0), complete,
                                 None, None, "footer" if complete else "footer without magic")


class _Window:
    """A read-only view of ``[start, stop)`` of a binary file that counts what it handed out."""

    def __init__(self, f: BinaryIO, start: int, stop: int) -> None:
        self._f = f
        self._pos = start
        self._stop = stop
        f.seek(start)

    def read(self, n: int = -1) -> bytes:
        left = self._stop - self._pos
        n = left if n is None or n < 0 else min(n, left)
        data = self._f.read(n) if n > 0 else b""
        self._pos += len(data)
        return data

    def tell(self) -> int:
        return self._pos


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records inside a complete chunk (decompressed and checked by rosbags)."""
    raw = decompress(chunk.data, chunk.compression, chunk.uncompressed_size,
                     chunk.uncompressed_crc)
    plain = Chunk(compression="", data=raw, message_end_time=chunk.message_end_time,
                  message_start_time=chunk.message_start_time,
                  uncompressed_crc=0, uncompressed_size=len(raw))
    return breakup_chunk(plain)


def _salvage_cut_chunk(f: BinaryIO, offset: int, size: int,
                       stats: RecoveryStats) -> Iterator[McapRecord]:
    """The complete records at the start of the uncompressed chunk cut short at ``offset``."""
    f.seek(offset + _FRAME.size)
    body = f.read(size - offset - _FRAME.size)
    if len(body) < _CHUNK_HEAD.size:
        return
    _, _, _, _, clen = _CHUNK_HEAD.unpack_from(body)
    inner_start = _CHUNK_HEAD.size + clen + 8
    if len(body) < inner_start:
        return
    compression = body[_CHUNK_HEAD.size:_CHUNK_HEAD.size + clen]
    if compression:
        stats.problems.append(f"the cut chunk at offset {offset} is compressed "
                              f"({compression.decode(errors='replace')}); its messages are lost")
        return
    window = _Window(BytesIO(body), inner_start, len(body))
    reader = StreamReader(window, skip_magic=True)  # type: ignore[arg-type]
    try:
        for record in reader.records:
            stats.recovered_end = offset + _FRAME.size + window.tell()
            if isinstance(record, Message):
                stats.salvaged_messages += 1
            yield record
    except (EndOfFile, struct.error):
        pass


def iter_records(path: Path, scan: FrameScan, stats: RecoveryStats) -> Iterator[McapRecord]:
    """Yield the complete Schema, Channel and Message records of ``path`` in file order.

    Parameters
    ----------
    path : Path
        The MCAP file.
    scan : FrameScan
        Its framing, from :func:`scan_frames`.
    stats : RecoveryStats
        Updated while iterating (offsets, salvaged messages, problems).

    Yields
    ------
    mcap.records.Schema or mcap.records.Channel or mcap.records.Message
        Messages of the data section only; the summary's repeated Schema and Channel
        records are yielded too (callers deduplicate by id).
    """
    with path.open("rb") as f:
        window = _Window(f, 0, scan.size if scan.complete else scan.good_end)
        reader = StreamReader(window, emit_chunks=True)  # type: ignore[arg-type]
        in_data = True
        try:
            for record in reader.records:
                stats.recovered_end = window.tell()
                if isinstance(record, Chunk):
                    try:
                        inner = _chunk_records(record)
                    except (ReaderError, McapError, EndOfFile, struct.error, ValueError) as err:
                        stats.bad_chunks += 1
                        stats.problems.append(f"chunk ending at offset {window.tell()} "
                                              f"skipped: {err}")
                        continue
                    yield from inner
                elif isinstance(record, DataEnd | Footer):
                    in_data = False
                elif isinstance(record, Schema | Channel) or (in_data
                                                              and isinstance(record, Message)):
                    yield record
        except EndOfFile:
            pass  # the expected end of a file without footer: ``good_end`` is a record boundary
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as err:
            stats.problems.append(f"unreadable record before offset {window.tell()}: {err}")
            return
        if scan.cut_opcode == Opcode.CHUNK and scan.cut_offset is not None:
            yield from _salvage_cut_chunk(f, scan.cut_offset, scan.size, stats)
