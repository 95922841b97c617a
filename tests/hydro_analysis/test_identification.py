"""Leakage (5.1.1) and friction (5.1.2) identification on known and simulated data."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import signal

from hydro_analysis.identification import (
    friction_from_chirp,
    leakage_flow_balance,
    leakage_speed_ratio,
)
from hydro_plant.errors import HydroError
from hydro_plant.linear import pump_offset_speeds, pump_steady_pressures
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant
from hydro_plant.sensors import SensorModel

RPS = 2 * math.pi  # rad/s per rev/s
MPA = 1e6  # Pa per MPa
BASE = RigParams()


def _params(c_i: float, c_e: float, *, gravity: float = 9.81) -> RigParams:
    return BASE.with_values({
        "pump_circuit": {"internal_leakage_mm3_per_s_MPa": c_i,
                         "external_leakage_a_mm3_per_s_MPa": c_e,
                         "external_leakage_b_mm3_per_s_MPa": c_e},
        "load": {"gravity_m_per_s2": gravity}})


def _settled_plant(params: RigParams, p_sum: float) -> tuple[float, float, float, float]:
    """Run the pump plant open loop at the offset speeds for ``p_sum`` until it settles.

    It starts at the steady state of another pressure sum, so the pressures have to
    move; the speeds include the static load (3.32)/(3.36), so the cylinder ends at rest.
    Returns mean (p_A, p_B) [Pa] of the last second and (n1o, n2o) [rad/s].
    """
    n1o, n2o = pump_offset_speeds(params, p_sum, p_static=params.static_load_pressure_MPa)
    plant = Plant(params, "pump", p_sum=0.6 * p_sum)
    pressures = np.empty((8000, 2))
    velocity = np.empty(8000)
    for k in range(pressures.shape[0]):
        plant.step([n1o, n2o])
        pressures[k] = plant.state[2:4]
        velocity[k] = plant.state[1]
    assert abs(velocity[-1000:]).max() < 1e-6  # settled at rest [mm/s]: the test's premise
    p_a, p_b = pressures[-1000:].mean(axis=0) * MPA
    return float(p_a), float(p_b), n1o * RPS, n2o * RPS


LEAKAGE_CASES = [(800.0, 60.0), (1500.0, 200.0)]


@pytest.mark.parametrize("c_i, c_e", LEAKAGE_CASES)
def test_flow_balance_recovers_the_leakage_of_the_plant_with_gravity(c_i, c_e) -> None:
    params = _params(c_i, c_e)
    est = leakage_flow_balance(*_settled_plant(params, 12.0), params=params)
    assert_allclose([est.c_i, est.c_e], [c_i, c_e], rtol=1e-6)
    assert est.residual_rms < 1e-6 * c_i


@pytest.mark.parametrize("c_i, c_e", LEAKAGE_CASES)
def test_speed_ratio_recovers_the_leakage_of_the_plant_without_gravity(c_i, c_e) -> None:
    params = _params(c_i, c_e, gravity=0.0)
    est = leakage_speed_ratio(*_settled_plant(params, 12.0), params=params)
    assert_allclose([est.c_i, est.c_e], [c_i, c_e], rtol=1e-6)


@pytest.mark.parametrize("c_i, c_e", LEAKAGE_CASES)
def test_speed_ratio_is_only_approximate_with_gravity(c_i, c_e) -> None:
    params = _params(c_i, c_e)  # p_Ls = 0.12 MPa, neglected by (5.1)-(5.2)
    est = leakage_speed_ratio(*_settled_plant(params, 12.0), params=params)
    assert est.c_i == pytest.approx(c_i, rel=0.1)
    assert est.c_e == pytest.approx(c_e, rel=0.3)
    assert abs(est.c_e - c_e) > 0.05 * c_e  # the static load is not negligible for C_e
    assert est.residual_rms > 10.0  # [mm^3/s]: the flow balances are not met


@settings(max_examples=40, deadline=None)
@given(c_i=st.floats(100.0, 5000.0), c_e=st.floats(5.0, 500.0), p_sum=st.floats(2.0, 20.0))
def test_speed_ratio_inverts_5_1_and_5_2(c_i, c_e, p_sum) -> None:
    params = _params(c_i, c_e, gravity=0.0)
    n1o, n2o = pump_offset_speeds(params, p_sum)  # (3.37)-(3.38)
    p_a, p_b = pump_steady_pressures(p_sum, params.cylinder.gamma)
    est = leakage_speed_ratio(p_a * MPA, p_b * MPA, n1o * RPS, n2o * RPS, params=params)
    assert_allclose([est.c_i, est.c_e], [c_i, c_e], rtol=1e-8)
    assert est.ratio == pytest.approx(c_i / c_e, rel=1e-8)


def test_flow_balance_over_several_operating_points_with_noise() -> None:
    params = _params(1500.0, 200.0)
    rng = np.random.default_rng(5)
    points = []
    for p_sum in (6.0, 9.0, 12.0, 15.0):
        n1o, n2o = pump_offset_speeds(params, p_sum, p_static=params.static_load_pressure_MPa)
        p_a, p_b = pump_steady_pressures(p_sum, params.cylinder.gamma,
                                         params.static_load_pressure_MPa)
        # means of 10 s of noisy pressure (std 0.08 MPa) scatter by about 1 kPa
        noise = 1e-3 * rng.standard_normal(2)
        points.append((p_a + noise[0], p_b + noise[1], n1o, n2o))
    pa, pb, n1, n2 = (np.array(col) for col in zip(*points, strict=True))
    est = leakage_flow_balance(pa * MPA, pb * MPA, n1 * RPS, n2 * RPS, params=params)
    assert est.points == 4
    assert_allclose([est.c_i, est.c_e], [1500.0, 200.0], rtol=0.03)
    assert est.residual_rms > 0.0


# The thesis' measurement (5.1.1): p_A 5.05 MPa, p_B 9.74 MPa, n1o 0.5 rps, n2o -0.42 rps;
# published C_i = 1097, C_e = 120 mm^3/(s MPa) (5.5)-(5.6).
THESIS_POINT = (5.05 * MPA, 9.74 * MPA, 0.5 * RPS, -0.42 * RPS)


def test_thesis_data_with_the_speed_ratio_method() -> None:
    est = leakage_speed_ratio(*THESIS_POINT, params=BASE)
    # by hand: gamma = 1.9608, beta = -1.1905, r = 1.6265/0.1438 = 11.31,
    # C_e = 0.42 * 15600 * 2.9608 / ((0.9608 * 11.31 + 1.9608) * 14.79) = 102.2
    assert_allclose([est.c_i, est.c_e], [1156.5, 102.24], rtol=1e-3)
    # the right order: the published values are within 25 % (the printed speeds are rounded)
    assert_allclose([est.c_i, est.c_e], [1097.0, 120.0], rtol=0.25)


def test_thesis_data_with_the_flow_balance_method() -> None:
    est = leakage_flow_balance(*THESIS_POINT, params=BASE)
    # by hand: -6552 = -4.69 C_i - 9.74 C_e and 1248 = 0.36 C_i + 10.1 C_e
    assert_allclose([est.c_i, est.c_e], [1231.6, 79.67], rtol=1e-3)
    assert_allclose([est.c_i, est.c_e], [1097.0, 120.0], rtol=0.4)


def test_speed_ratio_needs_a_nonzero_pump_2_speed() -> None:
    with pytest.raises(HydroError, match="n2o"):
        leakage_speed_ratio(4e6, 8e6, 1.0, 0.0)


def test_speed_ratio_takes_one_operating_point() -> None:
    with pytest.raises(HydroError, match="one operating point"):
        leakage_speed_ratio(np.array([4e6, 5e6]), 8e6, 1.0, -1.0)


def test_flow_balance_refuses_points_of_different_lengths() -> None:
    with pytest.raises(HydroError, match="same length"):
        leakage_flow_balance([4e6, 5e6], [8e6], [1.0, 1.0], [-1.0, -1.0])


def test_flow_balance_refuses_zero_pressures() -> None:
    with pytest.raises(HydroError, match="do not determine"):
        leakage_flow_balance(0.0, 0.0, 0.0, 0.0)


# --------------------------------------------------------------------------- friction
FS = 1000.0


def _chirp_motion(duration: float = 12.0) -> tuple[np.ndarray, np.ndarray]:
    """Velocity [m/s] and acceleration [m/s^2] of x = 5 mm sin(chirp 0.1 -> 4 Hz) (5.1.2)."""
    t = np.arange(int(duration * FS)) / FS
    f0, k = 0.1, (4.0 - 0.1) / duration
    phase = 2 * math.pi * (f0 * t + 0.5 * k * t ** 2)
    dphase, ddphase = 2 * math.pi * (f0 + k * t), 2 * math.pi * k
    amp = 0.005
    v = amp * np.cos(phase) * dphase
    a = -amp * np.sin(phase) * dphase ** 2 + amp * np.cos(phase) * ddphase
    return v, a


def _pressures_for(friction_n: np.ndarray, a: np.ndarray, params: RigParams,
                   rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Chamber pressures [Pa] whose force balance (5.7) gives the friction."""
    cyl, load = params.cylinder, params.load
    area_a, area_b = cyl.area_a_mm2 * 1e-6, cyl.area_b_mm2 * 1e-6
    p_b = 8e6 + 0.2e6 * rng.standard_normal(a.size).cumsum() / math.sqrt(a.size)
    p_a = (friction_n + load.mass_kg * (load.gravity_m_per_s2 + a) + p_b * area_b) / area_a
    return p_a, p_b


