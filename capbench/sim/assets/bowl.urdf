<?xml version="1.0"?>
<!-- A static open bowl 0.14 m across: a floor disc and a ring of 16 wall segments, 4.5 cm high.
     Origin at the centre of its base. Colour is set at load time. -->
<robot name="bowl">
  <material name="white"><color rgba="1 1 1 1"/></material>
  <link name="bowl">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.003" rpy="0 0 0"/><geometry><mesh filename="cylinder.obj" scale="0.07 0.07 0.006"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.067 0 0.0225" rpy="0 0 0"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.0618999287 0.02563979 0.0225" rpy="0 0 0.392699082"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.0473761543 0.0473761543 0.0225" rpy="0 0 0.785398163"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.02563979 0.0618999287 0.0225" rpy="0 0 1.17809725"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="4.10256678e-18 0.067 0.0225" rpy="0 0 1.57079633"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.02563979 0.0618999287 0.0225" rpy="0 0 1.96349541"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.0473761543 0.0473761543 0.0225" rpy="0 0 2.35619449"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.0618999287 0.02563979 0.0225" rpy="0 0 2.74889357"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.067 8.20513355e-18 0.0225" rpy="0 0 3.14159265"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.0618999287 -0.02563979 0.0225" rpy="0 0 3.53429174"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.0473761543 -0.0473761543 0.0225" rpy="0 0 3.92699082"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.02563979 -0.0618999287 0.0225" rpy="0 0 4.3196899"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-1.23077003e-17 -0.067 0.0225" rpy="0 0 4.71238898"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.02563979 -0.0618999287 0.0225" rpy="0 0 5.10508806"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.0473761543 -0.0473761543 0.0225" rpy="0 0 5.49778714"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <visual><origin xyz="0.0618999287 -0.02563979 0.0225" rpy="0 0 5.89048623"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.003" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.006"/></geometry></collision>
    <collision><origin xyz="0.067 0 0.0225" rpy="0 0 0"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.0618999287 0.02563979 0.0225" rpy="0 0 0.392699082"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.0473761543 0.0473761543 0.0225" rpy="0 0 0.785398163"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.02563979 0.0618999287 0.0225" rpy="0 0 1.17809725"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="4.10256678e-18 0.067 0.0225" rpy="0 0 1.57079633"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.02563979 0.0618999287 0.0225" rpy="0 0 1.96349541"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.0473761543 0.0473761543 0.0225" rpy="0 0 2.35619449"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.0618999287 0.02563979 0.0225" rpy="0 0 2.74889357"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.067 8.20513355e-18 0.0225" rpy="0 0 3.14159265"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.0618999287 -0.02563979 0.0225" rpy="0 0 3.53429174"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.0473761543 -0.0473761543 0.0225" rpy="0 0 3.92699082"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-0.02563979 -0.0618999287 0.0225" rpy="0 0 4.3196899"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="-1.23077003e-17 -0.067 0.0225" rpy="0 0 4.71238898"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.02563979 -0.0618999287 0.0225" rpy="0 0 5.10508806"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.0473761543 -0.0473761543 0.0225" rpy="0 0 5.49778714"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
    <collision><origin xyz="0.0618999287 -0.02563979 0.0225" rpy="0 0 5.89048623"/><geometry><box size="0.006 0.0280387144 0.045"/></geometry></collision>
  </link>
</robot>
