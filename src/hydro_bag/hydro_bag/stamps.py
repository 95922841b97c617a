"""Samples missing from the 1 kHz grid of header stamps, duplicates and out-of-order samples."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from hydro_msgs_py.units import SAMPLE_PERIOD_NS
from hydro_plant.errors import ParameterError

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
