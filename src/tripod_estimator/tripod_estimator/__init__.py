"""tripod_estimator: Unscented Kalman filter on the tripod's 36-dimensional state with the nonlinear dynamics as process model."""
