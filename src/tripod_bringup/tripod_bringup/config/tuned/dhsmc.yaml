# DHSMC gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 011a75ce20e5a2f2:
# trial 23 of study tripod-tune-dhsmc (30 trials, seed 0), objective J = 0.6012.
# Searched parameters: lambda = 58.4133, slope = 22.7248, kappa = 1.50791, k2 = 676.323, beta = 0.116336, q = 1.
# Rule: K1 = kappa eps, a = slope / K1, b = beta a^q, K2 = k2, Lambda = lambda on every coordinate; every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d0.5-m1-n1-c2-s1006-jleg3_knee, ukf-d0.5-m1.1-n3-c0-s1007-jleg3_knee.
# Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the
# acceleration a disturbance of 3 N m gives each coordinate on the nominal plant, enveloped over leg1_hip_yaw, leg1_hip_pitch, leg1_knee, leg2_hip_yaw, leg2_hip_pitch, leg2_knee, leg3_hip_yaw, leg3_hip_pitch, leg3_knee
# and the stance configurations of the scenario; the switching gain is kappa x eps,
# so eq. 8 holds for a disturbance up to 1.51 x 3 = 4.52 N m on any leg joint (a plant of mass m
# scales eps by about 1/m). For another joint or size: python -m
# tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: dhsmc
    lambda_: [58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965, 58.41331392941965]
    k1: [5.479489332992529, 5.311726706132397, 5.262062021138986, 167.29395058281415, 177.7767640053534, 142.31746436238154, 300.8015972940561, 375.6470647174875, 123.55228640031301, 327.6557817485582, 385.2704367126211, 126.30753250977868, 315.5047793410265, 393.848599148936, 128.78881817948326, 228.43835914394987, 212.69255039421478, 62.49060531921335]
    k2: [676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787, 676.3230288787]
    a: [4.147243802305551, 4.278228047730101, 4.318607056466015, 0.13583741729383925, 0.12782760617337108, 0.1596766656704111, 0.07554739861915519, 0.060495023947926344, 0.18392843093509173, 0.06935564528963983, 0.05898396557481879, 0.17991625459307664, 0.07202673196747242, 0.05769927384573265, 0.17644993173539986, 0.09947881897423665, 0.10684331977746014, 0.36365111299483105]
    b: [0.48247375602032905, 0.4977119392287382, 0.5024094715991196, 0.01580278181220629, 0.01487095242369595, 0.01857614461729434, 0.008788882184617553, 0.007037749121107828, 0.021397497987180394, 0.008068558367729357, 0.006861958633836769, 0.020930737439254134, 0.008379301908148494, 0.006712502736521096, 0.02052747930241812, 0.011572967909020506, 0.012429724476302776, 0.04230571597214787]
    q: 1
