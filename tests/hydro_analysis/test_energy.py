"""Energy of both drives: sign conventions, balances on simulated runs, the 2.1 limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hydro_analysis.energy import (
    constant_pressure_valve_limit,
    pump_energy,
    valve_energy,
)
from hydro_plant.errors import HydroError
from hydro_plant.linear import pump_offset_speeds
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant

FS = 1000.0
RPS = 2 * math.pi
MPA = 1e6
P = RigParams()
D_P = P.pump_circuit.displacement_mm3_per_rev * 1e-9  # [m^3/rev]


def test_the_constant_pressure_limit_of_section_2_1() -> None:
    limit = constant_pressure_valve_limit()
    assert limit.flow == pytest.approx(math.sqrt(1 / 3), abs=1e-6)  # (2.8)
    assert limit.pressure == pytest.approx(2 / 3, abs=1e-6)  # (2.9)
    # the published values, three decimals: (2.10), (2.11), (2.12)
    assert_allclose([limit.power, limit.relief_loss, limit.metering_loss],
                    [0.385, 0.423, 0.192], atol=5e-4)
    assert limit.power + limit.relief_loss + limit.metering_loss == pytest.approx(1.0)


def test_a_partly_open_valve_transmits_less() -> None:
    half = constant_pressure_valve_limit(opening=0.5)
    assert half.pressure == pytest.approx(2 / 3, abs=1e-6)  # same pressure, (2.4)
    assert half.power == pytest.approx(0.5 * constant_pressure_valve_limit().power, rel=1e-6)


def _constant(n: int = 1000, **values: float) -> dict[str, np.ndarray]:
    return {k: np.full(n, v) for k, v in values.items()}


@pytest.mark.parametrize("n2_rps, expected_sign", [(-1.0, 1), (1.0, -1)])
def test_pump_2_sign_follows_the_four_quadrants(n2_rps, expected_sign) -> None:
    # p_A < p_B: dp = p_A - p_B < 0. Turning negative (3rd quadrant) pumps B <- A up the
    # pressure: power > 0; turning positive (4th quadrant) the system drives the pump.
    s = _constant(p_a=4e6, p_b=8e6, n1=0.0, n2=n2_rps * RPS, v=0.0)
    e = pump_energy(s["p_a"], s["p_b"], s["n1"], s["n2"], s["v"], params=P)
    assert_allclose(e.power_2_W, expected_sign * 4e6 * D_P * 1.0)  # |dp| D_P |n| = 62.4 W
    assert np.sign(e.energy_2_J) == expected_sign


def test_pump_1_motoring_gives_negative_power() -> None:
    # pump 1 turning negative lets chamber A (4 MPa) drive it back to the tank
    s = _constant(p_a=4e6, p_b=8e6, n1=-0.5 * RPS, n2=0.0, v=0.0)
    e = pump_energy(s["p_a"], s["p_b"], s["n1"], s["n2"], s["v"], params=P)
    assert_allclose(e.power_1_W, -4e6 * D_P * 0.5)
    assert e.positive_energy_1_J == 0.0 and e.energy_1_J < 0.0


def test_net_energy_counts_motoring_negative_and_positive_energy_does_not() -> None:
    n = 2001  # 2 s: one second pumping, one second motoring
    n2 = np.where(np.arange(n) < 1000, -RPS, RPS)
    s = _constant(n, p_a=4e6, p_b=8e6, n1=0.0, v=0.0)
    e = pump_energy(s["p_a"], s["p_b"], s["n1"], n2, s["v"], params=P)
    one_second = 4e6 * D_P  # [J]
    assert e.energy_2_J == pytest.approx(0.0, abs=0.01 * one_second)
    assert e.positive_energy_2_J == pytest.approx(one_second, rel=0.01)
    assert e.positive_energy_J == pytest.approx(e.positive_energy_1_J + e.positive_energy_2_J)


def _pump_run(duration: float = 4.0, params: RigParams = P) -> np.ndarray:
    """Pump plant under proportional control following a 1 Hz, 8 mm sine (states)."""
    g = P.cylinder.gamma
    n1o, n2o = pump_offset_speeds(P, 12.0, p_static=P.static_load_pressure_MPa)
    plant = Plant(params, "pump", p_sum=12.0)
    n = int(duration * FS)
    X = np.empty((n, 7))
    for k in range(n):
        x_ref = 50.0 + 8.0 * math.sin(2 * math.pi * k / FS)
        n2 = 3.0 * (x_ref - plant.state[0])
        plant.step([n1o + (g - 1) * n2, n2o + n2])
        X[k] = plant.state
    return X


def _pump_energy_of(X: np.ndarray, params: RigParams = P):
    return pump_energy(X[:, 2] * MPA, X[:, 3] * MPA, X[:, 5] * RPS, X[:, 6] * RPS,
                       X[:, 1] * 1e-3, params=params, position=X[:, 0] * 1e-3)


def test_pump_drive_energy_balances_on_a_simulated_run() -> None:
    e = _pump_energy_of(_pump_run())
    # pumps = load + leakage (3.15)-(3.17) + compression, to the integration error
    assert abs(e.balance_residual_J) < 1e-3 * e.positive_energy_J
    assert e.leakage_loss_J > e.useful_energy_J  # at 12 MPa the leakage dominates
    assert 0.0 < e.efficiency < 1.0


def test_speed_dependent_leakage_is_in_the_leakage_loss() -> None:
    fast = P.with_values({"pump_circuit": {"leakage_speed_gain": 2.0}})  # 6.3
    X = _pump_run(params=fast)
    e = _pump_energy_of(X, fast)
    # the plant leaks more at speed: the balance closes only with the speed factor
    assert abs(e.balance_residual_J) < 1e-3 * e.positive_energy_J
    plain = _pump_energy_of(X, P)
    assert e.leakage_loss_J > plain.leakage_loss_J
    assert abs(plain.balance_residual_J) > 10 * abs(e.balance_residual_J)


def test_pumps_holding_the_pressures_at_rest_feed_only_the_leakage() -> None:
    n = 500
    X = np.empty((n, 7))
    n1o, n2o = pump_offset_speeds(P, 12.0, p_static=P.static_load_pressure_MPa)
    plant = Plant(P, "pump", p_sum=12.0)
    for k in range(n):
        plant.step([n1o, n2o])
        X[k] = plant.state
    e = _pump_energy_of(X)
    assert np.all(e.power_1_W > 0) and np.all(e.power_2_W > 0)  # both pump (beta < 0)
    assert e.energy_J == pytest.approx(e.leakage_loss_J, rel=1e-6)
    assert e.useful_energy_J == pytest.approx(0.0, abs=1e-9)


def _valve_run(duration: float = 4.0) -> np.ndarray:
    """Valve plant under proportional control following a 1 Hz, 8 mm sine (states)."""
    plant = Plant(P, "valve")
    n = int(duration * FS)
    X = np.empty((n, 7))
    for k in range(n):
        x_ref = 50.0 + 8.0 * math.sin(2 * math.pi * k / FS)
        u = min(max(0.5 * (x_ref - plant.state[0]), -10.0), 10.0)  # [V/mm]
        plant.step([u])
        X[k] = plant.state
    return X


@pytest.fixture(scope="module")
def valve_energy_run():
    X = _valve_run()
    return valve_energy(X[:, 5], X[:, 2] * MPA, X[:, 3] * MPA, X[:, 4] * MPA, X[:, 1] * 1e-3,
                        params=P, position=X[:, 0] * 1e-3)


def test_valve_drive_energy_balances_on_a_simulated_run(valve_energy_run) -> None:
    e = valve_energy_run
    # input = relief + metering + load + compression, to the integration error
    assert abs(e.balance_residual_J) < 1e-4 * e.input_energy_J
    assert e.relief_loss_J > e.metering_loss_J > e.useful_energy_J > 0.0


def test_valve_drive_efficiency_stays_below_the_constant_pressure_limit(valve_energy_run) -> None:
    e = valve_energy_run
    assert 0.0 < e.efficiency < constant_pressure_valve_limit().power
    assert np.all(e.metering_power_W >= 0.0)  # flow always follows the pressure drop


def test_valve_supply_input_is_pressure_times_delivery_at_rest() -> None:
    n = 100
    ps = np.full(n, P.valve_circuit.relief_pressure_MPa * MPA)
    zeros = np.zeros(n)
    e = valve_energy(zeros, 3e6 + zeros, 6e6 + zeros, ps, zeros, params=P)
    pc = P.pump_circuit
    speed = P.valve_circuit.supply_pump_speed_rpm / 60.0
    delivery = 2 * (pc.displacement_mm3_per_rev * speed - (pc.internal_leakage_mm3_per_s_MPa
                                                           + pc.external_leakage_a_mm3_per_s_MPa)
                    * P.valve_circuit.relief_pressure_MPa) * 1e-9  # [m^3/s]
    assert_allclose(e.input_power_W, ps * delivery, rtol=1e-9)
    # closed valve, at rest: the whole delivery goes over the relief valve
    assert_allclose(e.relief_power_W, e.input_power_W, rtol=0.01)
    assert_allclose(e.metering_power_W, 0.0, atol=1e-12)


def test_a_spool_beyond_the_valve_range_is_refused() -> None:
    n = 10
    with pytest.raises(HydroError, match="beyond the valve's range"):
        valve_energy(np.full(n, 12.0), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))


def test_records_of_different_lengths_are_refused() -> None:
    with pytest.raises(HydroError, match="same length"):
        pump_energy(np.zeros(10), np.zeros(10), np.zeros(10), np.zeros(9), np.zeros(10))


def test_opening_out_of_range_is_refused() -> None:
    with pytest.raises(HydroError, match="opening"):
        constant_pressure_valve_limit(opening=1.5)
