<?xml version="1.0"?>
<!--
  Kinova Gen3 7-DOF (ultra lightweight robot), written by hand for vgrasp from
  the classic DH table of Kinova's Gen3 user guide (see robots/README.md):

    frame    alpha   d                          theta
    base->0  pi      0                          0
    1        pi/2    -(0.1564 + 0.1284)         q1
    2        pi/2    -(0.0054 + 0.0064)         q2 + pi
    3        pi/2    -(0.2104 + 0.2104)         q3 + pi
    4        pi/2    -(0.0064 + 0.0064)         q4 + pi
    5        pi/2    -(0.2084 + 0.1059)         q5 + pi
    6        pi/2    0                          q6 + pi
    7        pi      -(0.1059 + 0.0615)         q7 + pi      (a = 0 throughout)

  With T_i = Rz(theta_i) Tz(d_i) Rx(alpha_i) and Rz, Tz commuting, joint i's
  <origin> is Rx(alpha_{i-1}) Tz(d_i) Rz(offset_i) (alpha_0 = pi, the base row):
  xyz = (0, -d_i sin alpha_{i-1}, d_i cos alpha_{i-1}), and since
  Rx(a) Rz(pi) = Rz(pi) Rx(-a), rpy = (-alpha_{i-1}, 0, pi) for i >= 2,
  rpy = (pi, 0, 0) for i = 1; axis z. end_effector_link (the tool interface)
  is Rx(alpha_7) from bracelet_link. At q = 0 the arm stands straight up with
  the interface at (0, -0.0246, 1.1873) m. The link frames are the DH frames,
  not those of Kinova's ROS description (same names, same joint zeros).

  Joints 1, 3, 5 and 7 turn without limit (continuous). Limits of 2, 4 and 6
  are the user guide's software limits, +-128.9, +-147.8 and +-120.3 deg.
  Speeds 80 deg/s (joints 1-4, large actuators) and 70 deg/s (5-7); torques
  39 and 9 Nm, from Kinova's ROS description (ros_kortex).
  Collision geometry: coarse primitives, not the real shells.
-->
<robot name="gen3">
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.078" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.156"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0 0 0.064" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.128"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <link name="half_arm_1_link">
    <collision>
      <origin xyz="0 0.2104 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.4208"/></geometry>
    </collision>
  </link>
  <link name="half_arm_2_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision>
      <origin xyz="0 0.15715 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.3143"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision>
      <origin xyz="0 0.0837 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.04" length="0.1674"/></geometry>
    </collision>
  </link>
  <link name="bracelet_link"/>
  <link name="end_effector_link"/>

  <joint name="joint_1" type="continuous">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.2848" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.39626340159546"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <origin xyz="0 0.0118 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24972940582069" upper="2.24972940582069" effort="39" velocity="1.39626340159546"/>
  </joint>
  <joint name="joint_3" type="continuous">
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <origin xyz="0 0.4208 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.39626340159546"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <origin xyz="0 0.0128 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57959663444762" upper="2.57959663444762" effort="39" velocity="1.39626340159546"/>
  </joint>
  <joint name="joint_5" type="continuous">
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <origin xyz="0 0.3143 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.22173047639603"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <origin xyz="0 0 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09963109014918" upper="2.09963109014918" effort="9" velocity="1.22173047639603"/>
  </joint>
  <joint name="joint_7" type="continuous">
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <origin xyz="0 0.1674 0" rpy="-1.5707963267949 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.22173047639603"/>
  </joint>
  <joint name="end_effector" type="fixed">
    <parent link="bracelet_link"/>
    <child link="end_effector_link"/>
    <origin xyz="0 0 0" rpy="3.141592653589793 0 0"/>
  </joint>
</robot>
