# ISMC gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 011a75ce20e5a2f2:
# trial 20 of study tripod-tune-ismc (30 trials, seed 0), objective J = 0.5979.
# Searched parameters: lambda = 58.9715, slope = 37.9746, kappa = 1.70723, rho = 0.161183.
# Rule: K = kappa eps, phi = K / slope, K_i = rho lambda^2 / 4, Lambda = lambda on every coordinate; every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d0.5-m1-n1-c2-s1006-jleg3_knee, ukf-d0.5-m1.1-n3-c0-s1007-jleg3_knee.
# Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the
# acceleration a disturbance of 3 N m gives each coordinate on the nominal plant, enveloped over leg1_hip_yaw, leg1_hip_pitch, leg1_knee, leg2_hip_yaw, leg2_hip_pitch, leg2_knee, leg3_hip_yaw, leg3_hip_pitch, leg3_knee
# and the stance configurations of the scenario; the switching gain is kappa x eps,
# so eq. 8 holds for a disturbance up to 1.71 x 3 = 5.12 N m on any leg joint (a plant of mass m
# scales eps by about 1/m). For another joint or size: python -m
# tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: ismc
    lambda_: [58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556, 58.971492860128556]
    ki: [140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272, 140.1338829800272]
    k: [6.2037624377387495, 6.013825124291535, 5.957595813762705, 189.40668803524798, 201.2751086490091, 161.1288362821546, 340.56123428668917, 425.29969643511373, 139.8832969437313, 370.9649764405157, 436.19507556256826, 143.00272856990694, 357.20786738605767, 445.9070904371676, 145.81198795514345, 258.63309985165046, 240.8060267546623, 70.7505474381807]
    phi: [0.1633661174559089, 0.15836442344049662, 0.15688371488008535, 4.987720847637664, 5.300256637887968, 4.243069050077783, 8.968132993449661, 11.19958426182197, 3.6836019025510813, 9.76876669947075, 11.486496567721158, 3.7657471230607236, 9.406495333311936, 11.742246877095615, 3.8397244558968184, 6.8106871906189905, 6.341239859795798, 1.8631020060575731]
