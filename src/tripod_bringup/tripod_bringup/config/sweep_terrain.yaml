# The terrain-and-payload grid of issue 28 (`tripod-sweep --grid config/sweep_terrain.yaml`;
# tripod_bringup.sweep.grid). The three laws on the UKF and the robot's own sensors (no
# motion capture: the estimator's base comes from the legs and the IMU alone), the paper's
# disturbance, one axis at a time:
#   roughness_m  the largest height difference between the feet's grounds (front foot r/2
#                up, back left r/2 down, back right at 0)
#   slope_deg    the ground tilted about the world x axis (scenario slope_axis_deg 0)
#   payload_kg   taken by the gripper at 2.0 s (scenario payload_attach_s), mid-square, with
#                the arm still turning; neither the controller nor the estimator is told
# Beyond the issue's ranges, to find where footing is lost: roughness 6 and 10 cm (the legs
# reach every foot's ground up to ±10 cm), the 1.5 kg the arm's torque limits allow.
# Budget: 3 laws x (6 + 3 + 5 - 2 shared) = 36 cells at 4-7 s of CPU each, about 4 minutes
# of CPU.
scenario:
  payload_attach_s: 2.0
motion_capture: false
controller: [dhsmc, ismc, id]
estimator: [ukf]
seed: [0]
blocks:
  - name: roughness
    roughness_m: [0.0, 0.01, 0.02, 0.03, 0.06, 0.1]
  - name: slope
    slope_deg: [0.0, 5.0, 10.0]
  - name: payload
    payload_kg: [0.0, 0.25, 0.5, 1.0, 1.5]
