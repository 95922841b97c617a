"""Frequency response from input/output records, and the model's curve to compare with.

Two estimators of ``H(f) = Y(f) / U(f)`` from a record of the input ``u`` (e.g. the
reference position of a chirp test, section 5.4) and the output ``y`` (e.g. the
filtered position):

* :func:`fft_response` — the method of Appendix C (MATLAB ``DrawBode``): remove the
  linear trend of the output, take the FFT of the whole input and output records,
  ``|H| = 20 log10 |Y|/|U|`` and ``angle H = angle Y - angle U`` (unwrapped), keep the
  bins between the sweep's start and stop frequency and thin them to a frequency
  increment (Appendix C: 0.01 Hz). It needs a sweep that puts energy into every bin
  of the band (a chirp) and uses no averaging, so it is noisy where the input is weak.
* :func:`h1_response` — the averaged H1 estimate ``H1 = P_uy / P_uu`` from Welch's
  segment averaging (:func:`scipy.signal.csd`, :func:`scipy.signal.welch`), with the
  magnitude-squared coherence (:func:`scipy.signal.coherence`) that tells how much of
  the output is explained linearly by the input (1 = all, noise and nonlinearity lower it).

Both return a :class:`FrequencyResponse`; :func:`model_response` gives the same for an
LTI model (e.g. the closed loop X/X_ref of Eq. (4.24) or (4.45) from
:func:`hydro_plant.linear.closed_loop_position_tf`), so that :func:`bandwidth_hz`,
:func:`phase_at` and :func:`magnitude_at` apply to estimates and models alike.

Units: the records may be in any unit (the ratio is in output unit per input unit;
for position over reference position, m/m, it is dimensionless); the sampling rate
is in Hz, frequencies in Hz, magnitude in dB, phase in degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sp_fft
from scipy import signal

from hydro_analysis._checks import positive, readonly, signal_1d, signals
from hydro_plant.errors import HydroError

__all__ = [
    "FrequencyResponse",
    "fft_response",
    "h1_response",
    "model_response",
    "bandwidth_hz",
    "phase_at",
    "magnitude_at",
]

Array = NDArray[np.float64]
DETREND_TYPES = ("linear", "constant", "none")


@dataclass(frozen=True)
class FrequencyResponse:
    """A frequency response on a frequency grid (estimate or model).

    Attributes
    ----------
    frequency_hz : (M,) ndarray
        Frequencies [Hz], increasing.
    magnitude_db : (M,) ndarray
        ``20 log10 |H|`` [dB].
    phase_deg : (M,) ndarray
        ``angle H`` [deg], unwrapped along the frequency axis.
    coherence : (M,) ndarray or None
        Magnitude-squared coherence in [0, 1] (H1 estimates only).
    """

    frequency_hz: Array
    magnitude_db: Array
    phase_deg: Array
    coherence: Array | None = None

    def __post_init__(self) -> None:
        arrays = {"frequency_hz": self.frequency_hz, "magnitude_db": self.magnitude_db,
                  "phase_deg": self.phase_deg}
        if self.coherence is not None:
            arrays["coherence"] = self.coherence
        checked = signals(arrays)
        if np.any(np.diff(checked[0]) <= 0):
            raise HydroError("frequency_hz must be strictly increasing")
        for name, a in zip(arrays, checked, strict=True):
            object.__setattr__(self, name, readonly(a))

    @property
    def gain(self) -> Array:
        """``|H|`` (linear, output unit per input unit)."""
        return np.asarray(10.0 ** (self.magnitude_db / 20.0))

    @property
    def complex_response(self) -> NDArray[np.complex128]:
        """``H = |H| exp(j angle H)``, shape (M,)."""
        return np.asarray(self.gain * np.exp(1j * np.deg2rad(self.phase_deg)))


def _band(name_start: str, f_start: float, name_stop: str, f_stop: float,
          fs: float) -> tuple[float, float]:
    f_start = positive(name_start, f_start, unit="Hz")
    f_stop = positive(name_stop, f_stop, unit="Hz")
    if not f_start < f_stop <= fs / 2:
        raise HydroError(f"frequency band {f_start!r} to {f_stop!r} Hz is not allowed "
                         f"(need 0 < {name_start} < {name_stop} <= fs/2 = {fs / 2:g} Hz)")
    return f_start, f_stop


def _detrend(y: Array, kind: str) -> Array:
    if kind not in DETREND_TYPES:
        raise HydroError(f"detrend = {kind!r} is not allowed (allowed: {', '.join(DETREND_TYPES)})")
    return y if kind == "none" else np.asarray(signal.detrend(y, type=kind))


def fft_response(u: ArrayLike, y: ArrayLike, *, f_start: float, f_stop: float,
                 fs: float = 1000.0, f_step: float = 0.01, detrend: str = "linear",
                 detrend_input: bool = True) -> FrequencyResponse:
    """Frequency response as the FFT ratio of output and input, Appendix C (``DrawBode``).

    Parameters
    ----------
    u, y : (N,) array_like
        Input and output records on one uniform time grid (any units; the estimate is
        in output unit per input unit).
    f_start, f_stop
        The sweep's start and stop frequency [Hz]; only bins between them are kept.
    fs
        Sampling rate [Hz].
    f_step
        Frequency increment of the thinned result [Hz] (Appendix C: 0.01 Hz). Each grid
        frequency ``f_start + k f_step`` takes the nearest FFT bin; bins are not
        repeated, so a step finer than the resolution ``fs/N`` keeps every bin.
    detrend
        Trend removed from the output before its FFT: ``"linear"`` (Appendix C),
        ``"constant"`` or ``"none"``.
    detrend_input
        Remove the same trend from the input (default). Appendix C detrends the output
        only (``detrend_input=False`` reproduces it); that removes from the output a
        ramp the input still contains and biases the lowest bins: for a 20 s chirp
        0.1 -> 10 Hz through a 5 Hz lag, about 1 dB and 24 deg at 0.1 Hz, against
        0.2 dB and 1 deg when both records are detrended alike.

    Returns
    -------
    FrequencyResponse
        Without coherence.

    Raises
    ------
    HydroError
        For records of different lengths, a band outside ``(0, fs/2]``, a record too
        short to put two bins into the band, or an input with no energy at a kept bin.

    Notes
    -----
    Appendix C builds the frequency axis as ``0:fs/(N-1):fs``; the FFT's bins are at
    ``k fs/N`` (:func:`scipy.fft.rfftfreq`), which is used here. Its phase unwrapping
    adds or removes 360 deg at jumps larger than 200 deg from the first bin on; here
    :func:`numpy.unwrap` runs over the kept band only, starting at ``f_start`` in
    (-180, 180] deg, so noise outside the sweep cannot shift the phase by 360 deg.
    """
    fs = positive("fs", fs, unit="Hz")
    f_step = positive("f_step", f_step, unit="Hz")
    f_start, f_stop = _band("f_start", f_start, "f_stop", f_stop, fs)
    u_a, y_a = signals({"u": u, "y": y}, min_length=4)
    n = u_a.size
    freqs = sp_fft.rfftfreq(n, d=1.0 / fs)
    in_band = np.flatnonzero((freqs >= f_start) & (freqs <= f_stop))
    if in_band.size < 2:
        raise HydroError(f"record too short: {n} samples at {fs:g} Hz resolve {fs / n:.4g} Hz, "
                         f"which puts {in_band.size} FFT bin(s) between {f_start:g} and "
                         f"{f_stop:g} Hz; at least 2 are needed (a record of at least "
                         f"{2.0 / (f_stop - f_start):.3g} s)")
    U = sp_fft.rfft(_detrend(u_a, detrend) if detrend_input else u_a)[in_band]
    Y = sp_fft.rfft(_detrend(y_a, detrend))[in_band]
    if np.any(np.abs(U) == 0.0):
        bad = freqs[in_band][np.abs(U) == 0.0][0]
        raise HydroError(f"the input has no energy at {bad:g} Hz; a sweep covering "
                         f"{f_start:g} to {f_stop:g} Hz is needed")
    # Appendix C: Mag = 20 log10(|Y|/|U|), Phase = angle(Y) - angle(U), unwrapped.
    magnitude = 20.0 * np.log10(np.abs(Y) / np.abs(U))
    phase = np.unwrap(np.angle(Y) - np.angle(U))
    f_band = freqs[in_band]
    grid = f_start + f_step * np.arange(int(math.floor((f_stop - f_start) / f_step)) + 1)
    nearest = np.clip(np.searchsorted(f_band, grid), 1, f_band.size - 1)
    left_closer = (grid - f_band[nearest - 1]) <= (f_band[nearest] - grid)
    keep = np.unique(np.where(left_closer, nearest - 1, nearest))
    return FrequencyResponse(frequency_hz=f_band[keep], magnitude_db=magnitude[keep],
                             phase_deg=np.rad2deg(phase[keep]))


def h1_response(u: ArrayLike, y: ArrayLike, *, fs: float = 1000.0, nperseg: int | None = None,
                f_start: float | None = None, f_stop: float | None = None,
                window: str = "hann", detrend: str = "constant") -> FrequencyResponse:
    """Averaged H1 estimate ``H1 = P_uy / P_uu`` with coherence (Welch's method).

    Parameters
    ----------
    u, y : (N,) array_like
        Input and output records on one uniform time grid (any units).
    fs
        Sampling rate [Hz].
    nperseg
        Samples per segment; the resolution is ``fs / nperseg``. Default: the largest
        power of two not above ``N / 8`` (at least 256, at most ``N``), which averages
        about 15 half-overlapping segments.
    f_start, f_stop
        Optional band [Hz] to keep (default: all bins except 0 Hz).
    window
        Segment window (any name :func:`scipy.signal.get_window` knows).
    detrend
        Per-segment detrending of both records: ``"constant"``, ``"linear"`` or ``"none"``.

    Returns
    -------
    FrequencyResponse
        With ``coherence`` (magnitude-squared, 0..1).

    Raises
    ------
    HydroError
        For records of different lengths, fewer than 256 samples or ``nperseg``
        outside ``[8, N]``, or an input with no energy in a kept bin.
    """
    fs = positive("fs", fs, unit="Hz")
    u_a, y_a = signals({"u": u, "y": y}, min_length=256)
    n = u_a.size
    if detrend not in DETREND_TYPES:
        raise HydroError(f"detrend = {detrend!r} is not allowed "
                         f"(allowed: {', '.join(DETREND_TYPES)})")
    if nperseg is None:
        nperseg = min(n, max(256, 2 ** int(math.floor(math.log2(n / 8)))))
    if not 8 <= int(nperseg) <= n:
        raise HydroError(f"nperseg = {nperseg!r} is out of range (allowed: 8 to the record "
                         f"length {n})")
    nperseg = int(nperseg)
    options = {"fs": fs, "window": window, "nperseg": nperseg,
               "detrend": False if detrend == "none" else detrend}
    f, p_uy = signal.csd(u_a, y_a, **options)  # conj(U) Y, averaged
    _, p_uu = signal.welch(u_a, **options)
    _, c_uy = signal.coherence(u_a, y_a, **options)
    lo = f_start if f_start is not None else f[1]
    hi = f_stop if f_stop is not None else f[-1]
    lo, hi = _band("f_start", lo, "f_stop", hi, fs)
    keep = (f >= lo) & (f <= hi) & (f > 0)
    if np.count_nonzero(keep) < 2:
        raise HydroError(f"only {np.count_nonzero(keep)} bin(s) of resolution "
                         f"{fs / nperseg:.4g} Hz lie between {lo:g} and {hi:g} Hz; use a wider "
                         f"band or a larger nperseg")
    if np.any(p_uu[keep] <= 0.0):
        raise HydroError("the input has no energy in part of the band; a broadband input "
                         "(chirp or noise) covering it is needed")
    H = p_uy[keep] / p_uu[keep]  # H1 estimate
    return FrequencyResponse(frequency_hz=f[keep], magnitude_db=20.0 * np.log10(np.abs(H)),
                             phase_deg=np.rad2deg(np.unwrap(np.angle(H))),
                             coherence=np.clip(c_uy[keep], 0.0, 1.0))


def model_response(system: signal.lti | tuple[ArrayLike, ...],
                   frequency_hz: ArrayLike) -> FrequencyResponse:
    """The response of a continuous-time LTI model at given frequencies.

    Parameters
    ----------
    system
        A :class:`scipy.signal.lti` (``TransferFunction``, ``StateSpace``,
        ``ZerosPolesGain``), e.g. the closed loop X/X_ref of Eq. (4.24)/(4.45) from
        :func:`hydro_plant.linear.closed_loop_position_tf`, or a tuple accepted by
        :func:`scipy.signal.freqresp` (``(num, den)``, ``(A, B, C, D)``...). Single input,
        single output.
    frequency_hz : (M,) array_like
        Increasing frequencies [Hz], > 0.

    Returns
    -------
    FrequencyResponse
        Magnitude [dB] and phase [deg], unwrapped from the lowest frequency.
    """
    f = signal_1d("frequency_hz", frequency_hz, min_length=1)
    if np.any(f <= 0) or np.any(np.diff(f) <= 0):
        raise HydroError("frequency_hz must be positive and strictly increasing")
    if isinstance(system, signal.dlti):
        raise HydroError("system is discrete-time; a continuous-time model (scipy.signal.lti) "
                         "is needed")
    try:
        _, H = signal.freqresp(system, w=2.0 * np.pi * f)
    except (ValueError, TypeError) as err:
        raise HydroError(f"system cannot be evaluated as a SISO LTI model: {err}") from None
    H = np.asarray(H).reshape(-1)
    if H.size != f.size:
        raise HydroError(f"system is not single-input single-output ({H.size} values for "
                         f"{f.size} frequencies)")
    return FrequencyResponse(frequency_hz=f, magnitude_db=20.0 * np.log10(np.abs(H)),
                             phase_deg=np.rad2deg(np.unwrap(np.angle(H))))


def bandwidth_hz(response: FrequencyResponse, *, drop_db: float = 3.0,
                 reference_db: float | None = None,
                 reference_band_hz: tuple[float, float] | None = None) -> float:
    """The -3 dB bandwidth: first frequency at which the magnitude falls ``drop_db`` below
    the low-frequency gain.

    Parameters
    ----------
    response
        Estimate or model.
    drop_db
        Drop below the reference [dB], > 0 (3 dB: the half-power bandwidth of 5.4.3).
    reference_db
        The low-frequency gain [dB] (give 0 for a closed position loop whose static
        gain is 1, as 5.4.3 reads its -3 dB).
    reference_band_hz
        ``(low, high)`` [Hz]: take the low-frequency gain as the mean magnitude [dB] of
        the points in this band instead (an FFT estimate ripples at the sweep's start,
        so one point is a poor reference). Default, when neither is given: the
        magnitude at the lowest frequency of ``response``.

    Returns
    -------
    float
        The crossing frequency [Hz], interpolated linearly in dB over log-frequency
        between the last point above and the first point below the level.

    Raises
    ------
    HydroError
        When the magnitude never falls below the level inside the frequency range, or
        is already below it at the lowest frequency.
    """
    drop_db = positive("drop_db", drop_db, unit="dB")
    f, mag = response.frequency_hz, response.magnitude_db
    if reference_db is not None and reference_band_hz is not None:
        raise HydroError("give reference_db or reference_band_hz, not both")
    if reference_db is not None:
        ref = float(reference_db)
    elif reference_band_hz is not None:
        lo, hi = (float(v) for v in reference_band_hz)
        in_ref = (f >= lo) & (f <= hi)
        if not np.any(in_ref):
            raise HydroError(f"reference_band_hz = {reference_band_hz!r} contains no point of "
                             f"the response (its range: {f[0]:g} to {f[-1]:g} Hz)")
        ref = float(np.mean(mag[in_ref]))
    else:
        ref = float(mag[0])
    level = ref - drop_db
    below = np.flatnonzero(mag < level)
    if below.size == 0:
        raise HydroError(f"the magnitude stays above {level:.3g} dB ({drop_db:g} dB below "
                         f"{ref:.3g} dB) up to {f[-1]:g} Hz; a response to higher frequencies "
                         f"is needed")
    k = int(below[0])
    if k == 0:
        raise HydroError(f"the magnitude is already {mag[0]:.3g} dB < {level:.3g} dB at the "
                         f"lowest frequency {f[0]:g} Hz; give reference_db or start lower")
    x0, x1 = math.log10(f[k - 1]), math.log10(f[k])
    frac = (mag[k - 1] - level) / (mag[k - 1] - mag[k])
    return float(10.0 ** (x0 + frac * (x1 - x0)))


def _at(response: FrequencyResponse, values: Array, frequency_hz: float) -> float:
    f = float(frequency_hz)
    lo, hi = response.frequency_hz[0], response.frequency_hz[-1]
    if not lo <= f <= hi:
        raise HydroError(f"frequency {frequency_hz!r} Hz is outside the response's range "
                         f"(allowed: {lo:g} to {hi:g} Hz)")
    return float(np.interp(f, response.frequency_hz, values))


def phase_at(response: FrequencyResponse, frequency_hz: float) -> float:
    """The phase [deg] at a frequency [Hz], interpolated linearly between grid points."""
    return _at(response, response.phase_deg, frequency_hz)


def magnitude_at(response: FrequencyResponse, frequency_hz: float) -> float:
    """The magnitude [dB] at a frequency [Hz], interpolated linearly between grid points."""
    return _at(response, response.magnitude_db, frequency_hz)
