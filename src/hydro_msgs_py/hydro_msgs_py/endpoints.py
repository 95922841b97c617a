"""Which DDS endpoints belong to processes of this host that are gone.

A reliable publisher's ``wait_for_all_acked`` waits for every matched reader; the reader
of a process that was killed stays matched until its participant's lease runs out (Fast
DDS: 20 s), so a node exiting after a peer was killed would wait its whole flush time for
acknowledgements that never come. Fast DDS builds an endpoint's GUID prefix from its
vendor id (``01 0f``), the host id (2 bytes) and the low 16 bits of the process id
(little endian), so a reader of this host whose process id matches no running process
is known to be gone. With another RMW, or without ``/proc``, no reader is known to be gone.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

__all__ = ["FASTDDS_VENDOR", "gone_local_processes", "live_process_ids"]

FASTDDS_VENDOR = b"\x01\x0f"  #: eProsima's RTPS vendor id, the GUID's first two bytes


def live_process_ids() -> set[int] | None:
    """The ids of this host's running processes (``/proc``; not the zombies, killed and
    not yet reaped by their parent); ``None``: not known."""
    try:
        names = [name for name in os.listdir("/proc") if name.isdigit()]
    except OSError:
        return None
    live = set()
    for name in names:
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                state = f.read().rpartition(b")")[2].split()[0]
        except (OSError, IndexError):  # ended meanwhile
            continue
        if state not in (b"Z", b"X"):
            live.add(int(name))
    return live


def gone_local_processes(gids: Iterable[bytes], own_gid: bytes,
                         live_pids: Iterable[int] | None) -> list[int]:
    """The process ids (low 16 bits) of the endpoints ``gids`` that a Fast DDS participant
    of this host (the host id of ``own_gid``, an endpoint of this process) created in a
    process that no longer runs (no id of ``live_pids`` has those low 16 bits); sorted.
    Endpoints of other vendors or hosts, and every endpoint when ``live_pids`` is
    ``None``, are taken to be alive."""
    if live_pids is None or bytes(own_gid[:2]) != FASTDDS_VENDOR:
        return []
    live = {pid & 0xFFFF for pid in live_pids}
    gone = set()
    for gid in gids:
        gid = bytes(gid)
        if len(gid) < 6 or gid[:2] != FASTDDS_VENDOR or gid[2:4] != bytes(own_gid[2:4]):
            continue
        pid = int.from_bytes(gid[4:6], "little")
        if pid not in live:
            gone.add(pid)
    return sorted(gone)
