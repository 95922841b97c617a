"""Frequency response estimates against known LTI systems, bandwidth and model curves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from hydro_analysis.frequency import (
    FrequencyResponse,
    bandwidth_hz,
    fft_response,
    h1_response,
    magnitude_at,
    model_response,
    phase_at,
)
from hydro_controller.design import design_pump
from hydro_plant.errors import HydroError
from hydro_plant.linear import pump_offset_speeds
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

FS = 1000.0
POLE_HZ = 5.0
LAG = signal.TransferFunction([2 * math.pi * POLE_HZ], [1.0, 2 * math.pi * POLE_HZ])


def _chirp_through_lag(duration: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """A 0.1 -> 10 Hz sine sweep (in m, around 50 mm) and the 5 Hz lag's response."""
    t = np.arange(int(duration * FS)) / FS
    u = 0.004 * signal.chirp(t, 0.1, duration, 10.0, phi=-90)
    _, y, _ = signal.lsim(LAG, u, t)
    return 0.05 + u, 0.05 + y


@pytest.fixture(scope="module")
def lag_records() -> tuple[np.ndarray, np.ndarray]:
    return _chirp_through_lag()


def test_fft_ratio_matches_the_analytic_response(lag_records) -> None:
    u, y = lag_records
    est = fft_response(u, y, f_start=0.1, f_stop=10.0)
    model = model_response(LAG, est.frequency_hz)
    # The chirp's finite record ripples the ratio (end effects): 0.25 dB, 1.5 deg.
    assert_allclose(est.magnitude_db, model.magnitude_db, atol=0.25)
    assert_allclose(est.phase_deg, model.phase_deg, atol=1.5)


def test_appendix_c_detrending_of_the_output_alone_biases_the_lowest_bins(lag_records) -> None:
    u, y = lag_records
    both = fft_response(u, y, f_start=0.1, f_stop=10.0)
    output_only = fft_response(u, y, f_start=0.1, f_stop=10.0, detrend_input=False)
    exact = phase_at(model_response(LAG, both.frequency_hz), 0.1)
    assert abs(phase_at(both, 0.1) - exact) < 1.5
    assert abs(phase_at(output_only, 0.1) - exact) > 10.0


@pytest.mark.parametrize("f_step, spacing", [(0.01, 0.05), (0.5, 0.5)])
def test_fft_ratio_is_thinned_to_the_frequency_increment(lag_records, f_step, spacing) -> None:
    u, y = lag_records  # 20 s: FFT bins every 0.05 Hz; a finer step keeps every bin
    est = fft_response(u, y, f_start=0.1, f_stop=10.0, f_step=f_step)
    assert_allclose(np.diff(est.frequency_hz), spacing, rtol=1e-9)
    assert est.frequency_hz[0] == pytest.approx(0.1)
    assert est.frequency_hz[-1] <= 10.0 + 1e-9


def test_h1_estimate_matches_the_analytic_response_with_full_coherence(lag_records) -> None:
    u, y = lag_records
    # inside the sweep: its first and last bins get little energy (0.1 -> 10 Hz)
    est = h1_response(u, y, nperseg=2048, f_start=0.5, f_stop=9.0)
    model = model_response(LAG, est.frequency_hz)
    assert_allclose(est.magnitude_db, model.magnitude_db, atol=0.05)
    assert_allclose(est.phase_deg, model.phase_deg, atol=0.3)
    assert est.coherence is not None and est.coherence.min() > 0.99


def test_h1_estimate_is_unbiased_by_output_noise_which_lowers_the_coherence() -> None:
    rng = np.random.default_rng(7)
    n = 120_000
    t = np.arange(n) / FS
    u = rng.standard_normal(n)
    _, y, _ = signal.lsim(LAG, u, t)
    noisy = y + 0.2 * rng.standard_normal(n)  # signal-to-noise falls with the lag's gain
    est = h1_response(u, noisy, nperseg=2048, f_start=0.5, f_stop=10.0)
    model = model_response(LAG, est.frequency_hz)
    error = est.magnitude_db - model.magnitude_db
    assert abs(np.mean(error)) < 0.1  # no bias, only scatter (about 0.3 dB at 10 Hz)
    assert np.max(np.abs(error)) < 1.0
    assert np.max(np.abs(est.phase_deg - model.phase_deg)) < 8.0
    # white input and noise: coherence |H|^2 / (|H|^2 + sigma^2), falling with frequency
    gain2 = 10 ** (model.magnitude_db / 10)
    assert est.coherence is not None
    assert_allclose(est.coherence, gain2 / (gain2 + 0.2 ** 2), atol=0.07)  # ~3.5 sigma


# The -3 dB point of a first-order lag is at sqrt(10^0.3 - 1) = 0.9976 of its pole.
LAG_BANDWIDTH = POLE_HZ * math.sqrt(10 ** 0.3 - 1)


@pytest.mark.parametrize("estimator", ["fft", "h1"])
def test_bandwidth_of_a_5_hz_lag_is_5_hz(lag_records, estimator) -> None:
    u, y = lag_records
    if estimator == "fft":
        est = fft_response(u, y, f_start=0.1, f_stop=10.0)
    else:
        est = h1_response(u, y, nperseg=2048, f_start=0.4, f_stop=10.0)
    # the lag's static gain is 1: the reference is 0 dB (as 5.4.3 reads the closed loop)
    assert bandwidth_hz(est, reference_db=0.0) == pytest.approx(POLE_HZ, rel=0.03)


