"""Unscented Kalman filter of the valve drive (4.5.3-4.5.4), on filterpy's UKF.

The process model is the nonlinear valve-drive model of :mod:`hydro_plant.model`
(orifices (3.66), moving chamber volumes, load (3.23)) with the supply held at the
filter's supply pressure and an ideal spool — the model of Appendix C's
``StateMatrix`` — integrated with classical RK4, 4 sub-steps per 1 ms sample (4.5.4).
The sigma points are filterpy's :class:`~filterpy.kalman.JulierSigmaPoints` with
kappa = 0: the 2n points ``x +- sqrt(n P)`` with equal weights 1/(2n) of (4.91)-(4.95),
(4.98)-(4.102) (the centre point gets weight 0). Noise is additive (Q, R of
(4.117), (4.116)) rather than augmented as in Appendix C; for additive Gaussian noise
the two give the same first two moments.

Two backends do a sample (``EstimatorConfig.filter_backend``). ``compiled`` (default):
one call of :func:`hydro_estimator.compiled.ukf_sample`, predict and update in place on
``x`` and ``P`` with the compiled functions below, in filterpy's order (it leaves
filterpy's ``K``, ``S``, ``y``, priors and posteriors as they were; ``sigmas_f`` holds the
prior's sigma points as after filterpy's predict). ``filterpy``: filterpy's ``predict``
and ``update``. In both, all sigma points go through the model in **one** call of the
compiled, batched RK4 (:meth:`ValveUnscentedKalmanFilter.compute_process_sigmas`);
filterpy's ``predict`` and ``update`` run as they are, with their hooks filled by
compiled kernels of the same formulas: the Julier sigma points without filterpy's
per-row Python loop (:class:`BatchJulierSigmaPoints`, same points and weights), the
unscented transform (4.101)-(4.105) (:func:`unscented_transform`, for filterpy's
``UT``), the 3x3 inverse of (4.107) (filterpy's ``inv``) and the cross covariance
(4.106) (:meth:`ValveUnscentedKalmanFilter.cross_variance`). Tests check each against
filterpy's own. :class:`PerSigmaPointUKF` is stock filterpy (one model call per sigma point, its
own loops and NumPy/SciPy linear algebra), kept as the benchmark's baseline and to test
that both give the same estimates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from filterpy.kalman import JulierSigmaPoints, UnscentedKalmanFilter
from numpy.typing import NDArray

from hydro_estimator.common import (
    VALVE_Q,
    Estimate,
    EstimatorConfig,
    FilterHealth,
    StateFilter,
)
from hydro_estimator.compiled import (
    inverse,
    julier_rows,
    mean_covariance,
    pack_coefficients,
    pack_ukf_constants,
    ukf_sample,
    ukf_scratch,
    upper_cholesky,
)
from hydro_plant.model import N_STATES, make_workspace, model_coefficients, rig_step
from hydro_plant.params import RigParams

__all__ = ["ValveUnscentedKalmanFilter", "PerSigmaPointUKF", "BatchJulierSigmaPoints",
           "upper_cholesky", "unscented_transform", "inverse"]

Array = NDArray[np.float64]
DIM_X = 4
MEASURED = np.array([0, 2, 3])


def unscented_transform(sigmas: Array, Wm: Array, Wc: Array, noise_cov: Array | None = None,
                        mean_fn: Any = None, residual_fn: Any = None) -> tuple[Array, Array]:
    """filterpy's ``unscented_transform`` (additive noise, plain residuals), compiled.

    ``x = sum_i Wm_i s_i``, ``P = sum_i Wc_i (s_i - x)(s_i - x)^T + noise`` — (4.101)-
    (4.102), (4.104)-(4.105). Same signature as filterpy's, for its ``UT`` hook; custom
    mean or residual functions are not supported (this filter has none).
    """
    if mean_fn is not None or (residual_fn is not None and residual_fn is not np.subtract):
        raise TypeError("custom mean_fn/residual_fn: use filterpy's unscented_transform")
    n = sigmas.shape[1]
    x, P = np.empty(n), np.empty((n, n))
    noise = np.zeros((n, n)) if noise_cov is None else np.asarray(noise_cov, dtype=float)
    mean_covariance(np.ascontiguousarray(sigmas), Wm, Wc, noise, x, P)
    return x, P


class BatchJulierSigmaPoints(JulierSigmaPoints):
    """filterpy's Julier sigma points (and weights), the rows built in one operation.

    ``sigma_points(x, P)`` returns the same (2n+1, n) array as
    :meth:`JulierSigmaPoints.sigma_points`: ``x``, ``x + U_k``, ``x - U_k`` with
    ``U^T U = (n + kappa) P`` (4.98)-(4.99).
    """

    def __init__(self, n: int, kappa: float = 0.0) -> None:
        super().__init__(n, kappa=kappa, sqrt_method=upper_cholesky)

    def sigma_points(self, x: Array, P: Array) -> Array:
        n = self.n
        U = self.sqrt((n + self.kappa) * np.asarray(P, dtype=float))
        sigmas = np.empty((2 * n + 1, n))
        julier_rows(np.asarray(x, dtype=float), U, sigmas)
        return sigmas


def _hx(x: Array) -> Array:
    """Measurement model h[]: position and both chamber pressures (Appendix C hfunc)."""
    return x[MEASURED]


class _ValveFilterBase(StateFilter, UnscentedKalmanFilter):
    """Model, tuning and the per-sample step shared by the batched and per-point UKFs."""

    UT: Any = None  # the unscented transform hook (None: filterpy's own)
    _holder = property(lambda self: self)  # filterpy's UKF holds x and P itself

    def __init__(self, params: RigParams, config: EstimatorConfig | None = None, *,
                 points: JulierSigmaPoints | None = None) -> None:
        config = config or EstimatorConfig()
        points = points or JulierSigmaPoints(DIM_X, kappa=0.0)
        super().__init__(dim_x=DIM_X, dim_z=3, dt=config.dt, hx=_hx, fx=self._fx_one,
                         points=points)
        self.config = config
        self.gamma = params.cylinder.gamma
        self.coeffs = model_coefficients(params, "valve", supply_dynamic=False,
                                         ideal_actuators=True, with_friction=False
                                         )._replace(supply_pressure=config.supply_pressure)
        self.substeps = config.substeps
        self.Q = config.Q(VALVE_Q)
        self.R = config.R(params)
        self.P0 = np.diag([self.R[0, 0], 100.0, self.R[1, 1], self.R[2, 2]])
        self.P = self.P0.copy()
        self.health = FilterHealth()
        self.initialised = False
        self._U = np.zeros(2)
        self._one = np.zeros((1, N_STATES))
        self._one_work = make_workspace(1)
        self.UT: Any = None  # filterpy's own unscented_transform

    def _fx_one(self, x: Array, dt: float, u: float = 0.0) -> Array:
        """f[] for one sigma point: RK4 of the valve model over ``dt`` (Appendix C ffunc)."""
        row = self._one
        row[0, :DIM_X] = x
        row[0, 4] = self.coeffs.supply_pressure
        row[0, 5:] = 0.0
        self._U[0] = u
        rig_step(row, self._U, self.coeffs, dt, self.substeps, self._one_work)
        return row[0, :DIM_X].copy()

    def step(self, z: Array, spool_command: float) -> Estimate:
        """One sample: predict with last sample's spool command [V], update with ``z``.

        Parameters
        ----------
        z : (3,) array
            ``[x mm, p_A MPa, p_B MPa]``; NaN channels are not used.
        spool_command
            The command held over the last sample [V].
        """
        not_run = self.start_or_run(z)
        if not_run is not None:
            return not_run
        m, finite = self._sample(z, float(spool_command))
        if self.health.count_update(m, len(z), finite):
            self.check(finite)
        return self.estimate()

    def _sample(self, z: Array, u: float) -> tuple[int, bool | None]:
        """filterpy's predict and update; returns the channels used (and ``None``: P's
        finiteness not checked yet)."""
        ut = self.UT  # filterpy's predict/update take the UT hook per call only
        try:
            self.predict(UT=ut, u=u)
        except np.linalg.LinAlgError:  # P lost positive definiteness: repair, predict again
            self.check(force=True)
            self.predict(UT=ut, u=u)
        valid = np.isfinite(z)
        if valid.all():
            self.update(z, UT=ut)
        elif valid.any():
            rows = MEASURED[valid]
            self.update(z[valid], R=self.R[np.ix_(valid, valid)], UT=ut,
                        hx=lambda x: x[rows])
        return int(valid.sum()), None


class ValveUnscentedKalmanFilter(_ValveFilterBase):
    """The valve drive's UKF with all sigma points propagated in one batched call.

    Parameters
    ----------
    params
        Rig parameters (model and default R).
    config
        Tuning; Q defaults to (4.117), R to the sensor variances (4.116); the model's
        supply pressure to ``config.supply_pressure``.

    Attributes
    ----------
    compiled : bool
        ``config.filter_backend == "compiled"``: a sample is one call of
        :func:`~hydro_estimator.compiled.ukf_sample`, which updates ``x`` (4,), ``P`` (4, 4)
        and ``sigmas_f`` (9, 4) in place.
    """

    def __init__(self, params: RigParams, config: EstimatorConfig | None = None) -> None:
        super().__init__(params, config, points=BatchJulierSigmaPoints(DIM_X, kappa=0.0))
        self.UT = unscented_transform
        self.inv = inverse
        n = self._num_sigmas
        self._rows = np.zeros((n, N_STATES))
        self._work = make_workspace(n)
        self.compiled = self.config.filter_backend == "compiled"
        self._constants = pack_ukf_constants(self.points_fn.kappa, self.config.dt,
                                             self.substeps, self.Wm, self.Wc,
                                             pack_coefficients(self.coeffs))
        # the compiled update's y, S (views of its scratch); filterpy keeps y[:m], S[:m, :m]
        self._scratch, y, S = ukf_scratch(n)
        self._innovations = [(y[:m], S[:m, :m]) for m in range(len(MEASURED) + 1)]
        if self.compiled:  # compile (or load from numba's cache) now, not at the first sample
            x0 = np.array([self.coeffs.x0, 0.0, 1.0, 1.0])
            ukf_sample(x0, self.P0.copy(), 0.0, np.array([x0[0], 1.0, np.nan]), self.Q,
                       self.R, MEASURED, self._constants, self.sigmas_f, self._scratch)

    def _sample(self, z: Array, u: float) -> tuple[int, bool | None]:
        """The compiled step (``filter_backend = "compiled"``: one call of
        :func:`hydro_estimator.compiled.ukf_sample` on ``x``, ``P``, in place) or
        filterpy's."""
        if not self.compiled:
            return super()._sample(z, u)
        m, finite = ukf_sample(self.x, self.P, u, z, self.Q, self.R, MEASURED,
                               self._constants, self.sigmas_f, self._scratch)
        if m < 0:  # P lost positive definiteness: repair, predict again (as filterpy's path)
            self.check(force=True)
            m, finite = ukf_sample(self.x, self.P, u, z, self.Q, self.R, MEASURED,
                                   self._constants, self.sigmas_f, self._scratch)
            if m < 0:
                raise np.linalg.LinAlgError("the UKF's covariance is not positive definite "
                                            "after a repair")
        self.y, self.S = self._innovations[m]
        return m, finite

    def compiled_inputs(self) -> tuple[Any, ...]:
        """``ukf_sample``'s arguments after the sample's command and z (x, P, Q, R, the
        measured states, the packed constants, sigmas_f, the scratch space), stepped in
        place: what a compiled loop steps this filter with."""
        return (self.x, self.P, self.Q, self.R, MEASURED, self._constants, self.sigmas_f,
                self._scratch)

    def stepped(self, samples: int) -> None:
        super().stepped(samples)
        if samples:
            self.y, self.S = self._innovations[len(MEASURED)]

    def compute_process_sigmas(self, dt: float, fx: Any = None, **fx_args: Any) -> None:
        """Sigma points of (x, P) through f[] (4.100), all in one call of the model."""
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        rows = self._rows
        rows[:, :DIM_X] = sigmas
        rows[:, 4] = self.coeffs.supply_pressure
        rows[:, 5:] = 0.0
        self._U[0] = fx_args.get("u", 0.0)
        rig_step(rows, self._U, self.coeffs, dt, self.substeps, self._work)
        self.sigmas_f[:] = rows[:, :DIM_X]

    def cross_variance(self, x: Array, z: Array, sigmas_f: Array, sigmas_h: Array) -> Array:
        """P_qz of (4.106): sum_i Wc_i (q_i - q)(z_i - z)^T as one product."""
        return ((sigmas_f - x).T * self.Wc) @ (sigmas_h - z)


class PerSigmaPointUKF(_ValveFilterBase):
    """Stock filterpy: one call of the model per sigma point (the benchmark's baseline)."""
