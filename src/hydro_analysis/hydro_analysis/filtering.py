"""Filter performance: the statistics 4.5.5.1 reports, and errors against a known truth.

Section 4.5.5.1 judges the pump drive's Kalman filter by the error between the
measured and the filtered position: its covariance (the variance; MATLAB ``cov`` of a
vector, normalised by N - 1) and its standard deviation (Figure 4-12); 5.4.3 looks
at the same error during the sweep (Figure 5-19). On a rig that is all one can do.
In simulation the true signal is known, and the better questions are how far the
measurement and the estimate are from the truth — :func:`errors_against_truth` gives
the RMS (and more) of both, e.g. for the position (measured and filtered) and for the
velocity estimate (which has no measurement).

Units: whatever comes in goes out (SI records: m, m/s, Pa); variances are in that
unit squared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hydro_analysis._checks import optional_signal, signal_1d, signals

__all__ = [
    "ErrorStatistics",
    "TruthComparison",
    "error_statistics",
    "filter_error",
    "errors_against_truth",
]


@dataclass(frozen=True)
class ErrorStatistics:
    """Statistics of an error record ``e`` (unit of the signal).

    Attributes
    ----------
    count : int
        Number of samples.
    mean : float
        Mean error (bias).
    variance : float
        Variance, normalised by ``N - 1`` (MATLAB ``cov``, the "covariance" of 4.5.5.1).
    std : float
        Standard deviation, ``sqrt(variance)``.
    rms : float
        Root mean square, ``sqrt(mean(e^2))`` (bias and spread together).
    max_abs : float
        Largest ``|e|``.
    """

    count: int
    mean: float
    variance: float
    std: float
    rms: float
    max_abs: float


@dataclass(frozen=True)
class TruthComparison:
    """Errors of an estimate, and optionally of the measurement, against the truth.

    Attributes
    ----------
    estimate : ErrorStatistics
        Of ``estimate - truth``.
    measurement : ErrorStatistics or None
        Of ``measured - truth`` (None without a measurement, e.g. velocity).
    rms_ratio : float or None
        ``measurement.rms / estimate.rms``: how many times closer to the truth the
        estimate is than the measurement (> 1: the filter helps).
    """

    estimate: ErrorStatistics
    measurement: ErrorStatistics | None
    rms_ratio: float | None


def error_statistics(error: ArrayLike) -> ErrorStatistics:
    """Statistics of an error record.

    Parameters
    ----------
    error : (N,) array_like
        Error samples (N >= 2), any unit.

    Returns
    -------
    ErrorStatistics
    """
    e = signal_1d("error", error, min_length=2)
    variance = float(np.var(e, ddof=1))  # MATLAB cov(e), 4.5.5.1
    return ErrorStatistics(count=int(e.size), mean=float(np.mean(e)), variance=variance,
                           std=float(np.sqrt(variance)), rms=float(np.sqrt(np.mean(e ** 2))),
                           max_abs=float(np.max(np.abs(e))))


def filter_error(measured: ArrayLike, filtered: ArrayLike) -> ErrorStatistics:
    """Statistics of ``measured - filtered``, as 4.5.5.1 reports them (Figure 4-12).

    Parameters
    ----------
    measured, filtered : (N,) array_like
        Measured and filtered records of one signal, same unit and length (N >= 2).

    Returns
    -------
    ErrorStatistics
        ``variance`` is the "covariance of the error" and ``std`` its standard deviation.
    """
    m, f = signals({"measured": measured, "filtered": filtered}, min_length=2)
    return error_statistics(m - f)


def errors_against_truth(truth: ArrayLike, estimate: ArrayLike, *,
                         measured: ArrayLike | None = None) -> TruthComparison:
    """Errors of the estimate and of the measurement against the true signal (simulation).

    Parameters
    ----------
    truth, estimate : (N,) array_like
        The true signal (the plant's state) and the filter's estimate, same unit and
        length (N >= 2).
    measured : (N,) array_like, optional
        The measurement of the same signal (absent for unmeasured states).

    Returns
    -------
    TruthComparison
    """
    x, xh = signals({"truth": truth, "estimate": estimate}, min_length=2)
    z = optional_signal("measured", measured, x.size)
    est = error_statistics(xh - x)
    meas = None if z is None else error_statistics(z - x)
    ratio = None
    if meas is not None:
        ratio = meas.rms / est.rms if est.rms > 0 else float("inf")
    return TruthComparison(estimate=est, measurement=meas, rms_ratio=ratio)