def test_bandwidth_reference_band_averages_the_low_frequency_magnitude() -> None:
    f = np.array([0.1, 0.2, 0.3, 1.0, 2.0])
    response = FrequencyResponse(frequency_hz=f, magnitude_db=np.array([1.0, -1.0, 0.0, -2.0,
                                                                        -4.0]),
                                 phase_deg=np.zeros(5))
    # reference mean(1, -1, 0) = 0 dB: -3 dB halfway (in dB) between 1 and 2 Hz, log f
    assert bandwidth_hz(response, reference_band_hz=(0.1, 0.3)) == pytest.approx(math.sqrt(2))
    # reference the first point, 1 dB: -2 dB is reached at 1 Hz
    assert bandwidth_hz(response) == pytest.approx(1.0)


def test_bandwidth_and_phase_of_the_model_curve() -> None:
    f = np.logspace(-2, 1.3, 400)
    model = model_response(LAG, f)
    assert bandwidth_hz(model) == pytest.approx(LAG_BANDWIDTH, rel=1e-4)
    assert phase_at(model, POLE_HZ) == pytest.approx(-45.0, abs=0.05)
    assert magnitude_at(model, POLE_HZ) == pytest.approx(-10 * math.log10(2), abs=0.01)


def test_phase_of_the_estimate_at_the_pole_is_minus_45_degrees(lag_records) -> None:
    u, y = lag_records
    assert phase_at(fft_response(u, y, f_start=0.1, f_stop=10.0), POLE_HZ) == pytest.approx(
        -45.0, abs=1.5)


def test_closed_loop_design_of_4_24_has_its_design_bandwidth() -> None:
    design = design_pump(RigParams(), bandwidth_hz=5.0)
    model = model_response(design.feedback.closed_loop_tf(), np.linspace(0.05, 20.0, 2000))
    assert bandwidth_hz(model, reference_db=0.0) == pytest.approx(5.0, rel=0.01)
    # dominant pole -45 deg, plus the lag of the fast poles -600 and -700 rad/s (4.37)
    w = 2 * math.pi * 5.0
    expected = -45.0 - math.degrees(math.atan(w / 600) + math.atan(w / 700))
    assert phase_at(model, 5.0) == pytest.approx(expected, abs=0.1)


def test_fft_and_h1_agree_on_a_simulated_closed_loop_near_the_design() -> None:
    params = RigParams()
    design = design_pump(params, bandwidth_hz=5.0)
    K = design.K[0]
    g = params.cylinder.gamma
    n1o, n2o = pump_offset_speeds(params, 12.0, p_static=params.static_load_pressure_MPa)
    plant = Plant(params, "pump", p_sum=12.0)
    p_l0 = g * plant.state[2] - plant.state[3]
    duration = 20.0
    t = np.arange(int(duration * FS)) / FS
    x_ref = 50.0 + 4.0 * signal.chirp(t, 0.2, duration, 10.0, phi=-90)  # [mm], 5.4.3
    x = np.empty_like(t)
    for k in range(t.size):
        s = plant.state
        u = -(K[0] * (s[0] - x_ref[k]) + K[1] * s[1] + K[2] * (g * s[2] - s[3] - p_l0))
        plant.step([n1o + (g - 1) * u, n2o + u])
        x[k] = plant.state[0]
    fft_bw = bandwidth_hz(fft_response(x_ref * 1e-3, x * 1e-3, f_start=0.2, f_stop=10.0),
                          reference_db=0.0)
    h1_bw = bandwidth_hz(h1_response(x_ref * 1e-3, x * 1e-3, nperseg=4096, f_start=0.2,
                                     f_stop=10.0), reference_db=0.0)
    assert fft_bw == pytest.approx(h1_bw, rel=0.03)
    # the nonlinear plant (moving volumes, gravity) is a little faster than (4.24)
    assert fft_bw == pytest.approx(5.0, rel=0.12)


def test_records_of_different_lengths_are_refused() -> None:
    with pytest.raises(HydroError, match="same length"):
        fft_response(np.zeros(1000), np.zeros(999), f_start=0.1, f_stop=10.0)


def test_a_record_too_short_for_the_band_is_refused() -> None:
    u = np.sin(np.arange(300) / 10.0)
    with pytest.raises(HydroError, match="record too short"):
        fft_response(u, u, f_start=1.0, f_stop=2.0)


@pytest.mark.parametrize("f_start, f_stop", [(0.0, 10.0), (10.0, 1.0), (1.0, 600.0)])
def test_a_band_outside_the_nyquist_range_is_refused(lag_records, f_start, f_stop) -> None:
    u, y = lag_records
    with pytest.raises(HydroError, match="f_start|frequency band"):
        fft_response(u, y, f_start=f_start, f_stop=f_stop)


def test_bandwidth_needs_the_magnitude_to_drop() -> None:
    flat = FrequencyResponse(frequency_hz=np.array([1.0, 2.0, 3.0]),
                             magnitude_db=np.array([0.0, -1.0, -2.0]),
                             phase_deg=np.zeros(3))
    with pytest.raises(HydroError, match="stays above"):
        bandwidth_hz(flat)


def test_phase_outside_the_range_is_refused() -> None:
    model = model_response(LAG, np.array([1.0, 2.0]))
    with pytest.raises(HydroError, match="outside the response's range"):
        phase_at(model, 5.0)


def test_results_are_read_only(lag_records) -> None:
    u, y = lag_records
    est = fft_response(u, y, f_start=1.0, f_stop=2.0)
    with pytest.raises(ValueError, match="read-only"):
        est.magnitude_db[0] = 0.0
