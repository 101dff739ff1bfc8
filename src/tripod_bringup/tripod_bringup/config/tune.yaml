# The tuning plan of `tripod-tune` / `make tune` (issue 27; tripod_bringup.sweep.tune_plan).
# Not a ROS parameter file. Every law gets the same budget: `trials` Optuna trials, each one
# run of every training cell with the trial's gains (a cell: one lock-step ClosedLoop run,
# as in tripod-sweep; axes and key as in config/sweep.yaml, plus disturbance_joint: the
# coordinate the shock and load act on, default the paper's leg1_hip_yaw; speed_scale: how
# much faster the square is driven). No `controller` axis: every law runs every cell.
#
# Budget (docs/sweep_and_tuning.md): 3 laws x 30 trials x 8 training cells = 720 cells, plus
# the hand-tuned gains on the training cells (24), then hand-tuned and tuned gains on the
# held-out and statistics cells (6 x 16 UKF + 6 x 10 raw): about 900 cells. Measured: 3144 s
# of CPU in the workers on a shared machine (3.5 s a cell), about 26 minutes on 2 workers.
trials: 30            # per law, the same for every law
seed: 0               # the samplers' seed: the studies are reproducible from it
startup_trials: 8     # TPE's random start-up trials (trial 0 is each law's hand-tuning rule)
scenario: {}          # overrides of config/scenario.yaml for every cell (the paper's: none)

# What the studies see: the disturbance on three joints (the paper's leg 1 hip yaw, leg 2's
# weight-bearing hip pitch, leg 3's knee), scales 0.5 (the knee) to 2, plant mass 0.9 to 1.2, encoder
# noise 1x to 3x, command delay 0 to 3 periods; UKF; a seed of its own per cell (1000 on,
# none of them held-out's). A knee's disturbance is 0.5x (1.5 N m): 3 N m on a knee alone
# pushes its foot to the friction cone (tripod_controller.gain_condition), and in the 30-trial
# run with the knee at 1x every trial of every law lost both knee cells, so no trial could be
# feasible; at 0.5x every hand-tuned law keeps them (foot slip 1.3-1.7 mm), at 0.75x only
# DHSMC keeps one of the two (measured 2026-12-18).
training:
  - {name: paper, seed: 1000}
  - {name: paper 2x heavier, disturbance_scale: 2.0, mass_scale: 1.2, seed: 1001}
  - {name: paper late and noisy, disturbance_scale: 1.5, noise_scale: 3.0, delay_periods: 3, seed: 1002}
  - {name: hip pitch, disturbance_joint: leg2_hip_pitch, seed: 1003}
  - {name: hip pitch 2x lighter, disturbance_joint: leg2_hip_pitch, disturbance_scale: 2.0, mass_scale: 0.9, noise_scale: 2.0, seed: 1004}
  - {name: hip pitch heavier and noisy, disturbance_joint: leg2_hip_pitch, disturbance_scale: 1.5, mass_scale: 1.2, noise_scale: 2.0, seed: 1005}
  - {name: knee late, disturbance_joint: leg3_knee, disturbance_scale: 0.5, delay_periods: 2, seed: 1006}
  - {name: knee heavier and noisy, disturbance_joint: leg3_knee, disturbance_scale: 0.5, mass_scale: 1.1, noise_scale: 3.0, seed: 1007}

# What the tuned gains are judged on, never seen by a study: other seeds, a joint (leg 2's
# knee) and disturbance scales (1.25x, 2.5x) not in training, the square driven 1.5x faster.
held_out:
  - {name: other seeds, seed: [0, 1, 2]}
  - {name: unseen joint, disturbance_joint: leg2_knee, seed: 0}
  - {name: unseen joint heavier and noisy, disturbance_joint: leg2_knee, mass_scale: 1.2, noise_scale: 2.0, seed: 0}
  - {name: unseen scale, disturbance_scale: 2.5, seed: 0}
  - {name: unseen scale on the hip pitch, disturbance_joint: leg2_hip_pitch, disturbance_scale: 1.25, delay_periods: 1, seed: 0}
  - {name: faster square, speed_scale: 1.5, seed: 0}
  - {name: faster square hip pitch heavier and noisy, disturbance_joint: leg2_hip_pitch, disturbance_scale: 1.5, mass_scale: 1.2, noise_scale: 2.0, speed_scale: 1.5, seed: 0}

# docs/results.md's headline ratios (DHSMC/ID, DHSMC/ISMC, the UKF's chattering cut) over these
# seeds of the paper cell, hand-tuned and tuned gains, on the UKF and the raw sensors.
statistics:
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  estimators: [ukf, raw]
