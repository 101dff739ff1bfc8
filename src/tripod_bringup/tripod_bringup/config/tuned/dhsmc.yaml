# DHSMC gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 6192f5834c322c72:
# trial 8 of study tripod-tune-dhsmc (30 trials, seed 0), objective J = 200.7462 (NO trial met the constraints: the best J is given).
# Searched parameters: lambda = 49.8553, slope = 54.4682, kappa = 1.94986, k2 = 15.0073, beta = 0.545357, q = 5.
# Rule: K1 = kappa eps, a = slope / K1, b = beta a^q, K2 = k2, Lambda = lambda on every coordinate; every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d1-m1-n1-c2-s1006-jleg3_knee, ukf-d1-m1.1-n3-c0-s1007-jleg3_knee.
# Eq. 8 (K1 > eps): eps is tripod_controller.gain_condition.epsilon, the
# acceleration a disturbance of 3 N m gives each coordinate on the nominal plant, enveloped over leg1_hip_yaw, leg1_hip_pitch, leg1_knee, leg2_hip_yaw, leg2_hip_pitch, leg2_knee, leg3_hip_yaw, leg3_hip_pitch, leg3_knee
# and the stance configurations of the scenario; the switching gain is kappa x eps,
# so eq. 8 holds for a disturbance up to 1.95 x 3 = 5.85 N m on any leg joint (a plant of mass m
# scales eps by about 1/m). For another joint or size: python -m
# tripod_controller.gain_condition --joint J --torque-nm T --params THIS_FILE.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: dhsmc
    lambda_: [49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126, 49.85531524613126]
    k1: [7.08543463027157, 6.868503625613344, 6.804283064614156, 216.32496732082393, 229.88011538900554, 184.02829701923122, 388.96143870113707, 485.74284196216377, 159.76336397609384, 423.6861287112032, 498.18666091145013, 163.32612594396272, 407.9738737876557, 509.27893712492823, 166.53463431824946, 295.3897639722193, 275.02912599720634, 80.80554082465457]
    k2: [15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998, 15.007315933444998]
    a: [7.687348360864418, 7.930141302963386, 8.004988001497674, 0.2517888016608377, 0.23694178245412167, 0.2959773316020967, 0.14003497229163994, 0.11213382799632252, 0.34093050456286383, 0.12855791256776605, 0.10933292391124771, 0.3334935178081565, 0.13350904994318344, 0.10695161397901846, 0.3270683273422922, 0.18439435259561918, 0.1980452219143634, 0.6740652155181338]
    b: [14640.770392897975, 17103.529801857345, 17926.04762812973, 0.0005519035326960715, 0.0004072765222415942, 0.0012387206335819768, 2.936727624426966e-05, 9.668617081863011e-06, 0.002511946731948518, 1.915028226855239e-05, 8.519928161133428e-06, 0.0022496663056239823, 2.313314322649409e-05, 7.631639257669464e-06, 0.002041143644847069, 0.00011625702329940012, 0.000166151001863773, 0.07589107441602846]
    q: 5
