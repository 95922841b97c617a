"""Energy of both drives: where the power goes, in W and J.

Pump drive (section 3.2, Figures 3-5/3-6)
    Each pump's hydraulic power is its theoretical flow ``D_P n`` (3.9) times the
    pressure rise from its inlet to its outlet, four-quadrant: pump 2 takes oil from
    chamber B to chamber A, ``P2 = (p_A - p_B) D_P n2``; pump 1 from the tank (0 bar)
    to chamber A, ``P1 = p_A D_P n1``. Positive power is pumping, negative is motoring
    (the load drives the pump and the servo drive takes the power back; 6.3 notes it
    is burnt in the drive's resistors). The leakage loss is each leakage flow of the
    model, :func:`hydro_plant.model.pump_leakage_flows` ((3.15)-(3.17)), times the
    pressure drop across it: ``C_i p_A^2 + C_i (p_A - p_B)^2 + 2 C_ea p_A^2 + C_eb p_B^2``,
    with the coefficients of the parameter set (a model figure, not a measurement);
    with ``leakage_speed_gain`` on (6.3) each pump's terms times its
    :func:`hydro_plant.model.leakage_speed_factor`, as the model's flows have them.
Valve drive (section 3.3, the losses of section 2.1)
    The supply pumps deliver ``Q`` at ``p_s`` (input ``p_s Q``); the excess flow goes
    over the relief valve (loss ``p_s q_relief``, area 2 of Figure 2-4); the four
    metering orifices throttle (loss ``q2 (p_s - p_A) + q4 p_B + q3 (p_s - p_B) + q1 p_A``,
    area 3; each term is >= 0 as flow follows the pressure drop). The flows are those of
    the model, :func:`hydro_plant.model.orifice_flows` and
    :func:`hydro_plant.model.supply_flows`, evaluated sample by sample.
Both
    The mechanical power to the load is ``f_L v`` with ``f_L = A_A p_A - A_B p_B``
    (3.20); its positive part is the useful output, and the efficiency is useful
    output energy over input energy. The power stored by compressing the oil,
    ``sum p_i (V_i / E) dp_i/dt`` over the chambers (3.18)-(3.19) (and the valve supply
    line), closes the balance ``input = load + losses + storage``; ``balance_residual_J``
    is what is left (integration error, check valves, end stops, a mismatched model).

:func:`constant_pressure_valve_limit` is the theoretical best of a constant-pressure
valve circuit (2.5)-(2.12): 38.5 % of the supplied power at the load.

Units: inputs SI as recorded (Pa gauge, rad/s, m/s, m, V); powers in W, energies in J.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import integrate, optimize

from hydro_analysis._checks import optional_signal, positive, readonly, series_or_scalar, signals
from hydro_msgs_py.units import (
    M2_PER_MM2,
    M3_PER_MM3,
    W_PER_MPA_MM3_S,
    m_to_mm,
    mpa_to_pa,
    pa_to_mpa,
    rad_s_to_rev_s,
)
from hydro_plant.errors import HydroError
from hydro_plant.model import (
    leakage_speed_factor,
    model_coefficients,
    orifice_flows,
    pump_leakage_flows,
    supply_flows,
)
from hydro_plant.params import RigParams

__all__ = ["PumpEnergy", "ValveEnergy", "ValveCircuitLimit", "pump_energy", "valve_energy",
           "constant_pressure_valve_limit"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PumpEnergy:
    """Power and energy of the pump drive.

    Attributes
    ----------
    power_1_W, power_2_W, total_power_W : (N,) ndarray
        Hydraulic power of pump 1, pump 2 and their sum [W] (negative: motoring).
    load_power_W : (N,) ndarray
        ``f_L v`` [W].
    leakage_power_W : (N,) ndarray
        Leakage loss of both pumps with the parameters' coefficients [W].
    storage_power_W : (N,) ndarray
        Power stored by compressing the oil in both chambers [W].
    energy_1_J, energy_2_J, energy_J : float
        Net energies (motoring counted negative) [J].
    positive_energy_1_J, positive_energy_2_J, positive_energy_J : float
        Pumping-only energies [J]; the total is the sum of the pumps' (a motoring pump's
        power is not credited to the other).
    load_energy_J : float
        Net mechanical energy to the load [J].
    useful_energy_J : float
        Energy of the positive part of ``f_L v`` [J].
    leakage_loss_J, storage_J : float
        Integrals of the leakage and storage powers [J].
    efficiency : float
        ``useful_energy_J / positive_energy_J`` (NaN without pumping).
    balance_residual_J : float
        ``energy_J - load_energy_J - leakage_loss_J - storage_J`` [J].
    """

    power_1_W: Array
    power_2_W: Array
    total_power_W: Array
    load_power_W: Array
    leakage_power_W: Array
    storage_power_W: Array
    energy_1_J: float
    energy_2_J: float
    energy_J: float
    positive_energy_1_J: float
    positive_energy_2_J: float
    positive_energy_J: float
    load_energy_J: float
    useful_energy_J: float
    leakage_loss_J: float
    storage_J: float
    efficiency: float
    balance_residual_J: float


@dataclass(frozen=True)
class ValveEnergy:
    """Power and energy of the valve drive.

    Attributes
    ----------
    input_power_W : (N,) ndarray
        ``p_s Q`` of the supply pumps' delivery [W].
    relief_power_W : (N,) ndarray
        ``p_s q_relief`` [W].
    metering_power_W : (N,) ndarray
        Throttling loss of the four orifices [W].
    load_power_W : (N,) ndarray
        ``f_L v`` [W].
    storage_power_W : (N,) ndarray
        Power stored by compressing the oil in the chambers and the supply line [W].
    input_energy_J, relief_loss_J, metering_loss_J, load_energy_J, storage_J : float
        Integrals of the above [J].
    useful_energy_J : float
        Energy of the positive part of ``f_L v`` [J].
    efficiency : float
        ``useful_energy_J / input_energy_J`` (NaN without input).
    balance_residual_J : float
        ``input - relief - metering - load - storage`` [J].
    """

    input_power_W: Array
    relief_power_W: Array
    metering_power_W: Array
    load_power_W: Array
    storage_power_W: Array
    input_energy_J: float
    relief_loss_J: float
    metering_loss_J: float
    load_energy_J: float
    useful_energy_J: float
    storage_J: float
    efficiency: float
    balance_residual_J: float


@dataclass(frozen=True)
class ValveCircuitLimit:
    """Best operating point of a constant-pressure valve circuit, section 2.1.

    All values are non-dimensional: flows per maximum (pump) flow, pressures per
    supply pressure, powers per supplied power ``p_s q_max``.

    Attributes
    ----------
    flow : float
        Load flow at maximum load power, Eq. (2.8) (``sqrt(1/3)`` at full opening).
    pressure : float
        Load pressure there, Eq. (2.9) (2/3).
    power : float
        Maximum load power = efficiency, Eq. (2.10) (0.385).
    relief_loss : float
        Loss at the relief valve, Eq. (2.11) (0.423).
    metering_loss : float
        Loss across the metering orifices, Eq. (2.12) (0.192).
    opening : float
        The valve opening ``lambda`` the point is for, Eq. (2.4).
    """

    flow: float
    pressure: float
    power: float
    relief_loss: float
    metering_loss: float
    opening: float


def _integral(power: Array, fs: float) -> float:
    return float(integrate.trapezoid(power, dx=1.0 / fs))


def _positive_integral(power: Array, fs: float) -> float:
    return _integral(np.maximum(power, 0.0), fs)


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else math.nan


def _storage_power(pressures_pa: list[Array], volumes_m3: list[Array], bulk_pa: float,
                   fs: float) -> Array:
    """``sum p_i V_i / E dp_i/dt`` [W] ((3.18)-(3.19): the compressibility flow times p)."""
    total = np.zeros_like(pressures_pa[0])
    for p, v in zip(pressures_pa, volumes_m3, strict=True):
        total += p * v / bulk_pa * np.gradient(p, 1.0 / fs)
    return total


def _chamber_volumes(params: RigParams, mode: str, position: Array | None,
                     n: int) -> tuple[Array, Array]:
    """V_A, V_B [m^3] at the recorded position (Figure 3-11), or at x_in without one."""
    cyl = params.cylinder
    circuit = params.pump_circuit if mode == "pump" else params.valve_circuit
    shift = np.zeros(n) if position is None else m_to_mm(position) - cyl.initial_position_mm
    v_a = (circuit.volume_a_mm3 + cyl.area_a_mm2 * shift) * M3_PER_MM3
    v_b = (circuit.volume_b_mm3 - cyl.area_b_mm2 * shift) * M3_PER_MM3
    return v_a, v_b


def _load_power(params: RigParams, pa: Array, pb: Array, v: Array) -> Array:
    cyl = params.cylinder
    # (3.20): f_L = A_A p_A - A_B p_B   [m^2 Pa = N], times v [m/s] -> W
    return (cyl.area_a_mm2 * M2_PER_MM2 * pa - cyl.area_b_mm2 * M2_PER_MM2 * pb) * v


def pump_energy(p_a: ArrayLike, p_b: ArrayLike, n1: ArrayLike, n2: ArrayLike,
                velocity: ArrayLike, *, params: RigParams | None = None, fs: float = 1000.0,
                position: ArrayLike | None = None) -> PumpEnergy:
    """Power and energy of the two pumps, of the load and of the losses (pump drive).

    Parameters
    ----------
    p_a, p_b : (N,) array_like
        Chamber pressures [Pa, gauge].
    n1, n2 : (N,) array_like
        Pump speeds [rad/s], counter-clockwise positive (Figure 3-5).
    velocity : (N,) array_like
        Piston velocity [m/s], positive = extension.
    params
        Rig parameters: ``D_P``, leakage coefficients, chamber volumes, areas, ``E``;
        default :class:`~hydro_plant.params.RigParams`.
    fs
        Sampling rate [Hz].
    position : (N,) array_like, optional
        Piston position [m] for the chamber volumes of the storage term (default: the
        volumes at the initial position).

    Returns
    -------
    PumpEnergy
    """
    params = params or RigParams()
    fs = positive("fs", fs, unit="Hz")
    pa, pb, w1, w2, v = signals({"p_a": p_a, "p_b": p_b, "n1": n1, "n2": n2,
                                 "velocity": velocity}, min_length=2)
    x = optional_signal("position", position, v.size)
    pc = params.pump_circuit
    dp = pc.displacement_mm3_per_rev * M3_PER_MM3  # [m^3/rev]
    q1 = rad_s_to_rev_s(dp * w1)  # theoretical flows D_P n, (3.9) [m^3/s]
    q2 = rad_s_to_rev_s(dp * w2)
    power_1 = pa * q1  # pump 1: tank (0) -> chamber A
    power_2 = (pa - pb) * q2  # pump 2: chamber B (inlet) -> chamber A (outlet)
    total = power_1 + power_2
    # (3.15)-(3.17): each leakage flow of the model [mm^3/s] times the drop across it [MPa]:
    # pump 2 A -> B, pump 1 A -> tank, both pumps' A ports and pump 2's B port -> tank.
    pa_m, pb_m = pa_to_mpa(pa), pa_to_mpa(pb)
    coeffs = model_coefficients(params, "pump")
    q_i2, q_i1, q_ea, q_eb = pump_leakage_flows(pa_m, pb_m, coeffs)
    # 6.3: each pump's leakage grows with its speed, as in pump_flows (1 when off, exactly)
    f1, f2 = ((leakage_speed_factor(rad_s_to_rev_s(w1), coeffs),
               leakage_speed_factor(rad_s_to_rev_s(w2), coeffs))
              if coeffs.leak_speed > 0 else (1.0, 1.0))
    leakage = (f2 * q_i2 * (pa_m - pb_m) + f1 * q_i1 * pa_m + (f1 + f2) * q_ea * pa_m
               + f2 * q_eb * pb_m) * W_PER_MPA_MM3_S
    v_a, v_b = _chamber_volumes(params, "pump", x, v.size)
    storage = _storage_power([pa, pb], [v_a, v_b], mpa_to_pa(params.oil.bulk_modulus_MPa), fs)
    load = _load_power(params, pa, pb, v)
    e1, e2 = _integral(power_1, fs), _integral(power_2, fs)
    pos1, pos2 = _positive_integral(power_1, fs), _positive_integral(power_2, fs)
    e_load, e_leak, e_store = _integral(load, fs), _integral(leakage, fs), _integral(storage, fs)
    useful = _positive_integral(load, fs)
    return PumpEnergy(
        power_1_W=readonly(power_1), power_2_W=readonly(power_2), total_power_W=readonly(total),
        load_power_W=readonly(load), leakage_power_W=readonly(leakage),
        storage_power_W=readonly(storage),
        energy_1_J=e1, energy_2_J=e2, energy_J=e1 + e2,
        positive_energy_1_J=pos1, positive_energy_2_J=pos2, positive_energy_J=pos1 + pos2,
        load_energy_J=e_load, useful_energy_J=useful, leakage_loss_J=e_leak, storage_J=e_store,
        efficiency=_ratio(useful, pos1 + pos2),
        balance_residual_J=e1 + e2 - e_load - e_leak - e_store,
    )


def valve_energy(spool: ArrayLike, p_a: ArrayLike, p_b: ArrayLike, p_s: ArrayLike,
                 velocity: ArrayLike, *, params: RigParams | None = None, fs: float = 1000.0,
                 supply_speed: ArrayLike | None = None,
                 position: ArrayLike | None = None) -> ValveEnergy:
    """Input, losses and useful output of the valve drive (sections 2.1 and 3.3).

    Parameters
    ----------
    spool : (N,) array_like
        Spool position [V] (the valve's opening in command volts; with ideal spool
        dynamics the command, clipped to the valve's range).
    p_a, p_b, p_s : (N,) array_like
        Chamber and supply pressures [Pa, gauge].
    velocity, fs, position
        As for :func:`pump_energy`.
    params
        Rig parameters (valve gain, relief valve, supply pumps, volumes, areas, ``E``);
        default :class:`~hydro_plant.params.RigParams`.
    supply_speed : float or (N,) array_like, optional
        Speed of each of the two supply pumps [rad/s]; default
        ``valve_circuit.supply_pump_speed_rev_s``.

    Returns
    -------
    ValveEnergy

    Notes
    -----
    The flows come from the model (:func:`hydro_plant.model.orifice_flows`,
    :func:`hydro_plant.model.supply_flows`, thesis units V, MPa -> mm^3/s) at the
    recorded pressures: on a rig record they are what the model says flowed, not
    a measurement.
    """
    params = params or RigParams()
    fs = positive("fs", fs, unit="Hz")
    u, pa, pb, ps, v = signals({"spool": spool, "p_a": p_a, "p_b": p_b, "p_s": p_s,
                                "velocity": velocity}, min_length=2)
    x = optional_signal("position", position, v.size)
    coeffs = model_coefficients(params, "valve")
    if supply_speed is None:
        n_supply = np.full(v.size, coeffs.supply_speed)  # [rev/s]
    else:
        n_supply = rad_s_to_rev_s(series_or_scalar("supply_speed", supply_speed, v.size))
    if np.any(np.abs(u) > coeffs.max_spool * (1 + 1e-9)):
        raise HydroError(f"spool reaches {np.max(np.abs(u)):.4g} V, beyond the valve's range "
                         f"+-{coeffs.max_spool:g} V (valve_circuit.max_command_V)")
    pa_m, pb_m, ps_m = pa_to_mpa(pa), pa_to_mpa(pb), pa_to_mpa(ps)
    flows = np.empty((v.size, 6))  # q1, q2, q3, q4, delivery, relief [mm^3/s]
    for k in range(v.size):
        flows[k, :4] = orifice_flows(u[k], pa_m[k], pb_m[k], ps_m[k], coeffs)  # (3.66)
        flows[k, 4:] = supply_flows(ps_m[k], n_supply[k], coeffs)
    q1, q2, q3, q4, delivery, relief = flows.T
    input_power = ps_m * delivery * W_PER_MPA_MM3_S
    relief_power = ps_m * relief * W_PER_MPA_MM3_S  # (2.11): excess flow at p_s
    # (2.12), per orifice: meter-in P->A, P->B and meter-out A->T, B->T
    metering = (q2 * (ps_m - pa_m) + q4 * pb_m + q3 * (ps_m - pb_m) + q1 * pa_m) \
        * W_PER_MPA_MM3_S
    v_a, v_b = _chamber_volumes(params, "valve", x, v.size)
    v_s = np.full(v.size, coeffs.supply_volume * M3_PER_MM3)
    storage = _storage_power([pa, pb, ps], [v_a, v_b, v_s],
                             mpa_to_pa(params.oil.bulk_modulus_MPa), fs)
    load = _load_power(params, pa, pb, v)
    e_in, e_rel, e_met = (_integral(p, fs) for p in (input_power, relief_power, metering))
    e_load, e_store = _integral(load, fs), _integral(storage, fs)
    useful = _positive_integral(load, fs)
    return ValveEnergy(
        input_power_W=readonly(input_power), relief_power_W=readonly(relief_power),
        metering_power_W=readonly(metering), load_power_W=readonly(load),
        storage_power_W=readonly(storage),
        input_energy_J=e_in, relief_loss_J=e_rel, metering_loss_J=e_met,
        load_energy_J=e_load, useful_energy_J=useful, storage_J=e_store,
        efficiency=_ratio(useful, e_in),
        balance_residual_J=e_in - e_rel - e_met - e_load - e_store,
    )


def constant_pressure_valve_limit(*, opening: float = 1.0) -> ValveCircuitLimit:
    """Maximum load power of a constant-pressure valve circuit and its losses, section 2.1.

    Maximises the non-dimensional load power (2.5) with the valve curve (2.4),
    ``P = q (1 - q^2 / lambda^2)`` ((2.6) for ``lambda = 1``), over the load flow
    ``0 <= q <= lambda`` with :func:`scipy.optimize.minimize_scalar`.

    Parameters
    ----------
    opening
        Non-dimensional valve opening ``lambda`` in (0, 1] (1: fully open, the case of 2.1).

    Returns
    -------
    ValveCircuitLimit
        Flow, pressure and power at the optimum, and the relief (2.11) and metering
        (2.12) losses, all per supplied power (the three powers add up to 1).

    Notes
    -----
    (2.7) is printed ``P = 1 - q^2/3 = 0``; setting ``dP/dq = 1 - 3 q^2`` to zero is
    what gives (2.8). (2.12) is printed ``sqrt(1/3 (1 - 2/3))`` = 0.333; the metering
    loss is ``q_L (1 - p_L) = sqrt(1/3) (1 - 2/3)`` = 0.192, the printed value.
    """
    lam = float(opening)
    if not (math.isfinite(lam) and 0 < lam <= 1):
        raise HydroError(f"opening = {opening!r} is out of range (allowed: 0 < opening <= 1)")

    def negative_power(q: float) -> float:
        return -q * (1.0 - q ** 2 / lam ** 2)  # (2.4)-(2.6)

    result = optimize.minimize_scalar(negative_power, bounds=(0.0, lam), method="bounded",
                                      options={"xatol": 1e-12})
    if not result.success:
        raise HydroError(f"the optimisation of (2.6) failed: {result.message}")
    q = float(result.x)
    p = 1.0 - q ** 2 / lam ** 2  # (2.4) -> (2.9)
    return ValveCircuitLimit(flow=q, pressure=p, power=q * p,  # (2.10)
                             relief_loss=(1.0 - q) * 1.0,  # (2.11): excess flow at p_s
                             metering_loss=q * (1.0 - p),  # (2.12)
                             opening=lam)
