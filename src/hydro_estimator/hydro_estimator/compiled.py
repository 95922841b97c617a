"""Compiled filter steps: one numba call per sample for the KF and the UKF.

The ``compiled`` backend of both filters (``EstimatorConfig.filter_backend``). Each
kernel does a whole sample — predict with the previous command, then update with the
finite channels of ``z`` — in place on ``x`` and ``P``, with the operations in the order
of filterpy's ``KalmanFilter`` and ``UnscentedKalmanFilter`` (the ``filterpy`` backend),
so that both agree to rounding. NaN channels are left out of the update (the rows of
``H``/``R`` or of h[] of the finite channels); with none left the sample is
predict-only.

The UKF's Cholesky factor of the sigma points is a loop here (:func:`upper_cholesky`:
0.05 us against 0.19 us for LAPACK through numba at n = 4), the innovation inverse
LAPACK's (through numba); both are the very functions the ``filterpy`` backend's hooks
call: the UKF's sigma points ``x +- U_k`` have ``|U_k|`` about 1e-5 of ``|x|`` in the
pressures, so a last-bit difference in ``U`` moves a sigma point by an ulp of ``x`` —
1e-11 of its spread — and P by 1e-10 over a few hundred samples (the size of the
difference between the ``filterpy`` backend and stock filterpy, which factors with
SciPy: :class:`~hydro_estimator.PerSigmaPointUKF`). The inverse stays LAPACK's: a loop
inverse (0.05 us against 0.6) parts the kernel from filterpy's ``update``, whose products
are NumPy's, by 3e-10 in P over 400 samples.
The small matrix products (n = 4 states, m <= 3 channels) are loops, faster than BLAS
calls at these sizes. Most of a sample's few microseconds is numba's argument unboxing:
the model's coefficients therefore travel as a float array (:func:`pack_coefficients`),
rebuilt into a :class:`ModelCoefficients` inside the kernel (unboxing the named tuple
alone costs about 3 us a call); both live with the model (:mod:`hydro_plant.model`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hydro_plant.model import N_STATES, pack_coefficients, rig_step, unpack_coefficients

__all__ = ["pack_coefficients", "unpack_coefficients", "upper_cholesky", "inverse",
           "julier_rows", "mean_covariance", "kf_step", "ukf_predict", "ukf_update",
           "ukf_step", "pack_ukf_constants", "ukf_scratch", "ukf_sample",
           "propagate_with_parameters",
           "CHOLESKY_FAILED_BEFORE", "CHOLESKY_FAILED_AFTER"]

Array = NDArray[np.float64]
CHOLESKY_FAILED_BEFORE = -1  #: UKF: P not positive definite before the predict (x, P kept)
CHOLESKY_FAILED_AFTER = -2  #: UKF: the predicted P not positive definite (x, P = prior)


# --------------------------------------------------------------------------- linear algebra
@njit(cache=True)
def upper_cholesky(P: Array) -> Array:
    """Upper-triangular U with U^T U = P (filterpy's convention for ``sqrt_method``), from
    P's upper triangle, row by row.

    Raises ``numpy.linalg.LinAlgError`` when P is not positive definite (a pivot that is
    not > 0, NaN included, as LAPACK).
    """
    n = P.shape[0]
    U = np.zeros((n, n))
    for j in range(n):
        d = P[j, j]
        for k in range(j):
            d -= U[k, j] * U[k, j]
        if not d > 0.0:
            raise np.linalg.LinAlgError("Matrix is not positive definite.")
        d = math.sqrt(d)
        U[j, j] = d
        for i in range(j + 1, n):
            acc = P[j, i]
            for k in range(j):
                acc -= U[k, j] * U[k, i]
            U[j, i] = acc / d
    return U


@njit(cache=True)
def inverse(S: Array) -> Array:
    """The inverse of S (filterpy's ``inv`` hook; the 3x3 innovation covariance)."""
    return np.linalg.inv(S)


@njit(cache=True)
def _inverse_or_nan(S: Array) -> Array:
    """:func:`inverse`, or NaN where ``S`` is not finite (as ``numpy.linalg.inv`` gives;
    numba's raises): the filter's covariance check then resets P."""
    if _all_finite(S):
        return inverse(S)
    return np.full(S.shape, np.nan)


@njit(cache=True)
def _mm(A: Array, B: Array) -> Array:
    """``A @ B`` (2-D), summed in index order: at these sizes (n <= 9) a loop is faster
    than a BLAS call."""
    rows, inner = A.shape
    cols = B.shape[1]
    out = np.empty((rows, cols))
    for i in range(rows):
        for j in range(cols):
            acc = 0.0
            for k in range(inner):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc
    return out


@njit(cache=True)
def _mv(A: Array, v: Array) -> Array:
    """``A @ v`` (matrix times vector), summed in index order."""
    rows, inner = A.shape
    out = np.empty(rows)
    for i in range(rows):
        acc = 0.0
        for k in range(inner):
            acc += A[i, k] * v[k]
        out[i] = acc
    return out


@njit(cache=True)
def _finite_channels(z: Array) -> NDArray[np.int64]:
    """Indices of the finite entries of ``z``."""
    m = 0
    for i in range(z.shape[0]):
        if math.isfinite(z[i]):
            m += 1
    idx = np.empty(m, dtype=np.int64)
    m = 0
    for i in range(z.shape[0]):
        if math.isfinite(z[i]):
            idx[m] = i
            m += 1
    return idx


@njit(cache=True)
def _covariance_ok(P: Array) -> bool:
    """The KF's cheap covariance check: the diagonal positive with a finite sum."""
    s = 0.0
    lowest = math.inf
    for i in range(P.shape[0]):
        s += P[i, i]
        lowest = min(lowest, P[i, i])
    return lowest > 0.0 and math.isfinite(s)


@njit(cache=True)
def _all_finite(P: Array) -> bool:
    for i in range(P.shape[0]):
        for j in range(P.shape[1]):
            if not math.isfinite(P[i, j]):
                return False
    return True


# --------------------------------------------------------------------------- KF
@njit(cache=True)
def kf_step(x: Array, P: Array, F: Array, B: Array, u: Array, H: Array, Q: Array, R: Array,
            z: Array, y_out: Array, S_out: Array) -> tuple[int, bool]:
    """One sample of the linear Kalman filter, in place on ``x`` (n,) and ``P`` (n, n).

    Predict (4.82)-(4.83), filterpy's ``KalmanFilter.predict``::

        x = F x + B u,   P = F P F^T + Q

    then update (4.84)-(4.86) with the finite channels of ``z`` (rows of ``H`` (m, n),
    ``R`` (m, m)), filterpy's ``update`` with the Joseph form::

        y = z - H x,  S = H P H^T + R,  K = P H^T S^-1,  x = x + K y,
        P = (I - K H) P (I - K H)^T + K R K^T

    The update's innovation ``y`` and its covariance ``S`` are written to ``y_out[:m]``
    and ``S_out[:m, :m]`` (filterpy keeps them as ``kf.y``, ``kf.S``; the NIS test reads
    them).

    Returns
    -------
    m : int
        Channels used in the update (0: predict-only).
    ok : bool
        ``P``'s diagonal is positive with a finite sum afterwards.
    """
    n = x.shape[0]
    # x = F x + B u
    x[:] = _mv(F, x) + _mv(B, u)
    # P = F P F^T + Q
    P[:, :] = _mm(_mm(F, P), F.T) + Q
    idx = _finite_channels(z)
    m = idx.shape[0]
    if m == 0:
        return 0, _covariance_ok(P)
    Hs = np.empty((m, n))
    Rs = np.empty((m, m))
    y = np.empty(m)
    for a in range(m):
        Hs[a] = H[idx[a]]
        for b in range(m):
            Rs[a, b] = R[idx[a], idx[b]]
    # y = z - H x
    Hx = _mv(Hs, x)
    for a in range(m):
        y[a] = z[idx[a]] - Hx[a]
    PHT = _mm(P, Hs.T)
    # S = H P H^T + R
    S = _mm(Hs, PHT) + Rs
    y_out[:m] = y
    S_out[:m, :m] = S
    SI = _inverse_or_nan(S)
    # K = P H^T S^-1
    K = _mm(PHT, SI)
    # x = x + K y
    x[:] = x + _mv(K, y)
    # P = (I - K H) P (I - K H)^T + K R K^T
    I_KH = np.eye(n) - _mm(K, Hs)
    P[:, :] = _mm(_mm(I_KH, P), I_KH.T) + _mm(_mm(K, Rs), K.T)
    return m, _covariance_ok(P)


# --------------------------------------------------------------------------- UKF
@njit(cache=True)
def julier_rows(x: Array, U: Array, out: Array) -> None:
    """Julier sigma points (4.98)-(4.99) from ``U`` (``U^T U = (n + kappa) P``):
    ``x``, ``x + U_k``, ``x - U_k`` into the rows of ``out`` (2n+1, n)."""
    n = x.shape[0]
    for j in range(n):
        out[0, j] = x[j]
    for k in range(n):
        for j in range(n):
            out[k + 1, j] = x[j] + U[k, j]
            out[n + k + 1, j] = x[j] - U[k, j]


@njit(cache=True)
def _julier_points(x: Array, P: Array, kappa: float, sigmas: Array) -> bool:
    """Julier sigma points of (x, P) into ``sigmas``, as :class:`BatchJulierSigmaPoints`
    computes them; ``False`` when P is not positive definite."""
    try:
        U = upper_cholesky((x.shape[0] + kappa) * P)
    except Exception:  # numpy.linalg.LinAlgError: where filterpy's predict raises
        return False
    julier_rows(x, U, sigmas)
    return True


@njit(cache=True)
def mean_covariance(sigmas: Array, Wm: Array, Wc: Array, noise: Array, x: Array,
                    P: Array) -> None:
    """The unscented transform (4.101)-(4.102), (4.104)-(4.105) into ``x``, ``P``::

        x = sum_i Wm_i s_i,   P = sum_i Wc_i (s_i - x)(s_i - x)^T + noise

    ``sigmas`` (N, n) C-contiguous, ``noise`` (n, n).
    """
    rows, n = sigmas.shape
    for j in range(n):
        acc = 0.0
        for i in range(rows):
            acc += Wm[i] * sigmas[i, j]
        x[j] = acc
    for a in range(n):
        for b in range(a, n):
            acc = 0.0
            for i in range(rows):
                acc += Wc[i] * (sigmas[i, a] - x[a]) * (sigmas[i, b] - x[b])
            P[a, b] = acc + noise[a, b]
            P[b, a] = acc + noise[b, a]


@njit(cache=True)
def ukf_predict(x: Array, P: Array, u: float, Q: Array, Wm: Array, Wc: Array, kappa: float,
                coefficients: Array, dt: float, substeps: int, sigmas_f: Array, rows: Array,
                U: Array, work: Array) -> int:
    """The UKF's predict, in place: sigma points of (x, P) through f[] (4.100), the
    unscented transform with ``Q``, and the prior's sigma points into ``sigmas_f``.

    f[] is :func:`hydro_plant.model.rig_step` on all 2n+1 points at once (RK4,
    ``substeps`` per ``dt`` [s], the spool command ``u`` [V] held, the supply at the
    coefficients' supply pressure). Returns 0, or :data:`CHOLESKY_FAILED_BEFORE` /
    :data:`CHOLESKY_FAILED_AFTER` as filterpy's ``predict`` would raise there.
    """
    n = x.shape[0]
    c = unpack_coefficients(coefficients)
    if not _julier_points(x, P, kappa, sigmas_f):
        return CHOLESKY_FAILED_BEFORE
    for i in range(rows.shape[0]):
        for j in range(n):
            rows[i, j] = sigmas_f[i, j]
        rows[i, 4] = c.supply_pressure
        for j in range(5, N_STATES):
            rows[i, j] = 0.0
    U[0] = u
    # Julier's points with kappa = 0 give the centre point weight 0 in the mean and the
    # covariance (4.95): f[] of it adds exact zeros to both sums, and the prior's sigma
    # points replace it below, so it is not propagated (1/(2n+1) of the work)
    first = 1 if Wm[0] == 0.0 and Wc[0] == 0.0 else 0
    rig_step(rows[first:], U, c, dt, substeps, work)
    for i in range(first, rows.shape[0]):
        for j in range(n):
            sigmas_f[i, j] = rows[i, j]
    mean_covariance(sigmas_f, Wm, Wc, Q, x, P)
    if not _julier_points(x, P, kappa, sigmas_f):
        return CHOLESKY_FAILED_AFTER
    return 0


@njit(cache=True)
def ukf_update(x: Array, P: Array, z: Array, R: Array, measured: NDArray[np.int64],
               Wm: Array, Wc: Array, sigmas_f: Array, y_out: Array, S_out: Array) -> int:
    """The UKF's update (4.103)-(4.109) with the finite channels of ``z``, in place.

    h[] picks the states ``measured`` of each sigma point (``sigmas_f``, the prior's);
    filterpy's ``update``::

        z_p, S = UT(h(sigmas), R),  P_xz = sum_i Wc_i (s_i - x)(h_i - z_p)^T,
        K = P_xz S^-1,  x = x + K (z - z_p),  P = P - K (S K^T)

    Returns the number of channels used (0: nothing done); the innovation and its
    covariance go to ``y_out[:m]``, ``S_out[:m, :m]`` as in :func:`kf_step`.
    """
    idx = _finite_channels(z)
    m = idx.shape[0]
    if m == 0:
        return 0
    N, n = sigmas_f.shape
    sigmas_h = np.empty((N, m))
    Rs = np.empty((m, m))
    for a in range(m):
        for i in range(N):
            sigmas_h[i, a] = sigmas_f[i, measured[idx[a]]]
        for b in range(m):
            Rs[a, b] = R[idx[a], idx[b]]
    zp = np.empty(m)
    S = np.empty((m, m))
    mean_covariance(sigmas_h, Wm, Wc, Rs, zp, S)
    SI = _inverse_or_nan(S)
    # P_xz = sum_i Wc_i (s_i - x)(h_i - z_p)^T (4.106)
    Pxz = np.zeros((n, m))
    for i in range(N):
        for a in range(n):
            dx = Wc[i] * (sigmas_f[i, a] - x[a])
            for b in range(m):
                Pxz[a, b] += dx * (sigmas_h[i, b] - zp[b])
    K = _mm(Pxz, SI)
    y = np.empty(m)
    for a in range(m):
        y[a] = z[idx[a]] - zp[a]
    y_out[:m] = y
    S_out[:m, :m] = S
    x[:] = x + _mv(K, y)
    P[:, :] = P - _mm(K, _mm(S, K.T))
    return m


@njit(cache=True)
def ukf_step(x: Array, P: Array, u: float, z: Array, Q: Array, R: Array,
             measured: NDArray[np.int64], Wm: Array, Wc: Array, kappa: float,
             coefficients: Array, dt: float, substeps: int, sigmas_f: Array, rows: Array,
             U: Array, work: Array, y_out: Array, S_out: Array) -> tuple[int, bool]:
    """One sample of the UKF: :func:`ukf_predict` then :func:`ukf_update`.

    Returns
    -------
    status : int
        Channels used (0 to m), or a negative :func:`ukf_predict` code (no update done).
    finite : bool
        ``P`` is finite afterwards.
    """
    status = ukf_predict(x, P, u, Q, Wm, Wc, kappa, coefficients, dt, substeps, sigmas_f,
                         rows, U, work)
    if status < 0:
        return status, _all_finite(P)
    return (ukf_update(x, P, z, R, measured, Wm, Wc, sigmas_f, y_out, S_out),
            _all_finite(P))


# --------------------------------------------------------------------------- UKF, packed
# numba unboxes every argument of a call (about 0.1 us each): :func:`ukf_step` takes 19.
# :func:`ukf_sample` takes 10 — the per-sample state and the user's tuning (x, P, u, z, Q,
# R, sigmas_f) and the measured states apart, the fixed inputs in one array
# (:func:`pack_ukf_constants`) and the scratch space in another (:func:`ukf_scratch`) — and
# slices them into ukf_step's.
def pack_ukf_constants(kappa: float, dt: float, substeps: int, Wm: Array, Wc: Array,
                       coefficients: Array) -> Array:
    """``[kappa, dt, substeps, Wm (N), Wc (N), coefficients]``, the fixed inputs of
    :func:`ukf_sample`."""
    return np.concatenate([[float(kappa), float(dt), float(substeps)], Wm, Wc, coefficients])


def ukf_scratch(sigma_points: int, m: int = 3) -> tuple[Array, Array, Array]:
    """Scratch space of :func:`ukf_sample` for ``sigma_points`` points and ``m`` channels:
    the flat array, and views of its innovation ``y`` (m,) and covariance ``S`` (m, m)
    (written by each update, as :func:`kf_step` writes its ``y_out``, ``S_out``)."""
    rows = sigma_points * N_STATES
    scratch = np.zeros(m + m * m + 2 + 6 * rows)
    return scratch, scratch[:m], scratch[m:m + m * m].reshape(m, m)


@njit(cache=True)
def ukf_sample(x: Array, P: Array, u: float, z: Array, Q: Array, R: Array,
               measured: NDArray[np.int64], constants: Array, sigmas_f: Array,
               scratch: Array) -> tuple[int, bool]:
    """:func:`ukf_step` with its fixed inputs in ``constants`` (:func:`pack_ukf_constants`)
    and its work arrays in ``scratch`` (:func:`ukf_scratch`); the same result."""
    N = sigmas_f.shape[0]
    m = z.shape[0]
    kappa, dt, substeps = constants[0], constants[1], int(constants[2])
    Wm, Wc, coefficients = constants[3:3 + N], constants[3 + N:3 + 2 * N], constants[3 + 2 * N:]
    y_out = scratch[:m]
    S_out = scratch[m:m + m * m].reshape((m, m))
    o = m + m * m
    U = scratch[o:o + 2]
    o += 2
    rows = scratch[o:o + N * N_STATES].reshape((N, N_STATES))
    o += N * N_STATES
    work = scratch[o:o + 5 * N * N_STATES].reshape((5, N, N_STATES))
    return ukf_step(x, P, u, z, Q, R, measured, Wm, Wc, kappa, coefficients, dt, substeps,
                    sigmas_f, rows, U, work, y_out, S_out)


# --------------------------------------------------------------------------- identification
@njit(cache=True)
def propagate_with_parameters(sigmas: Array, U: Array, coefficients: Array, initial: Array,
                              slots: NDArray[np.int64], dim_state: int, dt: float,
                              substeps: int, row: Array, work: Array, out: Array) -> None:
    """f[] of the augmented UKF (:mod:`hydro_estimator.identify`): each sigma point
    ``[x, x_dot, p_A, p_B, theta_1..theta_m]`` through the model with its own parameters.

    Parameter j is ``initial[j] exp(theta_j)``, written into the packed coefficients
    (:func:`pack_coefficients`) at the slots ``slots[j, :]`` (-1: unused); the state rows
    advance by RK4 (:func:`hydro_plant.model.rig_step`, ``row`` (1, N_STATES) holding the
    supply pressure and actuator columns as the caller set them), the parameters stay
    (random walk, theta_{k+1} = theta_k). Results into ``out`` (same shape as ``sigmas``).
    """
    coef = coefficients.copy()
    actuators = row[0, dim_state:].copy()
    for i in range(sigmas.shape[0]):
        for j in range(initial.shape[0]):
            value = initial[j] * math.exp(sigmas[i, dim_state + j])
            for k in range(slots.shape[1]):
                if slots[j, k] >= 0:
                    coef[slots[j, k]] = value
        for k in range(dim_state):
            row[0, k] = sigmas[i, k]
        row[0, dim_state:] = actuators
        rig_step(row, U, unpack_coefficients(coef), dt, substeps, work)
        for k in range(dim_state):
            out[i, k] = row[0, k]
        for k in range(dim_state, sigmas.shape[1]):
            out[i, k] = sigmas[i, k]
