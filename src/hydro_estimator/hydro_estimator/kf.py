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

Two backends do the sample (``EstimatorConfig.filter_backend``): ``compiled`` (default),
one call of :func:`hydro_estimator.compiled.kf_step` that updates ``kf.x`` and ``kf.P``
in place, and ``filterpy``, filterpy's own ``predict``/``update`` (which also keep
``kf.K``, ``kf.S``, ``kf.y``, priors and posteriors: the compiled step leaves those as
they were). Both compute the same formulas in the same order.
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import KalmanFilter
from numpy.typing import NDArray

from hydro_estimator.common import (
    PUMP_Q,
    Estimate,
    EstimatorConfig,
    FilterHealth,
    H,
    StateFilter,
)
from hydro_estimator.compiled import kf_step
from hydro_msgs_py.units import MM_PER_M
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
    from scipy import signal  # here: 1-2 s to import, for the filter's construction only

    A, B = pump_state_space_4th(params, inputs="speeds")
    gravity = np.array([[0.0], [-params.load.gravity_m_per_s2 * MM_PER_M], [0.0], [0.0]])
    F, G, *_ = signal.cont2discrete((A, np.hstack([B, gravity]), np.eye(4), np.zeros((4, 3))),
                                    dt, method="zoh")
    return F, G


class PumpKalmanFilter(StateFilter):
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
    compiled : bool
        ``config.filter_backend == "compiled"``: a sample is one call of
        :func:`~hydro_estimator.compiled.kf_step`, which updates ``kf.x`` and ``kf.P`` in
        place.
    """

    def __init__(self, params: RigParams, config: EstimatorConfig | None = None) -> None:
        self.config = config or EstimatorConfig()
        self.gamma = params.cylinder.gamma
        kf = KalmanFilter(dim_x=4, dim_z=3, dim_u=3)
        kf.F, kf.B = map(np.ascontiguousarray, discrete_pump_model(params, self.config.dt))
        kf.H = H.copy()
        kf.Q = self.config.Q(PUMP_Q)
        kf.R = self.config.R(params)
        self.P0 = np.diag([kf.R[0, 0], 100.0, kf.R[1, 1], kf.R[2, 2]])
        kf.P = self.P0.copy()
        self.kf = self._holder = kf
        self.health = FilterHealth()
        self._u = np.array([0.0, 0.0, 1.0])
        self._y, self._S = np.zeros(3), np.zeros((3, 3))  # the compiled update's y, S
        # filterpy keeps y[:m], S[:m, :m] of an update with m channels: the views, made once
        self._innovations = [(self._y[:m], self._S[:m, :m]) for m in range(4)]
        self.compiled = self.config.filter_backend == "compiled"
        if self.compiled:  # compile (or load from numba's cache) now, not at the first sample
            kf_step(np.zeros(4), self.P0.copy(), kf.F, kf.B, self._u, kf.H, kf.Q, kf.R,
                    np.zeros(3), self._y, self._S)
        self.initialised = False

    def step(self, z: Array, speeds: Array) -> Estimate:
        """One sample: predict with last sample's pump speeds, update with ``z``.

        Parameters
        ----------
        z : (3,) array
            ``[x mm, p_A MPa, p_B MPa]``; NaN channels are not used.
        speeds : (2,) array
            Total pump speeds ``[n1, n2]`` [rev/s] held over the last sample.
        """
        not_run = self.start_or_run(z)
        if not_run is not None:
            return not_run
        kf = self.kf
        self._u[0] = speeds[0]
        self._u[1] = speeds[1]
        if self.compiled:
            m, ok = kf_step(kf.x, kf.P, kf.F, kf.B, self._u, kf.H, kf.Q, kf.R, z, self._y,
                            self._S)
            kf.y, kf.S = self._innovations[m]
        else:
            m, ok = self._filterpy_step(z), None
        if self.health.count_update(m, len(z), ok):
            self.check(ok)
        return self.estimate()

    def compiled_inputs(self, speeds: Array) -> tuple[Array, ...]:
        """``kf_step``'s arrays, stepped in place (x, P, F, B, the input u, H, Q, R, and the
        update's y and S, filterpy's ``y``, ``S`` of a full update): what a compiled loop
        steps this filter with, ``u`` holding the pump ``speeds`` of the last sample (as
        :meth:`step` takes them), then each sample's."""
        kf = self.kf
        self._u[0] = speeds[0]
        self._u[1] = speeds[1]
        return kf.x, kf.P, kf.F, kf.B, self._u, kf.H, kf.Q, kf.R, self._y, self._S

    def stepped(self, samples: int) -> None:
        super().stepped(samples)
        if samples:
            self.kf.y, self.kf.S = self._innovations[3]

    def _filterpy_step(self, z: Array) -> int:
        """Predict and update with filterpy; returns the number of channels used."""
        kf = self.kf
        kf.predict(u=self._u)
        valid = np.isfinite(z)
        if valid.all():
            kf.update(z)
        elif valid.any():
            kf.update(z[valid], R=kf.R[np.ix_(valid, valid)], H=kf.H[valid])
        return int(valid.sum())

    def _quick_ok(self) -> bool:
        """P's diagonal finite and positive."""
        d = self.kf.P.diagonal()
        return bool(d.min() > 0.0 and math.isfinite(d.sum()))
