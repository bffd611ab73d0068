<?xml version="1.0"?>
<!--
  Universal Robots UR5e, kinematic model written for mtm-jax from published parameters.

  Geometry: Universal Robots, "DH parameters for calculations of kinematics and dynamics"
  (Universal Robots support article, UR5e row), standard (distal) Denavit-Hartenberg:
      joint   a [m]     d [m]    alpha [rad]
        1     0         0.1625    pi/2
        2    -0.425     0         0
        3    -0.3922    0         0
        4     0         0.1333    pi/2
        5     0         0.0997   -pi/2
        6     0         0.0996    0
  Standard DH gives T_i = RotZ(theta_i) TransZ(d_i) TransX(a_i) RotX(alpha_i). Joint i rotates
  about the z axis of frame i-1, so the fixed part TransZ(d_i) TransX(a_i) RotX(alpha_i) of row i
  becomes the <origin> of joint i+1 (xyz = (a_i, 0, d_i), rpy = (alpha_i, 0, 0)), and row 6
  becomes the fixed joint to tool0 (the tool flange). theta = 0 is the DH zero (arm stretched
  horizontally along -x of the base), which is also the UR controller's zero.

  Joint ranges: Universal Robots, UR5e technical specifications: every joint +-360 deg
  (+-6.283185307179586 rad). The elbow is given +-180 deg (+-3.141592653589793 rad), as in
  Universal Robots' ROS description (ur_description, joint_limits.yaml), because beyond that the
  forearm collides with the upper arm.
  Velocity: UR5e technical specifications, 180 deg/s = 3.141592653589793 rad/s for every joint.
  Effort: Universal Robots support article "Max. joint torques": 150 N m for the size-3 joints
  (base, shoulder, elbow), 28 N m for the size-1 wrist joints.
  No visual, collision or inertial data: this file is for kinematics only.
-->
<robot name="ur5e">
  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="upper_arm_link"/>
  <link name="forearm_link"/>
  <link name="wrist_1_link"/>
  <link name="wrist_2_link"/>
  <link name="wrist_3_link"/>
  <link name="tool0"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 1: d1 = 0.1625, a1 = 0, alpha1 = pi/2 -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.1625" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 2: d2 = 0, a2 = -0.425, alpha2 = 0 -->
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 3: d3 = 0, a3 = -0.3922, alpha3 = 0 -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 4: d4 = 0.1333, a4 = 0, alpha4 = pi/2 -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.1333" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 5: d5 = 0.0997, a5 = 0, alpha5 = -pi/2 -->
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.0997" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.141592653589793"/>
  </joint>

  <!-- DH row 6: d6 = 0.0996, a6 = 0, alpha6 = 0: wrist 3 to the tool flange -->
  <joint name="wrist_3_to_tool0" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/>
  </joint>
</robot>
