# The default grid of `tripod-sweep` / `make sweep` (issue 12; tripod_bringup.sweep.grid).
# Not a ROS parameter file: a grid is a union of blocks, each block the product of its axes;
# an axis a block does not name takes the top-level value, else its default (controller: all
# three laws; estimator: ukf; disturbance_scale, mass_scale, noise_scale: 1; delay_periods: 0;
# seed: 0). A cell is one lock-step ClosedLoop run of the paper scenario (config/scenario.yaml;
# `scenario:` overrides its fields), named by its key, e.g. dhsmc-ukf-d2-m1.15-n1-c0-s0.
#   disturbance_scale  the shock and the load together (1 = 3 N m shock, 1.5 N m load)
#   mass_scale         the plant's mass over the nominal model of controller and estimator
#   noise_scale        the encoders' white noise (1 = config/noise.yaml); the UKF's R follows
#   delay_periods      lock-step command delay (issue 15), compensated by the controller
# Budget: a paper-scenario cell costs about 5-7 s of CPU with the UKF, 3 s on the raw sensors
# (less when the robot falls: the run is cut); these 84 cells about 530 s, so about 5 minutes
# on 2 idle cores with 2 workers (docs/sweep_and_tuning.md). The plant mass barely moves any
# law's error, so it has three levels; the disturbance, which decides, has six.
seed: [0]
blocks:
  - name: disturbance_x_mass     # the maps: every law on the UKF, nominal noise
    controller: [dhsmc, ismc, id]
    estimator: [ukf]
    disturbance_scale: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    mass_scale: [0.9, 1.0, 1.3]
  - name: noise                  # the UKF against the raw sensors
    controller: [dhsmc, ismc, id]
    estimator: [ukf, raw]
    noise_scale: [1.0, 2.0, 5.0, 10.0]
  - name: delay                  # issue 15: the command delay as an axis
    controller: [dhsmc, ismc, id]
    delay_periods: [0, 1, 2, 4]
