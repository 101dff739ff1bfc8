# DHSMC gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 6192f5834c322c72:
# trial 2 of study tripod-tune-dhsmc (4 trials, seed 0), objective J = 201.4543 (NO trial met the constraints: the best J is given).
# Searched parameters: lambda = 15.073, slope = 51.1575, kappa = 1.71041, k2 = 23.6503, beta = 4.33504, q = 1.
# Rule: K1 = kappa eps, a = slope / K1, b = beta a^q, K2 = k2, Lambda = lambda on every coordinate; every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d1-m1-n1-c2-s1006-jleg3_knee, ukf-d1-m1.1-n3-c0-s1007-jleg3_knee.
# Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the
# acceleration a disturbance of 3 N m gives each coordinate on the nominal plant, enveloped over leg1_hip_yaw, leg1_hip_pitch, leg1_knee, leg2_hip_yaw, leg2_hip_pitch, leg2_knee, leg3_hip_yaw, leg3_hip_pitch, leg3_knee
# and the stance configurations of the scenario; the switching gain is kappa x eps,
# so eq. 8 holds for a disturbance up to 1.71 x 3 = 5.13 N m on any leg joint (a plant of mass m
# scales eps by about 1/m). For another joint or size: python -m
# tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: dhsmc
    lambda_: [15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688, 15.072990590932688]
    k1: [6.215320518350052, 6.025029337261711, 5.968695267256624, 189.75956708092417, 201.65009946372209, 161.42903154224783, 341.1957257325615, 426.0920620720467, 140.14391015039038, 371.65611236725397, 437.00774011834415, 143.26915351461344, 357.87337277374337, 446.73784921430456, 146.08364676345442, 259.114952960443, 241.25466667226883, 70.88236108172217]
    k2: [23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524, 23.65031362498524]
    a: [8.23087355722278, 8.490832897321955, 8.570971546293235, 0.26959124164915055, 0.25369448088645813, 0.31690407119095626, 0.14993598525982202, 0.12006212238589309, 0.36503560696468207, 0.1376474531208572, 0.11706318357267055, 0.35707279654537477, 0.14294865501629456, 0.11451350583820996, 0.3501933203172858, 0.197431744944343, 0.21204778340576638, 0.7217242276279533]
    b: [35.68118059089575, 36.80811518609787, 37.15551957596915, 1.1686892906483748, 1.0997761688951984, 1.3737923824904335, 0.649978757410863, 0.5204743143232964, 1.582444600036944, 0.5967074574207588, 0.5074737893326361, 1.547925484343198, 0.6196883890150625, 0.4964208298794999, 1.5181026676082945, 0.8558748590607342, 0.9192359961550931, 3.1287046658880824]
    q: 1