@pytest.mark.parametrize("b, f_c", [(1.5, 0.0), (4.0, 25.0), (2.6, 60.0)])
@pytest.mark.parametrize("given_acceleration", [True, False])
def test_viscous_and_coulomb_friction_are_recovered(b, f_c, given_acceleration) -> None:
    v, a = _chirp_motion()
    v_mm = v * 1e3
    law = b * v_mm + f_c * np.sign(v_mm)  # [N]
    p_a, p_b = _pressures_for(law, a, BASE, np.random.default_rng(6))
    result = friction_from_chirp(p_a, p_b, v, params=BASE,
                                 acceleration=a if given_acceleration else None)
    assert result.viscous_N_s_per_mm == pytest.approx(b, rel=0.01)
    assert result.coulomb_extension_N == pytest.approx(f_c, abs=1.0)
    assert result.coulomb_retraction_N == pytest.approx(-f_c, abs=1.0)
    assert result.viscous_extension_N_s_per_mm == pytest.approx(b, rel=0.02)
    assert result.viscous_retraction_N_s_per_mm == pytest.approx(b, rel=0.02)


def test_binned_curve_has_40_equal_intervals_and_10_sample_averages() -> None:
    v, a = _chirp_motion()
    p_a, p_b = _pressures_for(2.6 * v * 1e3, a, BASE, np.random.default_rng(7))
    result = friction_from_chirp(p_a, p_b, v, params=BASE, acceleration=a)
    assert result.velocity_mm_per_s.size == v.size // 10
    assert result.bin_friction_N.size == 40 and result.bin_count.sum() == v.size // 10
    assert_allclose(np.diff(result.bin_edges_mm_per_s), np.ptp(result.velocity_mm_per_s) / 40)
    filled = result.bin_count > 0
    # the mean of each bin lies on the viscous line (up to the spread of v inside a bin)
    assert_allclose(result.bin_friction_N[filled], 2.6 * result.bin_velocity_mm_per_s[filled],
                    atol=2.6 * np.diff(result.bin_edges_mm_per_s)[0] / 2)


