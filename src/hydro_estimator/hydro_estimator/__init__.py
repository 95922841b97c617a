"""hydro-servo estimation: linear Kalman filter (pump drive) and unscented Kalman filter
(valve drive) on filterpy, with compiled steps (:mod:`hydro_estimator.compiled`), and the
estimator node.

:func:`make_estimator` builds the filter of a drive; the node and the offline simulator
both use it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hydro_estimator.common import Estimate, EstimatorConfig, FilterHealth
from hydro_msgs_py.lazy import lazy_attributes
from hydro_plant.errors import ParameterError
from hydro_plant.params import RigParams

if TYPE_CHECKING:
    from hydro_estimator.kf import PumpKalmanFilter
    from hydro_estimator.ukf import ValveUnscentedKalmanFilter

# The filters load their module (and filterpy, scipy: 1-2 s) on first use (PEP 562):
# ``hydro launch`` and the run configuration need only the configuration classes.
_MODULE_OF = {"PumpKalmanFilter": "kf", "ValveUnscentedKalmanFilter": "ukf",
              "PerSigmaPointUKF": "ukf"}

__all__ = ["Estimate", "EstimatorConfig", "FilterHealth", "PumpKalmanFilter",
           "ValveUnscentedKalmanFilter", "PerSigmaPointUKF", "make_estimator"]


def make_estimator(params: RigParams, mode: str, config: EstimatorConfig | None = None
                   ) -> PumpKalmanFilter | ValveUnscentedKalmanFilter:
    """The filter of a drive: KF for ``"pump"``, batched UKF for ``"valve"``.

    Both have ``step(z, u_prev) -> Estimate``, ``initialise(z)`` and ``health``; ``u_prev``
    is the pump speeds [n1, n2] rev/s (pump) or the spool command V (valve). A sample is
    one compiled kernel call, or filterpy's ``predict``/``update`` with
    ``config.filter_backend = "filterpy"``.
    """
    if mode == "pump":
        from hydro_estimator.kf import PumpKalmanFilter

        return PumpKalmanFilter(params, config)
    if mode == "valve":
        from hydro_estimator.ukf import ValveUnscentedKalmanFilter

        return ValveUnscentedKalmanFilter(params, config)
    raise ParameterError(f"mode = {mode!r} is not allowed (allowed: pump, valve)")


__getattr__, __dir__ = lazy_attributes(__name__, globals(), _MODULE_OF)
