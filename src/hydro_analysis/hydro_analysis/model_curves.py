"""The linear models' curves that experiments are compared with (chapter 5's "model" traces).

* :func:`loop_gains` — the gains the controller of a run uses: the pole-placement design
  of the run's bandwidth (4.3, 4.4; :mod:`hydro_controller.design`) or the proportional
  gain of the friction test (5.1.2), on the reduced 3rd-order model (4.11)/(4.22).
* :func:`closed_loop_trace` — the linear closed loop (4.24)/(4.45) driven by the run's
  reference (:func:`scipy.signal.lsim`): position, velocity and dynamic load pressure,
  the magenta "linear model" traces of Figures 5-9, 5-17, 5-20 and 5-22.
* :func:`closed_loop_frequency_response` — its Bode curve (Figures 5-23/5-24, 5-32).
* :func:`open_loop_models` — position per drive voltage of the open loop: the pump
  drive's velocity TF (3.56) times pump 2's speed per volt, the valve drive's (3.111)
  for extension and retraction, each with the integrator ``1/s`` (Figures 5-15, 5-26).

For the valve drive both gain sets place the same poles and the reduced model's input
enters only the load-pressure row, so ``X/X_ref`` has no zeros and is the same for
extension and retraction; so is the load pressure, which follows from the position
through the mechanics alone (3.22). One closed-loop trace serves both directions.

Units: the models are in the thesis' units (mm, mm/s, MPa, rev/s, V); the traces come
back in SI (m, m/s, Pa) like the records.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from hydro_analysis import FrequencyResponse, model_response
from hydro_analysis.runconfig import RunConfig
from hydro_controller.design import design_pump, design_valve
from hydro_msgs_py.units import M_PER_MM, PA_PER_MPA
from hydro_plant.linear import (
    closed_loop_position_tf,
    pump_state_space_3rd,
    pump_velocity_tf_2nd,
    valve_state_space_3rd,
    valve_velocity_tf_2nd,
)

__all__ = ["LoopGains", "loop_gains", "closed_loop_trace", "closed_loop_frequency_response",
           "open_loop_models", "open_loop_frequency_responses", "dominant_bandwidth_hz"]

Array = NDArray[np.float64]
DIRECTIONS = ("extension", "retraction")


@dataclass(frozen=True)
class LoopGains:
    """The reduced model and gains of a closed-loop run.

    Attributes
    ----------
    A, B : (3, 3), (3, 1) ndarray
        Reduced model (4.11) (pump) or (4.22) (valve, extension), thesis units.
    K : dict of str to (1, 3) ndarray
        ``{"pump": K}`` or ``{"extension": K_ext, "retraction": K_ret}``
        [rev/(s mm) | V/mm, rev/(s mm/s) | V/(mm/s), rev/(s MPa) | V/MPa].
    """

    A: Array
    B: Array
    K: dict[str, Array]

    @property
    def main(self) -> Array:
        """The gain the closed-loop trace uses (pump, or valve extension)."""
        return self.K.get("pump", self.K.get("extension"))  # type: ignore[return-value]


def loop_gains(config: RunConfig) -> LoopGains:
    """Reduced model and gains of the run's control law (not for open-loop runs)."""
    law, params = config.law, config.params
    dt = law.sample_time if law.design == "sampled" else None
    if config.mode == "pump":
        A, B = pump_state_space_3rd(params)
        if law.law == "proportional":
            return LoopGains(A, B, {"pump": np.array([[law.proportional_gain, 0.0, 0.0]])})
        d = design_pump(params, bandwidth_hz=law.bandwidth_hz, poles=law.poles, sample_time=dt)
        return LoopGains(A, B, {"pump": d.K})
    A, B = valve_state_space_3rd(params, law.supply_pressure, law.spool_position, "extension")
    if law.law == "proportional":
        k = np.array([[law.proportional_gain, 0.0, 0.0]])
        return LoopGains(A, B, {"extension": k, "retraction": k})
    v = design_valve(params, bandwidth_hz=law.bandwidth_hz, poles=law.poles,
                     supply_pressure=law.supply_pressure, spool_position=law.spool_position,
                     sample_time=dt)
    return LoopGains(A, B, {"extension": v.extension.K, "retraction": v.retraction.K})


