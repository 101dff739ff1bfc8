# UKF of tripod_estimator (EstimatorConfig; issues 4, 10, 14, 19; DESIGN.md section 4).
# A ROS 2 parameter file (--params-file); every key is a field of EstimatorConfig, which
# validates it. The state is the stance state (tripod_estimator.estimator): base pose, arm,
# the three foot centres (x, y), base and arm velocities, and an unmodelled acceleration on
# the nine degrees of freedom; on uneven ground the feet's heights too (foot_heights). Standard deviations per group become the diagonal matrices Q
# (per control period) and P0. The measurement noise R comes from config/noise.yaml (the
# same specification the simulator samples from); an r_* > 0 here overrides it on purpose.
# Noise margin with these values (tests/test_noise_robustness.py, R following the sensors):
# every law keeps its footing up to 10x the encoder noise of config/noise.yaml, the estimate
# at 0.20-0.34 of the raw encoders' position error and 0.06-0.23 of their velocity error.
/**/estimator_node:  # in any namespace (tripod-launch --namespace, -r __ns:=/NS)
  ros__parameters:
    alpha: 0.5                              # sigma-point spread: points at ±alpha·sqrt(n+kappa)·σ ≈ ±2.9σ (n = 33)
    beta: 2.0                               # 2: optimal for Gaussian priors [VdM]
    kappa: 0.0                              # secondary scaling
    q_base_position_m: 2.0e-06              # Q: std per control period
    q_base_orientation_rad: 2.0e-05
    q_arm_rad: 2.0e-05
    q_foot_position_m: 2.0e-06              # the feet's slip
    q_foot_height_m: 2.0e-06                # a foot's height, when learned: rolling on a slope, sinking
    q_base_velocity_m_s: 0.001
    q_base_rate_rad_s: 0.01
    q_arm_velocity_rad_s: 0.02
    q_base_acceleration_m_s2: 0.015         # the unmodelled acceleration: a random walk (a gated
    q_base_angular_acceleration_rad_s2: 0.15  # encoder update reopens it: the shock onset)
    q_arm_acceleration_rad_s2: 0.15
    r_encoder_position_rad: 0.0             # R: 0 takes config/noise.yaml's sensors.*
    r_encoder_velocity_rad_s: 0.0
    r_imu_orientation_rad: 0.0
    r_imu_gyro_rad_s: 0.0
    r_base_position_m: 0.0
    r_base_orientation_rad: 0.0
    use_imu: true                           # orientation + angular velocity (the accelerometer is not used)
    use_base_pose: true                     # motion capture, when the simulator has it enabled
    p0_base_position_m: 0.02                # P0: initial standard deviations
    p0_base_orientation_rad: 0.05
    p0_arm_rad: 0.005
    p0_foot_position_m: 0.002
    p0_foot_height_m: 0.0005                # the start's kinematics (0.17 mm) and the contact's sink (0.45 mm)
    p0_base_velocity_m_s: 0.05
    p0_base_rate_rad_s: 0.1
    p0_arm_velocity_rad_s: 0.2
    p0_base_acceleration_m_s2: 1.0
    p0_base_angular_acceleration_rad_s2: 20.0
    p0_arm_acceleration_rad_s2: 20.0
    gate_probability: 1.0e-06               # chi-square false-rejection probability of the Mahalanobis gate
    gate_max_consecutive: 1                 # rejections in a row taken as outliers; the next inflates P
    gate_max_inflation: 10000.0             # bound of that inflation (P ← P·min(d²/gate, this))
    consistency_window: 50                  # encoder updates averaged by the consistency monitor
    consistency_nis_factor: 3.0             # inconsistent above 3 x the 24 dof (the shock: ~1.5 x)
    cholesky_jitter: 1.0e-12                # first jitter relative to mean(diag P), grown ×100 up to 6 times
    min_eigenvalue: 1.0e-14                 # floor of the eigenvalue-clipping fallback
    max_lag_s: 0.01                         # count encoder samples further behind the sim clock
    #                                         (lagging_samples; each is still filtered with its own
    #                                         torque and answered); 0: not counted
    predict_ahead: true                     # predict on the command, before its measurement (exact)
    enabled: true                           # false: the node passes raw measurements through
    foot_heights: auto                      # learned | held | auto: learned where the start puts the feet
    foot_height_tolerance_m: 0.001          #   on grounds further apart than this (uneven ground, a slope)
