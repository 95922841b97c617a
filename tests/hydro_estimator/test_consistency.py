"""The NIS test of filter consistency: no false alarm on a consistent run, a wrong
transducer or model flagged within 200 ms (of sample time)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import stats
from support.openloop import sine_run

from hydro_estimator import make_estimator
from hydro_estimator.consistency import (
    NisConfig,
    NisMonitor,
    checked_step,
    resolution_covariance,
)
from hydro_estimator.kf import discrete_pump_model
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

P = RigParams()
MS = 1_000_000  # [ns]
FAULT_K = 1500  # the sample the fault starts at (1.5 s: the filter has settled)
DETECT_MS = 200  # the promise: flagged within 200 ms of sample time


def _run(mode: str, steps: int, *, seed: int = 3,
         fault: Callable[[int, np.ndarray, object], np.ndarray] | None = None) -> NisMonitor:
    """Open-loop run (a 1 Hz sine on the drive) of the plant with its filter and a
    monitor; ``fault(k, z, filter)`` may change the measurement or the filter. Stops at
    the first flag."""
    est = make_estimator(P, mode)
    monitor = NisMonitor(extra_covariance=resolution_covariance(P))
    corrupt = None if fault is None else (lambda k, z: fault(k, z, est))
    for k, _plant, z, u_prev in sine_run(P, mode, steps, seed=seed, corrupt=corrupt):
        checked_step(est, monitor, k * MS, z, u_prev)
        if monitor.diverged:
            break
    return monitor


@pytest.mark.parametrize(("mode", "steps"), [("pump", 20_000), ("valve", 6_000)])
def test_a_consistent_filter_is_never_flagged(mode: str, steps: int) -> None:
    monitor = _run(mode, steps)
    assert not monitor.diverged, monitor.message
    assert monitor.tests == steps - 1 - monitor.config.window + 1  # every update tested
    assert 0.5 < monitor.peak_mean < monitor.bound(3 * monitor.config.window) / (
        3 * monitor.config.window)


def _offset(k: int, z: np.ndarray, _est: object) -> np.ndarray:
    if k >= FAULT_K:
        z[1] += 2.0  # chamber A's transducer reads 2 MPa high
    return z


def _wrong_displacement(k: int, z: np.ndarray, est: object) -> np.ndarray:
    if k == FAULT_K:  # from now on the KF's model has a pump displacement 30 % too large
        wrong = P.with_values({"pump_circuit": {
            "displacement_mm3_per_rev": 1.3 * P.pump_circuit.displacement_mm3_per_rev}})
        est.kf.F, est.kf.B = discrete_pump_model(wrong, 1e-3)  # type: ignore[attr-defined]
    return z


@pytest.mark.parametrize(("mode", "fault"), [("pump", _offset), ("valve", _offset),
                                             ("pump", _wrong_displacement)],
                         ids=["pump-offset-2MPa", "valve-offset-2MPa", "pump-gain-30pct"])
def test_a_wrong_transducer_or_model_is_flagged_within_200_ms(mode: str, fault) -> None:
    monitor = _run(mode, FAULT_K + 1000, fault=fault)
    assert monitor.diverged and monitor.flagged_at is not None
    delay_ms = (monitor.flagged_at - FAULT_K * MS) / MS
    assert 0 <= delay_ms <= DETECT_MS, monitor.message
    assert "above the chi-square bound" in monitor.message


def test_the_bound_is_the_chi_square_quantile_of_the_window() -> None:
    monitor = NisMonitor(NisConfig(window=10, false_alarm=1e-3))
    assert_allclose(monitor.bound(30), stats.chi2.ppf(1 - 1e-3, 30), rtol=1e-9)


def test_the_flag_latches_and_reset_clears_it() -> None:
    monitor = NisMonitor(NisConfig(window=2, false_alarm=1e-3))
    S = np.eye(3)
    monitor.update(0, np.full(3, 10.0), S)
    assert monitor.update(1, np.zeros(3), S)  # 300 > chi2(6) quantile: flagged at 1
    assert monitor.update(2, np.zeros(3), S) and monitor.flagged_at == 1  # latched
    monitor.reset()
    assert not monitor.diverged and monitor.tests == 0


def test_a_partial_update_counts_its_channels_and_their_extra_covariance() -> None:
    extra = np.diag([1.0, 2.0, 3.0])
    monitor = NisMonitor(NisConfig(window=1, false_alarm=0.01), extra_covariance=extra)
    # p_B only: nu^2 / (S + 3) = 16 / 4 = 4 < chi2(1) quantile 6.63
    assert not monitor.update(0, np.array([4.0]), np.eye(1), np.array([False, False, True]))
    assert_allclose(monitor.last_mean, 4.0, rtol=1e-12)
    assert monitor.update(1, np.array([6.0]), np.eye(1), np.array([False, False, True]))


@pytest.mark.parametrize(("kwargs", "match"), [({"window": 0}, "window = 0"),
                                               ({"window": 2.5}, "window = 2.5"),
                                               ({"false_alarm": 0.0}, "false_alarm = 0.0"),
                                               ({"false_alarm": 0.7}, "false_alarm = 0.7")])
def test_invalid_test_parameters_are_refused(kwargs, match) -> None:
    with pytest.raises(ParameterError, match=match):
        NisConfig(**kwargs)


def test_only_updates_are_tested() -> None:
    est = make_estimator(P, "pump")
    monitor = NisMonitor(NisConfig(window=1))
    z = np.array([50.0, 6.0, 5.0])
    checked_step(est, monitor, 0, z, np.zeros(2))  # initialises: no update
    checked_step(est, monitor, MS, np.full(3, np.nan), np.zeros(2))  # predict only
    assert monitor.tests == 0
    checked_step(est, monitor, 2 * MS, np.array([50.0, np.nan, 5.0]), np.zeros(2))
    assert monitor.tests == 1 and monitor.last_mean > 0  # a partial update: 2 channels
