"""Step and square-wave response metrics, edge by edge (sections 5.2-5.3).

The reference of a step test is a square wave (5.2: 10 mm at 0.5 Hz). Every jump of
the reference starts a *segment* that lasts until the next jump (or the end of the
record); for each segment:

* **initial value** — the response settled before the edge: the mean of the last
  ``tail_fraction`` of the previous segment (of the samples before the first edge for
  the first one);
* **final value** — the mean of the last ``tail_fraction`` of this segment;
* **time constant** — time from the edge until the response covers 63.2 % of the
  change from initial to final value. For the first-order closed loop (5.8),
  ``X/X_r = 1/(T s + 1)``, this is ``T`` (5.9), ``1/(2 pi f_bw)`` for the dominant
  pole of the design;
* **rise time** — from 10 % to 90 % of the change (``T ln 9`` for a first-order lag);
* **settling time** — time from the edge after which the response stays within
  ``settling_band`` (2 %) of the change around the final value;
* **overshoot** — the largest excursion beyond the final value, in % of the change;
* **steady-state error** — final value minus the reference level of the segment
  (5.2 reads 0.15 mm on a 20 mm step).

Crossing times are interpolated linearly between samples. Metrics a segment does not
reach (it ends first) are NaN. :func:`step_response` also aggregates the edges: all of
them, and rising and falling ones separately, because the valve drive extends and
retracts with different dynamics (5.3).

Units: the response and reference in any one unit (records are SI, m); levels and
errors come back in that unit, times in s, overshoot in %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hydro_analysis._checks import fraction, positive, signal_1d, signals
from hydro_plant.errors import HydroError

__all__ = [
    "TIME_CONSTANT_LEVEL",
    "StepEdge",
    "StepSummary",
    "StepAnalysis",
    "find_edges",
    "step_response",
    "summarise_edges",
]

Array = NDArray[np.float64]
TIME_CONSTANT_LEVEL = 1.0 - math.exp(-1.0)  # 63.2 %: a first-order response at t = T (5.9)
RISING = "rising"
FALLING = "falling"


@dataclass(frozen=True)
class StepEdge:
    """Metrics of the response to one edge of the reference.

    Attributes
    ----------
    index : int
        Sample index of the edge (first sample at the new reference level).
    time_s : float
        Time of the edge from the start of the record [s].
    direction : str
        ``"rising"`` (reference increases: extension) or ``"falling"``.
    reference_before, reference_after : float
        Reference levels before and after the edge (medians over the segments).
    initial_value, final_value : float
        Settled response before the edge and at the end of the segment.
    time_constant_s : float
        Time from the edge to 63.2 % of the change [s], Eq. (5.9).
    rise_time_s : float
        10-90 % rise time [s].
    settling_time_s : float
        Time from the edge after which the response stays in the settling band [s].
    overshoot_percent : float
        Largest excursion beyond the final value, % of the change (>= 0).
    steady_state_error : float
        ``final_value - reference_after``.
    segment_s : float
        Duration of the segment (until the next edge or the end) [s].
    """

    index: int
    time_s: float
    direction: str
    reference_before: float
    reference_after: float
    initial_value: float
    final_value: float
    time_constant_s: float
    rise_time_s: float
    settling_time_s: float
    overshoot_percent: float
    steady_state_error: float
    segment_s: float

    @property
    def change(self) -> float:
        """``final_value - initial_value``."""
        return self.final_value - self.initial_value


@dataclass(frozen=True)
class StepSummary:
    """Means of the edge metrics over a group of edges (NaN metrics are left out).

    Attributes
    ----------
    count : int
        Number of edges in the group (0 gives NaN means).
    time_constant_s, rise_time_s, settling_time_s : float
        Mean times [s].
    overshoot_percent : float
        Mean overshoot [%].
    steady_state_error : float
        Mean steady-state error (signed, unit of the response).
    max_overshoot_percent : float
        Largest overshoot of the group [%].
    max_abs_steady_state_error : float
        Largest ``|steady-state error|`` of the group.
    """

    count: int
    time_constant_s: float
    rise_time_s: float
    settling_time_s: float
    overshoot_percent: float
    steady_state_error: float
    max_overshoot_percent: float
    max_abs_steady_state_error: float


@dataclass(frozen=True)
class StepAnalysis:
    """Edge metrics of a square-wave test and their aggregates.

    Attributes
    ----------
    edges : tuple of StepEdge
        One per reference edge, in time order.
    overall, rising, falling : StepSummary
        Aggregates over all edges, the rising (extension) and the falling (retraction) ones.
    """

    edges: tuple[StepEdge, ...]
    overall: StepSummary
    rising: StepSummary
    falling: StepSummary


def find_edges(reference: ArrayLike, *, min_jump: float | None = None) -> NDArray[np.intp]:
    """Sample indices at which a square-wave reference jumps.

    Parameters
    ----------
    reference : (N,) array_like
        The reference record.
    min_jump
        Smallest change between two samples that counts as an edge (unit of the
        reference); default a quarter of the reference's peak-to-peak range.

    Returns
    -------
    (E,) ndarray of int
        Index of the first sample at the new level, for every jump, increasing.
        Consecutive jumping samples (a reference ramped over a few samples) count as
        one edge, at the first of them.

    Raises
    ------
    HydroError
        When the reference has no jump of at least ``min_jump``.
    """
    r = signal_1d("reference", reference, min_length=2)
    jumps = np.abs(np.diff(r))
    span = float(np.ptp(r))
    threshold = 0.25 * span if min_jump is None else positive("min_jump", min_jump)
    if span == 0.0 or not np.any(jumps >= threshold):
        raise HydroError(f"no step edges in the reference: its largest jump between two "
                         f"samples is {jumps.max():.4g}, below min_jump = {threshold:.4g}; a "
                         f"square-wave (stepped) reference is needed")
    big = np.flatnonzero(jumps >= threshold) + 1
    first = np.concatenate(([True], np.diff(big) > 1))
    return big[first]


def _crossing(t: Array, y: Array, level: float) -> float:
    """First time at which ``y`` (increasing towards the level) reaches ``level``."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(t[0])
    frac = (level - y[k - 1]) / (y[k] - y[k - 1])
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def _settling(t: Array, distance: Array, band: float) -> float:
    """Time after which ``distance`` (|y - final| / |change|) stays within ``band``."""
    outside = np.flatnonzero(distance > band)
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == distance.size - 1:
        return math.nan  # still outside at the end of the segment
    frac = (distance[k] - band) / (distance[k] - distance[k + 1])
    return float(t[k] + frac * (t[k + 1] - t[k]))


