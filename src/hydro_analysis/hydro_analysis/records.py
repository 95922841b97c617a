"""Records of a run from a bag: the same 1 kHz SI arrays the offline simulator returns.

Every hydro-servo message carries its sample time, so the topics of a bag are put on
one 1 kHz grid by header stamp (not by receive time); a sample a topic lacks is NaN
there, and :func:`records_from_bag` reports, per topic, the samples missing from the
grid (dropped by DDS or the recorder), duplicates and out-of-order stamps. The keys are
``t`` and the channels of :data:`hydro_msgs_py.channels.CHANNELS` for the bag's drive —
the same as :func:`hydro_experiments.simulate.simulate`'s, so analysis code takes
either. A rig's bag (no ``/hydro/sim/state``) has no truth channels; a channel whose
topic the bag lacks is all NaN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydro_bag import TopicArrays, bag_info, check_stamps, read_arrays
from hydro_msgs_py import topics as hi
from hydro_msgs_py.channels import channels_for
from hydro_msgs_py.errors import HydroError

__all__ = ["records_from_bag", "mode_of_topics"]

Array = NDArray[np.float64]
PERIOD = hi.SAMPLE_PERIOD_NS


def mode_of_topics(topics: set[str]) -> str:
    """``pump`` or ``valve`` from the topics of a bag."""
    if hi.PUMP_COMMAND in topics or hi.PUMP_SPEED in topics:
        return "pump"
    if hi.SPOOL_COMMAND in topics or hi.SPOOL_POSITION in topics:
        return "valve"
    raise HydroError(f"bag has neither pump nor valve topics (found: {', '.join(sorted(topics))})")


def _column(arrays: TopicArrays, field: str, index: NDArray[np.int64], n: int,
            offset: float) -> Array:
    """One channel on the grid: the field's values minus ``offset``, NaN where a sample is
    missing (or the messages lack the field)."""
    out = np.full(n, np.nan)
    values = arrays.fields.get(field)
    if values is None:
        return out
    keep = (index >= 0) & (index < n)
    # the first message of a stamp wins (resent samples are duplicates)
    idx = index[keep]
    vals = np.asarray(values, dtype=float)[keep]
    first = np.unique(idx, return_index=True)[1]
    out[idx[first]] = vals[first] - offset
    return out


def records_from_bag(path: str | Path) -> dict[str, Any]:
    """Load a run's bag as 1 kHz SI records (see the module docstring).

    Returns
    -------
    dict
        ``t`` and the drive's channels (:func:`~hydro_msgs_py.channels.channels_for`),
        arrays of shape (N,) on the grid ``t = k * 1 ms`` from the first sample, and
        ``meta``: ``mode``, ``source`` (``sim`` when the truth topic is present),
        ``stamps`` (per topic: ``StampReport.to_dict()``), ``first_stamp_ns``.
    """
    info = bag_info(path)
    topics = {t.name for t in info.topics}
    mode = mode_of_topics(topics)
    data = read_arrays(path, [t for t in hi.topics_for_mode(mode) if t in topics
                              and t != hi.DIAGNOSTICS])
    stamped = {t: a for t, a in data.items() if a.stamp is not None and len(a)}
    if hi.ROD_POSITION not in stamped:
        raise HydroError(f"bag {str(path)!r} has no {hi.ROD_POSITION} samples")
    # the run's samples are the source's: the reference runs ahead of them (lockstep)
    rod = stamped[hi.ROD_POSITION].stamp
    first, last = int(rod.min()), int(rod.max())  # type: ignore[union-attr]
    n = (last - first) // PERIOD + 1
    idx = {t: ((a.stamp - first) // PERIOD).astype(np.int64)  # type: ignore[operator]
           for t, a in stamped.items()}
    reports = {t: check_stamps(a.stamp, first_ns=first, last_ns=last).to_dict()
               for t, a in stamped.items()}

    truth = hi.SIM_STATE in stamped
    rec: dict[str, Any] = {"t": np.arange(n) * (PERIOD * 1e-9)}
    for ch in channels_for(mode, truth=truth):
        rec[ch.name] = (_column(stamped[ch.topic], ch.field, idx[ch.topic], n, ch.offset)
                        if ch.topic in stamped else np.full(n, np.nan))
    open_loop = bool(np.any(np.isfinite(rec["u_ref"])))
    rec["meta"] = {"mode": mode, "source": "sim" if truth else "rig", "open_loop": open_loop,
                   "first_stamp_ns": first, "samples": int(n), "stamps": reports,
                   "bag": str(path)}
    return rec
