# ID gains tuned by tripod-tune (issue 27; `make tune`: config/tune.yaml), plan digest 011a75ce20e5a2f2:
# trial 19 of study tripod-tune-id (30 trials, seed 0), objective J = 0.6101.
# Searched parameters: omega = 48.3216.
# Rule: K_p = omega^2, K_d = 2 omega on every coordinate (critically damped); every array below follows from them exactly.
# Objective: minimise J = R x max(1, r) + 100 mm x (cells that lost their footing), where R is the mean base x-y RMSE (mm) over the training cells that kept their footing (100 mm if none did) and r the chattering ratio: the trial's torque_hf_power_nm2 (the commanded torque's power above 50 Hz) summed over the cells it kept, over the hand-tuned ISMC's on the same cells.
# Constraints: footing in every training cell (a lost cell costs 100 mm); chattering budget r <= 1 (above it R is multiplied by r); a trial meeting both is feasible, and the tuned gains are the best feasible trial's.
# Training cells (the study saw only these): ukf-d1-m1-n1-c0-s1000, ukf-d2-m1.2-n1-c0-s1001, ukf-d1.5-m1-n3-c3-s1002, ukf-d1-m1-n1-c0-s1003-jleg2_hip_pitch, ukf-d2-m0.9-n2-c0-s1004-jleg2_hip_pitch, ukf-d1.5-m1.2-n2-c0-s1005-jleg2_hip_pitch, ukf-d0.5-m1-n1-c2-s1006-jleg3_knee, ukf-d0.5-m1.1-n3-c0-s1007-jleg3_knee.
# Arrays: one value per coordinate in COORDINATES order (base x y z roll pitch yaw, legs 1-3
# hip_yaw hip_pitch knee, arm 1 2 3).
/**/controller_node:  # in any namespace (tripod-launch --namespace)
  ros__parameters:
    controller: id
    kp: [2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337, 2334.97853411337]
    kd: [96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801, 96.64323119832801]