def test_stribeck_friction_shows_a_low_speed_peak_above_the_coulomb_level() -> None:
    v, a = _chirp_motion()
    v_mm = v * 1e3
    f_c, f_s, v_s = 30.0, 120.0, 5.0
    law = 1.0 * v_mm + np.sign(v_mm) * (f_c + (f_s - f_c) * np.exp(-(v_mm / v_s) ** 2))
    p_a, p_b = _pressures_for(law, a, BASE, np.random.default_rng(8))
    result = friction_from_chirp(p_a, p_b, v, params=BASE, acceleration=a)
    assert result.coulomb_extension_N == pytest.approx(f_c, abs=2.0)
    # the bins are 6 mm/s wide: their means smear the 90 N bump over v_s = 5 mm/s
    assert result.peak_extension_N > f_c + 15.0
    assert result.peak_retraction_N < -(f_c + 15.0)


def _simulated_friction_run(params: RigParams, *, sensors: SensorModel | None = None,
                            duration: float = 12.0) -> dict[str, np.ndarray]:
    """Pump plant under proportional position control following a 5 mm chirp (5.1.2)."""
    g = params.cylinder.gamma
    n1o, n2o = pump_offset_speeds(params, 12.0, p_static=params.static_load_pressure_MPa)
    plant = Plant(params, "pump", p_sum=12.0)
    n = int(duration * FS)
    t = np.arange(n) / FS
    x_ref = 50.0 + 5.0 * signal.chirp(t, 0.1, duration, 4.0, phi=-90)  # [mm]
    out = {name: np.empty(n) for name in ("p_a", "p_b", "v")}
    for k in range(n):
        n2 = 5.0 * (x_ref[k] - plant.state[0])  # [rev/s per mm]
        plant.step([n1o + (g - 1) * n2, n2o + n2])  # (3.4): n1 = (gamma - 1) n2
        p = sensors.measure(plant.state)[1:3] if sensors is not None else plant.state[2:4]
        out["p_a"][k], out["p_b"][k] = p * MPA
        out["v"][k] = plant.state[1] * 1e-3
    return out


