<?xml version="1.0"?>
<!-- A 4 cm cube; origin at its centre. Colour is set at load time. -->
<robot name="block">
  <link name="block">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0.0001"/><spinning_friction value="0.001"/><friction_anchor/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="0.1"/>
      <inertia ixx="2.67e-05" ixy="0" ixz="0" iyy="2.67e-05" iyz="0" izz="2.67e-05"/></inertial>
    <visual><geometry><box size="0.04 0.04 0.04"/></geometry><material name="white"><color rgba="1 1 1 1"/></material></visual>
    <collision><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>
</robot>
