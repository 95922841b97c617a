"""Nonlinear models of both drives, compiled with numba, batched over states.

One right-hand side serves both circuits; they share the load (3.23) and the
chamber continuity with moving volumes (3.18)-(3.19), Figure 3-11, and differ in the
flow sources:

* **pump circuit** (section 3.2): pumps 1 and 2 as speed sources with linear leakage,
  Eqs. (3.15)-(3.17); check valves from the tank into both lines (cavitation guard,
  Figure 3-2), ideal: a line never falls below minus their cracking pressure, the
  check valve supplying whatever flow that takes; optionally (6.3, all off by default)
  the servomotor as a first-order speed lag or a second-order speed loop (natural
  frequency and damping; its two speed rates are extra state columns 7, 8), a speed
  dead band (commands within +- the band do not turn the motor) and leakage that grows
  with the pump speed (each pump's coefficients times ``1 + gain |n| / n_max``).
* **valve circuit** (section 3.3): the four orifices of a zero-lapped valve, Eq. (3.66),
  each ``q = K_v u sqrt(dp)`` with the sign of the pressure drop (flow may reverse) and
  a laminar region below ``laminar_transition_MPa`` that keeps the square root's slope
  finite at zero drop; the supply is a line volume fed by the two pumps at constant
  speed and held by a relief valve (Figure 3-2); optionally 2nd-order spool dynamics
  (about 70 Hz, Figure 3-3).

Both have stroke end stops (stiff contact spring-damper) and optional Coulomb/Stribeck
friction with a Karnopp stick band (the stick-slip of 5.1.2). Pressures in the valve
circuit do not fall below the vapour pressure (``P_MIN``, gauge).

State rows have ``N_STATES`` entries, in the thesis' units (mm, mm/s, MPa, rev/s, V)::

    0 x [mm]   1 x_dot [mm/s]   2 p_A [MPa]   3 p_B [MPa]   4 p_s [MPa] (valve supply)
    5, 6  pump circuit: actual speeds n1, n2 [rev/s]; valve circuit: spool [V], spool rate [V/s]
    7, 8  only with the second-order servomotor speed loop on: the speeds' rates [rev/s^2]

Inputs are ``U = [n1_cmd, n2_cmd]`` [rev/s] (pump) or ``[u_cmd [V], n_supply [rev/s]]``
(valve), shared by all rows of a batch. :func:`rig_rhs` takes ``X`` of shape
``(N, N_STATES)`` — the unscented Kalman filter passes all its sigma points at once.
"""

from __future__ import annotations

import math
from typing import NamedTuple, TypeVar

import numpy as np
from numba import njit
from numpy.typing import NDArray

from hydro_msgs_py.units import MM_PER_M, TWO_PI
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = [
    "PUMP",
    "VALVE",
    "N_STATES",
    "P_MIN",
    "ModelCoefficients",
    "model_coefficients",
    "rig_rhs",
    "rig_step",
    "rig_step_packed",
    "pack_coefficients",
    "unpack_coefficients",
    "make_workspace",
    "state_columns",
    "orifice_flows",
    "pump_flows",
    "pump_leakage_flows",
    "leakage_speed_factor",
    "supply_flows",
    "stable_substeps",
]

PUMP = 0
VALVE = 1
N_STATES = 7
P_MIN = -0.1  # vapour pressure, gauge [MPa]
STICK_TIME_CONSTANT = 0.002  # [s] velocity decay inside the Karnopp stick band

Array = NDArray[np.float64]
P = TypeVar("P", float, Array)  # a pressure [MPa] or a record of them


