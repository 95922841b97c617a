"""Compiled filter steps: the same estimates as filterpy's KalmanFilter and UKF.

The inputs are those of a closed loop: the measurements and commands of a short
simulated chirp (:func:`hydro_experiments.simulate.simulate`, run with the ``filterpy``
backend), with some channels dropped (NaN) to exercise partial and predict-only
samples. Agreement is measured entry by entry against the filter's own scale: a state
``x_i`` against ``max(|x_i|, sqrt(P_ii))`` (the velocity crosses zero), a covariance entry
``P_ij`` against ``sqrt(P_ii P_jj)`` (its largest possible size; on the diagonal this is
the plain relative error).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from hydro_analysis.runconfig import run_config
from hydro_estimator import EstimatorConfig, PerSigmaPointUKF, make_estimator
from hydro_estimator.compiled import (
    kf_step,
    pack_coefficients,
    ukf_sample,
    unpack_coefficients,
    upper_cholesky,
)
from hydro_experiments.simulate import simulate
from hydro_msgs_py.units import M_PER_MM, PA_PER_MPA, RAD_S_PER_REV_S
from hydro_plant.errors import ParameterError
from hydro_plant.model import model_coefficients
from hydro_plant.params import RigParams

STEPS = 400
FILTERPY = EstimatorConfig(filter_backend="filterpy")


def _relative_error(x, P, x_ref, P_ref) -> tuple[float, float]:
    """Largest error of the state and of the covariance, relative to the reference's
    scale (module docstring)."""
    sd = np.sqrt(np.diag(P_ref))
    ex = np.max(np.abs(x - x_ref) / np.maximum(np.abs(x_ref), sd))
    eP = np.max(np.abs(P - P_ref) / np.outer(sd, sd))
    return float(ex), float(eP)


@functools.cache
def closed_loop(mode: str) -> tuple[RigParams, np.ndarray, np.ndarray]:
    """Rig parameters, measurements (STEPS, 3) and previous commands of a chirp."""
    config = run_config(mode=mode, reference="chirp", duration=STEPS * 1e-3)
    out = simulate(dataclasses.replace(config, estimator=FILTERPY), progress=False)
    Z = np.column_stack([out["x_meas"] / M_PER_MM, out["p_a_meas"] / PA_PER_MPA,
                         out["p_b_meas"] / PA_PER_MPA])
    Z[100:103, 1] = np.nan  # partial updates
    Z[200, 0] = Z[200, 2] = np.nan
    Z[150] = np.nan  # a predict-only sample
    if mode == "pump":
        commands = np.column_stack([out["n1_cmd"], out["n2_cmd"]]) / RAD_S_PER_REV_S
        u_prev = np.vstack([np.zeros((1, 2)), commands[:-1]])
    else:
        u_prev = np.concatenate([[0.0], out["u"][:-1]])
    assert np.ptp(out["x"]) > 1e-4  # the rod moves [m]
    return config.params, Z, u_prev


def _state(est):
    return (est.kf.x, est.kf.P) if hasattr(est, "kf") else (est.x, est.P)


def test_compiled_kf_equals_filterpys_kalman_filter() -> None:
    params, Z, u_prev = closed_loop("pump")
    est = make_estimator(params, "pump")
    assert est.compiled
    ref = KalmanFilter(dim_x=4, dim_z=3, dim_u=3)  # stock filterpy, driven by hand
    ref.F, ref.B, ref.H, ref.Q, ref.R = est.kf.F, est.kf.B, est.kf.H, est.kf.Q, est.kf.R
    worst = (0.0, 0.0)
    for k in range(STEPS):
        z = Z[k]
        est.step(z.copy(), u_prev[k])
        if k == 0:
            ref.x, ref.P = np.array([z[0], 0.0, z[1], z[2]]), est.P0.copy()
            continue
        ref.predict(u=np.array([u_prev[k, 0], u_prev[k, 1], 1.0]))
        valid = np.isfinite(z)
        if valid.any():
            ref.update(z[valid], R=ref.R[np.ix_(valid, valid)], H=ref.H[valid])
        worst = np.maximum(worst, _relative_error(*_state(est), ref.x, ref.P))
    assert worst[0] <= 1e-12 and worst[1] <= 1e-12, worst
    assert est.health.partial_updates == 4 and est.health.skipped_updates == 1


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_compiled_step_equals_the_filterpy_backend(mode: str) -> None:
    """Through the estimator's public step API: estimates, state, covariance and health
    counters."""
    params, Z, u_prev = closed_loop(mode)
    compiled, reference = make_estimator(params, mode), make_estimator(params, mode, FILTERPY)
    assert compiled.compiled and not reference.compiled
    worst = np.zeros(3)
    for k in range(STEPS):
        a, b = compiled.step(Z[k].copy(), u_prev[k]), reference.step(Z[k].copy(), u_prev[k])
        ea = np.array(tuple(a))
        eb = np.array(tuple(b))
        x_ref, P_ref = _state(reference)
        scale = np.sqrt(np.diag(P_ref))
        estimate_error = np.max(np.abs(ea - eb)[:4] / np.maximum(np.abs(eb[:4]), scale))
        worst = np.maximum(worst, [estimate_error, *_relative_error(*_state(compiled), x_ref,
                                                                    P_ref)])
    assert np.all(worst <= 1e-12), worst
    assert compiled.health == reference.health
    assert compiled.health.partial_updates == 4 and compiled.health.skipped_updates == 1


def test_compiled_ukf_equals_stock_filterpy() -> None:
    """Against stock filterpy (one model call per sigma point, SciPy's Cholesky, NumPy's
    products): the state to 1e-12; the covariance to 1e-9, the size of the difference
    between stock filterpy and the ``filterpy`` backend themselves (a sigma point
    ``x + U_k`` with ``|U_k|`` 1e-5 of ``|x|`` rounds to an ulp of ``x``, 1e-11 of its
    spread, and that adds up over the samples)."""
    params, Z, u_prev = closed_loop("valve")
    compiled, stock = make_estimator(params, "valve"), PerSigmaPointUKF(params)
    worst = np.zeros(2)
    for k in range(STEPS):
        compiled.step(Z[k].copy(), u_prev[k])
        stock.step(Z[k].copy(), u_prev[k])
        worst = np.maximum(worst, _relative_error(compiled.x, compiled.P, stock.x, stock.P))
    assert worst[0] <= 1e-12 and worst[1] <= 1e-9, worst


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_broken_covariance_is_repaired_as_by_the_filterpy_backend(mode: str) -> None:
    params = RigParams()
    z = np.array([50.0, 4.0, 7.9]) if mode == "pump" else np.array([50.0, 1.0, 1.9])
    u = np.array([0.4, -0.33]) if mode == "pump" else 0.05
    filters = make_estimator(params, mode), make_estimator(params, mode, FILTERPY)
    for est in filters:
        est.step(z, u)
        holder = est.kf if mode == "pump" else est
        holder.P = np.diag([1e-3, -5.0, 1e-3, 1e-3])  # not positive definite
        for _ in range(3):
            est.step(z, u)
    (xa, Pa), (xb, Pb) = _state(filters[0]), _state(filters[1])
    assert filters[0].health == filters[1].health
    assert filters[0].health.covariance_repairs + filters[0].health.covariance_resets >= 1
    assert max(_relative_error(xa, Pa, xb, Pb)) <= 1e-12


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_the_first_sample_compiles_nothing(mode: str) -> None:
    """The kernels are compiled (or loaded from numba's cache) when the filter is built,
    for the argument types the steps use."""
    est = make_estimator(RigParams(), mode)
    kernel = kf_step if mode == "pump" else ukf_sample
    before = list(kernel.signatures)
    assert before  # compiled by the constructor
    u = np.array([0.4, -0.33]) if mode == "pump" else 0.05
    est.step(np.array([50.0, 4.0, 7.9]), u)
    est.step(np.array([50.1, np.nan, 7.9]), u)
    assert list(kernel.signatures) == before


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_packed_coefficients_rebuild_the_model(mode: str) -> None:
    c = model_coefficients(RigParams(), mode)
    rebuilt = unpack_coefficients(pack_coefficients(c))
    assert tuple(rebuilt) == tuple(c)
    for name in ("circuit", "friction", "supply_dynamic"):  # switches stay integers
        assert isinstance(getattr(rebuilt, name), int)


def test_unknown_backend_is_refused() -> None:
    with pytest.raises(ParameterError, match=r"filter_backend = 'numba' is not allowed "
                                             r"\(allowed: compiled, filterpy\)"):
        EstimatorConfig(filter_backend="numba")


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_the_model_coefficients_survive_the_packing_into_the_kernel(mode: str) -> None:
    from hydro_plant.model import model_coefficients
    from hydro_plant.params import RigParams

    c = model_coefficients(RigParams(), mode)
    back = unpack_coefficients(pack_coefficients(c))
    assert tuple(back) == tuple(c)
    assert [type(v) for v in back] == [type(v) for v in c]


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_the_compiled_update_keeps_filterpys_innovation_and_its_covariance(mode: str) -> None:
    """What the NIS consistency test reads (hydro_estimator.consistency.innovation_of)."""
    from hydro_estimator.consistency import innovation_of

    params, Z, u_prev = closed_loop(mode)
    fast, ref = make_estimator(params, mode), make_estimator(params, mode, FILTERPY)
    checked = 0
    for k in range(STEPS):
        fast.step(Z[k].copy(), u_prev[k])
        ref.step(Z[k].copy(), u_prev[k])
        if k == 0 or not np.any(np.isfinite(Z[k])):
            continue
        (y, S), (y_ref, S_ref) = innovation_of(fast), innovation_of(ref)
        assert y.shape == y_ref.shape == (int(np.isfinite(Z[k]).sum()),)
        sd = np.sqrt(np.diag(S_ref))
        assert np.max(np.abs(y - y_ref) / sd) < 1e-9
        assert np.max(np.abs(S - S_ref) / np.outer(sd, sd)) < 1e-9
        checked += 1
    assert checked > STEPS - 5


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_cholesky_factor_is_lapacks(seed: int) -> None:
    """The UKF's sigma-point factor (a loop, not LAPACK): U upper triangular with
    U^T U = P, equal to NumPy's factor to rounding on covariances of the filter's
    scales (entries to 1e-13 of their column's scale); a matrix that is not positive
    definite is refused as by NumPy, one with NaN too."""
    rng = np.random.default_rng(seed)
    scale = np.array([1e-2, 1.0, 1e-3, 1e-3])  # mm, mm/s, MPa, MPa: P's spread of scales
    Q, _ = np.linalg.qr(rng.normal(size=(4, 4)))  # correlations with eigenvalues 0.2-1
    P = scale[:, None] * (Q @ np.diag(rng.uniform(0.2, 1.0, 4)) @ Q.T) * scale[None, :]
    P = (P + P.T) / 2
    U = upper_cholesky(P)
    np.testing.assert_array_equal(np.tril(U, -1), 0.0)
    # column j of U is bounded by sqrt(P_jj): the scale of its rounding
    column_scale = np.sqrt(np.diag(P))[None, :]
    assert np.all(np.abs(U - np.linalg.cholesky(P).T) <= 1e-13 * column_scale)
    np.testing.assert_allclose(U.T @ U, P, rtol=1e-12, atol=1e-15 * np.abs(P).max())
    indefinite = P - 2 * np.abs(P).max() * np.eye(4)
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.cholesky(indefinite)
    # NaN: refused as numba's LAPACK wrapper refused it (NumPy returns NaN instead)
    for broken in (indefinite, np.where(np.eye(4) > 0, np.nan, P)):
        with pytest.raises(np.linalg.LinAlgError):
            upper_cholesky(broken)
