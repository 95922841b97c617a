"""The valve drive's linearised models and gains.

The valve tables of the thesis disagree with each other and with the equations by
1-10 % (docs/valve_tables.md lists how far each one is), so the design is checked
against an independent evaluation of the equations: the gains that make the
closed-loop characteristic polynomial of (4.45) equal to the desired one, solved in
closed form, and the steady state of the nonlinear orifice equations (3.74)-(3.77).
Each thesis table is then compared within the band that docs/valve_tables.md states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from hydro_controller.design import design_valve
from hydro_plant import linear
from hydro_plant.params import RigParams

P = RigParams()
DIRECTIONS = ("extension", "retraction")


def _closed_form_gains(ps: float, u0: float, direction: str, poles) -> np.ndarray:
    """K_pos, K_vel, K_LP from the coefficients of (4.45) (independent of place_poles)."""
    c = linear.valve_coefficients(P, ps, u0)
    ku, kp = c.gains(direction)
    g = P.cylinder.gamma
    vc = P.valve_circuit
    a = vc.volume_a_mm3 / vc.volume_b_mm3
    phi = g * vc.volume_b_mm3 / vc.volume_a_mm3
    vb, E, ab = vc.volume_b_mm3, P.oil.bulk_modulus_MPa, P.cylinder.area_b_mm2
    m, b = P.load.mass_t, P.load.viscous_friction_N_s_per_mm
    leak = (phi + a) / (g * phi + 1) * g * kp
    g2a = g ** 2 + a
    a1 = m * a * vb / E
    _, c1, c2, c3 = np.poly(poles).real  # desired s^3 + c1 s^2 + c2 s + c3
    k_lp = (c1 * a1 - b * a * vb / E - m * leak) / (m * g2a * ku)
    k_vel = ((c2 * a1 - b * (leak + k_lp * g2a * ku)) / (g2a * ab) - ab) / ku
    k_pos = c3 * a1 / (g2a * ku * ab)
    return np.array([k_pos, k_vel, k_lp])


@pytest.mark.parametrize("bandwidth", [2.0, 5.0, 10.0])
@pytest.mark.parametrize("direction", DIRECTIONS)
def test_gains_equal_the_closed_form_solution_of_4_45(bandwidth, direction) -> None:
    poles = [-2 * math.pi * bandwidth, -600, -700]
    d = design_valve(P, bandwidth_hz=bandwidth, supply_pressure=8.3, spool_position=0.1)
    K = getattr(d, direction).K[0]
    assert_allclose(K, _closed_form_gains(8.3, 0.1, direction, poles), rtol=1e-9)


@pytest.mark.parametrize("ps", [8.3, 12.0, 21.0])
def test_steady_pressures_solve_the_orifice_equations(ps: float) -> None:
    g = P.cylinder.gamma
    pa_e, pb_e, pa_r, pb_r = linear.valve_steady_pressures(ps, g)
    # extension: q2 = gamma q4 (3.74) with gamma p_A = p_B (zero load, (3.78) corrected)
    pa = brentq(lambda pa: math.sqrt(ps - pa) - g * math.sqrt(g * pa), 0, ps)
    assert (pa_e, pb_e) == pytest.approx((pa, g * pa), rel=1e-9)
    # retraction: q1 = gamma q3 (3.76)
    pa = brentq(lambda pa: math.sqrt(pa) - g * math.sqrt(ps - g * pa), 0, ps / g)
    assert (pa_r, pb_r) == pytest.approx((pa, g * pa), rel=1e-9)


def test_orifice_gain_relations_3_89_3_90_3_97_3_98() -> None:
    c = linear.valve_coefficients(P, 8.3, 0.1)
    g = P.cylinder.gamma
    assert c.ku2_ext == pytest.approx(g * c.ku4_ext)
    assert c.kp4_ext == pytest.approx(g * c.kp2_ext)
    assert c.ku1_ret == pytest.approx(g * c.ku3_ret)
    assert c.kp3_ret == pytest.approx(g * c.kp1_ret)


def test_coefficients_are_the_orifice_derivatives() -> None:
    # K_u = dq/du and K_p = |dq/dp| of q = K_v u sqrt(dp) at the steady state (3.83)-(3.96)
    ps, u0, h = 8.3, 0.1, 1e-6
    c = linear.valve_coefficients(P, ps, u0)
    kv = P.valve_circuit.flow_gain_mm3_per_s_V_sqrtMPa

    def q2(u, pa):
        return kv * u * math.sqrt(ps - pa)

    assert (q2(u0 + h, c.pa_ext) - q2(u0, c.pa_ext)) / h == pytest.approx(c.ku2_ext, rel=1e-6)
    assert -(q2(u0, c.pa_ext + h) - q2(u0, c.pa_ext)) / h == pytest.approx(c.kp2_ext, rel=1e-4)


def test_table_3_6_structure_pole_zero_cancel() -> None:
    # Table 3-6 (p_s 12 MPa, u_o 0.1 V): the 3rd-order TF's real pole sits on its zero
    # and the complex pair equals the reduced model's.
    tf3 = linear.valve_velocity_tf_3rd(P, 12.0, 0.1, "extension")
    tf2 = linear.valve_velocity_tf_2nd(P, 12.0, 0.1, "extension")
    p3 = np.roots(tf3.den)
    real = p3[np.argmin(np.abs(p3.imag))].real
    assert real == pytest.approx(np.roots(tf3.num)[0].real, rel=1e-3)
    pair = np.sort_complex(p3[np.abs(p3.imag) > 1])
    assert_allclose(pair, np.sort_complex(np.roots(tf2.den)), rtol=1e-5)


def _rel(ours, theirs) -> float:
    ours, theirs = np.asarray(ours, float), np.asarray(theirs, float)
    return float(np.max(np.abs(ours - theirs) / np.maximum(np.abs(theirs), 1e-12)))


# (name, our value, published value, band) -- the band is docs/valve_tables.md's.
def _table_cases():
    c = linear.valve_coefficients(P, 8.3, 0.1)
    A_e, B_e = linear.valve_state_space_3rd(P, 8.3, 0.1, "extension")
    A_r, B_r = linear.valve_state_space_3rd(P, 8.3, 0.1, "retraction")
    g = {bw: design_valve(P, bandwidth_hz=bw) for bw in (2.0, 5.0, 10.0)}
    tf3 = linear.valve_velocity_tf_3rd(P, 12.0, 0.1, "extension")
    real3 = sorted(np.roots(tf3.den), key=lambda z: abs(z.imag))[0].real
    pair3 = max(np.roots(tf3.den), key=lambda z: z.imag)
    return [
        ("(4.53) A_ext[2,1]", A_e[2, 1], -48.21, 0.001),
        ("(4.53) A_ext[2,2]", A_e[2, 2], -5.68, 0.10),
        ("(4.54) A_ret[2,2]", A_r[2, 2], -7.96, 0.10),
        ("(4.54) B_ext", B_e[2, 0], 1295.98, 0.10),
        ("(4.54) B_ret", B_r[2, 0], 925.52, 0.10),
        ("(4.57) a1_ext", np.poly(A_e)[1], 217.07, 0.005),
        ("(4.58) a1_ret", np.poly(A_r)[1], 219.34, 0.005),
        ("(4.68) K_ext", g[5.0].extension.K[0], [0.1251, -0.0351, 0.8598], 0.10),
        ("(4.68) K_ret", g[5.0].retraction.K[0], [0.1751, -0.0491, 1.2015], 0.10),
        ("Table 5-3 K_ext", g[2.0].extension.K[0], [0.0449, -0.0317, 0.7588], 0.02),
        ("Table 5-3 K_ret", g[2.0].retraction.K[0], [0.0629, -0.0443, 1.0602], 0.02),
        ("Table 5-4 K_ext", g[10.0].extension.K[0], [0.2246, -0.0312, 0.7936], 0.02),
        ("Table 5-4 K_ret", g[10.0].retraction.K[0], [0.3145, -0.0437, 1.1090], 0.02),
        ("Table 5-6 K_ext", g[5.0].extension.K[0], [0.1132, -0.0315, 0.7719], 0.02),
        ("Table 5-6 K_ret", g[5.0].retraction.K[0], [0.1573, -0.0441, 1.0784], 0.02),
        ("Table 3-6 complex pole", [pair3.real, pair3.imag], [-108.79, 1978.14], 0.005),
        ("Table 3-6 real pole", real3, -9.2330, 0.20),
        ("steady p_A/p_B ratio", c.pb_ext / c.pa_ext, P.cylinder.gamma, 1e-12),
    ]


@pytest.mark.parametrize("name, ours, published, band", _table_cases(),
                         ids=[c[0] for c in _table_cases()])
def test_thesis_valve_tables_within_their_documented_band(name, ours, published, band) -> None:
    assert _rel(ours, published) <= band, f"{name}: {_rel(ours, published):.3%} > {band:.1%}"