def _tail_mean(y: Array, tail_fraction: float) -> float:
    n = max(1, int(round(tail_fraction * y.size)))
    return float(np.mean(y[-n:]))


def _edge(t: Array, y: Array, r: Array, start: int, stop: int, before: int, *,
          tail_fraction: float, settling_band: float) -> StepEdge:
    seg_t = t[start:stop] - t[start]
    seg_y = y[start:stop]
    initial = _tail_mean(y[before:start], tail_fraction)
    final = _tail_mean(seg_y, tail_fraction)
    ref_before = float(np.median(r[before:start]))
    ref_after = float(np.median(r[start:stop]))
    direction = RISING if ref_after > ref_before else FALLING
    change = final - initial
    nan = math.nan
    if change == 0.0:
        tau = rise = settle = overshoot = nan
    else:
        # Normalised progress from initial (0) to final (1), increasing for both directions.
        progress = (seg_y - initial) / change
        tau = _crossing(seg_t, progress, TIME_CONSTANT_LEVEL)  # (5.9): 63.2 % at t = T
        rise = _crossing(seg_t, progress, 0.9) - _crossing(seg_t, progress, 0.1)
        settle = _settling(seg_t, np.abs(progress - 1.0), settling_band)
        overshoot = 100.0 * max(float(np.max(progress)) - 1.0, 0.0)
    return StepEdge(index=int(start), time_s=float(t[start]), direction=direction,
                    reference_before=ref_before, reference_after=ref_after,
                    initial_value=initial, final_value=final, time_constant_s=tau,
                    rise_time_s=rise, settling_time_s=settle, overshoot_percent=overshoot,
                    steady_state_error=final - ref_after,
                    segment_s=float(seg_t[-1] + (t[1] - t[0])))


def _mean(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _max(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.max(finite)) if finite else math.nan


def summarise_edges(edges: tuple[StepEdge, ...] | list[StepEdge]) -> StepSummary:
    """Means (and maxima of overshoot and |error|) of a group of edges, NaNs left out."""
    edges = list(edges)
    return StepSummary(
        count=len(edges),
        time_constant_s=_mean([e.time_constant_s for e in edges]),
        rise_time_s=_mean([e.rise_time_s for e in edges]),
        settling_time_s=_mean([e.settling_time_s for e in edges]),
        overshoot_percent=_mean([e.overshoot_percent for e in edges]),
        steady_state_error=_mean([e.steady_state_error for e in edges]),
        max_overshoot_percent=_max([e.overshoot_percent for e in edges]),
        max_abs_steady_state_error=_max([abs(e.steady_state_error) for e in edges]),
    )


def step_response(reference: ArrayLike, response: ArrayLike, *, fs: float = 1000.0,
                  min_jump: float | None = None, tail_fraction: float = 0.2,
                  settling_band: float = 0.02) -> StepAnalysis:
    """Metrics of the response to every edge of a square-wave reference.

    Parameters
    ----------
    reference, response : (N,) array_like
        Reference and response (e.g. position, measured or filtered) records on one
        uniform time grid, in one unit (SI records: m).
    fs
        Sampling rate [Hz].
    min_jump
        Smallest reference jump that is an edge (see :func:`find_edges`).
    tail_fraction
        Fraction of a segment, at its end, averaged for the final value and the
        steady-state error (and, of the previous segment, for the initial value).
    settling_band
        Half-width of the settling band as a fraction of the change (0.02 = 2 %).

    Returns
    -------
    StepAnalysis
        The edges with their metrics, and the aggregates over all, rising and falling edges.

    Raises
    ------
    HydroError
        For records of different lengths or shorter than 4 samples, options out of
        range, or a reference without edges.
    """
    fs = positive("fs", fs, unit="Hz")
    tail_fraction = fraction("tail_fraction", tail_fraction)
    settling_band = fraction("settling_band", settling_band)
    r, y = signals({"reference": reference, "response": response}, min_length=4)
    idx = find_edges(r, min_jump=min_jump)
    t = np.arange(r.size) / fs
    bounds = np.concatenate(([0], idx, [r.size]))
    edges = tuple(
        _edge(t, y, r, int(bounds[i]), int(bounds[i + 1]), int(bounds[i - 1]),
              tail_fraction=tail_fraction, settling_band=settling_band)
        for i in range(1, bounds.size - 1))
    return StepAnalysis(
        edges=edges,
        overall=summarise_edges(edges),
        rising=summarise_edges([e for e in edges if e.direction == RISING]),
        falling=summarise_edges([e for e in edges if e.direction == FALLING]),
    )
