<?xml version="1.0"?>
<!-- UR5e from Universal Robots' published DH parameters (standard DH, theta offsets 0),
     primitive visual shapes; a two-finger parallel gripper with an 85 mm stroke on the flange.
     Link i's frame is DH frame i-1 turned by joint i; joint i+1 sits at (a_i, 0, d_i), rpy (alpha_i, 0, 0).
     Arm links carry no collision shapes (see docs/sim.md); the gripper does. -->
<robot name="ur5e_gripper">
  <material name="arm"><color rgba="0.72 0.74 0.76 1"/></material>
  <material name="joint"><color rgba="0.25 0.27 0.3 1"/></material>
  <material name="black"><color rgba="0.12 0.12 0.12 1"/></material>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.045"/><mass value="4"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="0 0 0.045" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.075 0.075 0.09"/></geometry><material name="joint"/></visual>
  </link>
  <link name="link1">
    <inertial><origin xyz="0 0 0.08125"/><mass value="3.761"/>
      <inertia ixx="0.0116610589" ixy="0" ixz="0" iyy="0.0116610589" iyz="0" izz="0.0067698"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.066 0.066 0.144"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.08125" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.06 0.06 0.1625"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="150" velocity="3.14159"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="-0.2125 0 0"/><mass value="8.058"/>
      <inertia ixx="0.011748564" ixy="0" ixz="0" iyy="0.12716397" iyz="0" izz="0.12716397"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.0594 0.0594 0.1296"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="-0.2125 0 0" rpy="0 1.57079633 0"/><geometry><mesh filename="cylinder.obj" scale="0.054 0.054 0.425"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.1625" rpy="1.57079633 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="150" velocity="3.14159"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="-0.1961 0 0"/><mass value="2.846"/>
      <inertia ixx="0.002881575" ixy="0" ixz="0" iyy="0.0379219634" iyz="0" izz="0.0379219634"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.0495 0.0495 0.108"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="-0.1961 0 0" rpy="0 1.57079633 0"/><geometry><mesh filename="cylinder.obj" scale="0.045 0.045 0.3922"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14159265" upper="3.14159265" effort="150" velocity="3.14159"/>
  </joint>
  <link name="link4">
    <inertial><origin xyz="0 0 0.06665"/><mass value="1.37"/>
      <inertia ixx="0.00257661494" ixy="0" ixz="0" iyy="0.00257661494" iyz="0" izz="0.001096"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.044 0.044 0.096"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.06665" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.04 0.04 0.1333"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="-0.3922 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="28" velocity="3.14159"/>
  </joint>
  <link name="link5">
    <inertial><origin xyz="0 0 0.04985"/><mass value="1.3"/>
      <inertia ixx="0.00159684308" ixy="0" ixz="0" iyy="0.00159684308" iyz="0" izz="0.00104"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.044 0.044 0.096"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.04985" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.04 0.04 0.0997"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0.1333" rpy="1.57079633 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="28" velocity="3.14159"/>
  </joint>
  <link name="link6">
    <inertial><origin xyz="0 0 0.0498"/><mass value="0.365"/>
      <inertia ixx="0.00041351945" ixy="0" ixz="0" iyy="0.00041351945" iyz="0" izz="0.0002235625"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.0385 0.0385 0.084"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.0498" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.035 0.035 0.0996"/></geometry><material name="arm"/></visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.0997" rpy="-1.57079633 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="28" velocity="3.14159"/>
  </joint>
  <link name="flange">
    <inertial><origin xyz="0 0 0"/><mass value="0.01"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/></inertial>
  </link>
  <joint name="flange_joint" type="fixed"><parent link="link6"/><child link="flange"/>
    <origin xyz="0 0 0.0996" rpy="0 0 0"/></joint>
  <link name="gripper_base">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.6"/>
      <inertia ixx="0.0006" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0008"/></inertial>
    <visual><origin xyz="0 0 0.006" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.035 0.035 0.012"/></geometry><material name="black"/></visual>
    <visual><origin xyz="0 0 0.036" rpy="0 0 0"/><geometry><box size="0.12 0.05 0.048"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 0.036" rpy="0 0 0"/><geometry><box size="0.12 0.05 0.048"/></geometry></collision>
  </link>
  <joint name="gripper_joint" type="fixed"><parent link="flange"/><child link="gripper_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="left_finger">
    <inertial><origin xyz="0.006 0 0.1145"/><mass value="0.05"/>
      <inertia ixx="5e-05" ixy="0" ixz="0" iyy="5e-05" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="0.006 0 0.1145" rpy="0 0 0"/><geometry><box size="0.012 0.022 0.109"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0.006 0 0.1145" rpy="0 0 0"/><geometry><box size="0.012 0.022 0.109"/></geometry></collision>
    <contact><lateral_friction value="1.0"/><friction_anchor/></contact>
  </link>
  <joint name="left_finger_joint" type="prismatic">
    <parent link="gripper_base"/><child link="left_finger"/>
    <origin xyz="0.0425 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.0425" effort="100" velocity="0.5"/>
  </joint>
  <link name="right_finger">
    <inertial><origin xyz="-0.006 0 0.1145"/><mass value="0.05"/>
      <inertia ixx="5e-05" ixy="0" ixz="0" iyy="5e-05" iyz="0" izz="2e-06"/></inertial>
    <visual><origin xyz="-0.006 0 0.1145" rpy="0 0 0"/><geometry><box size="0.012 0.022 0.109"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="-0.006 0 0.1145" rpy="0 0 0"/><geometry><box size="0.012 0.022 0.109"/></geometry></collision>
    <contact><lateral_friction value="1.0"/><friction_anchor/></contact>
  </link>
  <joint name="right_finger_joint" type="prismatic">
    <parent link="gripper_base"/><child link="right_finger"/>
    <origin xyz="-0.0425 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.0425" effort="100" velocity="0.5"/>
  </joint>
  <link name="tcp">
    <inertial><origin xyz="0 0 0"/><mass value="0.001"/>
      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>
  </link>
  <joint name="tcp_joint" type="fixed"><parent link="gripper_base"/><child link="tcp"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/></joint>
</robot>
