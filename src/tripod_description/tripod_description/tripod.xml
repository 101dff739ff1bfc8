<!--
  Three-legged mobile manipulator of DESIGN.md section 2 (paper: Ghoreishi, Ehyaei, Rahmani).

  q = [base_x base_y base_z base_roll base_pitch base_yaw, leg1(3), leg2(3), leg3(3), arm(3)]:
  the base carries three slide and three hinge joints (no free joint), so nq = nv = 18 and q is
  exactly the paper's generalized coordinates. The base orientation is intrinsic roll-pitch-yaw
  (R = Rx(roll) Ry(pitch) Rz(yaw)), the order MuJoCo composes joints of one body.

  Legs: 1 front (+x), 2 back left, 3 back right (paper, Table 1). Each leg: hip yaw (z), hip
  pitch (positive lifts the thigh), knee (positive bends the shank down). The foot is a sphere
  of radius 0.015 m at the end of the shank; it rolls, so the point that stays on the ground is
  the contact point below the sphere's centre, not the centre (RobotModel.contact_jacobian).

  Contact: MuJoCo friction has no position term, so under a sustained sideways load a soft foot
  contact creeps. An elliptic cone with impratio 10 and a 4 ms solref keep the creep to about
  2 mm under a 1.5 N m hip-yaw load (issue 2; 37 mm with default settings).