def closed_loop_trace(gains: LoopGains, t: Array, x_ref: Array, x0: float,
                      p_static_mpa: float) -> dict[str, Array]:
    """The linear closed loop (4.24)/(4.45) driven by a reference record.

    Parameters
    ----------
    t, x_ref : (N,) ndarray
        Time [s] and reference position [m].
    x0
        Position the loop starts at rest from [m] (the run's first estimate).
    p_static_mpa
        Static load pressure ``m g / A_B`` [MPa] (3.25), added to the model's dynamic
        load pressure so that it compares with the measured ``gamma p_A - p_B``.

    Returns
    -------
    dict
        ``x`` [m], ``v`` [m/s], ``p_load`` [Pa] (``gamma p_A - p_B``), shape (N,).
    """
    K = gains.main
    A_cl = gains.A - gains.B @ K
    B_cl = gains.B * K[0, 0]  # the reference enters through the position gain (4.24)
    system = signal.StateSpace(A_cl, B_cl, np.eye(3), np.zeros((3, 1)))
    u = (np.asarray(x_ref) - x0) / M_PER_MM  # deviation from the start [mm]
    _, y, _ = signal.lsim(system, u, np.asarray(t))
    y = np.atleast_2d(y)
    return {"x": x0 + y[:, 0] * M_PER_MM, "v": y[:, 1] * M_PER_MM,
            "p_load": (y[:, 2] + p_static_mpa) * PA_PER_MPA}


def closed_loop_frequency_response(gains: LoopGains,
                                   frequency_hz: Array) -> FrequencyResponse:
    """X/X_ref of (4.24)/(4.45) at the given frequencies [Hz]."""
    return model_response(closed_loop_position_tf(gains.A, gains.B, gains.main), frequency_hz)


def dominant_bandwidth_hz(gains: LoopGains) -> float:
    """``|p| / (2 pi)`` of the slowest closed-loop pole of (A - B K) [Hz] (4.37)."""
    poles = np.linalg.eigvals(gains.A - gains.B @ gains.main)
    return float(np.min(np.abs(poles)) / (2 * np.pi))


def open_loop_models(config: RunConfig) -> dict[str, signal.TransferFunction]:
    """Position per drive voltage of the open loop [mm/V]: ``{"model": G}`` (pump) or
    ``{"extension": G_ext, "retraction": G_ret}`` (valve).

    Pump: ``(3.56) * k_V / s`` with ``k_V`` = ``drive_command_rev_s_per_V``
    (the drive voltage commands pump 2's speed). Valve: ``(3.111) / s`` linearised at the
    run's supply pressure and spool position.
    """
    params, law = config.params, config.law
    integrator = [1.0, 0.0]
    if config.mode == "pump":
        tf = pump_velocity_tf_2nd(params)
        k_v = params.pump_circuit.drive_command_rev_s_per_V
        return {"model": signal.TransferFunction(np.asarray(tf.num) * k_v,
                                                 np.polymul(tf.den, integrator))}
    out = {}
    for d in DIRECTIONS:
        tf = valve_velocity_tf_2nd(params, law.supply_pressure, law.spool_position, d)
        out[d] = signal.TransferFunction(tf.num, np.polymul(tf.den, integrator))
    return out


def open_loop_frequency_responses(config: RunConfig,
                                  frequency_hz: Array) -> dict[str, FrequencyResponse]:
    """The open-loop models' responses [mm/V] at the given frequencies [Hz]."""
    return {k: model_response(m, frequency_hz) for k, m in open_loop_models(config).items()}
