"""The nonlinear models: consistency with the linear analysis, steady states, limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from hydro_plant import linear
from hydro_plant.model import (
    N_STATES,
    make_workspace,
    model_coefficients,
    pump_flows,
    pump_leakage_flows,
    rig_rhs,
    rig_step,
    stable_substeps,
)
from hydro_plant.params import RigParams
from hydro_plant.plant import Plant, initial_state

P = RigParams()
NO_GRAVITY = P.with_values({"load": {"gravity_m_per_s2": 0.0}})


def _rhs(coeffs, x, u) -> np.ndarray:
    out = np.zeros((1, N_STATES))
    rig_rhs(np.asarray(x, float)[None, :], np.asarray(u, float), coeffs, out)
    return out[0]


def _jacobian(coeffs, x, u, *, states=(0, 1, 2, 3), inputs=(0, 1)):
    """Central differences of the rhs w.r.t. the listed states and inputs."""
    x, u = np.asarray(x, float), np.asarray(u, float)
    rows = list(states)
    J = np.zeros((len(rows), len(states)))
    for k, j in enumerate(states):
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        J[:, k] = (_rhs(coeffs, xp, u)[rows] - _rhs(coeffs, xm, u)[rows]) / (2 * h)
    G = np.zeros((len(rows), len(inputs)))
    for k, j in enumerate(inputs):
        h = 1e-6 * max(1.0, abs(u[j]))
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        G[:, k] = (_rhs(coeffs, x, up)[rows] - _rhs(coeffs, x, um)[rows]) / (2 * h)
    return J, G


def test_pump_model_linearises_to_4_5() -> None:
    coeffs = model_coefficients(NO_GRAVITY, "pump")
    an = linear.pump_analysis(NO_GRAVITY)
    n1o, n2o = linear.pump_offset_speeds(NO_GRAVITY, 12.0)
    x = initial_state(NO_GRAVITY, coeffs, p_sum=12.0)
    J, G = _jacobian(coeffs, x, [n1o, n2o])
    A4, B4 = linear.pump_state_space_4th(NO_GRAVITY)
    assert_allclose(J, A4, rtol=1e-6, atol=1e-6)
    # (4.5)'s inputs [n2, p_sum] are the pump speeds n1 = (gamma-1) n2 + beta Psi p_sum,
    # n2_total = n2 + Psi p_sum (3.4), (3.37)-(3.39)
    T = np.array([[NO_GRAVITY.cylinder.gamma - 1, an.beta * an.psi], [1.0, an.psi]])
    assert_allclose(G @ T, B4, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("direction, spool", [("extension", 0.1), ("retraction", -0.1)])
def test_valve_model_linearises_to_4_16(direction: str, spool: float) -> None:
    coeffs = model_coefficients(NO_GRAVITY, "valve", supply_dynamic=False)
    c = linear.valve_coefficients(NO_GRAVITY, coeffs.supply_pressure, abs(spool))
    pa, pb = (c.pa_ext, c.pb_ext) if direction == "extension" else (c.pa_ret, c.pb_ret)
    x = np.zeros(N_STATES)
    x[0], x[2], x[3], x[4] = NO_GRAVITY.cylinder.initial_position_mm, pa, pb, coeffs.supply_pressure
    x[1] = _rhs(coeffs, x, [spool, 0])[2] * 0  # placeholder, set below
    # steady motion: the chamber A flow equals A_A v
    kv = NO_GRAVITY.valve_circuit.flow_gain_mm3_per_s_V_sqrtMPa
    q_a = kv * spool * math.sqrt(coeffs.supply_pressure - pa if spool > 0 else pa)
    x[1] = q_a / coeffs.area_a
    J, G = _jacobian(coeffs, x, [spool, 0], inputs=(0,))
    A4, B4 = linear.valve_state_space_4th(NO_GRAVITY, coeffs.supply_pressure, abs(spool), direction)
    assert_allclose(J, A4, rtol=1e-5, atol=1e-6)
    assert_allclose(G, B4, rtol=1e-5)


def test_pump_steady_state_holds_with_the_offset_speeds() -> None:
    plant = Plant(P, "pump", p_sum=12.0)
    n1o, n2o = linear.pump_offset_speeds(P, 12.0, p_static=P.static_load_pressure_MPa)
    start = plant.state.copy()
    for _ in range(1000):
        plant.step([n1o, n2o])
    assert abs(plant.state[1]) < 1e-9
    assert_allclose(plant.state[:4], start[:4], atol=1e-9)


def test_valve_steady_velocity_follows_the_orifice_equation() -> None:
    plant = Plant(NO_GRAVITY, "valve")
    for _ in range(300):
        plant.step([1.0])
    x, v, pa, pb, ps = plant.state[:5]
    kv = NO_GRAVITY.valve_circuit.flow_gain_mm3_per_s_V_sqrtMPa
    assert v == pytest.approx(kv * 1.0 * math.sqrt(ps - pa) / plant.coeffs.area_a, rel=1e-3)
    assert NO_GRAVITY.cylinder.gamma * pa - pb == pytest.approx(
        NO_GRAVITY.load.viscous_friction_N_s_per_mm * v / plant.coeffs.area_b, abs=1e-3)


def test_relief_valve_holds_the_set_pressure_at_rest() -> None:
    plant = Plant(P, "valve")
    for _ in range(200):
        plant.step([0.0])
    assert plant.state[4] == pytest.approx(P.valve_circuit.relief_pressure_MPa, abs=1e-6)


@pytest.mark.parametrize("mode", ["pump", "valve"])
def test_rk4_agrees_with_an_adaptive_stiff_solver(mode: str) -> None:
    coeffs = model_coefficients(P, mode)
    x0 = initial_state(P, coeffs, p_sum=12.0)
    n1o, n2o = linear.pump_offset_speeds(P, 12.0, p_static=P.static_load_pressure_MPa)
    g = P.cylinder.gamma

    def command(t: float) -> np.ndarray:
        if mode == "pump":
            n2 = 3.0 * math.sin(2 * math.pi * 3 * t)
            return np.array([n1o + (g - 1) * n2, n2o + n2])
        return np.array([0.8 * math.sin(2 * math.pi * 3 * t), coeffs.supply_speed])

    dt, steps = 1e-3, 300
    X = x0[None, :].copy()
    work = make_workspace(1)
    sub = stable_substeps(coeffs, dt)
    rk = [X[0].copy()]
    for k in range(steps):
        rig_step(X, command(k * dt), coeffs, dt, sub, work)
        rk.append(X[0].copy())
    rk = np.array(rk)
    ref = [x0]
    state = x0.copy()
    for k in range(steps):
        u = command(k * dt)  # zero-order hold over the sample, as the plant does
        sol = solve_ivp(lambda t, y: _rhs(coeffs, y, u), (0, dt), state, method="Radau",
                        rtol=1e-9, atol=1e-9)
        state = sol.y[:, -1]
        ref.append(state)
    ref = np.array(ref)
    assert np.max(np.abs(rk[:, 0] - ref[:, 0])) < 1e-4  # position [mm]
    assert np.max(np.abs(rk[:, 2:4] - ref[:, 2:4])) < 1e-3  # pressures [MPa]


@settings(max_examples=30, deadline=None)
@given(rows=st.integers(1, 12), seed=st.integers(0, 2**32 - 1), mode=st.sampled_from(["pump", "valve"]))
def test_batched_rhs_equals_row_by_row(rows: int, seed: int, mode: str) -> None:
    rng = np.random.default_rng(seed)
    coeffs = model_coefficients(P, mode)
    X = np.column_stack([rng.uniform(-2, 102, rows), rng.uniform(-300, 300, rows),
                         rng.uniform(-0.1, 20, rows), rng.uniform(-0.1, 20, rows),
                         rng.uniform(0, 10, rows), rng.uniform(-5, 5, rows),
                         rng.uniform(-5, 5, rows)])
    U = rng.uniform(-3, 3, 2)
    batch = np.zeros_like(X)
    rig_rhs(X, U, coeffs, batch)
    for i in range(rows):
        assert_allclose(batch[i], _rhs(coeffs, X[i], U), rtol=1e-12)


def test_pump_leakage_flows_of_a_record_equal_sample_by_sample() -> None:
    rng = np.random.default_rng(3)
    pa, pb = rng.uniform(-0.1, 20, 50), rng.uniform(-0.1, 20, 50)  # [MPa]
    coeffs = model_coefficients(P, "pump")
    batch = pump_leakage_flows(pa, pb, coeffs)
    for k in range(pa.size):
        assert [q[k] for q in batch] == list(pump_leakage_flows(pa[k], pb[k], coeffs))


def test_pump_flows_are_displacement_flow_less_the_leakage() -> None:
    # (3.15)-(3.17): A gets D_P (n1 + n2) less both internal leakages and both pumps'
    # external leakage from port A; B gives D_P n2 less pump 2's internal, plus its
    # external leakage from port B
    coeffs = model_coefficients(P, "pump")
    pa, pb, n1, n2 = 7.0, 4.0, 2.0, -3.0
    q_i2, q_i1, q_ea, q_eb = pump_leakage_flows(pa, pb, coeffs)
    assert (q_i2, q_i1, q_ea, q_eb) == pytest.approx((1097 * 3.0, 1097 * 7.0, 120 * 7.0,
                                                      120 * 4.0), rel=1e-12)
    q_in_a, q_out_b = pump_flows(pa, pb, n1, n2, coeffs)
    d = P.pump_circuit.displacement_mm3_per_rev
    assert q_in_a == pytest.approx(d * (n1 + n2) - q_i2 - q_i1 - 2 * q_ea, rel=1e-12)
    assert q_out_b == pytest.approx(d * n2 - q_i2 + q_eb, rel=1e-12)


def test_end_stop_holds_the_piston_at_full_stroke() -> None:
    plant = Plant(P, "pump", p_sum=12.0)
    n1o, n2o = linear.pump_offset_speeds(P, 12.0, p_static=P.static_load_pressure_MPa)
    g = P.cylinder.gamma
    for _ in range(4000):  # drive out at 1 rev/s: 4 s would travel 62 mm beyond the stroke
        plant.step([n1o + (g - 1) * 1.0, n2o + 1.0])
    x, v, pa, pb = plant.state[:4]
    force = plant.coeffs.area_a * pa - plant.coeffs.area_b * pb  # pushes into the stop
    assert abs(v) < 0.01
    assert x - P.cylinder.stroke_mm == pytest.approx(
        (force - plant.coeffs.mass * plant.coeffs.gravity) / P.cylinder.end_stop_stiffness_N_per_mm,
        rel=0.01)


def test_check_valves_stop_the_pressure_falling_below_cracking() -> None:
    plant = Plant(P, "pump", p_sum=12.0)
    for _ in range(2000):  # pump 2 sucks chamber B empty, pump 1 off
        plant.step([0.0, -8.0])
    crack = P.pump_circuit.check_valve_cracking_MPa
    assert plant.state[2] == pytest.approx(-crack)  # pump 2 empties chamber A into B
    assert plant.state[3] > 0


def test_karnopp_friction_sticks_below_breakaway() -> None:
    params = P.with_values({"load": {"static_friction_N": 400.0, "coulomb_friction_N": 200.0}})
    plant = Plant(params, "valve")
    plant.step([0.0])
    for _ in range(500):
        plant.step([0.0])  # chambers isolated: pressures balance gravity; no motion
    assert abs(plant.state[1]) < 1e-3
    plant.set_state(np.r_[plant.state[:2], plant.state[2] + 0.15, plant.state[3:]])  # ~290 N
    for _ in range(200):
        plant.step([0.0])
    assert abs(plant.state[1]) < 0.05  # 290 N < 400 N breakaway: stays stuck


def test_motor_lag_is_first_order() -> None:
    tau = 0.02
    params = P.with_values({"pump_circuit": {"motor_time_constant_s": tau}})
    plant = Plant(params, "pump", p_sum=0.0)
    steps = int(round(tau / plant.dt))
    for _ in range(steps):
        plant.step([0.0, 2.0])
    assert plant.state[6] == pytest.approx(2.0 * (1 - math.exp(-1)), rel=2e-3)


def test_spool_dynamics_second_order() -> None:
    params = P.with_values({"valve_circuit": {"spool_bandwidth_Hz": 70.0, "spool_damping": 0.7}})
    plant = Plant(params, "valve")
    w, z = 2 * math.pi * 70.0, 0.7
    t = 0.005
    for _ in range(int(round(t / plant.dt))):
        plant.step([1.0])
    wd = w * math.sqrt(1 - z ** 2)
    expected = 1 - math.exp(-z * w * t) * (math.cos(wd * t) + z / math.sqrt(1 - z ** 2) * math.sin(wd * t))
    assert plant.state[5] == pytest.approx(expected, rel=1e-3)


def test_substeps_grow_with_stiffness() -> None:
    soft = model_coefficients(P, "pump")
    stiff = model_coefficients(P.with_values({"cylinder": {"end_stop_stiffness_N_per_mm": 1e7}}), "pump")
    assert stable_substeps(soft, 1e-3) >= 4
    assert stable_substeps(stiff, 1e-3) > stable_substeps(soft, 1e-3)