class ModelCoefficients(NamedTuple):
    """Everything the compiled right-hand side needs, in thesis units (mm, t, s, MPa)."""

    circuit: int  #: PUMP or VALVE
    area_a: float  #: A_A [mm^2]
    area_b: float  #: A_B [mm^2]
    x0: float  #: position at which the volumes are given [mm]
    stroke: float  #: [mm]
    volume_a0: float  #: V_A at x0 [mm^3]
    volume_b0: float  #: V_B at x0 [mm^3]
    bulk: float  #: E [MPa]
    mass: float  #: m [t]
    viscous: float  #: b [N s/mm]
    gravity: float  #: g along the rod [mm/s^2]
    coulomb: float  #: F_c [N]
    static: float  #: F_s [N]
    stribeck_v: float  #: [mm/s]
    stick_v: float  #: [mm/s]
    friction: int  #: 1 = Coulomb/Stribeck/Karnopp friction on
    stop_k: float  #: end stop stiffness [N/mm]
    stop_c: float  #: end stop damping [N s/mm]
    displacement: float  #: D_P [mm^3/rev]
    c_i: float  #: [mm^3/(s MPa)]
    c_ea: float
    c_eb: float
    motor_tau: float  #: servomotor lag [s], 0 = ideal
    dead_band: float  #: servomotor speed dead band [rev/s], 0 = none
    leak_speed: float  #: leakage speed gain [-], 0 = leakage independent of speed
    max_speed: float  #: [rev/s]
    check_crack: float  #: check valve cracking pressure [MPa]
    kv: float  #: K_v [mm^3/(s V sqrt(MPa))]
    laminar_dp: float  #: [MPa]
    max_spool: float  #: [V]
    spool_omega: float  #: [rad/s], 0 = ideal
    spool_zeta: float
    relief_crack: float  #: relief valve cracking pressure [MPa]
    relief_k: float  #: [mm^3/(s MPa)]
    supply_speed: float  #: nominal supply pump speed [rev/s]
    supply_pressure: float  #: set pressure [MPa]; the held value when not dynamic
    supply_volume: float  #: [mm^3]
    supply_dynamic: int  #: 1 = supply pressure is a state; 0 = held at supply_pressure
    motor_omega: float = 0.0  #: second-order servomotor speed loop [rad/s], 0 = off
    motor_zeta: float = 0.7  #: its damping ratio


def model_coefficients(params: RigParams, mode: str, *, supply_dynamic: bool = True,
                       ideal_actuators: bool = False,
                       with_friction: bool = True) -> ModelCoefficients:
    """Coefficients of the nonlinear model of one drive.

    Parameters
    ----------
    params
        Rig parameters.
    mode
        ``"pump"`` or ``"valve"``.
    supply_dynamic
        Valve circuit only: integrate the supply pressure (relief valve supply); with
        ``False`` it is held at the relief pressure (the thesis' assumption; the
        unscented Kalman filter uses this).
    ideal_actuators
        Ignore the servomotor lag and spool dynamics even if the parameters set them.
    with_friction
        Include Coulomb/Stribeck friction when the parameters set it.
    """
    if mode not in ("pump", "valve"):
        raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
    cyl, load, pc, vc = params.cylinder, params.load, params.pump_circuit, params.valve_circuit
    circuit = pc if mode == "pump" else vc
    # The relief valve holds its set pressure while the whole supply delivery passes it.
    supply_speed = vc.supply_pump_speed_rev_s
    delivery = 2.0 * (pc.displacement_mm3_per_rev * supply_speed
                      - (pc.internal_leakage_mm3_per_s_MPa + pc.external_leakage_a_mm3_per_s_MPa)
                      * vc.relief_pressure_MPa)
    relief_crack = vc.relief_pressure_MPa - delivery / vc.relief_conductance_mm3_per_s_MPa
    if mode == "valve" and supply_dynamic and relief_crack < 0:
        raise ParameterError(
            f"valve_circuit.relief_conductance_mm3_per_s_MPa = "
            f"{vc.relief_conductance_mm3_per_s_MPa!r} is too small for the supply flow "
            f"{delivery:.0f} mm^3/s at valve_circuit.relief_pressure_MPa (allowed: > "
            f"{delivery / vc.relief_pressure_MPa:.0f})")
    return ModelCoefficients(
        circuit=PUMP if mode == "pump" else VALVE,
        area_a=cyl.area_a_mm2, area_b=cyl.area_b_mm2, x0=cyl.initial_position_mm,
        stroke=cyl.stroke_mm, volume_a0=circuit.volume_a_mm3, volume_b0=circuit.volume_b_mm3,
        bulk=params.oil.bulk_modulus_MPa, mass=load.mass_t,
        viscous=load.viscous_friction_N_s_per_mm, gravity=load.gravity_m_per_s2 * MM_PER_M,
        coulomb=load.coulomb_friction_N,
        static=max(load.static_friction_N, load.coulomb_friction_N),
        stribeck_v=load.stribeck_velocity_mm_per_s, stick_v=load.stick_velocity_mm_per_s,
        friction=int(with_friction and load.friction_enabled),
        stop_k=cyl.end_stop_stiffness_N_per_mm, stop_c=cyl.end_stop_damping_N_s_per_mm,
        displacement=pc.displacement_mm3_per_rev, c_i=pc.internal_leakage_mm3_per_s_MPa,
        c_ea=pc.external_leakage_a_mm3_per_s_MPa, c_eb=pc.external_leakage_b_mm3_per_s_MPa,
        motor_tau=0.0 if ideal_actuators else pc.motor_time_constant_s,
        motor_omega=0.0 if ideal_actuators else TWO_PI * pc.motor_natural_frequency_hz,
        motor_zeta=pc.motor_damping_ratio,
        dead_band=pc.motor_dead_band_rev_s, leak_speed=pc.leakage_speed_gain,
        max_speed=pc.max_speed_rev_s,
        check_crack=pc.check_valve_cracking_MPa,
        kv=vc.flow_gain_mm3_per_s_V_sqrtMPa, laminar_dp=vc.laminar_transition_MPa,
        max_spool=vc.max_command_V,
        spool_omega=0.0 if ideal_actuators else TWO_PI * vc.spool_bandwidth_Hz,
        spool_zeta=vc.spool_damping, relief_crack=relief_crack,
        relief_k=vc.relief_conductance_mm3_per_s_MPa, supply_speed=supply_speed,
        supply_pressure=vc.relief_pressure_MPa,
        supply_volume=vc.supply_volume_mm3, supply_dynamic=int(supply_dynamic),
    )


