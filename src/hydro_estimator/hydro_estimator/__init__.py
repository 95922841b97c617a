"""hydro-servo estimation: linear Kalman filter (pump drive) and unscented Kalman filter
(valve drive) on filterpy, and the estimator node.

:func:`make_estimator` builds the filter of a drive; the node and the offline simulator
both use it.
"""

from __future__ import annotations

from hydro_estimator.common import Estimate, EstimatorConfig, FilterHealth
from hydro_estimator.kf import PumpKalmanFilter
from hydro_estimator.ukf import PerSigmaPointUKF, ValveUnscentedKalmanFilter
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

__all__ = ["Estimate", "EstimatorConfig", "FilterHealth", "PumpKalmanFilter",
           "ValveUnscentedKalmanFilter", "PerSigmaPointUKF", "make_estimator"]


def make_estimator(params: RigParams, mode: str, config: EstimatorConfig | None = None
                   ) -> PumpKalmanFilter | ValveUnscentedKalmanFilter:
    """The filter of a drive: KF for ``"pump"``, batched UKF for ``"valve"``.

    Both have ``step(z, u_prev) -> Estimate``, ``initialise(z)`` and ``health``; ``u_prev``
    is the pump speeds [n1, n2] rev/s (pump) or the spool command V (valve).
    """
    if mode == "pump":
        return PumpKalmanFilter(params, config)
    if mode == "valve":
        return ValveUnscentedKalmanFilter(params, config)
    raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")
