"""What both filters share: tuning defaults, the measurement model, covariance health.

Measurements are ``z = [x [mm], p_A [MPa], p_B [MPa]]`` (4.110); states
``[x, x_dot, p_A, p_B]`` in mm, mm/s, MPa. ``H`` selects the measured states (4.89,
the UKF's ``hfunc``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = ["H", "EstimatorConfig", "Estimate", "FilterHealth", "repair_covariance",
           "measurement_noise", "PUMP_Q", "VALVE_Q"]

Array = NDArray[np.float64]
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
PUMP_Q = (2.36e-5, 2.36e-9, 5.77e-7, 6.55e-7)  # diagonal of Q, Eq. (4.115)
VALVE_Q = (2.36e-6, 2.36e-11, 5.77e-12, 6.55e-12)  # diagonal of Q, Eq. (4.117)


def measurement_noise(params: RigParams) -> Array:
    """R from the transducers' noise variances (Eq. (4.114)/(4.116) by default)."""
    s = params.sensors
    r = np.array([s.position_noise_variance_mm2, s.pressure_a_noise_variance_MPa2,
                  s.pressure_b_noise_variance_MPa2])
    return np.diag(np.maximum(r, 1e-12))


@dataclass(frozen=True)
class EstimatorConfig:
    """Tuning of either filter.

    Attributes
    ----------
    q_diagonal : tuple of 4 floats, optional
        Diagonal of Q [mm^2, (mm/s)^2, MPa^2, MPa^2]; default (4.115) (pump) or (4.117)
        (valve).
    r_diagonal : tuple of 3 floats, optional
        Diagonal of R [mm^2, MPa^2, MPa^2]; default the sensor variances (4.114).
    dt : float
        Sample time [s].
    supply_pressure : float
        Valve drive: the supply pressure of the UKF's model [MPa].
    substeps : int
        Valve drive: RK4 sub-steps per sample of the UKF's model (4.5.4: 4).
    """

    q_diagonal: tuple[float, ...] | None = None
    r_diagonal: tuple[float, ...] | None = None
    dt: float = 1e-3
    supply_pressure: float = 8.3
    substeps: int = 4

    def __post_init__(self) -> None:
        for name, n in (("q_diagonal", 4), ("r_diagonal", 3)):
            v = getattr(self, name)
            if v is None:
                continue
            arr = np.asarray(v, dtype=float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
                raise ParameterError(f"{name} = {list(v)!r} is not allowed "
                                     f"(allowed: {n} positive finite numbers)")
        if not self.dt > 0:
            raise ParameterError(f"dt = {self.dt!r} is out of range (allowed: > 0)")
        if not self.supply_pressure > 0:
            raise ParameterError(f"supply_pressure = {self.supply_pressure!r} MPa is out of "
                                 f"range (allowed: > 0)")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 100):
            raise ParameterError(f"substeps = {self.substeps!r} is out of range "
                                 f"(allowed: integer 1 to 100)")

    def Q(self, default: tuple[float, ...]) -> Array:
        return np.diag(np.asarray(self.q_diagonal or default, dtype=float))

    def R(self, params: RigParams) -> Array:
        if self.r_diagonal is None:
            return measurement_noise(params)
        return np.diag(np.asarray(self.r_diagonal, dtype=float))


@dataclass
class FilterHealth:
    """Counters a node publishes on diagnostics."""

    steps: int = 0
    skipped_updates: int = 0  #: samples with no valid measurement (predict only)
    partial_updates: int = 0  #: samples where some channels were NaN
    covariance_repairs: int = 0  #: P symmetrised / raised to positive definite
    covariance_resets: int = 0  #: P (and the state) reset after it became unusable
    last_event: str = ""
    events: list[str] = field(default_factory=list)

    def note(self, event: str) -> None:
        self.last_event = event
        if len(self.events) < 100:
            self.events.append(event)


@dataclass(frozen=True)
class Estimate:
    """One filtered sample, thesis units."""

    x: float  #: position [mm]
    v: float  #: velocity [mm/s]
    p_a: float  #: [MPa]
    p_b: float  #: [MPa]
    p_load: float  #: gamma p_A - p_B [MPa], Eq. (3.21)


def repair_covariance(P: Array, P0: Array) -> tuple[Array, str]:
    """Keep ``P`` a covariance: symmetric, finite, positive definite.

    Returns the (possibly repaired) matrix and what was done: ``""`` (nothing),
    ``"repaired"`` (symmetrised, eigenvalues raised) or ``"reset"`` (not finite:
    replaced by ``P0``).
    """
    if not np.all(np.isfinite(P)):
        return P0.copy(), "reset"
    try:
        np.linalg.cholesky(P)
        return P, ""
    except np.linalg.LinAlgError:
        pass
    S = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(S)
    floor = 1e-9 * np.diag(P0)
    w = np.maximum(w, floor.min())
    return (V * w) @ V.T, "repaired"
