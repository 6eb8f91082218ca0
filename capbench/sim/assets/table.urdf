<?xml version="1.0"?>
<!-- The table: a static slab whose top is at z = 0, covering x in [-0.5, 0.5], y in [-1.0, 0.1].
     The robot base stands on it at the origin. -->
<robot name="table">
  <link name="table">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 -0.45 -0.025"/><geometry><box size="1.0 1.1 0.05"/></geometry><material name="wood"><color rgba="0.82 0.76 0.66 1"/></material></visual>
    <collision><origin xyz="0 -0.45 -0.025"/><geometry><box size="1.0 1.1 0.05"/></geometry></collision>
  </link>
</robot>