-->
<mujoco model="tripod">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10" noslip_iterations="2"/>

  <default>
    <joint damping="0.02" armature="0.002"/>
    <geom contype="0" conaffinity="0" rgba="0.6 0.6 0.65 1"/>
    <motor ctrllimited="true"/>
    <default class="foot">
      <geom type="sphere" size="0.015" contype="1" conaffinity="0" condim="3"
            friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
            rgba="0.1 0.1 0.1 1"/>
    </default>
    <default class="hip_yaw">
      <joint axis="0 0 1" range="-1.0472 1.0472"/>
    </default>
    <default class="hip_pitch">
      <joint axis="0 -1 0" range="-1.0472 1.5708"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="0.1745 2.618"/>
    </default>
  </default>

  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" contype="0" conaffinity="1"
          friction="1.0 0.005 0.0001" rgba="0.85 0.85 0.8 1"/>
    <light pos="0 0 2" dir="0 0 -1"/>

    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0" damping="0" armature="0"/>
      <joint name="base_y" type="slide" axis="0 1 0" damping="0" armature="0"/>
      <joint name="base_z" type="slide" axis="0 0 1" damping="0" armature="0"/>
      <joint name="base_roll" type="hinge" axis="1 0 0" damping="0" armature="0"/>
      <joint name="base_pitch" type="hinge" axis="0 1 0" damping="0" armature="0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" damping="0" armature="0"/>
      <geom name="base" type="cylinder" size="0.12 0.03" mass="4.0" contype="1"/>
      <site name="imu" pos="0 0 0"/>

      <!-- leg 1: front, hip on the +x axis -->
      <body name="leg1_hip" pos="0.10 0 0">
        <joint name="leg1_hip_yaw" class="hip_yaw"/>
        <geom type="cylinder" fromto="0 0 0 0.03 0 0" size="0.02" mass="0.15"/>
        <body name="leg1_thigh" pos="0.03 0 0">
          <joint name="leg1_hip_pitch" class="hip_pitch"/>
          <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.015" mass="0.45"/>
          <body name="leg1_shank" pos="0.15 0 0">
            <joint name="leg1_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.012" mass="0.20"/>
            <geom name="leg1_foot" class="foot" pos="0.15 0 0" mass="0.05"/>
            <site name="leg1_foot" pos="0.15 0 0"/>
          </body>
        </body>
      </body>

      <!-- leg 2: back left, hip at 120 degrees -->
      <body name="leg2_hip" pos="-0.05 0.08660254038 0" euler="0 0 2.09439510239">
        <joint name="leg2_hip_yaw" class="hip_yaw"/>
        <geom type="cylinder" fromto="0 0 0 0.03 0 0" size="0.02" mass="0.15"/>
        <body name="leg2_thigh" pos="0.03 0 0">
          <joint name="leg2_hip_pitch" class="hip_pitch"/>
          <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.015" mass="0.45"/>
          <body name="leg2_shank" pos="0.15 0 0">
            <joint name="leg2_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.012" mass="0.20"/>
            <geom name="leg2_foot" class="foot" pos="0.15 0 0" mass="0.05"/>
            <site name="leg2_foot" pos="0.15 0 0"/>
          </body>
        </body>
      </body>

      <!-- leg 3: back right, hip at -120 degrees -->
      <body name="leg3_hip" pos="-0.05 -0.08660254038 0" euler="0 0 -2.09439510239">
        <joint name="leg3_hip_yaw" class="hip_yaw"/>
        <geom type="cylinder" fromto="0 0 0 0.03 0 0" size="0.02" mass="0.15"/>
        <body name="leg3_thigh" pos="0.03 0 0">
          <joint name="leg3_hip_pitch" class="hip_pitch"/>
          <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.015" mass="0.45"/>
          <body name="leg3_shank" pos="0.15 0 0">
            <joint name="leg3_knee" class="knee"/>
            <geom type="capsule" fromto="0 0 0 0.15 0 0" size="0.012" mass="0.20"/>
            <geom name="leg3_foot" class="foot" pos="0.15 0 0" mass="0.05"/>
            <site name="leg3_foot" pos="0.15 0 0"/>
          </body>
        </body>
      </body>

      <!-- arm on top of the base: turret yaw, shoulder pitch, elbow pitch; upright at zero -->
      <body name="arm_link1" pos="0 0 0.03">
        <joint name="arm_joint1" axis="0 0 1" range="-3.1416 3.1416"/>
        <geom type="cylinder" fromto="0 0 0 0 0 0.04" size="0.03" mass="0.5"/>
        <body name="arm_link2" pos="0 0 0.04">
          <joint name="arm_joint2" axis="0 1 0" range="-1.5708 1.5708"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.15" size="0.015" mass="0.4"/>
          <body name="arm_link3" pos="0 0 0.15">
            <joint name="arm_joint3" axis="0 1 0" range="-2.3562 2.3562"/>
            <geom type="capsule" fromto="0 0 0 0 0 0.12" size="0.012" mass="0.3"/>
            <geom name="gripper" type="box" pos="0 0 0.13" size="0.02 0.02 0.01" mass="0.3"/>
            <site name="end_effector" pos="0 0 0.14"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="leg1_hip_yaw" joint="leg1_hip_yaw" ctrlrange="-6 6"/>
    <motor name="leg1_hip_pitch" joint="leg1_hip_pitch" ctrlrange="-15 15"/>
    <motor name="leg1_knee" joint="leg1_knee" ctrlrange="-10 10"/>
    <motor name="leg2_hip_yaw" joint="leg2_hip_yaw" ctrlrange="-6 6"/>
    <motor name="leg2_hip_pitch" joint="leg2_hip_pitch" ctrlrange="-15 15"/>
    <motor name="leg2_knee" joint="leg2_knee" ctrlrange="-10 10"/>
    <motor name="leg3_hip_yaw" joint="leg3_hip_yaw" ctrlrange="-6 6"/>
    <motor name="leg3_hip_pitch" joint="leg3_hip_pitch" ctrlrange="-15 15"/>
    <motor name="leg3_knee" joint="leg3_knee" ctrlrange="-10 10"/>
    <motor name="arm_joint1" joint="arm_joint1" ctrlrange="-5 5"/>
    <motor name="arm_joint2" joint="arm_joint2" ctrlrange="-5 5"/>
    <motor name="arm_joint3" joint="arm_joint3" ctrlrange="-3 3"/>
  </actuator>

  <!-- Stance: base 0.11 m high, foot contact points on a 0.30 m circle (leg IK, rounded to
       1e-10 rad; tests/test_description.py checks it). From here the base reaches the whole
       9 cm square of the paper with every joint inside its limits and no knee near straight. -->
  <keyframe>
    <key name="stance" qpos="0 0 0.11 0 0 0  0 0.3547445285 1.7286735866  0 0.3547445285 1.7286735866  0 0.3547445285 1.7286735866  0 0 0"/>
  </keyframe>

  <sensor>
    <framequat name="imu_orientation" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_accel" site="imu"/>
  </sensor>
</mujoco>
