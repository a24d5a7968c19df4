<?xml version="1.0"?>
<!--
  UFACTORY xArm 7, written by hand for vgrasp from the modified (Craig) DH
  table of UFACTORY's xArm user manual (see robots/README.md):

    joint   a        d        alpha
    1       0        0.267    0
    2       0        0        -pi/2
    3       0        0.293    pi/2
    4       0.0525   0        pi/2
    5       0.0775   0.3425   pi/2
    6       0        0        pi/2
    7       0.076    0.097    -pi/2       (theta offsets 0)

  With T_i = Rx(alpha_i) Tx(a_i) Rz(q_i) Tz(d_i) (Rx, Tx commute, and so do
  Rz, Tz), joint i's <origin> is xyz = (a_i, -d_i sin alpha_i, d_i cos alpha_i),
  rpy = (alpha_i, 0, 0), axis z. link7 is the flange; link_eef is the flange
  too (the tip of UFACTORY's ROS description, same name). At q = 0 the flange
  is at (0.206, 0, 0.1205) m pointing straight down, the manual's initial
  position.

  Limits from the xArm 7 specifications: J1, J3, J5, J7 +-360 deg, J2 -118 to
  120, J4 -11 to 225, J6 -97 to 180 deg; 180 deg/s on every joint. Torques
  50, 50, 30, 30, 30, 20, 20 Nm as in UFACTORY's ROS description (xarm_ros).
  Collision geometry: coarse primitives, not the real shells.
-->
<robot name="xarm7">
  <link name="link_base">
    <collision>
      <origin xyz="0 0 0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.24"/></geometry>
    </collision>
  </link>
  <link name="link1">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <link name="link2">
    <collision>
      <origin xyz="0 -0.1465 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.293"/></geometry>
    </collision>
  </link>
  <link name="link3">
    <collision>
      <origin xyz="0.02625 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.045" length="0.0525"/></geometry>
    </collision>
  </link>
  <link name="link4">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.0775 -0.17125 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.3425"/></geometry>
    </collision>
  </link>
  <link name="link5">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <link name="link6">
    <collision>
      <origin xyz="0.038 0 0" rpy="0 1.5707963267949 0"/>
      <geometry><cylinder radius="0.04" length="0.076"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.076 0.0385 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.04" length="0.077"/></geometry>
    </collision>
  </link>
  <link name="link7"/>
  <link name="link_eef"/>

  <joint name="joint1" type="revolute">
    <parent link="link_base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.267" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="50" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.05948851735331" upper="2.0943951023932" effort="50" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 -0.293 1.79410756075087e-17" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="30" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0525 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.191986217719376" upper="3.92699081698724" effort="30" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0775 -0.3425 2.09720764353984e-17" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="30" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6929693744345" upper="3.141592653589793" effort="20" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.076 0.097 5.93953697586466e-18" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318530717959" upper="6.28318530717959" effort="20" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint_eef" type="fixed">
    <parent link="link7"/>
    <child link="link_eef"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
