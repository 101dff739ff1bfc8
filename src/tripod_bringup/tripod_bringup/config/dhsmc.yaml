# Double hyperbolic SMC, eq. (2), (3), (7) of the paper:
#   s = e_dot + Lambda e,  qdd* = qdd_d - Lambda e_dot - k1 tanh(a s) - k2 |s| asinh(b s^q)
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw,
# leg1 hip_yaw hip_pitch knee, leg2 ..., leg3 ..., arm 1 2 3); base x y z in m, the rest rad.
#
# How the gains were chosen (the same rule as config/ismc.yaml):
# - lambda_ = 25 rad/s, shared with ID and ISMC.
# - k1 (the tanh term's saturation, the "switching gain" of eq. 8) = 1.5 x eps, eps the
#   largest generalized acceleration the paper's disturbance (3 N m shock) imposed on each
#   coordinate in an ID run with the true state (max |qdd_plant - qdd_commanded|, rounded
#   up): eps = [2 5 0.5 | 40 20 120 | 250 30 30 | 150 40 40 | 150 60 30 | 40 20 10]
#   (m/s^2, rad/s^2). Eq. 8 needs k1 > eps for the reaching condition outside the layer.
#   That eps holds for the disturbance on leg1_hip_yaw only; for a disturbance of a given size
#   on any joint, tripod_controller.gain_condition derives it from the constrained dynamics
#   (python -m tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE).
#   For the paper's own 3 N m it finds eps above these k1 on leg2_hip_pitch (61 vs 60) and
#   arm joints 1 and 2 (71 vs 60, 35 vs 30); config/tuned/dhsmc.yaml scales k1 on eps of any
#   leg joint (issue 27).
# - a = slope / k1, so that near s = 0 every coordinate's surface obeys ds/dt = -slope s with
#   the same slope = 100 1/s (boundary layer |s| < 1/a). The slope was swept over
#   {25, 50, 100, 200} for DHSMC and ISMC alike with the default scenario and both
#   disturbances: base x-y RMSE DHSMC 1.86 / 0.90 / 0.43 / 0.22 mm, ISMC 1.39 / 0.78 / 0.51 /
#   0.40 mm; at 200 DHSMC asked for a foot force outside the friction cone (a foot unloading),
#   so 100 (slope x control period = 0.2) is the largest slope safe for both.
# - k2 = slope (100 1/s) and b = a, q = 1: the double hyperbolic term equals 0.88 k1 at the
#   layer's edge s = 1/a and grows like |s| ln|s| beyond it (faster reaching from large s),
#   while staying second order (b s |s|) inside the layer.
# What these gains buy (seed 0, the paper scenario, measured with the UKF):
# - sensor noise (tests/test_noise_robustness.py, R following the sensors): base x-y RMSE
#   0.38 / 0.35 / 0.44 / 0.74 mm at 1x / 3x / 5x / 10x the encoder noise of config/noise.yaml,
#   footing kept at every level; on the raw encoders the same gains lose the footing from 2x
#   (the slope of 100 1/s amplifies the noise into the torques): the UKF is what makes them
#   usable with noisy sensors.
# - command delay (bench/delay.py, controller_node compensate_delay: true): 0.38 to 0.43 mm
#   for 0 to 6 periods (12 ms); without compensation the robot falls from 3 periods on.
/**/controller_node:  # in any namespace (tripod-launch --namespace, -r __ns:=/NS)
  ros__parameters:
    controller: dhsmc
    lambda_: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0]
    k1: [3.0, 7.5, 0.75, 60.0, 30.0, 180.0, 375.0, 45.0, 45.0, 225.0, 60.0, 60.0, 225.0, 90.0, 45.0, 60.0, 30.0, 15.0]
    a: [33.3333, 13.3333, 133.333, 1.66667, 3.33333, 0.555556, 0.266667, 2.22222, 2.22222, 0.444444, 1.66667, 1.66667, 0.444444, 1.11111, 2.22222, 1.66667, 3.33333, 6.66667]
    k2: [100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0, 100.0]
    b: [33.3333, 13.3333, 133.333, 1.66667, 3.33333, 0.555556, 0.266667, 2.22222, 2.22222, 0.444444, 1.66667, 1.66667, 0.444444, 1.11111, 2.22222, 1.66667, 3.33333, 6.66667]
    q: 1
