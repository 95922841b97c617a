"""rosbag2 facts shared by the writer, the reader and the repair: version, typestore, error.

The sample grid (``SAMPLE_PERIOD_NS``) and ``NS_PER_S`` come from :mod:`hydro_msgs_py.units`.
"""

from __future__ import annotations

import errno
import functools
from typing import TYPE_CHECKING, Literal

from rosbags.typesys import Stores, get_typestore

from hydro_plant.errors import HydroError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


BAG_VERSION: Literal[9] = 9
"""rosbag2 metadata version written (Jazzy)."""
DEFAULT_FLUSH_EVERY = 1000
"""Messages between two flushes of :class:`BagWriter` (at most this many lost on SIGKILL)."""
DEFAULT_FLUSH_PERIOD_NS = 100_000_000
"""Longest time between two flushes of :class:`BagWriter` [ns] (100 ms)."""
_MAX_TIME_NS = 2**63


class BagError(HydroError):
    """A bag cannot be written, read or repaired; the message names the path and the reason."""


@functools.cache
def jazzy_typestore() -> Typestore:
    """The shared ROS 2 Jazzy typestore of rosbags (do not register types into it)."""
    return get_typestore(Stores.ROS2_JAZZY)


def io_reason(err: OSError) -> str:
    code = errno.errorcode.get(err.errno, str(err.errno)) if err.errno is not None else "?"
    hint = {errno.ENOSPC: " (disk full)", errno.EFBIG: " (file size limit reached)"}
    return f"{err.strerror or err} [{code}]{hint.get(err.errno or 0, '')}"
