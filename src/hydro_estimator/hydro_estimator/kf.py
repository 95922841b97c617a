"""Linear Kalman filter of the pump drive (4.5.1-4.5.2), on filterpy's KalmanFilter.

The model is the 4th-order pump model (4.5) discretised by zero-order hold at the
sample time (the thesis' (4.87)-(4.88), computed with ``c2dm``). It is written with the
pump speeds as inputs — ``u = [n1, n2]`` [rev/s], the totals the controller commanded —
which is (4.5) before the pump law is substituted (``B_(4.5) = B_speeds T``, see
:func:`hydro_plant.linear.pump_state_space_4th`), plus the static load: a constant
third input carries the weight ``-m g`` (3.23) that the rig's vertical cylinder feels
(zero for a horizontal one). With that the filter needs no copy of the controller's
settings (p_sum, beta, Psi) and works in open-loop runs with arbitrary pump speeds too.

Per sample: ``predict(u_{k-1})`` (4.82)-(4.83), then ``update(z_k)`` (4.84)-(4.86) with
the measured ``[x, p_A, p_B]``. NaN channels are left out of the update; with none
left the sample is predict-only. ``P`` is kept symmetric positive definite.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray
from scipy import signal

from hydro_estimator.common import (
    PUMP_Q,
    Estimate,
    EstimatorConfig,
    FilterHealth,
    H,
    repair_covariance,
)
from hydro_plant.linear import pump_state_space_4th
from hydro_plant.params import RigParams

__all__ = ["PumpKalmanFilter", "discrete_pump_model"]

Array = NDArray[np.float64]


def discrete_pump_model(params: RigParams, dt: float) -> tuple[Array, Array]:
    """ZOH discretisation of (4.5) with inputs [n1, n2, 1] (the 1 carries gravity).

    Returns
    -------
    F : (4, 4) ndarray
        Phi of (4.70).
    G : (4, 3) ndarray
        Input matrix of (4.70) for ``[n1, n2, 1]``.
    """
    A, B = pump_state_space_4th(params, inputs="speeds")
    gravity = np.array([[0.0], [-params.load.gravity_m_per_s2 * 1000.0], [0.0], [0.0]])
    F, G, *_ = signal.cont2discrete((A, np.hstack([B, gravity]), np.eye(4), np.zeros((4, 3))),
                                    dt, method="zoh")
    return F, G


class PumpKalmanFilter:
    """The pump drive's Kalman filter.

    Parameters
    ----------
    params
        Rig parameters (model and default R).
    config
        Tuning; Q defaults to (4.115), R to the sensor variances (4.114).

    Attributes
    ----------
    kf : filterpy.kalman.KalmanFilter
        The filter (``kf.x`` (4,), ``kf.P`` (4, 4), ``kf.F``, ``kf.B``, ``kf.H``, ``kf.Q``,
        ``kf.R``).
    health : FilterHealth
        Counters of skipped/partial updates and covariance repairs.
    """

    def __init__(self, params: RigParams, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.gamma = params.cylinder.gamma
        kf = KalmanFilter(dim_x=4, dim_z=3, dim_u=3)
        kf.F, kf.B = discrete_pump_model(params, self.config.dt)
        kf.H = H.copy()
        kf.Q = self.config.Q(PUMP_Q)
        kf.R = self.config.R(params)
        self.P0 = np.diag([kf.R[0, 0], 100.0, kf.R[1, 1], kf.R[2, 2]])
        kf.P = self.P0.copy()
        self.kf = kf
        self.health = FilterHealth()
        self._u = np.array([0.0, 0.0, 1.0])
        self.initialised = False

    def initialise(self, z: Array, velocity: float = 0.0) -> None:
        """Start at the measurement ``z = [x, p_A, p_B]`` at rest."""
        self.kf.x = np.array([z[0], velocity, z[1], z[2]], dtype=float)
        self.kf.P = self.P0.copy()
        self.initialised = True

    def step(self, z: Array, speeds: Array) -> Estimate:
        """One sample: predict with last sample's pump speeds, update with ``z``.

        Parameters
        ----------
        z : (3,) array
            ``[x mm, p_A MPa, p_B MPa]``; NaN channels are not used.
        speeds : (2,) array
            Total pump speeds ``[n1, n2]`` [rev/s] held over the last sample.
        """
        kf, health = self.kf, self.health
        health.steps += 1
        if not self.initialised:  # the first usable sample starts the filter
            if not np.all(np.isfinite(z)):
                health.skipped_updates += 1
                return Estimate(x=np.nan, v=np.nan, p_a=np.nan, p_b=np.nan, p_load=np.nan)
            self.initialise(z)
            return self.estimate()
        self._u[0] = speeds[0]
        self._u[1] = speeds[1]
        kf.predict(u=self._u)
        valid = np.isfinite(z)
        if valid.all():
            kf.update(z)
        elif valid.any():
            health.partial_updates += 1
            kf.update(z[valid], R=kf.R[np.ix_(valid, valid)], H=kf.H[valid])
        else:
            health.skipped_updates += 1
        self._check()
        return self.estimate()

    def estimate(self) -> Estimate:
        """The current estimate."""
        x = self.kf.x
        return Estimate(x=x[0], v=x[1], p_a=x[2], p_b=x[3], p_load=self.gamma * x[2] - x[3])

    def _check(self) -> None:
        """Repair P when its diagonal is not finite and positive, or (every 100 steps)
        when it is not positive definite (a Cholesky factorisation each sample would
        cost a third of the filter)."""
        d = self.kf.P.diagonal()
        if d.min() > 0.0 and math.isfinite(d.sum()) and self.health.steps % 100:
            return
        P, what = repair_covariance(self.kf.P, self.P0)
        if what:
            self.kf.P = P
            if what == "reset":
                self.health.covariance_resets += 1
                if not np.all(np.isfinite(self.kf.x)):
                    self.initialised = False
            else:
                self.health.covariance_repairs += 1
            self.health.note(f"covariance {what} at step {self.health.steps}")
