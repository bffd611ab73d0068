<?xml version="1.0"?>
<!--
  Neuronics Katana 6M180 (5 arm joints), kinematic model written for mtm-jax from published
  parameters: the manufacturer's kinematics library, Neuronics KNI (Katana Native Interface),
  kinematics lib 1.3.0, file kinematics.h, table Katana6M180_data (modified Denavit-Hartenberg
  rows theta, d, a, alpha and joint ranges theta_min, theta_max in radians, in KNI's mDH
  convention) and Link_length_180 = {0.19, 0.139, 0.1473, 0.041} m:
      joint  theta   d [m]            a [m]   alpha [rad]   range [rad]
        1      0     0                0        0            [-3.025529,  3.013311]
        2      0     0                0        pi/2         [-0.274889,  2.168572]
        3      0     0                0.19     0            [-2.221804,  2.141519]
        4      0     0                0.139    0            [-3.551745,  0.462512]
        5      0     0.1473 + 0.041   0       -pi/2         [-1.40499,   4.564036]
  KNI's modified DH (Craig's convention, as documented in kinematics.h): from link i-1 to link i,
  move a along the previous x axis, rotate alpha about the previous x axis, move d along the new
  z axis, rotate theta about the new z axis. So joint i has <origin> xyz = (a, 0, 0),
  rpy = (alpha, 0, 0) and rotates about its z axis. Joint 5 (wrist roll) turns about the tool
  axis; its d = 0.1473 m (wrist to flange) + 0.041 m (flange to tool centre point, the 6M180
  "flange" tool of KNI) is a translation along that axis, so it is written here as two fixed
  joints after joint 5, which gives the same forward kinematics.
  The base frame is KNI's kinematic base: the intersection of the joint-1 and joint-2 axes
  (no base height is added). The tool axis is the z axis of katana_tcp.
  KNI gives no velocity or effort limits in this table. URDF requires the attributes, so they are
  written as 0 = "not given"; nothing in mtm-jax reads them.
  No visual, collision or inertial data: this file is for kinematics only.
-->
<robot name="katana">
  <link name="katana_base_link"/>
  <link name="katana_link1"/>
  <link name="katana_link2"/>
  <link name="katana_link3"/>
  <link name="katana_link4"/>
  <link name="katana_link5"/>
  <link name="katana_flange"/>
  <link name="katana_tcp"/>

  <!-- mDH row 1: a0 = 0, alpha0 = 0, d1 = 0 -->
  <joint name="katana_joint1" type="revolute">
    <parent link="katana_base_link"/>
    <child link="katana_link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.025529" upper="3.013311" effort="0" velocity="0"/>
  </joint>

  <!-- mDH row 2: a1 = 0, alpha1 = pi/2, d2 = 0 -->
  <joint name="katana_joint2" type="revolute">
    <parent link="katana_link1"/>
    <child link="katana_link2"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.274889" upper="2.168572" effort="0" velocity="0"/>
  </joint>

  <!-- mDH row 3: a2 = 0.19 (upper arm), alpha2 = 0, d3 = 0 -->
  <joint name="katana_joint3" type="revolute">
    <parent link="katana_link2"/>
    <child link="katana_link3"/>
    <origin xyz="0.19 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.221804" upper="2.141519" effort="0" velocity="0"/>
  </joint>

  <!-- mDH row 4: a3 = 0.139 (forearm), alpha3 = 0, d4 = 0 -->
  <joint name="katana_joint4" type="revolute">
    <parent link="katana_link3"/>
    <child link="katana_link4"/>
    <origin xyz="0.139 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.551745" upper="0.462512" effort="0" velocity="0"/>
  </joint>

  <!-- mDH row 5: a4 = 0, alpha4 = -pi/2; its d5 follows as the two fixed joints below -->
  <joint name="katana_joint5" type="revolute">
    <parent link="katana_link4"/>
    <child link="katana_link5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.40499" upper="4.564036" effort="0" velocity="0"/>
  </joint>

  <!-- first part of d5: 0.1473 m from the wrist to the flange (Link_length_180[2]) -->
  <joint name="katana_wrist_to_flange" type="fixed">
    <parent link="katana_link5"/>
    <child link="katana_flange"/>
    <origin xyz="0 0 0.1473" rpy="0 0 0"/>
  </joint>

  <!-- second part of d5: 0.041 m from the flange to the tool centre point (Link_length_180[3]) -->
  <joint name="katana_flange_to_tcp" type="fixed">
    <parent link="katana_flange"/>
    <child link="katana_tcp"/>
    <origin xyz="0 0 0.041" rpy="0 0 0"/>
  </joint>
</robot>