# --------------------------------------------------------------------------- flows
@njit(cache=True)
def _signed_root(dp: float, laminar_dp: float) -> float:
    """sign(dp) sqrt(|dp|), linear below the laminar transition (same value at it)."""
    if abs(dp) < laminar_dp:
        return dp / math.sqrt(laminar_dp)
    return math.copysign(math.sqrt(abs(dp)), dp)


@njit(cache=True)
def orifice_flows(spool: float, pa: float, pb: float, ps: float,
                  c: ModelCoefficients) -> tuple[float, float, float, float]:
    """Flows of the four orifices (q1, q2, q3, q4) [mm^3/s], Eq. (3.66), tank at 0.

    q2: P -> A and q4: B -> T open for spool > 0; q3: P -> B and q1: A -> T for spool < 0.
    """
    open_pos = max(spool, 0.0)
    open_neg = max(-spool, 0.0)
    q1 = c.kv * open_neg * _signed_root(pa, c.laminar_dp)
    q2 = c.kv * open_pos * _signed_root(ps - pa, c.laminar_dp)
    q3 = c.kv * open_neg * _signed_root(ps - pb, c.laminar_dp)
    q4 = c.kv * open_pos * _signed_root(pb, c.laminar_dp)
    return q1, q2, q3, q4


@njit(cache=True)
def pump_leakage_flows(pa: P, pb: P, c: ModelCoefficients) -> tuple[P, P, P, P]:
    """Leakage flows of the two pumps [mm^3/s], the loss terms of Eqs. (3.15)-(3.17).

    Parameters
    ----------
    pa, pb : float or (N,) ndarray
        Chamber pressures [MPa, gauge] (arrays give arrays: the energy analysis passes
        whole records).
    c : ModelCoefficients
        ``c_i``, ``c_ea``, ``c_eb`` [mm^3/(s MPa)].

    Returns
    -------
    q_i2, q_i1, q_ea, q_eb : float or (N,) ndarray
        Internal leakage of pump 2 from A to B, ``C_i (p_A - p_B)``; of pump 1 from A to
        the tank, ``C_i p_A``; external leakage from the A port of each pump,
        ``C_ea p_A``; from the B port of pump 2, ``C_eb p_B``.
    """
    return c.c_i * (pa - pb), c.c_i * pa, c.c_ea * pa, c.c_eb * pb


@njit(cache=True)
def leakage_speed_factor(n: P, c: ModelCoefficients) -> P:
    """The factor of a pump's leakage coefficients at speed ``n`` [rev/s] (6.3, off by
    default): ``1 + leak_speed |n| / n_max`` (float or (N,) array, as ``n``)."""
    return 1.0 + c.leak_speed * np.abs(n) / c.max_speed


