"""tripod_estimator: The stance unscented Kalman filter of the tripod (33 states, the feet as
landmarks) on its noisy sensors."""
