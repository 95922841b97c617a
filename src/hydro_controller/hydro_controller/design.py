"""State-feedback design by pole placement on the reduced 3rd-order models (4.3, 4.4).

The gains come from :func:`scipy.signal.place_poles` on the models of
:mod:`hydro_plant.linear`: for the pump drive one gain vector on (4.11); for the valve
drive one per direction, on (4.22) (extension) and (4.47) (retraction), linearised at a
supply pressure and spool position. The default poles are those of the thesis,
``[-2 pi f_bw, -600, -700]`` (4.37): the first one dominates and sets the bandwidth.

The thesis places the poles of the continuous model and runs the gains at 1 kHz. With
poles at -600 and -700 rad/s (0.6-0.7 of the sample rate in rad) the sampled loop is
slower than designed: at 10 Hz the 63.2 % time is 1.32 T against 1.20 T of (4.24).
``sample_time`` designs for the sampled loop instead: the poles ``exp(p dt)`` are
placed on the zero-order-hold model (:func:`scipy.signal.cont2discrete`), so the loop
at that rate has exactly the requested (continuous-equivalent) poles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hydro_plant.errors import DesignError
from hydro_plant.linear import (
    PumpAnalysis,
    ValveCoefficients,
    closed_loop_position_tf,
    mech_of,
    pump_analysis,
    pump_state_space_3rd,
    pump_velocity_tf_2nd,
    pump_velocity_tf_3rd,
    second_order_characteristics,
    valve_coefficients,
    valve_equivalent_leakage,
    valve_state_space_3rd,
    valve_velocity_tf_2nd,
    valve_velocity_tf_3rd,
)
from hydro_plant.params import RigParams

if TYPE_CHECKING:  # scipy.signal (1-2 s to import) loads with the first design
    from scipy import signal

__all__ = [
    "FAST_POLES",
    "DirectionDesign",
    "PumpDesign",
    "ValveDesign",
    "default_poles",
    "validate_poles",
    "place",
    "design_pump",
    "design_valve",
]

Array = NDArray[np.float64]
FAST_POLES = (-600.0, -700.0)  # the two fast poles of (4.37)
DEFAULT_SUPPLY_PRESSURE = 8.3  # [MPa], 5.4.5
DEFAULT_SPOOL_POSITION = 0.1  # [V], 4.4


def default_poles(bandwidth_hz: float) -> list[float]:
    """``[-2 pi f_bw, -600, -700]`` rad/s, Eq. (4.37)."""
    if not (math.isfinite(bandwidth_hz) and bandwidth_hz > 0):
        raise DesignError(f"bandwidth = {bandwidth_hz!r} Hz is out of range (allowed: > 0)")
    return [-2.0 * math.pi * bandwidth_hz, *FAST_POLES]


def validate_poles(poles: Sequence[complex]) -> NDArray[np.complex128]:
    """Check desired closed-loop poles: three, finite, in the open left half plane,
    complex ones in conjugate pairs, none repeated (single-input placement)."""
    p = np.asarray(poles, dtype=complex).ravel()
    if p.size != 3:
        raise DesignError(f"poles = {list(poles)!r}: three poles are needed for the 3rd-order "
                          f"model (allowed: 3 values in the left half plane)")
    if not np.all(np.isfinite(p)) or np.any(p.real >= 0):
        raise DesignError(f"poles = {list(poles)!r}: every pole must have a negative real part "
                          f"(allowed: left half plane)")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj())):
        raise DesignError(f"poles = {list(poles)!r}: complex poles must come in conjugate pairs")
    if len({complex(round(z.real, 9), round(z.imag, 9)) for z in p}) < 3:
        raise DesignError(f"poles = {list(poles)!r}: repeated poles cannot be placed with one "
                          f"input (allowed: three distinct poles)")
    return p


def place(A: Array, B: Array, poles: Sequence[complex]) -> Array:
    """Gain ``K`` (1, n) with ``eig(A - B K) = poles``, by :func:`scipy.signal.place_poles`."""
    from scipy import signal
    p = validate_poles(poles)
    ctrb = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(A.shape[0])])
    if np.linalg.matrix_rank(ctrb) < A.shape[0]:  # (4.29)-(4.30)
        raise DesignError("the model is not controllable; no gain places these poles")
    return np.asarray(signal.place_poles(A, B, p).gain_matrix, dtype=float)


@dataclass(frozen=True)
class DirectionDesign:
    """A gain on one reduced model: ``u = -K [x - x_ref, x_dot, p_L]``."""

    A: Array  #: (3, 3) reduced model, thesis units
    B: Array  #: (3, 1)
    K: Array  #: (1, 3): [rev/(s mm) | V/mm, rev/(s mm/s) | V/(mm/s), rev/(s MPa) | V/MPa]
    closed_loop_poles: NDArray[np.complex128]

    def closed_loop_tf(self) -> signal.TransferFunction:
        """X(s)/X_ref(s), Eq. (4.24) / (4.45)."""
        return closed_loop_position_tf(self.A, self.B, self.K)


def _direction(A: Array, B: Array, poles: Sequence[complex],
               sample_time: float | None = None) -> DirectionDesign:
    """Gain on (A, B); with ``sample_time`` for the ZOH-sampled loop (poles exp(p dt))."""
    from scipy import signal
    if sample_time is None:
        K = place(A, B, poles)
        return DirectionDesign(A=A, B=B, K=K, closed_loop_poles=np.linalg.eigvals(A - B @ K))
    if not (math.isfinite(sample_time) and sample_time > 0):
        raise DesignError(f"sample_time = {sample_time!r} s is out of range (allowed: > 0)")
    p = validate_poles(poles)
    Ad, Bd, *_ = signal.cont2discrete((A, B, np.eye(3), np.zeros((3, 1))), sample_time,
                                      method="zoh")
    K = np.asarray(signal.place_poles(Ad, Bd, np.exp(p * sample_time)).gain_matrix, dtype=float)
    z = np.linalg.eigvals(Ad - Bd @ K)
    return DirectionDesign(A=A, B=B, K=K, closed_loop_poles=np.log(z.astype(complex)) / sample_time)


@dataclass(frozen=True)
class _Design:
    """What a drive's design places: the poles [rad/s] for a bandwidth [Hz] (4.37)."""

    bandwidth_hz: float
    desired_poles: NDArray[np.complex128]