@njit(cache=True)
def pump_flows(pa: float, pb: float, n1: float, n2: float,
               c: ModelCoefficients) -> tuple[float, float]:
    """Flow into chamber A and out of chamber B [mm^3/s], Eqs. (3.15)-(3.17).

    These are the flows of the continuity equations (3.41) (pump 2 draws from B) and
    (3.43) (both pumps deliver into A).
    """
    q_i2, q_i1, q_ea, q_eb = pump_leakage_flows(pa, pb, c)
    if c.leak_speed > 0.0:  # 6.3: leakage that depends on speed (off by default)
        f1 = leakage_speed_factor(n1, c)
        f2 = leakage_speed_factor(n2, c)
        q_p2a = c.displacement * n2 - f2 * (q_i2 + q_ea)
        q_p2b = c.displacement * n2 - f2 * (q_i2 - q_eb)
        q_p1a = c.displacement * n1 - f1 * (q_i1 + q_ea)
        return q_p1a + q_p2a, q_p2b
    q_p2a = c.displacement * n2 - q_i2 - q_ea  # (3.15)
    q_p2b = c.displacement * n2 - q_i2 + q_eb  # (3.16)
    q_p1a = c.displacement * n1 - q_i1 - q_ea  # (3.17)
    return q_p1a + q_p2a, q_p2b


@njit(cache=True)
def supply_flows(ps: float, n_supply: float, c: ModelCoefficients) -> tuple[float, float]:
    """(pump delivery, relief valve flow) of the valve circuit's supply [mm^3/s].

    Two pumps from the tank at speed ``n_supply`` (Eq. (3.17) with the suction at tank
    pressure), and a relief valve opening linearly above its cracking pressure.
    """
    delivery = 2.0 * (c.displacement * n_supply - (c.c_i + c.c_ea) * ps)
    relief = c.relief_k * max(ps - c.relief_crack, 0.0)
    return delivery, relief


@njit(cache=True)
def _acceleration(x: float, v: float, force_hydraulic: float, c: ModelCoefficients) -> float:
    """x_ddot from the load equation (3.23) with end stops and optional friction [mm/s^2]."""
    stop = 0.0
    if x < 0.0:
        stop = max(-c.stop_k * x - c.stop_c * v, 0.0)
    elif x > c.stroke:
        stop = min(-c.stop_k * (x - c.stroke) - c.stop_c * v, 0.0)
    net = force_hydraulic - c.mass * c.gravity - c.viscous * v + stop
    if c.friction == 0:
        return net / c.mass
    if abs(v) < c.stick_v:  # Karnopp: stuck unless the net force exceeds static friction
        if abs(net) <= c.static:
            return -v / STICK_TIME_CONSTANT
        return (net - math.copysign(c.static, net)) / c.mass
    stribeck = c.coulomb + (c.static - c.coulomb) * math.exp(-(v / c.stribeck_v) ** 2)
    return (net - math.copysign(stribeck, v)) / c.mass


@njit(cache=True)
def _dead_band(command: float, band: float) -> float:
    """The speed a servomotor with a dead band runs at: 0 for ``|command| < band``."""
    return 0.0 if abs(command) < band else command


