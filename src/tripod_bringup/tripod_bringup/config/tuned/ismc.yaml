# ISMC gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 6192f5834c322c72:
# trial 2 of study tripod-tune-ismc (4 trials, seed 0), objective J = 201.0060 (NO trial met the constraints: the best J is given).
# Searched parameters: lambda = 37.5511, slope = 39.1233, kappa = 1.44414, rho = 0.4167.
# Rule: K = kappa eps, phi = K / slope, K_i = rho lambda^2 / 4, Lambda = lambda on every coordinate; every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d1-m1-n1-c2-s1006-jleg3_knee, ukf-d1-m1.1-n3-c0-s1007-jleg3_knee.
# Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the
# acceleration a disturbance of 3 N m gives each coordinate on the nominal plant, enveloped over leg1_hip_yaw, leg1_hip_pitch, leg1_knee, leg2_hip_yaw, leg2_hip_pitch, leg2_knee, leg3_hip_yaw, leg3_hip_pitch, leg3_knee
# and the stance configurations of the scenario; the switching gain is kappa x eps,
# so eq. 8 holds for a disturbance up to 1.44 x 3 = 4.33 N m on any leg joint (a plant of mass m
# scales eps by about 1/m). For another joint or size: python -m
# tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: ismc
    lambda_: [37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064, 37.55112352582064]
    ki: [146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086, 146.89571090984086]
    k: [5.247754411535243, 5.087086690203039, 5.039522391062532, 160.2188660005406, 170.25834724420383, 136.29866873713192, 288.0802960400401, 359.7604486940148, 118.32709521097125, 313.798781171634, 368.9768354359752, 120.96581828298373, 302.1616608829305, 377.1922159271812, 123.3421670680923, 218.7773958685373, 203.69749839851437, 59.84779416740157]
    phi: [0.13413373181159582, 0.13002703028673362, 0.12881127656725788, 4.095228686013786, 4.351839986593134, 3.483823297537942, 7.36339434717092, 9.195554470969412, 3.0244660116307336, 8.020764360458664, 9.431127298996707, 3.0919123410718337, 7.723317062156534, 9.64111419188853, 3.152652327289922, 5.591997308289555, 5.206551884520445, 1.5297224951533765]
