"""The offline loop's samples in one compiled call: plant, sensors, filter and law in numba.

:func:`hydro_experiments.simulate.simulate` steps the loop here between the samples
that need Python: a compiled call runs samples until the next one whose filter
covariance check is due (every ``REPAIR_CHECK_EVERY``), whose plant coefficients change,
or that leaves the noise block; a sample with a non-finite channel or a covariance the
filter's check would repair is undone (the filter's x and P) and left to Python, which
runs it as every other sample (:mod:`hydro_experiments.simulate`).

Nothing is computed here that is not computed by the same function on the other path:
the plant's RK4 step, the sensors' reading and the filters' steps are the kernels the
objects call (:func:`~hydro_plant.model.rig_step_packed`,
:func:`~hydro_plant.sensors.read_channels`, :func:`~hydro_estimator.compiled.kf_step`,
:func:`~hydro_estimator.compiled.ukf_sample`); the laws' samples
(:func:`~hydro_controller.laws.pump_law_step`, :func:`~hydro_controller.laws.valve_law_step`)
and the trips through the messages (:class:`~hydro_msgs_py.units.Wire`) are plain
functions that numba compiles here from their source, so both paths agree bit for bit
(tested against the Python loop).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numba.extending import register_jitable

from hydro_controller import laws
from hydro_estimator.compiled import kf_step, ukf_sample
from hydro_msgs_py import units
from hydro_msgs_py.units import Wire
from hydro_plant.model import N_STATES, rig_step_packed
from hydro_plant.sensors import read_channels

__all__ = ["pump_samples", "valve_samples"]

# the plain functions the compiled ones below call: the laws' shared clamp, and the
# unit conversions Wire's trips are made of
for _function in (laws.clamp_reference, units.mm_to_m, units.m_to_mm,
                  units.gauge_mpa_to_absolute_pa, units.absolute_pa_to_gauge_mpa,
                  units.rev_s_to_rad_s, units.rad_s_to_rev_s):
    register_jitable(_function)
_pump_law = njit(cache=True)(laws.pump_law_step)
_valve_law = njit(cache=True)(laws.valve_law_step)
_length_mm = njit(cache=True)(Wire.length_mm)
_pressure_mpa = njit(cache=True)(Wire.pressure_mpa)
_speed_rev_s = njit(cache=True)(Wire.speed_rev_s)
_load_pressure_mpa = njit(cache=True)(Wire.load_pressure_mpa)


@njit(cache=True)
def _measure(k: int, X: Any, noise: Any, resolution: Any, z6: Any, zw: Any, states: Any,
             readings: Any) -> bool:
    """Sample ``k``'s state and readings into their rows, the filter's z (x [mm], p_A,
    p_B [MPa]) after its trip through the messages into ``zw``; whether every one is
    finite (else the sample is Python's)."""
    state = X[0, :N_STATES]
    states[k] = state
    read_channels(state, noise, resolution, z6)
    readings[k] = z6
    zw[0] = _length_mm(z6[0])
    zw[1] = _pressure_mpa(z6[1])
    zw[2] = _pressure_mpa(z6[2])
    return math.isfinite(zw[0]) and math.isfinite(zw[1]) and math.isfinite(zw[2])


@njit(cache=True)
def _copy(x: Any, P: Any, x_to: Any, P_to: Any) -> None:
    """A filter's state and covariance into ``x_to``, ``P_to`` (kept, or put back)."""
    x_to[:] = x
    P_to[:, :] = P


@njit(cache=True)
def _record(k: int, x: Any, gamma: float, estimates: Any) -> float:
    """The estimate of sample ``k`` (:meth:`hydro_estimator.common.Estimate.of_state`)
    into its row; its load pressure."""
    p_load = gamma * x[2] - x[3]
    for i in range(4):
        estimates[k, i] = x[i]
    estimates[k, 4] = p_load
    return p_load


@njit(cache=True)
def pump_samples(k: int, stop: int, reference: Any, closed: bool, area_b: float, gamma: float,
                 X: Any, U: Any, packed: Any, dt: float, substeps: int, work: Any, noise: Any,
                 resolution: Any, x: Any, P: Any, F: Any, B: Any, u: Any, H: Any, Q: Any,
                 R: Any, y: Any, S: Any, law: Any, states: Any, readings: Any,
                 estimates: Any, commands: Any) -> tuple[int, int, int]:
    """Samples ``k`` to ``stop`` (exclusive) of the pump drive's loop, the rows written
    (``noise`` from sample ``k`` on; ``law``: :attr:`PumpLaw.step_args`); ``(`` the first
    sample not run, references clamped, speeds saturated ``)``."""
    z6 = np.empty(6)
    zw = np.empty(3)
    x_kept = np.empty_like(x)
    P_kept = np.empty_like(P)
    clamped = saturated = 0
    k0 = k
    K0, K1, K2, low, high, p_static, n2_low, n2_high, g, n1o, n2o, open_loop, v2s = law
    while k < stop:
        if not _measure(k, X, noise[k - k0], resolution, z6, zw, states, readings):
            break
        _copy(x, P, x_kept, P_kept)
        _m, ok = kf_step(x, P, F, B, u, H, Q, R, zw, y, S)
        if not ok:  # the check would repair P: Python's sample
            _copy(x_kept, P_kept, x, P)
            break
        p_load = _record(k, x, gamma, estimates)
        ref = _length_mm(reference[k]) if closed else reference[k]
        n1, n2, c, s = _pump_law(ref, _length_mm(x[0]), _length_mm(x[1]),
                                 _load_pressure_mpa(p_load, area_b), K0, K1, K2, low, high,
                                 p_static, n2_low, n2_high, g, n1o, n2o, open_loop, v2s)
        clamped += c
        saturated += s
        commands[k, 0] = n1
        commands[k, 1] = n2
        u[0] = U[0] = _speed_rev_s(n1)  # the command through its message: the plant's
        u[1] = U[1] = _speed_rev_s(n2)  # input and the filter's of the next sample
        rig_step_packed(X, U, packed, dt, substeps, work)
        k += 1
    return k, clamped, saturated


@njit(cache=True)
def valve_samples(k: int, stop: int, reference: Any, closed: bool, area_b: float,
                  gamma: float, X: Any, U: Any, packed: Any, dt: float, substeps: int,
                  work: Any, noise: Any, resolution: Any, x: Any, P: Any, Q: Any, R: Any,
                  measured: Any, constants: Any, sigmas_f: Any, scratch: Any, command: float,
                  gains: Any, extending: bool, previous: float, law: Any, states: Any,
                  readings: Any, estimates: Any, commands: Any
                  ) -> tuple[int, float, bool, float, int, int, int]:
    """Samples ``k`` to ``stop`` of the valve drive's loop (``command``: the spool command
    of sample ``k - 1`` [V]; ``gains``, ``law``: :attr:`ValveLaw.gains`,
    :attr:`ValveLaw.step_args`; ``extending``, ``previous``: the law's state); ``(`` the
    first sample not run, its predecessor's command, the law's state, switches,
    references clamped, commands saturated ``)``."""
    z6 = np.empty(6)
    zw = np.empty(3)
    x_kept = np.empty_like(x)
    P_kept = np.empty_like(P)
    switches = clamped = saturated = 0
    k0 = k
    Ke0, Ke1, Ke2, Kr0, Kr1, Kr2 = gains
    dead_band, low, high, p_static, max_command, open_loop = law
    while k < stop:
        if not _measure(k, X, noise[k - k0], resolution, z6, zw, states, readings):
            break
        _copy(x, P, x_kept, P_kept)
        m, finite = ukf_sample(x, P, command, zw, Q, R, measured, constants, sigmas_f,
                               scratch)
        if m < 0 or not finite:  # a repair: Python's sample
            _copy(x_kept, P_kept, x, P)
            break
        p_load = _record(k, x, gamma, estimates)
        ref = _length_mm(reference[k]) if closed else reference[k]
        command, extending, previous, sw, c, s = _valve_law(
            ref, _length_mm(x[0]), _length_mm(x[1]), _load_pressure_mpa(p_load, area_b),
            Ke0, Ke1, Ke2, Kr0, Kr1, Kr2, extending, previous, dead_band, low, high,
            p_static, max_command, open_loop)
        switches += sw
        clamped += c
        saturated += s
        commands[k, 0] = command
        U[0] = command
        rig_step_packed(X, U, packed, dt, substeps, work)
        k += 1
    return k, command, extending, previous, switches, clamped, saturated
