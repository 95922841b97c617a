"""hydro-servo estimation: linear Kalman filter (pump drive) and unscented Kalman filter (valve drive) on filterpy, and the estimator node."""
