# The paper's scenario (issue 3, DESIGN.md section 3), shared by every node: --params-file.
# Read by tripod_scenario.load_scenario and, in the nodes, as scenario.* ROS
# parameters (unknown keys are rejected in both).
/**:
  ros__parameters:
    scenario:                    # every node reads its scenario.* parameters
      control_period_s: 0.002      # control (and sensor) period; physics runs at 1 kHz
      # --- base: the 9 cm square, centred on the stance point (corners at ±45 mm) ---------
      # centre -> (+x,+y) -> (-x,+y) -> (-x,-y) -> (+x,-y) -> (+x,+y) -> centre
      profile: min_jerk            # min_jerk (smooth segments) or step (jump at segment start)
      square_side_m: 0.09
      start_hold_s: 0.2            # at rest at the stance first
      to_corner_s: 0.8             # centre -> first corner
      side_s: 1.25                 # each side of the square
      back_s: 0.8                  # first corner -> centre
      end_hold_s: 0.5              # total: 0.2 + 0.8 + 4 x 1.25 + 0.8 + 0.5 = 7.3 s
      # --- arm joints 1 and 3: 0 -> 90 degrees, one minimum-jerk segment -------------------
      arm_start_s: 0.5
      arm_duration_s: 2.5
      arm_target_rad: 1.5707963267948966
      # --- disturbance of the paper on the front leg's first joint (tripod_scenario.disturbance)
      # With these defaults and the true state, the ID controller's base x-y error rises from
      # 0.12 mm RMSE (no disturbance) to 2.2 mm RMSE, 5.5 mm peak during the shock and 2.3 mm
      # mean under the load (bench/compare_controllers.py). The hip-yaw motor limit is 6 N m.
      disturbance_joint: leg1_hip_yaw
      shock_start_s: 1.0
      shock_end_s: 1.25
      shock_torque_nm: 3.0
      load_start_s: 1.5            # constant load from here to the end
      load_torque_nm: 1.5
      # --- model mismatch: mass scale of the controller's (and estimator's) nominal model
      # and of the plant; 1.0 / 1.0 is the exact model
      nominal_mass_scale: 1.0
      plant_mass_scale: 1.0
      # --- terrain, in the plant only (issue 28, tripod_scenario.terrain): the ground under
      # each foot (legs 1, 2, 3) raised by terrain_heights_m (the issue's roughness: up to
      # ±0.03 m) above a plane tilted by slope_deg (0-10) about the horizontal axis at
      # slope_axis_deg from world x; each foot's sliding friction. The robot starts on it with
      # its base level at the nominal height, the legs solved by the leg IK (a foot out of
      # reach is refused by name). All zero and 1.0: tripod.xml's floor, unchanged.
      terrain_heights_m: [0.0, 0.0, 0.0]
      slope_deg: 0.0
      slope_axis_deg: 0.0
      foot_friction: [1.0, 1.0, 1.0]
      # --- payload, in the plant only: the gripper takes payload_mass_kg (at most 1.5 kg) at
      # payload_attach_s and lets go of it at payload_release_s (0: held to the end)
      payload_mass_kg: 0.0
      payload_attach_s: 0.0
      payload_release_s: 0.0
