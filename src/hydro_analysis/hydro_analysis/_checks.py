"""Input checks shared by the analysis modules (validate once, at the entry).

Every public function of :mod:`hydro_analysis` turns its array arguments
into 1-D float arrays here; anything a user can get wrong (shapes, lengths, NaNs,
non-positive rates) raises :class:`~hydro_plant.errors.HydroError` with the bad value
and what is needed.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hydro_plant.errors import HydroError

Array = NDArray[np.float64]


def signal_1d(name: str, values: ArrayLike, *, min_length: int = 1) -> Array:
    """``values`` as a finite 1-D float array of at least ``min_length`` samples."""
    try:
        a = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise HydroError(f"{name} must be an array of numbers, got {type(values).__name__}") \
            from None
    if a.ndim != 1:
        raise HydroError(f"{name} must be 1-D (one sample per time step), got shape {a.shape}")
    if a.size < min_length:
        raise HydroError(f"{name} has {a.size} samples; at least {min_length} are needed")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise HydroError(f"{name} contains a non-finite value at index {bad} ({a[bad]!r}); "
                         f"remove or fill gaps first")
    return a


def signals(named: dict[str, ArrayLike], *, min_length: int = 1) -> list[Array]:
    """Several records of equal length, ``{name: record}`` in order (see :func:`signal_1d`)."""
    arrays = [signal_1d(name, values, min_length=min_length) for name, values in named.items()]
    lengths = {name: a.size for name, a in zip(named, arrays, strict=True)}
    if len(set(lengths.values())) > 1:
        text = ", ".join(f"{name}: {n}" for name, n in lengths.items())
        raise HydroError(f"records must have the same length ({text})")
    return arrays


def optional_signal(name: str, values: ArrayLike | None, length: int) -> Array | None:
    """An optional record that, when given, has ``length`` samples."""
    if values is None:
        return None
    a = signal_1d(name, values)
    if a.size != length:
        raise HydroError(f"{name} has {a.size} samples; the other records have {length}")
    return a


def series_or_scalar(name: str, values: ArrayLike, length: int) -> Array:
    """A scalar broadcast to ``length`` samples, or a record of ``length`` samples."""
    a = np.asarray(values, dtype=float)
    if a.ndim == 0:
        if not math.isfinite(float(a)):
            raise HydroError(f"{name} = {float(a)!r} is not finite")
        return np.full(length, float(a))
    out = signal_1d(name, a)
    if out.size != length:
        raise HydroError(f"{name} has {out.size} samples; the other records have {length} "
                         f"(or give one number for all samples)")
    return out


def positive(name: str, value: float, *, unit: str = "") -> float:
    """A finite number > 0."""
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise HydroError(f"{name} = {value!r}{' ' + unit if unit else ''} is out of range "
                         f"(allowed: > 0)")
    return v


def fraction(name: str, value: float) -> float:
    """A number in (0, 1]."""
    v = float(value)
    if not (math.isfinite(v) and 0 < v <= 1):
        raise HydroError(f"{name} = {value!r} is out of range (allowed: 0 < {name} <= 1)")
    return v


def readonly(a: ArrayLike) -> Array:
    """A read-only float copy (arrays stored in frozen result dataclasses)."""
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out
