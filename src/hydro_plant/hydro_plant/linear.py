"""Linear and reduced-order models of both drives, from the thesis' equations.

Everything here is in the thesis' unit system: mm, mm/s, MPa, tonne, N, s, and
pump speeds in rev/s (so that ``D_P * n`` is a flow in mm^3/s), valve commands in V.
States are ``[x, x_dot, p_A, p_B]`` (4th order) or ``[x, x_dot, p_L]`` (reduced 3rd
order, p_L the dynamic load pressure ``gamma p_A - p_B``, Eq. (3.21)).

Both reduced models share one structure (compare Figures 3-15 and 3-22): a flow gain
(``D_P`` for the pump drive, ``K_u4_ext``/``K_u3_ret`` for the valve drive) and an
equivalent leakage (``C_Leak`` (3.57), or ``gamma K_p (phi + alpha)/(gamma phi + 1)``
(4.21)); :func:`reduced_state_space` and :func:`second_order_characteristics` are that
shared structure.

Errata followed here (the equations, not the misprints):

* (3.78) is printed ``p_A - gamma p_B = 0``; the static balance (3.20)-(3.21) and the
  results (3.79)-(3.82) need ``gamma p_A - p_B = 0``.
* (3.75) is printed ``p_A^2 + gamma^2 p_B^2 = p_s^2``; squaring (3.74) gives
  ``p_s - p_A = gamma^2 p_B``, which is what (3.79)-(3.80) solve.
* (7.37) prints ``phi^2 gamma C_ea``; the derivation (7.35) and (3.57) give
  ``2 gamma phi C_ea``.
* (4.3) divides the p_B row's inputs by V_A; (4.5) and (3.41) divide by V_B.
* (3.94) writes ``K_p1_ret p_B``; orifice 1 meters chamber A, so it is ``p_A``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

if TYPE_CHECKING:  # scipy.signal (1-2 s to import) loads with the first transfer function
    from scipy import signal

__all__ = [
    "PumpAnalysis",
    "ValveCoefficients",
    "pump_analysis",
    "pump_offset_speeds",
    "pump_steady_pressures",
    "pump_state_space_4th",
    "pump_state_space_3rd",
    "pump_velocity_tf_3rd",
    "pump_velocity_tf_2nd",
    "pump_pressure_ratio_tf",
    "valve_steady_pressures",
    "valve_coefficients",
    "valve_state_space_4th",
    "valve_state_space_3rd",
    "valve_velocity_tf_3rd",
    "valve_velocity_tf_2nd",
    "valve_equivalent_leakage",
    "reduced_state_space",
    "second_order_characteristics",
    "closed_loop_position_tf",
]

Array = NDArray[np.float64]
DIRECTIONS = ("extension", "retraction")


@dataclass(frozen=True)
class _Mech:
    """The quantities both drives share, in thesis units."""

    m: float  # [t]
    b: float  # [N s/mm]
    area_a: float  # [mm^2]
    area_b: float  # [mm^2]
    gamma: float  # Eq. (3.3)
    volume_a: float  # [mm^3]
    volume_b: float  # [mm^3]
    bulk: float  # E [MPa]

    @property
    def alpha(self) -> float:
        """Volume ratio alpha = V_A / V_B, Eq. (3.49)."""
        return self.volume_a / self.volume_b

    @property
    def phi_high(self) -> float:
        """High-frequency dynamic pressure ratio phi = gamma V_B / V_A, Eq. (3.62)/(3.110)."""
        return self.gamma * self.volume_b / self.volume_a


def _mech(params: RigParams, mode: str) -> _Mech:
    circuit = params.pump_circuit if mode == "pump" else params.valve_circuit
    cyl = params.cylinder
    return _Mech(m=params.load.mass_t, b=params.load.viscous_friction_N_s_per_mm,
                 area_a=cyl.area_a_mm2, area_b=cyl.area_b_mm2, gamma=cyl.gamma,
                 volume_a=circuit.volume_a_mm3, volume_b=circuit.volume_b_mm3,
                 bulk=params.oil.bulk_modulus_MPa)


# --------------------------------------------------------------------------- shared
def reduced_state_space(mech: _Mech, flow_gain: float, leakage: float) -> tuple[Array, Array]:
    """The reduced 3rd-order model on ``[x, x_dot, p_L]``, Eqs. (4.11) and (4.22).

    Parameters
    ----------
    mech
        Mechanical and hydraulic quantities of the drive.
    flow_gain
        ``D_P`` [mm^3/rev] (pump) or ``K_u4_ext``/``K_u3_ret`` [mm^3/(s V)] (valve).
    leakage
        Equivalent leakage ``C_Leak`` (3.57) or ``gamma K_p (phi+alpha)/(gamma phi+1)``
        [mm^3/(s MPa)].

    Returns
    -------
    A : (3, 3) ndarray
    B : (3, 1) ndarray
    """
    g2a = mech.gamma ** 2 + mech.alpha
    cap = mech.bulk / (mech.alpha * mech.volume_b)  # E / (alpha V_B) = E / V_A
    A = np.array([[0.0, 1.0, 0.0],
                  [0.0, -mech.b / mech.m, mech.area_b / mech.m],
                  [0.0, -g2a * mech.area_b * cap, -leakage * cap]])
    B = np.array([[0.0], [0.0], [g2a * flow_gain * cap]])
    return A, B


def second_order_characteristics(mech: _Mech, leakage: float) -> tuple[float, float]:
    """Natural frequency [rad/s] and damping ratio of the reduced velocity response.

    Eqs. (3.58)-(3.59) (pump, ``leakage = C_Leak``) and (3.113)-(3.114) (valve).
    """
    g2a = mech.gamma ** 2 + mech.alpha
    avb_e = mech.alpha * mech.volume_b / mech.bulk
    stiff = mech.b * leakage + g2a * mech.area_b ** 2
    omega_n = float(np.sqrt(stiff / (mech.m * avb_e)))
    zeta = float(0.5 * (mech.b * avb_e + mech.m * leakage) / np.sqrt(mech.m * avb_e * stiff))
    return omega_n, zeta


def _second_order_velocity_tf(mech: _Mech, flow_gain: float,
                              leakage: float) -> signal.TransferFunction:
    """V(s)/input of the reduced model, Eqs. (3.56) and (3.111)."""
    from scipy import signal
    g2a = mech.gamma ** 2 + mech.alpha
    avb_e = mech.alpha * mech.volume_b / mech.bulk
    num = [g2a * flow_gain * mech.area_b]
    den = [mech.m * avb_e, mech.b * avb_e + mech.m * leakage,
           mech.b * leakage + g2a * mech.area_b ** 2]
    return signal.TransferFunction(num, den)


def closed_loop_position_tf(A: Array, B: Array, K: Array) -> signal.TransferFunction:
    """X(s)/X_ref(s) with u = -K [x - x_ref, x_dot, p_L], Eqs. (4.24) and (4.45).

    The reference enters through the position gain: ``u = -K x + K_pos x_ref``.
    """
    from scipy import signal
    K = np.atleast_2d(np.asarray(K, dtype=float))
    Acl = A - B @ K
    Bcl = B * K[0, 0]
    C = np.array([[1.0, 0.0, 0.0]])
    num, den = signal.ss2tf(Acl, Bcl, C, np.zeros((1, 1)))
    return signal.TransferFunction(np.trim_zeros(num[0], "f"), den)


# --------------------------------------------------------------------------- pump drive
@dataclass(frozen=True)
class PumpAnalysis:
    """Steady-state and dynamic characteristics of the pump drive (sections 3.2.3-3.2.4).

    All leakage coefficients in mm^3/(s MPa), speeds in rev/s.
    """

    gamma: float  #: area ratio, Eq. (3.3)
    alpha: float  #: volume ratio, Eq. (3.49)
    phi: float  #: dynamic pressure ratio used for the reduction, Eq. (3.62)
    k_ol: float  #: low-frequency pressure ratio K_OL, Eq. (3.61)
    t1: float  #: numerator time constant T1 [s], Eq. (3.61)
    t2: float  #: denominator time constant T2 [s], Eq. (3.61)
    c_leak: float  #: equivalent leakage C_Leak, Eq. (3.57)
    c_aext: float  #: artificial leakage C_Aext making (3.51) exact, Eq. (3.55)
    omega_n: float  #: natural frequency [rad/s], Eq. (3.58)
    zeta: float  #: damping ratio, Eq. (3.59)
    beta: float  #: offset speed ratio n1o/n2o, Eq. (3.37)
    psi: float  #: n2o per MPa of pressure sum [rev/(s MPa)], Eq. (3.39)


def _pump_leakages(params: RigParams) -> tuple[float, float, float]:
    pc = params.pump_circuit
    return (pc.internal_leakage_mm3_per_s_MPa, pc.external_leakage_a_mm3_per_s_MPa,
            pc.external_leakage_b_mm3_per_s_MPa)


def _c_leak(mech: _Mech, ci: float, cea: float, ceb: float, phi: float) -> float:
    """Equivalent leakage coefficient, Eq. (3.57) (``2 gamma phi C_ea``, see errata)."""
    g, a = mech.gamma, mech.alpha
    return ((phi * (2 * g + a) + (a + g)) * ci + phi * 2 * g * cea + a * ceb) / (g * phi + 1)


def pump_analysis(params: RigParams, *, phi: float | None = None) -> PumpAnalysis:
    """Characteristics of the pump drive from the rig parameters.

    Parameters
    ----------
    params
        Rig parameters.
    phi
        Dynamic pressure ratio for the reduction; default ``gamma V_B / V_A`` (3.62).
    """
    mech = _mech(params, "pump")
    ci, cea, ceb = _pump_leakages(params)
    g, a, E = mech.gamma, mech.alpha, mech.bulk
    dp = params.pump_circuit.displacement_mm3_per_rev
    num_leak = (g - 1) * ci + g * ceb  # recurring group of (3.37)-(3.39), (3.52), (3.61)
    den_leak = ci * (2 - g) + 2 * cea
    phi = mech.phi_high if phi is None else float(phi)
    c_leak = _c_leak(mech, ci, cea, ceb, phi)
    omega_n, zeta = second_order_characteristics(mech, c_leak)
    return PumpAnalysis(
        gamma=g, alpha=a, phi=phi,
        k_ol=num_leak / den_leak,
        t1=g * mech.volume_b / (E * num_leak),
        t2=mech.volume_a / (E * den_leak),
        c_leak=c_leak,
        c_aext=mech.volume_a / (g * mech.volume_b) * num_leak - ci * (2 - g) - 2 * cea,
        omega_n=omega_n, zeta=zeta,
        beta=-(ci + 2 * cea + g * ceb) / num_leak,
        psi=-num_leak / (dp * (g + 1)),
    )


def pump_offset_speeds(params: RigParams, p_sum: float, *,
                       p_static: float = 0.0) -> tuple[float, float]:
    """Offset speeds (n1o, n2o) [rev/s] that hold the pressure sum at rest.

    Eqs. (3.32) and (3.36); with ``p_static = 0`` they reduce to ``n2o = Psi p_sum``
    (3.38) and ``n1o = beta n2o`` (3.37).

    Parameters
    ----------
    p_sum
        Desired sum of the chamber pressures [MPa], Eq. (3.26).
    p_static
        Static load pressure p_Ls = m g / A_B [MPa], Eq. (3.25).
    """
    ci, cea, ceb = _pump_leakages(params)
    g = params.cylinder.gamma
    dp = params.pump_circuit.displacement_mm3_per_rev
    n2o = (-((g - 1) * ci + g * ceb) * p_sum + (2 * ci + ceb) * p_static) / (dp * (g + 1))
    n1o = ((2 * cea + g * ceb + ci) * p_sum + (ci + 2 * cea - ceb) * p_static) / (dp * (g + 1))
    return n1o, n2o


def pump_steady_pressures(p_sum: float, gamma: float,
                          p_static: float = 0.0) -> tuple[float, float]:
    """Steady chamber pressures (p_A, p_B) [MPa] for a pressure sum, Eqs. (3.27)-(3.28)."""
    return (p_sum + p_static) / (gamma + 1), (gamma * p_sum - p_static) / (gamma + 1)


def pump_state_space_4th(params: RigParams, *, inputs: str = "thesis") -> tuple[Array, Array]:
    """The 4th-order pump model, Eq. (4.5): states [x, x_dot, p_A, p_B].

    Parameters
    ----------
    inputs
        ``"thesis"``: inputs ``[n2, p_sum]`` as (4.4)-(4.5), the pump law's dynamic speed
        of pump 2 and the pressure-sum set point (with n1 = (gamma-1) n2 (3.4) and the
        offsets n2o = Psi p_sum, n1o = beta n2o (3.37)-(3.39) folded in).
        ``"speeds"``: inputs ``[n1, n2]``, the total speeds of both pumps [rev/s], the
        same continuity equations (3.41), (3.43) before the pump law is substituted —
        what an estimator on a rig, which knows the speeds it commands, uses.

    The chamber volumes are constant (those at the initial position); the static load
    (gravity) is not part of it, as in the thesis ("not included in the dynamic
    analysis", 3.2.2.3).

    Returns
    -------
    A : (4, 4) ndarray
    B : (4, 2) ndarray
    """
    mech = _mech(params, "pump")
    ci, cea, ceb = _pump_leakages(params)
    dp = params.pump_circuit.displacement_mm3_per_rev
    g, E, va, vb, ab, m = mech.gamma, mech.bulk, mech.volume_a, mech.volume_b, mech.area_b, mech.m
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -mech.b / m, g * ab / m, -ab / m],
        [0.0, -g * ab * E / va, -(2 * ci + 2 * cea) * E / va, ci * E / va],
        [0.0, ab * E / vb, ci * E / vb, -(ci + ceb) * E / vb],
    ])
    # (3.43): both pumps deliver into A; (3.41): pump 2 draws from B
    B_speeds = np.array([[0.0, 0.0], [0.0, 0.0], [dp * E / va, dp * E / va], [0.0, -dp * E / vb]])
    if inputs == "speeds":
        return A, B_speeds
    if inputs != "thesis":
        raise ParameterError(f"inputs = {inputs!r} is not allowed (allowed: thesis, speeds)")
    an = pump_analysis(params)
    # [n1, n2] = T [n2_dynamic, p_sum]; gives (4.5)'s B: gamma D_P E / V_A, D_P Psi (beta+1) E/V_A,
    # -D_P E / V_B, -D_P Psi E / V_B (the p_B row divides by V_B, not V_A as (4.3) prints)
    T = np.array([[g - 1.0, an.beta * an.psi], [1.0, an.psi]])
    return A, B_speeds @ T


def pump_state_space_3rd(params: RigParams, *, phi: float | None = None) -> tuple[Array, Array]:
    """The reduced 3rd-order pump model, Eq. (4.11), on [x, x_dot, p_L] with input n2."""
    an = pump_analysis(params, phi=phi)
    return reduced_state_space(_mech(params, "pump"),
                               params.pump_circuit.displacement_mm3_per_rev, an.c_leak)


def pump_velocity_tf_3rd(params: RigParams) -> signal.TransferFunction:
    """V(s)/N2(s) of the full model, Eq. (3.48) [(mm/s)/(rev/s)]."""
    from scipy import signal
    mech = _mech(params, "pump")
    ci, cea, ceb = _pump_leakages(params)
    g, a, E, vb, ab, m, b = (mech.gamma, mech.alpha, mech.bulk, mech.volume_b, mech.area_b,
                             mech.m, mech.b)
    dp = params.pump_circuit.displacement_mm3_per_rev
    lin = (g ** 2 - 2 * g + 2) * ci + g ** 2 * ceb + 2 * cea
    quad = ci ** 2 + 2 * (cea + ceb) * ci + 2 * cea * ceb
    mid = (2 + a) * ci + 2 * cea + a * ceb
    num = [(g ** 2 + a) * vb / E * dp * ab, lin * dp * ab]
    den = [m * a * vb ** 2 / E ** 2,
           m * mid * vb / E + b * a * vb ** 2 / E ** 2,
           m * quad + b * mid * vb / E + (g ** 2 + a) * vb / E * ab ** 2,
           b * quad + lin * ab ** 2]
    return signal.TransferFunction(num, den)


def pump_velocity_tf_2nd(params: RigParams, *, phi: float | None = None) -> signal.TransferFunction:
    """V(s)/N2(s) of the reduced model, Eq. (3.56)."""
    an = pump_analysis(params, phi=phi)
    return _second_order_velocity_tf(_mech(params, "pump"),
                                     params.pump_circuit.displacement_mm3_per_rev, an.c_leak)


def pump_pressure_ratio_tf(params: RigParams) -> signal.TransferFunction:
    """P_A(s)/P_B(s) of the dynamic pressure changes, Eq. (3.60): -K (T1 s + 1)/(T2 s + 1)."""
    from scipy import signal
    an = pump_analysis(params)
    return signal.TransferFunction([-an.k_ol * an.t1, -an.k_ol], [an.t2, 1.0])


# --------------------------------------------------------------------------- valve drive
@dataclass(frozen=True)
class ValveCoefficients:
    """Linearised valve coefficients at a supply pressure and spool position (3.3.3).

    Flow gains ``k_u*`` in mm^3/(s V), pressure gains ``k_p*`` in mm^3/(s MPa).
    """

    supply_pressure: float  #: p_s [MPa]
    spool_position: float  #: u_o [V]
    pa_ext: float  #: p_A_ss_ext, Eq. (3.79) [MPa]
    pb_ext: float  #: p_B_ss_ext, Eq. (3.80) [MPa]
    pa_ret: float  #: p_A_ss_ret, Eq. (3.81) [MPa]
    pb_ret: float  #: p_B_ss_ret, Eq. (3.82) [MPa]
    ku2_ext: float  #: Eq. (3.84)
    kp2_ext: float  #: Eq. (3.85)
    ku4_ext: float  #: Eq. (3.87)
    kp4_ext: float  #: Eq. (3.88)
    ku3_ret: float  #: Eq. (3.92)
    kp3_ret: float  #: Eq. (3.93)
    ku1_ret: float  #: Eq. (3.95)
    kp1_ret: float  #: Eq. (3.96)

    def gains(self, direction: str) -> tuple[float, float]:
        """(flow gain, pressure gain) of the reduced model, Eq. (3.112)."""
        if direction == "extension":
            return self.ku4_ext, self.kp2_ext
        if direction == "retraction":
            return self.ku3_ret, self.kp1_ret
        raise ParameterError(f"direction = {direction!r} is not allowed "
                             f"(allowed: {', '.join(DIRECTIONS)})")


def valve_steady_pressures(supply_pressure: float, gamma: float) -> tuple[float, float, float, float]:
    """Steady chamber pressures at zero load, Eqs. (3.79)-(3.82).

    Returns
    -------
    (p_A_ext, p_B_ext, p_A_ret, p_B_ret) [MPa]
    """
    d = gamma ** 3 + 1
    ps = supply_pressure
    return ps / d, gamma * ps / d, gamma ** 2 * ps / d, gamma ** 3 * ps / d


def valve_coefficients(params: RigParams, supply_pressure: float,
                       spool_position: float) -> ValveCoefficients:
    """Linearised coefficients of the four orifices, Eqs. (3.84)-(3.96).

    Parameters
    ----------
    supply_pressure
        p_s [MPa], > 0.
    spool_position
        u_o [V], >= 0: the magnitude of the spool command the pressure gains are
        linearised at (the thesis uses 0.1 V).
    """
    if not supply_pressure > 0:
        raise ParameterError(f"supply_pressure = {supply_pressure!r} MPa is out of range "
                             f"(allowed: > 0)")
    if not spool_position >= 0:
        raise ParameterError(f"spool_position = {spool_position!r} V is out of range "
                             f"(allowed: >= 0, the magnitude of the spool command)")
    kv = params.valve_circuit.flow_gain_mm3_per_s_V_sqrtMPa
    g = params.cylinder.gamma
    pa_e, pb_e, pa_r, pb_r = valve_steady_pressures(supply_pressure, g)
    ps, u0 = supply_pressure, spool_position
    # Each orifice q = K_v u sqrt(dp): dq/du = K_v sqrt(dp), |dq/dp| = K_v u_o / (2 sqrt(dp)).
    dp2, dp4, dp3, dp1 = ps - pa_e, pb_e, ps - pb_r, pa_r
    return ValveCoefficients(
        supply_pressure=ps, spool_position=u0,
        pa_ext=pa_e, pb_ext=pb_e, pa_ret=pa_r, pb_ret=pb_r,
        ku2_ext=kv * np.sqrt(dp2), kp2_ext=kv * u0 / (2 * np.sqrt(dp2)),
        ku4_ext=kv * np.sqrt(dp4), kp4_ext=kv * u0 / (2 * np.sqrt(dp4)),
        ku3_ret=kv * np.sqrt(dp3), kp3_ret=kv * u0 / (2 * np.sqrt(dp3)),
        ku1_ret=kv * np.sqrt(dp1), kp1_ret=kv * u0 / (2 * np.sqrt(dp1)),
    )


def valve_equivalent_leakage(mech_gamma: float, alpha: float, phi: float, kp: float) -> float:
    """Equivalent leakage of the reduced valve model: gamma K_p (phi+alpha)/(gamma phi+1), (4.21)."""
    return mech_gamma * kp * (phi + alpha) / (mech_gamma * phi + 1)


def valve_state_space_4th(params: RigParams, supply_pressure: float, spool_position: float,
                          direction: str) -> tuple[Array, Array]:
    """The linearised 4th-order valve model, Eq. (4.16), input u [V].

    For retraction the replacements of (3.112) apply: K_p2_ext -> K_p1_ret,
    K_u4_ext -> K_u3_ret (with (3.89)-(3.90) and (3.97)-(3.98) relating the orifices).
    """
    mech = _mech(params, "valve")
    ku, kp = valve_coefficients(params, supply_pressure, spool_position).gains(direction)
    g, E, va, vb, ab, m = mech.gamma, mech.bulk, mech.volume_a, mech.volume_b, mech.area_b, mech.m
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [0.0, -mech.b / m, g * ab / m, -ab / m],
        [0.0, -g * ab * E / va, -kp * E / va, 0.0],
        [0.0, ab * E / vb, 0.0, -g * kp * E / vb],
    ])
    B = np.array([[0.0], [0.0], [g * ku * E / va], [-ku * E / vb]])
    return A, B


def valve_state_space_3rd(params: RigParams, supply_pressure: float, spool_position: float,
                          direction: str, *, phi: float | None = None) -> tuple[Array, Array]:
    """The reduced 3rd-order valve model, Eq. (4.22) (extension) / (4.47) (retraction)."""
    mech = _mech(params, "valve")
    ku, kp = valve_coefficients(params, supply_pressure, spool_position).gains(direction)
    phi = mech.phi_high if phi is None else float(phi)
    return reduced_state_space(mech, ku, valve_equivalent_leakage(mech.gamma, mech.alpha, phi, kp))


def valve_velocity_tf_3rd(params: RigParams, supply_pressure: float, spool_position: float,
                          direction: str) -> signal.TransferFunction:
    """V(s)/U(s) of the linearised full model, Eq. (3.104) [(mm/s)/V]."""
    from scipy import signal
    mech = _mech(params, "valve")
    ku, kp = valve_coefficients(params, supply_pressure, spool_position).gains(direction)
    g, a, E, vb, ab, m, b = (mech.gamma, mech.alpha, mech.bulk, mech.volume_b, mech.area_b,
                             mech.m, mech.b)
    num = [ku * ab * (g ** 2 + a) * vb / E, ku * ab * (g ** 3 + 1) * kp]
    den = [m * a * vb ** 2 / E ** 2,
           m * kp * vb / E * (g * a + 1) + b * a * vb ** 2 / E ** 2,
           m * g * kp ** 2 + b * kp * vb / E * (g * a + 1) + (g ** 2 + a) * vb / E * ab ** 2,
           b * g * kp ** 2 + (g ** 3 + 1) * kp * ab ** 2]
    return signal.TransferFunction(num, den)


def valve_velocity_tf_2nd(params: RigParams, supply_pressure: float, spool_position: float,
                          direction: str, *, phi: float | None = None) -> signal.TransferFunction:
    """V(s)/U(s) of the reduced model, Eq. (3.111)."""
    mech = _mech(params, "valve")
    ku, kp = valve_coefficients(params, supply_pressure, spool_position).gains(direction)
    phi = mech.phi_high if phi is None else float(phi)
    return _second_order_velocity_tf(mech, ku,
                                     valve_equivalent_leakage(mech.gamma, mech.alpha, phi, kp))


def valve_characteristics(params: RigParams, supply_pressure: float, spool_position: float,
                          direction: str, *, phi: float | None = None) -> tuple[float, float]:
    """(omega_n [rad/s], zeta) of the reduced valve model, Eqs. (3.113)-(3.114)."""
    mech = _mech(params, "valve")
    ku, kp = valve_coefficients(params, supply_pressure, spool_position).gains(direction)
    phi = mech.phi_high if phi is None else float(phi)
    return second_order_characteristics(
        mech, valve_equivalent_leakage(mech.gamma, mech.alpha, phi, kp))


def mech_of(params: RigParams, mode: str) -> _Mech:
    """The shared mechanical/hydraulic quantities of a drive (``mode`` pump or valve)."""
    if mode not in ("pump", "valve"):
        raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
    return _mech(params, mode)