# --------------------------------------------------------------------------- rhs, step
@njit(cache=True)
def rig_rhs(X: Array, U: Array, c: ModelCoefficients, out: Array) -> None:
    """Time derivative of every row of ``X`` (shape (N, N_STATES)) into ``out``."""
    for i in range(X.shape[0]):
        x = X[i, 0]
        v = X[i, 1]
        pa = X[i, 2]
        pb = X[i, 3]
        volume_a = c.volume_a0 + c.area_a * (x - c.x0)  # Figure 3-11
        volume_b = c.volume_b0 - c.area_b * (x - c.x0)
        d5 = 0.0
        d6 = 0.0
        d7 = 0.0
        d8 = 0.0
        dps = 0.0
        if c.circuit == PUMP:
            u1 = U[0]
            u2 = U[1]
            if c.dead_band > 0.0:  # 6.3: the servomotor does not turn within its dead band
                u1 = _dead_band(u1, c.dead_band)
                u2 = _dead_band(u2, c.dead_band)
            if c.motor_omega > 0.0:
                # 6.3: a second-order speed loop, n'' = w^2 (n_cmd - n) - 2 zeta w n';
                # the speeds' rates are columns 7 and 8, which rows have only then
                n1 = X[i, 5]
                n2 = X[i, 6]
                d5 = X[i, 7]
                d6 = X[i, 8]
                d7 = c.motor_omega * (c.motor_omega * (u1 - n1) - 2.0 * c.motor_zeta * d5)
                d8 = c.motor_omega * (c.motor_omega * (u2 - n2) - 2.0 * c.motor_zeta * d6)
            elif c.motor_tau > 0.0:
                n1 = X[i, 5]
                n2 = X[i, 6]
                d5 = (u1 - n1) / c.motor_tau
                d6 = (u2 - n2) / c.motor_tau
            else:
                n1 = u1
                n2 = u2
            q_in_a, q_out_b = pump_flows(pa, pb, n1, n2, c)
        else:
            command = min(max(U[0], -c.max_spool), c.max_spool)
            if c.spool_omega > 0.0:
                spool = X[i, 5]
                d5 = X[i, 6]
                d6 = c.spool_omega * (c.spool_omega * (command - spool)
                                      - 2.0 * c.spool_zeta * X[i, 6])
            else:
                spool = command
            ps = X[i, 4]
            q1, q2, q3, q4 = orifice_flows(spool, pa, pb, ps, c)
            q_in_a = q2 - q1
            q_out_b = q4 - q3
            if c.supply_dynamic == 1:
                delivery, relief = supply_flows(ps, U[1], c)
                dps = c.bulk / c.supply_volume * (delivery - relief - q2 - q3)
        out[i, 0] = v
        out[i, 1] = _acceleration(x, v, c.area_a * pa - c.area_b * pb, c)  # (3.20), (3.23)
        out[i, 2] = c.bulk / volume_a * (q_in_a - c.area_a * v)  # (3.18)
        out[i, 3] = c.bulk / volume_b * (c.area_b * v - q_out_b)  # (3.19)
        out[i, 4] = dps
        out[i, 5] = d5
        out[i, 6] = d6
        if c.motor_omega > 0.0:
            out[i, 7] = d7
            out[i, 8] = d8


@njit(cache=True)
def _hold_algebraic(X: Array, U: Array, c: ModelCoefficients) -> None:
    """Pressure floors; ideal actuators follow their command exactly.

    Pump circuit: the check valves refill a line that would fall below -cracking
    (Figure 3-2). Valve circuit: cavitation holds pressures at the vapour pressure.
    """
    floor = -c.check_crack if c.circuit == PUMP else P_MIN
    for i in range(X.shape[0]):
        X[i, 2] = max(X[i, 2], floor)
        X[i, 3] = max(X[i, 3], floor)
        if c.circuit == PUMP:
            if c.motor_tau == 0.0 and c.motor_omega == 0.0:
                X[i, 5] = _dead_band(U[0], c.dead_band) if c.dead_band > 0.0 else U[0]
                X[i, 6] = _dead_band(U[1], c.dead_band) if c.dead_band > 0.0 else U[1]
        else:
            if c.supply_dynamic == 1:
                X[i, 4] = max(X[i, 4], P_MIN)
            if c.spool_omega == 0.0:
                X[i, 5] = min(max(U[0], -c.max_spool), c.max_spool)
                X[i, 6] = 0.0


@njit(cache=True)
def rig_step(X: Array, U: Array, c: ModelCoefficients, dt: float, substeps: int,
             work: Array) -> None:
    """Advance every row of ``X`` by ``dt`` in place: classical RK4, ``substeps`` steps.

    ``work`` is scratch space of shape (5, N, N_STATES) (see :func:`make_workspace`);
    nothing is allocated here.
    """
    h = dt / substeps
    k1, k2, k3, k4, tmp = work[0], work[1], work[2], work[3], work[4]
    rows, cols = X.shape
    for _ in range(substeps):
        rig_rhs(X, U, c, k1)
        for i in range(rows):
            for j in range(cols):
                tmp[i, j] = X[i, j] + 0.5 * h * k1[i, j]
        rig_rhs(tmp, U, c, k2)
        for i in range(rows):
            for j in range(cols):
                tmp[i, j] = X[i, j] + 0.5 * h * k2[i, j]
        rig_rhs(tmp, U, c, k3)
        for i in range(rows):
            for j in range(cols):
                tmp[i, j] = X[i, j] + h * k3[i, j]
        rig_rhs(tmp, U, c, k4)
        for i in range(rows):
            for j in range(cols):
                X[i, j] += h / 6.0 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
        _hold_algebraic(X, U, c)


