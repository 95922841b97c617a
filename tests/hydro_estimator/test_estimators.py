"""Kalman filters: filtering on simulated data, bad measurements, covariance health."""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import JulierSigmaPoints
from numpy.testing import assert_allclose
from support.openloop import sine_run

from hydro_estimator import EstimatorConfig, PerSigmaPointUKF, make_estimator
from hydro_estimator.kf import discrete_pump_model
from hydro_estimator.ukf import BatchJulierSigmaPoints
from hydro_plant.errors import ParameterError
from hydro_plant.linear import pump_offset_speeds
from hydro_plant.params import RigParams

P = RigParams()


def _run(mode: str, steps: int, *, seed: int = 3, corrupt=None):
    """Open-loop run with a sine on the drive; returns truth, measurements, estimates."""
    est = make_estimator(P, mode)
    rows = []
    for _k, plant, z, u_prev in sine_run(P, mode, steps, seed=seed, corrupt=corrupt):
        e = est.step(z, u_prev)
        rows.append([plant.state[0], plant.state[1], z[0], e.x, e.v, plant.state[2], e.p_a])
    return np.array(rows), est


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_filtered_position_is_closer_to_the_truth_than_the_measurement(mode: str) -> None:
    r, _ = _run(mode, 3000)
    r = r[500:]
    raw = np.sqrt(np.mean((r[:, 2] - r[:, 0]) ** 2))
    filtered = np.sqrt(np.mean((r[:, 3] - r[:, 0]) ** 2))
    assert filtered < 0.3 * raw  # raw is the sensor noise, about 0.154 mm


@pytest.mark.parametrize("mode, bound", [("pump", 1.0), ("valve", 1.0)])
def test_velocity_is_estimated(mode: str, bound: float) -> None:
    r, _ = _run(mode, 3000)
    r = r[500:]
    err = np.sqrt(np.mean((r[:, 4] - r[:, 1]) ** 2))  # [mm/s]
    assert err < bound
    assert np.std(r[:, 1]) > 5.0  # the truth moves: the estimate is not trivially right


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_nan_measurement_is_predict_only_and_counted(mode: str) -> None:
    def corrupt(k, z):
        if 1000 <= k < 1010:
            return np.full(3, np.nan)
        if 1500 <= k < 1505:
            z = z.copy()
            z[1] = np.inf
        return z

    r, est = _run(mode, 2000, corrupt=corrupt)
    assert est.health.skipped_updates == 10
    assert est.health.partial_updates == 5
    assert np.all(np.isfinite(r[:, 3:5]))
    assert np.max(np.abs(r[1000:1010, 3] - r[1000:1010, 0])) < 0.2  # prediction keeps track


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_broken_covariance_is_repaired_and_flagged(mode: str) -> None:
    est = make_estimator(P, mode)
    z = np.array([50.0, 4.0, 7.9])
    u = np.array([0.4, -0.33]) if mode == "pump" else 0.0
    est.step(z, u)
    bad = np.diag([1e-3, -5.0, 1e-3, 1e-3])  # not positive definite
    if mode == "pump":
        est.kf.P = bad
    else:
        est.P = bad
    est.step(z, u)
    est.step(z, u)
    assert est.health.covariance_repairs + est.health.covariance_resets >= 1
    P_now = est.kf.P if mode == "pump" else est.P
    np.linalg.cholesky(P_now)  # positive definite again
    assert "covariance" in est.health.last_event


def test_non_finite_covariance_is_reset() -> None:
    est = make_estimator(P, "pump")
    z = np.array([50.0, 4.0, 7.9])
    est.step(z, np.zeros(2))
    est.kf.P = np.full((4, 4), np.nan)
    est.step(z, np.zeros(2))
    assert est.health.covariance_resets == 1
    assert_allclose(est.kf.P, est.kf.P, equal_nan=False)


def test_batched_ukf_equals_the_per_sigma_point_ukf() -> None:
    a, b = make_estimator(P, "valve"), PerSigmaPointUKF(P)
    rng = np.random.default_rng(1)
    for k in range(300):
        z = np.array([50 + 0.1 * rng.standard_normal(), 1.0 + 0.07 * rng.standard_normal(),
                      1.9 + 0.08 * rng.standard_normal()])
        u = 0.2 * math.sin(k / 50)
        ea, eb = a.step(z, u), b.step(z, u)
        assert_allclose([ea.x, ea.v, ea.p_a, ea.p_b], [eb.x, eb.v, eb.p_a, eb.p_b], rtol=1e-9,
                        atol=1e-9)


def test_batch_sigma_points_are_filterpys() -> None:
    rng = np.random.default_rng(0)
    M = rng.standard_normal((4, 4))
    Pm = M @ M.T + np.eye(4)
    x = rng.standard_normal(4)
    assert_allclose(BatchJulierSigmaPoints(4).sigma_points(x, Pm),
                    JulierSigmaPoints(4, kappa=0.0).sigma_points(x, Pm), rtol=1e-12)


def test_kf_model_holds_the_loaded_steady_state() -> None:
    # At the steady pressures of (3.27)-(3.28) with the static load and the offset speeds
    # of (3.32)/(3.36), the discretised model (with its gravity input) stays put.
    from hydro_plant.linear import pump_steady_pressures

    F, G = discrete_pump_model(P, 1e-3)
    pls = P.static_load_pressure_MPa
    pa, pb = pump_steady_pressures(12.0, P.cylinder.gamma, pls)
    n1o, n2o = pump_offset_speeds(P, 12.0, p_static=pls)
    x = np.array([50.0, 0.0, pa, pb])
    assert_allclose(F @ x + G @ [n1o, n2o, 1.0], x, atol=1e-9)
    no_gravity = P.with_values({"load": {"gravity_m_per_s2": 0.0}})
    F0, G0 = discrete_pump_model(no_gravity, 1e-3)
    assert np.max(np.abs(F0 @ x + G0 @ [n1o, n2o, 1.0] - x)) > 1e-4  # gravity matters


@pytest.mark.parametrize("kwargs, match", [
    (dict(q_diagonal=(1, 1, 1)), "q_diagonal"),
    (dict(r_diagonal=(1, -1, 1)), "r_diagonal"),
    (dict(substeps=0), "substeps"),
    (dict(supply_pressure=0.0), "supply_pressure"),
])
def test_invalid_tuning_is_refused(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        EstimatorConfig(**kwargs)


def test_compiled_unscented_transform_equals_filterpys() -> None:
    from filterpy.kalman import unscented_transform as filterpy_ut

    from hydro_estimator.ukf import inverse, unscented_transform

    rng = np.random.default_rng(5)
    pts = JulierSigmaPoints(4, kappa=0.0)
    sigmas = rng.standard_normal((9, 4)) * [1.0, 10.0, 0.1, 0.1]
    noise = np.diag([1e-3, 1e-2, 1e-6, 1e-6])
    x1, P1 = unscented_transform(sigmas, pts.Wm, pts.Wc, noise)
    x2, P2 = filterpy_ut(sigmas, pts.Wm, pts.Wc, noise)
    assert_allclose(x1, x2, rtol=1e-12)
    assert_allclose(P1, P2, rtol=1e-10, atol=1e-15)
    S = P1[:3, :3]
    assert_allclose(inverse(S), np.linalg.inv(S), rtol=1e-9)
