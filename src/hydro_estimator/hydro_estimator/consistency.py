"""Filter consistency: a normalised-innovation-squared (NIS) test over a sliding window.

A Kalman filter whose model and noise covariances are right has innovations
``nu_k = z_k - H x_k^-`` (the update of Eq. (4.84)-(4.86)) that are zero-mean, white
and of covariance ``S_k = H P_k^- H^T + R``; then ``eps_k = nu_k^T S_k^-1 nu_k`` is
chi-square with ``m_k`` degrees of freedom (``m_k`` the channels used in the update),
and the sum over a window of ``N`` samples is chi-square with ``sum m_k`` degrees of
freedom (Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to Tracking and
Navigation*, 5.4.2). :class:`NisMonitor` flags the filter as *diverged* when that
windowed sum exceeds the chi-square quantile of ``1 - false_alarm``: a model wrong in
a gain, or a transducer with an offset, makes the innovations biased and the sum grows
far beyond the bound within a few samples.

The thesis' R (4.114) is the transducers' noise variance only. The rig's transducers
also round their output (``sensors.position_resolution_mm``,
``sensors.pressure_resolution_MPa``: 0.4 MPa, a quantisation variance of
``0.4^2 / 12 = 0.013 MPa^2``, twice R_22), which a filter with that R does not know:
on the simulated plant its NIS averages 2.1 times its degrees of freedom. The test
therefore uses ``S + R_q`` with ``R_q = diag(resolution^2 / 12)`` (a uniform rounding
error); with it the pump KF's NIS averages 0.9 per degree of freedom.

False alarms: the test runs at every sample on overlapping windows, so the probability
of a false alarm in a run of ``n`` samples is at most ``n * false_alarm`` (union
bound). The default ``1e-9`` gives at most one in 10^6 s (11 days) of running at 1 kHz
for a consistent filter. The UKF of the valve drive (Q of (4.117)) is slightly
over-confident in p_A (its NIS averages 1.2 per degree of freedom); the default window
of 50 samples keeps that bias below the bound.

The innovation and its covariance come from the filter's public attributes, as
filterpy names them (``y``, ``S``; :func:`innovation_of`): both filters of this package
expose them after every update. :func:`checked_step` steps a filter and tests the
innovation of its update (none for the initialising sample or a predict-only one).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = ["NisConfig", "NisMonitor", "innovation_of", "resolution_covariance", "checked_step"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class NisConfig:
    """Parameters of the NIS test.

    Attributes
    ----------
    window : int
        Samples in the sliding window ``N`` (at 1 kHz, 50 = 50 ms).
    false_alarm : float
        Probability that one test of a consistent filter exceeds the bound (0 < p < 0.5).
    """

    window: int = 50
    false_alarm: float = 1e-9

    def __post_init__(self) -> None:
        if not (isinstance(self.window, int) and not isinstance(self.window, bool)
                and 1 <= self.window <= 100_000):
            raise ParameterError(f"window = {self.window!r} is out of range (allowed: integer "
                                 f"1 to 100000 samples)")
        if not 0.0 < self.false_alarm < 0.5:
            raise ParameterError(f"false_alarm = {self.false_alarm!r} is out of range "
                                 f"(allowed: 0 < p < 0.5)")


def resolution_covariance(params: RigParams) -> Array:
    """``R_q = diag(Delta^2 / 12)`` of the measured channels ``[x, p_A, p_B]``.

    Parameters
    ----------
    params
        Rig parameters (``sensors.position_resolution_mm`` [mm],
        ``sensors.pressure_resolution_MPa`` [MPa]).

    Returns
    -------
    (3, 3) ndarray
        [mm^2, MPa^2, MPa^2] on the diagonal (0 for a channel of resolution 0).
    """
    s = params.sensors
    res = np.array([s.position_resolution_mm, s.pressure_resolution_MPa,
                    s.pressure_resolution_MPa])
    return np.diag(res ** 2 / 12.0)


def innovation_of(filt: Any) -> tuple[Array, Array]:
    """The innovation ``nu`` (m,) and its covariance ``S`` (m, m) of the last update.

    ``filt`` is a :class:`~hydro_estimator.kf.PumpKalmanFilter` (its filterpy filter
    ``kf``) or a valve UKF (a filterpy ``UnscentedKalmanFilter`` itself); both keep
    filterpy's ``y`` and ``S``. A partial update leaves the used channels only (``m <
    3``).
    """
    inner = getattr(filt, "kf", filt)
    return np.atleast_1d(np.asarray(inner.y, dtype=float)), np.atleast_2d(
        np.asarray(inner.S, dtype=float))


class NisMonitor:
    """The windowed NIS test (see the module docstring); latches once it flags.

    Parameters
    ----------
    config
        Window length and false-alarm probability.
    extra_covariance
        ``R_q`` (3, 3) added to ``S`` (:func:`resolution_covariance`); default none.
        For a partial update the rows and columns of the used channels are taken.

    Attributes
    ----------
    diverged : bool
        Latched: the windowed NIS exceeded the bound at least once (:meth:`reset`).
    tests : int
        Tests made (samples with a full window).
    last_mean : float
        The last windowed NIS sum divided by its degrees of freedom (1 on average for a
        consistent filter).
    peak_mean : float
        The largest ``last_mean`` seen.
    flagged_at : int or None
        The ``ns`` [ns] of the sample that set ``diverged``.
    message : str
        Why it flagged (``""`` while consistent).
    """

    def __init__(self, config: NisConfig | None = None, *,
                 extra_covariance: Array | None = None) -> None:
        self.config = config or NisConfig()
        self.extra = None if extra_covariance is None else np.asarray(extra_covariance, float)
        self._nis: deque[float] = deque(maxlen=self.config.window)
        self._dof: deque[int] = deque(maxlen=self.config.window)
        self._bounds: dict[int, float] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the window and the flag."""
        self._nis.clear()
        self._dof.clear()
        self.diverged = False
        self.tests = 0
        self.last_mean = 0.0
        self.peak_mean = 0.0
        self.flagged_at: int | None = None
        self.message = ""

    def bound(self, dof: int) -> float:
        """The chi-square quantile of ``1 - false_alarm`` for ``dof`` degrees of freedom."""
        b = self._bounds.get(dof)
        if b is None:
            b = self._bounds[dof] = float(stats.chi2.isf(self.config.false_alarm, dof))
        return b

    def update(self, ns: int, nu: Array, S: Array, used: NDArray[np.bool_] | None = None
               ) -> bool:
        """Add the innovation of one update; whether the filter is (now) diverged.

        Parameters
        ----------
        ns
            Sample time [ns] (reported in :attr:`flagged_at`).
        nu : (m,) array
            Innovation [mm, MPa, MPa] of the channels used.
        S : (m, m) array
            Its covariance from the filter.
        used : (3,) bool array, optional
            Which channels of ``[x, p_A, p_B]`` ``nu`` holds (default: the first ``m``).
        """
        m = len(nu)
        if self.extra is not None:
            idx = np.flatnonzero(used) if used is not None else np.arange(m)
            S = S + self.extra[np.ix_(idx, idx)]
        eps = float(nu @ np.linalg.solve(S, nu))
        if not np.isfinite(eps):
            eps = np.inf
        self._nis.append(eps)
        self._dof.append(m)
        if len(self._nis) < self.config.window:
            return self.diverged
        self.tests += 1
        total, dof = sum(self._nis), sum(self._dof)  # 50 additions: no drift to manage
        self.last_mean = total / dof
        self.peak_mean = max(self.peak_mean, self.last_mean)
        bound = self.bound(dof)
        if not self.diverged and total > bound:
            self.diverged = True
            self.flagged_at = int(ns)
            self.message = (f"normalised innovation over the last {self.config.window} "
                            f"samples = {total:.4g} (mean {self.last_mean:.3g} per degree "
                            f"of freedom) above the chi-square bound {bound:.4g} ({dof} dof, "
                            f"false alarm {self.config.false_alarm:g}): the model or a "
                            f"transducer is wrong")
        return self.diverged


def checked_step(filt: Any, monitor: NisMonitor, ns: int, z: Array, u: Any) -> Any:
    """``filt.step(z, u)``, then the NIS test of its update; the filter's estimate.

    Parameters
    ----------
    filt
        A filter of :func:`hydro_estimator.make_estimator` (``step``, ``initialised``,
        ``health``).
    monitor
        The test; updated only when the step made an update (not the initialising
        sample, not a predict-only one), with the channels of ``z`` that were finite.
    ns
        Sample time [ns].
    z : (3,) array
        ``[x mm, p_A MPa, p_B MPa]``.
    u
        The filter's input of the last sample (pump speeds [rev/s] or spool command [V]).
    """
    was_running, skipped = filt.initialised, filt.health.skipped_updates
    estimate = filt.step(z, u)
    if was_running and filt.initialised and filt.health.skipped_updates == skipped:
        monitor.update(ns, *innovation_of(filt), np.isfinite(z))
    return estimate
