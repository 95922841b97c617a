"""The pump drive's linear analysis against the numbers the thesis publishes.

The code computes everything from the equations and Table 3-7 (with C_i = 1097, see
DESIGN errata); the published values appear only here.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from hydro_plant import linear
from hydro_plant.params import RigParams

P = RigParams()


def _sorted_roots(coeffs) -> np.ndarray:
    return np.sort_complex(np.roots(coeffs))


def test_table_3_5_third_order_poles_and_zero() -> None:
    tf = linear.pump_velocity_tf_3rd(P)
    assert_allclose(_sorted_roots(tf.den), np.sort_complex(
        [-120.02 + 1874.63j, -120.02 - 1874.63j, -6.9582]), atol=0.01)
    assert_allclose(np.roots(tf.num), [-6.9588], atol=1e-4)


@pytest.mark.parametrize("phi, expected", [
    (None, -120.02 + 1874.63j),  # phi = gamma V_B / V_A = 1.047
    ("k_ol", -119.21 + 1874.59j),  # phi = K = 4.555
    (2.0, -119.58 + 1874.61j),
])
def test_table_3_5_reduced_poles(phi, expected) -> None:
    if phi == "k_ol":
        phi = linear.pump_analysis(P).k_ol
    poles = _sorted_roots(linear.pump_velocity_tf_2nd(P, phi=phi).den)
    assert_allclose(poles, np.sort_complex([expected, expected.conjugate()]), atol=0.01)


def test_pressure_ratio_limits_of_figure_3_16() -> None:
    a = linear.pump_analysis(P)
    assert 20 * np.log10(a.k_ol) == pytest.approx(13.17, abs=0.01)  # magnitude 4.55
    assert a.phi == pytest.approx(1.047, abs=1e-3)  # 0.39 dB
    tf = linear.pump_pressure_ratio_tf(P)
    _, h = signal.freqresp(tf, [1e-4, 1e4])
    assert_allclose(np.abs(h), [a.k_ol, a.phi], rtol=1e-3)
    assert a.t1 / a.t2 == pytest.approx(a.phi / a.k_ol, rel=1e-12)  # (3.62): T1/T2 ratio


def test_c_aext_makes_the_pressure_ratio_exact() -> None:
    # With C_Aext added to 2 C_ea (3.53) the time constants of (3.50) agree (3.54).
    a = linear.pump_analysis(P)
    pc = P.pump_circuit
    ext = P.with_values({"pump_circuit": {"external_leakage_a_mm3_per_s_MPa":
                                          pc.external_leakage_a_mm3_per_s_MPa + a.c_aext / 2}})
    b = linear.pump_analysis(ext)
    assert b.k_ol == pytest.approx(b.phi, rel=1e-9)


def test_reduced_matrices_4_31_4_32() -> None:
    A, B = linear.pump_state_space_3rd(P)
    assert_allclose(A, [[0, 1, 0], [0, -211.38, 81413.22], [0, -43.27, -28.66]], atol=0.01)
    assert_allclose(B.ravel(), [0, 0, 674.04], atol=0.01)


def test_controllability_4_33_4_34() -> None:
    A, B = linear.pump_state_space_3rd(P)
    M = np.hstack([B, A @ B, A @ A @ B])
    assert_allclose(M, [[0, 0, 5.48e7], [0, 5.48e7, -1.32e10], [6.74e2, -1.93e4, -2.37e9]],
                    rtol=0.01)
    assert np.linalg.det(M) == pytest.approx(-2.03e18, rel=0.01)


def test_characteristic_polynomial_4_35() -> None:
    A, _ = linear.pump_state_space_3rd(P)
    assert_allclose(np.poly(A), [1, 240.04, 3.53e6, 0], rtol=1e-3, atol=1e-6)


def test_natural_frequency_and_damping() -> None:
    a = linear.pump_analysis(P)
    # 4.3: dominant pole pair -120.02 +- 1874.63j, "damping ratio of 0.064"
    assert a.zeta == pytest.approx(0.064, abs=0.001)
    assert a.omega_n == pytest.approx(abs(-120.02 + 1874.63j), rel=1e-4)


def test_zoh_discretisation_4_87_4_88() -> None:
    A, B = linear.pump_state_space_4th(P)
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 2))), 1e-3, method="zoh")
    # The thesis calls it "forward difference" but the numbers are a zero-order hold.
    # Printed values, with three misprints corrected: A_d[3,1] is +0.0064 (printed
    # -0.0067, the value of A_d[2,1]); B_d[0,1] is -0.0001 (printed +0.0001); B_d[1,1]
    # is -0.1323 (printed -0.1223). A_d[1,1] prints -0.3069 against -0.3066 computed.
    Ad_thesis = np.array([[1, 0.0005, 0.0548, -0.0279],
                          [0, -0.3069, 72.1932, -36.6187],
                          [0, -0.0067, 0.1762, 0.4178],
                          [0, 0.0064, 0.7826, 0.5927]])
    Bd_thesis = np.array([[0.0072, -0.0001], [18.8356, -0.1323],
                          [0.1213, 0.0015], [-0.1153, 0.0054]])
    assert_allclose(Ad, Ad_thesis, atol=5e-4)
    assert_allclose(Bd, Bd_thesis, atol=6e-4)
    forward = np.eye(4) + A * 1e-3
    assert not np.allclose(forward, Ad_thesis, atol=0.05)  # it is not Euler


def test_beta_psi_against_the_measured_steady_state_of_5_1_1() -> None:
    # 5.1.1: n1o = 0.5 rps and n2o = -0.42 rps held p_A = 5.05, p_B = 9.74 MPa at rest.
    a = linear.pump_analysis(P)
    assert a.beta == pytest.approx(0.5 / -0.42, rel=0.03)
    assert a.psi * (5.05 + 9.74) == pytest.approx(-0.42, rel=0.03)


def test_offset_speeds_reduce_to_beta_and_psi_without_load() -> None:
    a = linear.pump_analysis(P)
    n1o, n2o = linear.pump_offset_speeds(P, 12.0)
    assert n2o == pytest.approx(a.psi * 12.0)
    assert n1o == pytest.approx(a.beta * n2o)


def test_steady_pressures_for_a_12_mpa_sum() -> None:
    pa, pb = linear.pump_steady_pressures(12.0, P.cylinder.gamma, P.static_load_pressure_MPa)
    assert pa + pb == pytest.approx(12.0)
    assert (pa, pb) == pytest.approx((4.1, 7.9), abs=0.05)  # 5.4.3: "around 4 and 8 MPa"
    assert P.cylinder.gamma * pa - pb == pytest.approx(P.static_load_pressure_MPa)


def test_second_order_tf_equals_third_order_when_c_aext_is_added() -> None:
    # 3.2.4: with the artificial leakage the 3rd-order TF has a pole on its zero and
    # reduces exactly to (3.56).
    a = linear.pump_analysis(P)
    pc = P.pump_circuit
    ext = P.with_values({"pump_circuit": {"external_leakage_a_mm3_per_s_MPa":
                                          pc.external_leakage_a_mm3_per_s_MPa + a.c_aext / 2}})
    w = np.logspace(0, 4, 50)
    _, h3 = signal.freqresp(linear.pump_velocity_tf_3rd(ext), w)
    _, h2 = signal.freqresp(linear.pump_velocity_tf_2nd(ext), w)
    assert_allclose(h3, h2, rtol=1e-6)


def test_thesis_input_matrix_of_4_5_entry_by_entry() -> None:
    _, B = linear.pump_state_space_4th(P)
    a = linear.pump_analysis(P)
    pc, E, g = P.pump_circuit, P.oil.bulk_modulus_MPa, P.cylinder.gamma
    dp, va, vb = pc.displacement_mm3_per_rev, pc.volume_a_mm3, pc.volume_b_mm3
    assert_allclose(B, [[0, 0], [0, 0],
                        [g * dp * E / va, dp * a.psi * (a.beta + 1) * E / va],
                        [-dp * E / vb, -dp * a.psi * E / vb]], rtol=1e-12)
