"""What both filters share: tuning defaults, the measurement model, covariance health.

Measurements are ``z = [x [mm], p_A [MPa], p_B [MPa]]`` (4.110); states
``[x, x_dot, p_A, p_B]`` in mm, mm/s, MPa. ``H`` selects the measured states (4.89,
the UKF's ``hfunc``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = ["H", "FILTER_BACKENDS", "EstimatorConfig", "Estimate", "FilterHealth",
           "repair_covariance", "measurement_noise", "initial_state", "StateFilter", "PUMP_Q",
           "VALVE_Q"]

Array = NDArray[np.float64]
H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
PUMP_Q = (2.36e-5, 2.36e-9, 5.77e-7, 6.55e-7)  # diagonal of Q, Eq. (4.115)
VALVE_Q = (2.36e-6, 2.36e-11, 5.77e-12, 6.55e-12)  # diagonal of Q, Eq. (4.117)
# compiled: one numba kernel per sample (hydro_estimator.compiled); filterpy: filterpy's
# KalmanFilter / UnscentedKalmanFilter (the reference)
FILTER_BACKENDS = ("compiled", "filterpy")
#: Every this many steps a filter checks that P is positive definite (a Cholesky
#: factorisation every sample would cost a third of the KF).
REPAIR_CHECK_EVERY = 100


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
    filter_backend : {"compiled", "filterpy"}
        How a sample is filtered: one compiled kernel (:mod:`hydro_estimator.compiled`)
        or filterpy's ``predict``/``update`` (the reference; the same estimates to
        rounding, several times slower).
    """

    q_diagonal: tuple[float, ...] | None = None
    r_diagonal: tuple[float, ...] | None = None
    dt: float = 1e-3
    supply_pressure: float = 8.3
    substeps: int = 4
    filter_backend: str = "compiled"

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
        if self.filter_backend not in FILTER_BACKENDS:
            raise ParameterError(f"filter_backend = {self.filter_backend!r} is not allowed "
                                 f"(allowed: {', '.join(FILTER_BACKENDS)})")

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

    def count_repair(self, what: str) -> None:
        """Count and note what :func:`repair_covariance` did (``"reset"`` or
        ``"repaired"``) at this step."""
        if what == "reset":
            self.covariance_resets += 1
        else:
            self.covariance_repairs += 1
        self.note(f"covariance {what} at step {self.steps}")

    def count_update(self, used: int, channels: int, ok: bool | None = None) -> bool:
        """Count a sample whose update used ``used`` of its ``channels`` measurement
        channels: none, a skipped update (predict only); some, a partial one. Whether the
        filter's covariance check is due: P not known to be fine (``ok`` not True) or
        every ``REPAIR_CHECK_EVERY`` steps."""
        if used == 0:
            self.skipped_updates += 1
        elif used < channels:
            self.partial_updates += 1
        return ok is not True or not self.steps % REPAIR_CHECK_EVERY


class Estimate(NamedTuple):
    """One filtered sample, thesis units (immutable; a named tuple, since one is built
    every sample: 0.4 us against a frozen dataclass' 1.9)."""

    x: float  #: position [mm]
    v: float  #: velocity [mm/s]
    p_a: float  #: [MPa]
    p_b: float  #: [MPa]
    p_load: float  #: gamma p_A - p_B [MPa], Eq. (3.21)

    @classmethod
    def of_state(cls, x: Array, gamma: float) -> Estimate:
        """The estimate of a filter state ``x = [x, x_dot, p_A, p_B]`` (4,) [mm, mm/s,
        MPa, MPa] of a cylinder with area ratio ``gamma``."""
        pos, vel, p_a, p_b = x.tolist()
        return tuple.__new__(cls, (pos, vel, p_a, p_b, gamma * p_a - p_b))


def initial_state(z: Array, velocity: float = 0.0) -> Array:
    """The filter state ``[x, x_dot, p_A, p_B]`` (4,) a filter starts at: the measurement
    ``z = [x [mm], p_A [MPa], p_B [MPa]]`` (3,) and ``velocity`` [mm/s]."""
    return np.array([z[0], velocity, z[1], z[2]], dtype=float)


class StateFilter:
    """The start at rest, the estimate and the covariance repair that the pump drive's KF
    and the valve drive's UKF share. ``_holder`` is the filterpy filter that holds the
    state ``x`` (4,) and its covariance ``P`` (4, 4); a subclass sets ``P0``, ``gamma``,
    ``health`` and ``initialised``."""

    _holder: Any
    P0: Array
    gamma: float
    health: FilterHealth
    initialised: bool

    def samples_before_check(self) -> int:
        """Samples this filter steps before the one whose covariance check is due
        (:meth:`FilterHealth.count_update`, every ``REPAIR_CHECK_EVERY`` steps): how far a
        compiled loop may step it without the checks (:meth:`stepped` counts them)."""
        return -(self.health.steps + 1) % REPAIR_CHECK_EVERY

    def stepped(self, samples: int) -> None:
        """A compiled loop stepped the filter ``samples`` samples, every channel used, the
        covariance fine (no count but the steps')."""
        self.health.steps += samples

    def initialise(self, z: Array, velocity: float = 0.0) -> None:
        """Start at the measurement ``z = [x, p_A, p_B]`` at rest."""
        self._holder.x = initial_state(z, velocity)
        self._holder.P = self.P0.copy()
        self.initialised = True

    def estimate(self) -> Estimate:
        """The current estimate."""
        return Estimate.of_state(self._holder.x, self.gamma)

    def start_or_run(self, z: Array) -> Estimate | None:
        """Count a step; until the filter has started, the first sample with every channel
        of ``z`` finite starts it (at rest) and the ones before are skipped. The estimate
        of a sample the filter does not run (NaN before the start), or ``None``: it runs
        this one."""
        health = self.health
        health.steps += 1
        if self.initialised:
            return None
        if not np.all(np.isfinite(z)):
            health.skipped_updates += 1
            return Estimate(x=np.nan, v=np.nan, p_a=np.nan, p_b=np.nan, p_load=np.nan)
        self.initialise(z)
        return self.estimate()

    def check(self, ok: bool | None = None, *, force: bool = False) -> None:
        """:meth:`repair` when ``force``, when P fails the filter's quick test
        (:meth:`_quick_ok`; ``ok``: its result, had already), or every
        ``REPAIR_CHECK_EVERY`` steps (the full positive-definiteness test)."""
        if ok is None:
            ok = self._quick_ok()
        if force or not ok or not self.health.steps % REPAIR_CHECK_EVERY:
            self.repair()

    def _quick_ok(self) -> bool:
        """The test of P a filter can afford every sample."""
        return bool(np.all(np.isfinite(self._holder.P)))

    def repair(self) -> None:
        """Make ``P`` a covariance again (:func:`repair_covariance`); a reset with a state
        that is not finite either makes the next finite sample start the filter again."""
        holder = self._holder
        P, what = repair_covariance(holder.P, self.P0)
        if what:
            holder.P = P
            self.health.count_repair(what)
            if what == "reset" and not np.all(np.isfinite(holder.x)):
                self.initialised = False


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