@dataclass(frozen=True)
class PumpDesign(_Design):
    """The pump drive's design: one gain vector (section 4.3)."""

    feedback: DirectionDesign
    analysis: PumpAnalysis
    velocity_tf_3rd: signal.TransferFunction  #: Eq. (3.48)
    velocity_tf_reduced: signal.TransferFunction  #: Eq. (3.56)

    @property
    def K(self) -> Array:
        return self.feedback.K


@dataclass(frozen=True)
class ValveDesign(_Design):
    """The valve drive's design: gains for extension and retraction (section 4.4)."""

    coefficients: ValveCoefficients
    extension: DirectionDesign
    retraction: DirectionDesign
    phi: float
    characteristics: dict[str, tuple[float, float]]  #: direction -> (omega_n, zeta)
    velocity_tf_3rd: dict[str, signal.TransferFunction]  #: Eq. (3.104) per direction
    velocity_tf_reduced: dict[str, signal.TransferFunction]  #: Eq. (3.111) per direction


def _poles(bandwidth_hz: float, poles: Sequence[complex] | None) -> NDArray[np.complex128]:
    return validate_poles(default_poles(bandwidth_hz) if poles is None else poles)


def design_pump(params: RigParams, *, bandwidth_hz: float,
                poles: Sequence[complex] | None = None,
                sample_time: float | None = None) -> PumpDesign:
    """Pole placement for the pump drive on (4.11).

    Parameters
    ----------
    bandwidth_hz
        Design bandwidth; sets the dominant pole ``-2 pi f`` when ``poles`` is None.
    poles
        Explicit desired poles [rad/s] (overrides the bandwidth's defaults).
    sample_time
        Design for the loop sampled at this period [s] (see the module docstring);
        ``None`` places the continuous model's poles, as the thesis.
    """
    desired = _poles(bandwidth_hz, poles)
    A, B = pump_state_space_3rd(params)
    return PumpDesign(bandwidth_hz=float(bandwidth_hz), desired_poles=desired,
                      feedback=_direction(A, B, desired, sample_time),
                      analysis=pump_analysis(params),
                      velocity_tf_3rd=pump_velocity_tf_3rd(params),
                      velocity_tf_reduced=pump_velocity_tf_2nd(params))


def design_valve(params: RigParams, *, bandwidth_hz: float,
                 poles: Sequence[complex] | None = None,
                 supply_pressure: float = DEFAULT_SUPPLY_PRESSURE,
                 spool_position: float = DEFAULT_SPOOL_POSITION,
                 sample_time: float | None = None) -> ValveDesign:
    """Pole placement for the valve drive on (4.22) and (4.47), the same poles for both.

    ``sample_time`` as in :func:`design_pump`.
    """
    desired = _poles(bandwidth_hz, poles)
    coeffs = valve_coefficients(params, supply_pressure, spool_position)
    mech = mech_of(params, "valve")
    designs, chars, tf3, tf2 = {}, {}, {}, {}
    for direction in ("extension", "retraction"):
        A, B = valve_state_space_3rd(params, supply_pressure, spool_position, direction)
        designs[direction] = _direction(A, B, desired, sample_time)
        _, kp = coeffs.gains(direction)
        chars[direction] = second_order_characteristics(
            mech, valve_equivalent_leakage(mech.gamma, mech.alpha, mech.phi_high, kp))
        tf3[direction] = valve_velocity_tf_3rd(params, supply_pressure, spool_position, direction)
        tf2[direction] = valve_velocity_tf_2nd(params, supply_pressure, spool_position, direction)
    return ValveDesign(bandwidth_hz=float(bandwidth_hz), desired_poles=desired,
                       coefficients=coeffs, extension=designs["extension"],
                       retraction=designs["retraction"], phi=mech.phi_high,
                       characteristics=chars, velocity_tf_3rd=tf3, velocity_tf_reduced=tf2)
