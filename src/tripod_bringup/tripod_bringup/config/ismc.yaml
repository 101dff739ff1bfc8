# Integral SMC (DESIGN.md section 3):
#   s = e_dot + Lambda e + Ki int(e),  qdd* = qdd_d - Lambda e_dot - Ki e - k sat(s / phi)
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw,
# leg1 hip_yaw hip_pitch knee, leg2 ..., leg3 ..., arm 1 2 3); base x y z in m, the rest rad.
#
# How the gains were chosen (the same rule as config/dhsmc.yaml):
# - lambda_ = 25 rad/s, shared with ID and DHSMC.
# - ki = Lambda^2 / 4 = 156.25: on s = 0 the error obeys e_ddot + Lambda e_dot + Ki e = 0,
#   critically damped (double pole at Lambda / 2).
# - k (switching gain) = DHSMC's k1 = 1.5 x eps, eps the disturbance acceleration bound per
#   coordinate measured in an ID run (see config/dhsmc.yaml).
#   For a disturbance elsewhere, eq. 8's eps per joint: tripod_controller.gain_condition
#   (config/dhsmc.yaml says what it finds for these gains; config/tuned/ismc.yaml scales k
#   on eps of any leg joint).
# - phi = k / slope with the same slope = 100 1/s as DHSMC's k1 a: inside the boundary layer
#   ds/dt = -100 s for both sliding-mode laws. Sweep of the slope {25, 50, 100, 200}: base
#   x-y RMSE 1.39 / 0.78 / 0.51 / 0.40 mm; 100 is the value safe for both laws (DHSMC left
#   the friction cone at 200).
# What these gains buy (seed 0, the paper scenario, measured with the UKF):
# - sensor noise (tests/test_noise_robustness.py): base x-y RMSE 0.47 / 0.51 / 0.57 / 0.67 mm
#   at 1x / 3x / 5x / 10x the encoder noise, footing kept at every level (raw encoders: lost
#   from 5x).
# - command delay (bench/delay.py, compensated): 0.47 to 0.57 mm for 0 to 6 periods;
#   without compensation the robot falls from 4 periods on.
/**/controller_node:  # in any namespace (tripod-launch --namespace, -r __ns:=/NS)
  ros__parameters:
    controller: ismc
    lambda_: [25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0, 25.0]
    ki: [156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25, 156.25]
    k: [3.0, 7.5, 0.75, 60.0, 30.0, 180.0, 375.0, 45.0, 45.0, 225.0, 60.0, 60.0, 225.0, 90.0, 45.0, 60.0, 30.0, 15.0]
    phi: [0.03, 0.075, 0.0075, 0.6, 0.3, 1.8, 3.75, 0.45, 0.45, 2.25, 0.6, 0.6, 2.25, 0.9, 0.45, 0.6, 0.3, 0.15]