@pytest.mark.parametrize("b, f_c, f_s", [(4.0, 30.0, 45.0), (1.5, 0.0, 0.0)])
def test_friction_of_the_simulated_plant_is_recovered(b, f_c, f_s) -> None:
    params = BASE.with_values({"load": {"viscous_friction_N_s_per_mm": b,
                                        "coulomb_friction_N": f_c, "static_friction_N": f_s}})
    run = _simulated_friction_run(params)
    result = friction_from_chirp(run["p_a"], run["p_b"], run["v"], params=params)
    assert result.viscous_N_s_per_mm == pytest.approx(b, rel=0.02)
    assert result.coulomb_extension_N == pytest.approx(f_c, abs=2.0)
    assert result.coulomb_retraction_N == pytest.approx(-f_c, abs=2.0)


def test_friction_from_noisy_measured_pressures() -> None:
    # noise of (4.114) without the 0.4 MPa quantisation (785 N on A_A: it swamps friction)
    params = BASE.with_values({"load": {"viscous_friction_N_s_per_mm": 4.0,
                                        "coulomb_friction_N": 30.0, "static_friction_N": 45.0},
                               "sensors": {"pressure_resolution_MPa": 0.0}})
    run = _simulated_friction_run(params, sensors=SensorModel(params, seed=3))
    result = friction_from_chirp(run["p_a"], run["p_b"], run["v"], params=params)
    assert result.viscous_N_s_per_mm == pytest.approx(4.0, rel=0.05)
    assert result.coulomb_extension_N == pytest.approx(30.0, abs=10.0)
    assert result.coulomb_retraction_N == pytest.approx(-30.0, abs=10.0)


def test_a_sweep_too_slow_for_the_threshold_is_refused() -> None:
    v, a = _chirp_motion()
    slow = 0.1 * v  # peaks near 12 mm/s: nothing above 20 mm/s
    p_a, p_b = _pressures_for(2.6 * slow * 1e3, 0.1 * a, BASE, np.random.default_rng(9))
    with pytest.raises(HydroError, match="does not exceed"):
        friction_from_chirp(p_a, p_b, slow, params=BASE)


def test_friction_records_of_different_lengths_are_refused() -> None:
    with pytest.raises(HydroError, match="same length"):
        friction_from_chirp(np.zeros(1000), np.zeros(1000), np.zeros(999))


@pytest.mark.parametrize("option, value", [("average", 0), ("bins", 2),
                                           ("savgol_window", 50)])
def test_friction_options_out_of_range_are_refused(option, value) -> None:
    v, a = _chirp_motion()
    p_a, p_b = _pressures_for(2.6 * v * 1e3, a, BASE, np.random.default_rng(10))
    with pytest.raises(HydroError, match=option):
        friction_from_chirp(p_a, p_b, v, params=BASE, **{option: value})