def pack_coefficients(c: ModelCoefficients) -> Array:
    """The model's coefficients as a float array, in the order of ``ModelCoefficients``:
    what a compiled function takes instead of the named tuple, whose unboxing costs
    about 3 us a call (numba types every field at each call)."""
    return np.array([float(v) for v in c])


@njit(cache=True)
def unpack_coefficients(a: Array) -> ModelCoefficients:
    """The inverse of :func:`pack_coefficients` (inside compiled code)."""
    # positional, in the order of ModelCoefficients' fields (the int fields: circuit,
    # friction, supply_dynamic); tests/hydro_estimator/test_compiled_filters.py checks the
    # round trip, so a field added to the model without a slot here fails there
    return ModelCoefficients(
        int(a[0]), a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10], a[11], a[12],
        a[13], a[14], int(a[15]), a[16], a[17], a[18], a[19], a[20], a[21], a[22], a[23],
        a[24], a[25], a[26], a[27], a[28], a[29], a[30], a[31], a[32], a[33], a[34], a[35],
        a[36], int(a[37]), a[38], a[39])


@njit(cache=True)
def rig_step_packed(X: Array, U: Array, packed: Array, dt: float, substeps: int,
                    work: Array) -> None:
    """:func:`rig_step` with the coefficients packed (:func:`pack_coefficients`): the
    same result, without typing the named tuple at each call."""
    rig_step(X, U, unpack_coefficients(packed), dt, substeps, work)


def make_workspace(rows: int, columns: int = N_STATES) -> Array:
    """Scratch space for :func:`rig_step` on a batch of ``rows`` states of ``columns``
    entries (:func:`state_columns`)."""
    return np.zeros((5, rows, columns))


def state_columns(c: ModelCoefficients) -> int:
    """Entries of a state row for ``c``: ``N_STATES``, and two more (the pump speeds'
    rates) with the second-order servomotor speed loop on."""
    return N_STATES + 2 if c.motor_omega > 0.0 else N_STATES


def stable_substeps(c: ModelCoefficients, dt: float, *, minimum: int = 4) -> int:
    """RK4 sub-steps per ``dt`` that keep the stiffest element of the model stable.

    Estimates the fastest eigenvalue among the hydraulic stiffness at the smallest
    chamber volume, the end stops, the check valves, the orifices in their laminar
    region at full opening, the relief valve, leakage and the spool/motor dynamics, keeping
    ``|lambda h|`` below 2 (RK4 is stable to about 2.8 on both axes).
    """
    v_min = min(c.volume_a0 - c.area_a * c.x0, c.volume_b0 - c.area_b * (c.stroke - c.x0))
    rates = [
        math.sqrt(c.bulk * (c.area_a ** 2 + c.area_b ** 2) / (v_min * c.mass)),
        math.sqrt(c.stop_k / c.mass) + c.stop_c / c.mass,
        1.0 / STICK_TIME_CONSTANT,
    ]
    if c.circuit == PUMP:
        rates.append(c.bulk * (2 * c.c_i + 2 * c.c_ea) / v_min)
        if c.motor_tau > 0:
            rates.append(1.0 / c.motor_tau)
        if c.motor_omega > 0:
            rates.append(c.motor_omega * (c.motor_zeta + math.sqrt(abs(c.motor_zeta ** 2 - 1))))
    else:
        rates.append(c.bulk * c.kv * c.max_spool / (math.sqrt(c.laminar_dp) * v_min))
        if c.supply_dynamic:
            rates.append(c.bulk * (c.relief_k + 2 * (c.c_i + c.c_ea)) / c.supply_volume)
        if c.spool_omega > 0:
            rates.append(c.spool_omega * (c.spool_zeta + math.sqrt(abs(c.spool_zeta ** 2 - 1))))
    return max(minimum, int(math.ceil(dt * max(rates) / 2.0)))
