<?xml version="1.0"?>
<!--
  Universal Robots UR10e, 6-DOF, written by hand for vgrasp from the published
  standard Denavit-Hartenberg parameters (see robots/README.md), with the same
  construction and frames as ur5e.urdf:

    d1 = 0.1807, a2 = -0.6127, a3 = -0.57155, d4 = 0.17415, d5 = 0.11985, d6 = 0.11655,
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0], theta offsets all 0.

  With T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) and Rz, Tz commuting, joint i's
  <origin> is Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i):
  xyz = (a_{i-1}, -d_i sin alpha_{i-1}, d_i cos alpha_{i-1}), rpy = (alpha_{i-1}, 0, 0),
  every axis is the joint frame's z. base_link_inertia is the DH base frame,
  tool0 DH frame 6; base_link is turned 180 degrees about z from it.

  Limits from the UR10e technical specifications: +-360 deg on every joint;
  120 deg/s base and shoulder, 180 deg/s elbow and wrists; torque 330 Nm
  (size-4 joints), 150 Nm (elbow), 56 Nm (wrists).
  Collision geometry: coarse primitives, not the real shells.
-->
<robot name="ur10e">
  <link name="base_link"/>
  <link name="base"/>
  <link name="base_link_inertia">
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.095" length="0.10"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0 0 -0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.08" length="0.15"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 -0.025 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.08" length="0.2"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <collision>
      <origin xyz="-0.30635 0 0.176" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.065" length="0.6127"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.6127 0 0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.18"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision>
      <origin xyz="-0.285775 0 0.015" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.055" length="0.57155"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <collision>
      <origin xyz="0 -0.05 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <collision>
      <origin xyz="0 0.05 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <collision>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="flange"/>
  <link name="tool0"/>

  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1807" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330" velocity="2.0943951023931953"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330" velocity="2.0943951023931953"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.6127 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.57155 0 0.17415" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.11985 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.141592653589793"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.11655 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56" velocity="3.141592653589793"/>
  </joint>
  <!-- flange: the ROS-Industrial flange frame (x out of the flange); tool0
       turns back to the controller's flange frame (z out of the flange). -->
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
