"""Filter performance statistics (4.5.5.1) and errors against a known truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from hydro_analysis.filtering import (
    error_statistics,
    errors_against_truth,
    filter_error,
)
from hydro_plant.errors import HydroError

FS = 1000.0
N = 20_000
T = np.arange(N) / FS
SIGMA_X = math.sqrt(2.3635e-2) * 1e-3  # position noise of (4.114) [m]


def _truth() -> np.ndarray:
    """A 1 Hz, 5 mm sine around 50 mm [m], the test of 4.5.5.1."""
    return 0.05 + 0.005 * np.sin(2 * math.pi * 1.0 * T)


def test_measured_minus_filtered_gives_the_noise_variance_and_std() -> None:
    rng = np.random.default_rng(1)
    x = _truth()
    measured = x + SIGMA_X * rng.standard_normal(N)
    stats = filter_error(measured, x)  # a perfect filter: the error is the noise
    assert stats.variance == pytest.approx(SIGMA_X ** 2, rel=0.03)  # 2.3 % = 3 sigma at N
    assert stats.std == pytest.approx(SIGMA_X, rel=0.015)
    assert abs(stats.mean) < 3 * SIGMA_X / math.sqrt(N)


def test_variance_is_matlab_cov_normalised_by_n_minus_1() -> None:
    e = np.random.default_rng(2).standard_normal(50)
    stats = error_statistics(e)
    assert stats.variance == pytest.approx(float(np.cov(e)), rel=1e-12)
    assert stats.std == pytest.approx(math.sqrt(float(np.cov(e))), rel=1e-12)
    assert stats.count == 50


def test_rms_contains_bias_and_spread() -> None:
    e = 0.3 + np.random.default_rng(3).standard_normal(1000)
    stats = error_statistics(e)
    n = e.size
    assert stats.rms ** 2 == pytest.approx(stats.mean ** 2 + stats.variance * (n - 1) / n,
                                           rel=1e-12)
    assert stats.max_abs == pytest.approx(np.max(np.abs(e)))


def test_a_smoothing_filter_is_closer_to_the_truth_than_the_measurement() -> None:
    rng = np.random.default_rng(4)
    x = _truth()
    measured = x + SIGMA_X * rng.standard_normal(N)
    b, a = signal.butter(2, 10.0, fs=FS)  # 10 Hz zero-phase low-pass of a 1 Hz signal
    filtered = signal.filtfilt(b, a, measured)
    result = errors_against_truth(x, filtered, measured=measured)
    assert result.measurement is not None and result.rms_ratio is not None
    assert result.measurement.rms == pytest.approx(SIGMA_X, rel=0.02)
    # white noise through a 10 Hz band of 500: about sqrt(500/10 / 1.1) less
    assert result.rms_ratio > 4.0
    assert result.estimate.rms < result.measurement.rms


def test_an_unmeasured_state_has_no_measurement_statistics() -> None:
    v_true = 2 * math.pi * 0.005 * np.cos(2 * math.pi * T)  # [m/s]
    v_hat = v_true + 1e-4
    result = errors_against_truth(v_true, v_hat)
    assert result.measurement is None and result.rms_ratio is None
    assert_allclose([result.estimate.mean, result.estimate.rms], [1e-4, 1e-4], rtol=1e-9)


def test_records_of_different_lengths_are_refused() -> None:
    with pytest.raises(HydroError, match="same length"):
        filter_error(np.zeros(10), np.zeros(11))


def test_a_measurement_of_another_length_is_refused() -> None:
    with pytest.raises(HydroError, match="measured has 5 samples"):
        errors_against_truth(np.zeros(10), np.zeros(10), measured=np.zeros(5))


def test_non_finite_samples_are_refused() -> None:
    e = np.zeros(10)
    e[3] = np.nan
    with pytest.raises(HydroError, match="non-finite value at index 3"):
        error_statistics(e)
