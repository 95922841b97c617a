"""Identification of the pump leakage coefficients (5.1.1) and the cylinder friction (5.1.2).

Leakage
-------
The pumps are driven open loop with constant offset speeds ``n1o, n2o`` that keep the
cylinder at rest; the chamber pressures settle where the theoretical flows ``D_P n``
just feed the leakages (Figure 3-13). Two ways to get ``C_i`` and ``C_e``
(``C_ea = C_eb = C_e``, two identical pumps, 5.1.1) from the settled means:

* :func:`leakage_speed_ratio` — the thesis' method: the speed ratio
  ``beta = n1o/n2o`` (5.1) fixes ``r = C_i/C_e``, and the pressure sum with ``n2o``
  (5.2) fixes ``C_e`` (5.4). (5.1)-(5.2) are (3.37)-(3.38), which neglect the static
  load pressure ``p_Ls = m g / A_B``, so with a vertical (gravity) load the result is
  approximate.
* :func:`leakage_flow_balance` — exact at rest with any static load: the flow
  balances of chamber B (3.31) and chamber A (3.35) are linear in ``C_i`` and ``C_e``
  and use both pressures individually; they are solved by least squares over one or
  more operating points (:func:`numpy.linalg.lstsq`).

Friction
--------
:func:`friction_from_chirp` evaluates (5.7), ``f_f = p_A A_A - p_B A_B - m (g + x_ddot)``,
on a slow closed-loop sweep, averages blocks of 10 samples (the thesis averaged the
1 kHz pressures every 10 samples), bins the velocity into 40 equal intervals between
its minimum and maximum and takes the mean friction per bin (Figure 5-7). A straight
line with one slope and one intercept per direction, fitted to the bins above a
velocity threshold (20 mm/s in 5.1.2), gives the viscous coefficient ``b`` and the
Coulomb level of each direction; the largest mean friction of the bins close to zero
velocity is the low-speed (static, stick-slip) peak — above the Coulomb level when
the friction falls with speed (Stribeck), as Figure 5-7 shows. Without an acceleration record
the (estimated) velocity is differentiated with a Savitzky-Golay filter
(:func:`scipy.signal.savgol_filter`, ``deriv=1``); 5.1.2 took it from the simulation model.

The slope of each direction alone (5.1.2 reports b for extension and retraction) does
not survive the transducers' 0.4 MPa resolution in one sweep: the quantisation error
is nearly a function of the velocity there. :func:`pooled_friction` fits the block
means of several sweeps at the pressure sums of :func:`dithered_pressure_sums`, which
shift the chamber pressures by fractions of a resolution step so that the error
averages out (see its Notes). The filtered pressures of the estimator are no way out:
the Kalman filter's pressures follow its own model, and the slope fitted to them is
the b of the filter's parameters, whatever the rig's.

Units: inputs are SI as recorded (Pa gauge, rad/s, m/s, m/s^2); the results are in
the thesis' units — leakage coefficients in mm^3/(s MPa), friction in N, velocity in
mm/s and ``b`` in N s/mm (Table 3-7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal, stats

from hydro_analysis._checks import optional_signal, positive, readonly, signals
from hydro_msgs_py.units import M2_PER_MM2, MM_PER_M, pa_to_mpa, rad_s_to_rev_s
from hydro_plant.errors import HydroError
from hydro_plant.params import RigParams

__all__ = ["LeakageEstimate", "FrictionAnalysis", "leakage_speed_ratio", "leakage_flow_balance",
           "friction_from_chirp", "pooled_friction", "dithered_pressure_sums"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LeakageEstimate:
    """Identified pump leakage coefficients.

    Attributes
    ----------
    c_i : float
        Internal (cross-port) leakage C_i [mm^3/(s MPa)].
    c_e : float
        External leakage C_e = C_ea = C_eb [mm^3/(s MPa)].
    method : str
        ``"speed_ratio"`` ((5.1)-(5.4)) or ``"flow_balance"`` ((3.31), (3.35)).
    residual_rms : float
        RMS of the flow balances (3.31) and (3.35) over all operating points with
        these coefficients [mm^3/s]: 0 when the coefficients explain the pressures
        exactly; for the speed-ratio method it shows what the static load costs.
    points : int
        Number of operating points used.
    """

    c_i: float
    c_e: float
    method: str
    residual_rms: float
    points: int

    @property
    def ratio(self) -> float:
        """C_i / C_e."""
        return self.c_i / self.c_e if self.c_e != 0 else math.inf


def _displacement(params: RigParams | None, displacement_mm3_per_rev: float | None) -> float:
    if displacement_mm3_per_rev is not None:
        return positive("displacement_mm3_per_rev", displacement_mm3_per_rev, unit="mm^3/rev")
    return (params or RigParams()).pump_circuit.displacement_mm3_per_rev


def _gamma(params: RigParams | None, gamma: float | None) -> float:
    if gamma is not None:
        g = positive("gamma", gamma)
        if g <= 1.0:
            raise HydroError(f"gamma = {gamma!r} is out of range (allowed: > 1, a single-rod "
                             f"cylinder, Eq. (3.3))")
        return g
    return (params or RigParams()).cylinder.gamma


def _operating_points(p_a: ArrayLike, p_b: ArrayLike, n1o: ArrayLike,
                      n2o: ArrayLike) -> tuple[Array, Array, Array, Array]:
    """Operating points in thesis units: pressures [MPa], speeds [rev/s], shape (K,)."""
    arrays = {name: np.atleast_1d(np.asarray(v, dtype=float))
              for name, v in (("p_a", p_a), ("p_b", p_b), ("n1o", n1o), ("n2o", n2o))}
    pa, pb, n1, n2 = signals(arrays, min_length=1)
    return pa_to_mpa(pa), pa_to_mpa(pb), rad_s_to_rev_s(n1), rad_s_to_rev_s(n2)


def _balance(pa: Array, pb: Array, n1: Array, n2: Array,
             dp: float) -> tuple[Array, Array]:
    """Rows ``M [C_i, C_e] = q`` of the flow balances at rest, two per operating point."""
    # (3.31): D_P n2o = C_i (p_A - p_B) - C_eb p_B
    # (3.35): D_P (n1o + n2o) = 2 (C_i + C_ea) p_A - C_i p_B,   C_ea = C_eb = C_e
    M = np.concatenate([np.column_stack([pa - pb, -pb]),
                        np.column_stack([2.0 * pa - pb, 2.0 * pa])])
    q = np.concatenate([dp * n2, dp * (n1 + n2)])
    return M, q


def _residual_rms(M: Array, q: Array, c_i: float, c_e: float) -> float:
    return float(np.sqrt(np.mean((M @ np.array([c_i, c_e]) - q) ** 2)))


def leakage_speed_ratio(p_a: float, p_b: float, n1o: float, n2o: float, *,
                        params: RigParams | None = None, gamma: float | None = None,
                        displacement_mm3_per_rev: float | None = None) -> LeakageEstimate:
    """C_i and C_e from the offset speed ratio and the pressure sum, Eqs. (5.1)-(5.4).

    Parameters
    ----------
    p_a, p_b
        Mean settled chamber pressures [Pa, gauge].
    n1o, n2o
        The constant pump speeds that hold the cylinder at rest [rad/s] (pump 2
        negative, pump 1 positive: ``beta < 0``).
    params
        Rig parameters for ``gamma`` (``cylinder``) and ``D_P`` (``pump_circuit``);
        default :class:`~hydro_plant.params.RigParams`.
    gamma, displacement_mm3_per_rev
        Override the area ratio [-] and the pump displacement [mm^3/rev].

    Returns
    -------
    LeakageEstimate
        ``c_i``, ``c_e`` [mm^3/(s MPa)]; negative values mean the data do not fit the
        leakage model (e.g. speeds that do not hold the cylinder at rest).

    Raises
    ------
    HydroError
        For ``n2o = 0``, a pressure sum <= 0 or a speed ratio for which (5.3) has no
        solution (``beta = 1/(1 - gamma)``).

    Notes
    -----
    (5.3) is misprinted: it reads ``C_i/C_e = -(1 + beta gamma)/(1 + beta (gamma + 1))``,
    which is negative for the thesis' own numbers. With ``C_ea = C_eb = C_e`` and
    ``r = C_i/C_e``, (5.1) is ``beta = -(r + 2 + gamma)/((gamma - 1) r + gamma)``;
    multiplying out, ``r (1 + beta (gamma - 1)) = -(2 + gamma + beta gamma)``, so

    .. math:: r = -\\frac{2 + \\gamma + \\beta\\gamma}{1 + \\beta(\\gamma - 1)}

    which is what is used here. (5.4) follows from (5.2) with ``C_i = r C_e`` and is right.
    The static load pressure is neglected, as in (3.37)-(3.38).
    """
    g = _gamma(params, gamma)
    dp = _displacement(params, displacement_mm3_per_rev)
    values = [np.asarray(v, dtype=float) for v in (p_a, p_b, n1o, n2o)]
    if any(v.ndim != 0 for v in values):
        raise HydroError("leakage_speed_ratio takes one operating point (scalars); use "
                         "leakage_flow_balance for several")
    pa, pb, n1, n2 = _operating_points(*values)
    if n2[0] == 0.0:
        raise HydroError("n2o = 0 rad/s: the speed ratio beta = n1o/n2o (5.1) needs n2o != 0")
    p_sum = float(pa[0] + pb[0])  # (3.26)
    if not p_sum > 0:
        raise HydroError(f"pressure sum p_A + p_B = {p_sum!r} MPa is out of range (allowed: > 0)")
    beta = float(n1[0] / n2[0])  # (5.1)
    denominator = 1.0 + beta * (g - 1.0)
    if denominator == 0.0:
        raise HydroError(f"beta = {beta!r} = 1/(1 - gamma): (5.1) cannot be solved for C_i/C_e")
    # (5.3), corrected (see Notes): r = C_i / C_e
    r = -(2.0 + g + beta * g) / denominator
    # (5.4)
    c_e = -float(n2[0]) * dp * (g + 1.0) / (((g - 1.0) * r + g) * p_sum)
    c_i = r * c_e
    M, q = _balance(pa, pb, n1, n2, dp)
    return LeakageEstimate(c_i=c_i, c_e=c_e, method="speed_ratio",
                           residual_rms=_residual_rms(M, q, c_i, c_e), points=1)


def leakage_flow_balance(p_a: ArrayLike, p_b: ArrayLike, n1o: ArrayLike, n2o: ArrayLike, *,
                         params: RigParams | None = None,
                         displacement_mm3_per_rev: float | None = None) -> LeakageEstimate:
    """C_i and C_e from the flow balances at rest, Eqs. (3.31) and (3.35), least squares.

    Parameters
    ----------
    p_a, p_b : float or (K,) array_like
        Mean settled chamber pressures of K operating points [Pa, gauge].
    n1o, n2o : float or (K,) array_like
        The constant pump speeds of each point, at which the cylinder is at rest [rad/s].
    params
        Rig parameters for ``D_P`` (``pump_circuit``); default
        :class:`~hydro_plant.params.RigParams`.
    displacement_mm3_per_rev
        Override the pump displacement [mm^3/rev].

    Returns
    -------
    LeakageEstimate
        ``c_i``, ``c_e`` [mm^3/(s MPa)]; ``residual_rms`` is 0 for one point (two
        equations, two unknowns) and shows the scatter for several.

    Raises
    ------
    HydroError
        For arrays of different lengths or pressures that do not determine both
        coefficients (rank < 2, e.g. all zero).

    Notes
    -----
    At rest the chamber volumes do not change, so the chamber flows vanish and
    (3.31) ``D_P n2o = C_i (p_A - p_B) - C_eb p_B`` and (3.35)
    ``D_P (n1o + n2o) = 2 (C_i + C_ea) p_A - C_i p_B`` hold whatever holds the cylinder
    at rest (gravity, a static force): unlike the speed-ratio method, the static load
    pressure does not enter.
    """
    dp = _displacement(params, displacement_mm3_per_rev)
    pa, pb, n1, n2 = _operating_points(p_a, p_b, n1o, n2o)
    M, q = _balance(pa, pb, n1, n2, dp)
    solution, _, rank, _ = np.linalg.lstsq(M, q, rcond=None)
    if rank < 2:
        raise HydroError("the chamber pressures do not determine C_i and C_e (the flow "
                         "balances (3.31), (3.35) are degenerate); settled pressures p_A, "
                         "p_B > 0 are needed")
    c_i, c_e = (float(v) for v in solution)
    return LeakageEstimate(c_i=c_i, c_e=c_e, method="flow_balance",
                           residual_rms=_residual_rms(M, q, c_i, c_e), points=int(pa.size))


# --------------------------------------------------------------------------- friction
@dataclass(frozen=True)
class FrictionAnalysis:
    """Friction force against velocity from a chirp test (5.1.2).

    Attributes
    ----------
    velocity_mm_per_s : (K,) ndarray
        Block-averaged velocity [mm/s] (the scatter of Figure 5-6).
    friction_N : (K,) ndarray
        Block-averaged friction force, Eq. (5.7) [N].
    inertial_N : (K,) ndarray
        Block-averaged body force ``m x_ddot`` [N] (Figure 5-8).
    bin_edges_mm_per_s : (bins + 1,) ndarray
        Equal velocity intervals between the minimum and maximum velocity [mm/s].
    bin_velocity_mm_per_s : (bins,) ndarray
        Bin centres [mm/s].
    bin_friction_N : (bins,) ndarray
        Mean friction of each bin [N] (Figure 5-7); NaN for empty bins.
    bin_count : (bins,) ndarray of int
        Samples per bin.
    viscous_N_s_per_mm : float
        Viscous coefficient b [N s/mm]: the common slope of the fit above the threshold.
    coulomb_extension_N, coulomb_retraction_N : float
        Intercepts of that fit at v -> 0+ and v -> 0- [N] (signed: the retraction
        level is negative for friction opposing the motion).
    viscous_extension_N_s_per_mm, viscous_retraction_N_s_per_mm : float
        Slopes fitted to each direction alone [N s/mm] (NaN with fewer than 2 bins).
    peak_extension_N, peak_retraction_N : float
        Largest mean bin friction of the bins with centres in ``(0, static_band]``
        (extension) and smallest of those in ``[-static_band, 0)`` (retraction) [N]:
        the low-speed peak of the stick-slip picture, to compare with the Coulomb
        levels; NaN without bins there.
    threshold_mm_per_s : float
        The velocity magnitude above which the fit is made [mm/s].
    static_band_mm_per_s : float
        The speed band of the low-speed peaks [mm/s].
    """

    velocity_mm_per_s: Array
    friction_N: Array
    inertial_N: Array
    bin_edges_mm_per_s: Array
    bin_velocity_mm_per_s: Array
    bin_friction_N: Array
    bin_count: NDArray[np.intp]
    viscous_N_s_per_mm: float
    coulomb_extension_N: float
    coulomb_retraction_N: float
    viscous_extension_N_s_per_mm: float
    viscous_retraction_N_s_per_mm: float
    peak_extension_N: float
    peak_retraction_N: float
    threshold_mm_per_s: float
    static_band_mm_per_s: float = 10.0

    def fitted_friction(self, velocity_mm_per_s: ArrayLike) -> Array:
        """The fitted law ``b v + F_c(sign v)`` [N] at velocities [mm/s] (0 at v = 0)."""
        v = np.asarray(velocity_mm_per_s, dtype=float)
        level = np.where(v > 0, self.coulomb_extension_N,
                         np.where(v < 0, self.coulomb_retraction_N, 0.0))
        return np.asarray(self.viscous_N_s_per_mm * v + level)


def _block_mean(a: Array, n: int) -> Array:
    usable = (a.size // n) * n
    return np.asarray(a[:usable].reshape(-1, n).mean(axis=1))


def _slope(v: Array, f: Array) -> float:
    if v.size < 2 or np.ptp(v) == 0:
        return math.nan
    return float(stats.linregress(v, f).slope)


def friction_from_chirp(p_a: ArrayLike, p_b: ArrayLike, velocity: ArrayLike, *,
                        params: RigParams | None = None, acceleration: ArrayLike | None = None,
                        fs: float = 1000.0, average: int = 10, bins: int = 40,
                        threshold_mm_per_s: float = 20.0, static_band_mm_per_s: float = 10.0,
                        savgol_window: int = 51, savgol_order: int = 3) -> FrictionAnalysis:
    """Friction characteristic from a slow closed-loop sweep, Eq. (5.7), Figures 5-6/5-7.

    Parameters
    ----------
    p_a, p_b : (N,) array_like
        Chamber pressures [Pa, gauge] (unfiltered, as 5.1.2 used them).
    velocity : (N,) array_like
        Piston velocity [m/s] (5.1.2: the Kalman filter's estimate), positive = extension.
    params
        Rig parameters for ``A_A``, ``A_B`` (``cylinder``), ``m`` and ``g`` (``load``);
        default :class:`~hydro_plant.params.RigParams`.
    acceleration : (N,) array_like, optional
        Piston acceleration [m/s^2]; default: the Savitzky-Golay derivative of ``velocity``.
    fs
        Sampling rate [Hz].
    average
        Block length for averaging [samples] (10 in 5.1.2); 1 keeps every sample.
    bins
        Number of equal velocity intervals between the minimum and maximum velocity (40).
    threshold_mm_per_s
        The fit uses the bins whose centre is above this speed in magnitude [mm/s] (20).
    static_band_mm_per_s
        The low-speed peaks are taken over the bins whose centre is within this speed
        of zero [mm/s] (the bump of Figure 5-7 around zero velocity).
    savgol_window, savgol_order
        Window length [samples, odd] and polynomial order of the derivative filter.

    Returns
    -------
    FrictionAnalysis

    Raises
    ------
    HydroError
        For records of different lengths, fewer than ``average * bins`` samples,
        options out of range, or a velocity that does not exceed the threshold in both
        directions in at least one bin each (and three bins in all).
    """
    params = params or RigParams()
    fs = positive("fs", fs, unit="Hz")
    threshold = positive("threshold_mm_per_s", threshold_mm_per_s, unit="mm/s")
    band = positive("static_band_mm_per_s", static_band_mm_per_s, unit="mm/s")
    if int(average) != average or average < 1:
        raise HydroError(f"average = {average!r} is out of range (allowed: an integer >= 1)")
    if int(bins) != bins or bins < 4:
        raise HydroError(f"bins = {bins!r} is out of range (allowed: an integer >= 4)")
    average, bins = int(average), int(bins)
    pa, pb, v = signals({"p_a": p_a, "p_b": p_b, "velocity": velocity},
                        min_length=average * bins)
    acc = optional_signal("acceleration", acceleration, v.size)
    if acc is None:
        if not (int(savgol_window) == savgol_window and savgol_window % 2 == 1
                and savgol_order < savgol_window <= v.size):
            raise HydroError(f"savgol_window = {savgol_window!r} is out of range (allowed: odd, "
                             f"> savgol_order = {savgol_order!r}, <= {v.size} samples)")
        acc = np.asarray(signal.savgol_filter(v, int(savgol_window), int(savgol_order),
                                              deriv=1, delta=1.0 / fs))
    cyl, load = params.cylinder, params.load
    area_a = cyl.area_a_mm2 * M2_PER_MM2
    area_b = cyl.area_b_mm2 * M2_PER_MM2
    inertial = load.mass_kg * acc
    # (5.7): f_f = p_A A_A - p_B A_B - m (g + x_ddot)   [Pa m^2 = N]
    friction = pa * area_a - pb * area_b - load.mass_kg * load.gravity_m_per_s2 - inertial
    # 5.1.2: the 1 kHz pressures are averaged every 10 samples (the other signals alike,
    # so that all stay on one grid; (5.7) is linear, so averaging f_f is the same).
    return _fit_friction(_block_mean(v, average) * MM_PER_M, _block_mean(friction, average),
                         _block_mean(inertial, average), bins=bins, threshold=threshold,
                         band=band)


def _fit_friction(v_blk: Array, f_blk: Array, i_blk: Array, *, bins: int, threshold: float,
                  band: float) -> FrictionAnalysis:
    """Bin the block means by velocity and fit the straight lines (Figure 5-7)."""
    edges = np.linspace(float(v_blk.min()), float(v_blk.max()), bins + 1)
    if edges[-1] == edges[0]:
        raise HydroError("the velocity is constant; a sweep that moves the cylinder both "
                         "ways is needed")
    means, _, _ = stats.binned_statistic(v_blk, f_blk, statistic="mean", bins=edges)
    counts, _, _ = stats.binned_statistic(v_blk, f_blk, statistic="count", bins=edges)
    centres = 0.5 * (edges[:-1] + edges[1:])
    filled = counts > 0
    pos = filled & (centres > threshold)
    neg = filled & (centres < -threshold)
    if np.count_nonzero(pos) < 1 or np.count_nonzero(neg) < 1 or \
            np.count_nonzero(pos | neg) < 3:
        raise HydroError(
            f"the velocity ({edges[0]:.3g} to {edges[-1]:.3g} mm/s) does not exceed "
            f"+-{threshold:g} mm/s in both directions ({np.count_nonzero(pos)} bins above, "
            f"{np.count_nonzero(neg)} below; need >= 1 each and >= 3 in all); a faster sweep "
            f"or a lower threshold_mm_per_s is needed")
    fit = pos | neg
    # f = b v + F_c+ [v > 0] + F_c- [v < 0] over the high-speed bins (Figure 5-7)
    M = np.column_stack([centres[fit], (centres[fit] > 0).astype(float),
                         (centres[fit] < 0).astype(float)])
    (b, fc_pos, fc_neg), *_ = np.linalg.lstsq(M, means[fit], rcond=None)
    low_pos = filled & (centres > 0) & (centres <= band)
    low_neg = filled & (centres < 0) & (centres >= -band)
    return FrictionAnalysis(
        velocity_mm_per_s=readonly(v_blk), friction_N=readonly(f_blk), inertial_N=readonly(i_blk),
        bin_edges_mm_per_s=readonly(edges), bin_velocity_mm_per_s=readonly(centres),
        bin_friction_N=readonly(means),
        bin_count=_readonly_int(counts),
        viscous_N_s_per_mm=float(b), coulomb_extension_N=float(fc_pos),
        coulomb_retraction_N=float(fc_neg),
        viscous_extension_N_s_per_mm=_slope(centres[pos], means[pos]),
        viscous_retraction_N_s_per_mm=_slope(centres[neg], means[neg]),
        peak_extension_N=float(means[low_pos].max()) if np.any(low_pos) else math.nan,
        peak_retraction_N=float(means[low_neg].min()) if np.any(low_neg) else math.nan,
        threshold_mm_per_s=threshold, static_band_mm_per_s=band,
    )


def pooled_friction(analyses: Sequence[FrictionAnalysis]) -> FrictionAnalysis:
    """One friction characteristic from the block means of several sweeps.

    The block means (velocity, friction (5.7), inertial force) of every sweep are put
    together and binned and fitted as one sweep (:func:`friction_from_chirp`), with the
    first analysis' bin count, threshold and static band.

    Parameters
    ----------
    analyses
        :func:`friction_from_chirp` of each sweep, e.g. of the sweeps at the pressure
        sums of :func:`dithered_pressure_sums`.

    Returns
    -------
    FrictionAnalysis
        The analysis of the pooled block means; for one sweep, the same numbers.

    Raises
    ------
    HydroError
        For no analyses.

    Notes
    -----
    Why pool sweeps at different pressure sums: a transducer of resolution ``q`` with
    noise ``sigma`` much smaller than ``q`` (0.4 MPa and 0.08 MPa, section 3.1 and
    (4.114)) reads ``p + e(p)``, with ``e`` a sawtooth of period ``q`` (smoothed by the
    noise) that does not average out at one operating point: in a sweep, the friction
    force, and with it the pressures, is nearly a function of the velocity, so every
    visit of a velocity bin sees the same true pressures and the same error (up to
    +-0.2 MPa, 390 N on A_A). The fit of one line per direction to ~10 bins picks up the
    slope of that error (the issue's 6.7 and 0.9 N s/mm for a true 4.0 both ways). Sweeps
    whose pressures are shifted by fractions of ``q`` (subtractive dither by the
    operating point) see the error at evenly spread phases, and the mean of a sawtooth
    over its phase is 0: pooled, the bins' mean errors cancel.
    """
    if not analyses:
        raise HydroError("pooled_friction needs at least one friction analysis")
    first = analyses[0]
    return _fit_friction(np.concatenate([a.velocity_mm_per_s for a in analyses]),
                         np.concatenate([a.friction_N for a in analyses]),
                         np.concatenate([a.inertial_N for a in analyses]),
                         bins=int(first.bin_count.size), threshold=first.threshold_mm_per_s,
                         band=first.static_band_mm_per_s)


def dithered_pressure_sums(p_sum: float, *, params: RigParams | None = None,
                           count: int = 4) -> tuple[float, ...]:
    """Pressure sums for sweeps whose chamber pressures dither the transducer resolution.

    With the pressure sum regulated (3.26) and ``gamma p_A - p_B = p_L``, the chamber
    pressures move with the pressure sum as ``dp_A = dp_sum / (1 + gamma)`` and ``dp_B =
    gamma dp_sum / (1 + gamma)``, Eqs. (3.27)-(3.28). The sums
    ``p_sum + k (1 + gamma) q / count``, ``k = 0 .. count-1``, shift ``p_A`` by ``k q /
    count`` (evenly over one resolution step ``q``) and ``p_B`` by ``k gamma q / count``
    (about 2 steps for gamma = 1.96: the phases 0 and about q/2, which cancel the
    sawtooth's fundamental). See :func:`pooled_friction`.

    Parameters
    ----------
    p_sum
        The first pressure sum [MPa].
    params
        Rig parameters (``cylinder.gamma``, ``sensors.pressure_resolution_MPa``).
    count
        Number of sweeps (>= 1).

    Returns
    -------
    tuple of float
        The pressure sums [MPa], rounded to 1 kPa; ``(p_sum,)`` when the transducers
        have no resolution step (0).
    """
    params = params or RigParams()
    if int(count) != count or count < 1:
        raise HydroError(f"count = {count!r} is out of range (allowed: an integer >= 1)")
    q = params.sensors.pressure_resolution_MPa
    if q <= 0:
        return (float(p_sum),)
    span = (1.0 + params.cylinder.gamma) * q
    return tuple(round(float(p_sum) + k * span / int(count), 3) for k in range(int(count)))


def _readonly_int(a: ArrayLike) -> NDArray[np.intp]:
    out = np.asarray(a).astype(np.intp)
    out.setflags(write=False)
    return out

