<?xml version="1.0"?>
<!-- Two bodies on prismatic joints facing each other along x (test scene with a closed-form
     answer). Body a: 0.2 m cube centred at x = -0.5 + x_a. Body b: sphere of radius 0.1 m
     centred at x = 0.5 - x_b (its joint axis is -x). They touch when x_a + x_b = 0.8. -->
<robot name="two_boxes">
  <link name="world"/>
  <link name="body_a">
    <inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.2 0.2 0.2"/></geometry></collision>
  </link>
  <link name="body_b">
    <inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.1"/></geometry></collision>
  </link>
  <joint name="slide_a" type="prismatic">
    <parent link="world"/><child link="body_a"/>
    <origin xyz="-0.5 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.6" effort="1" velocity="1"/>
  </joint>
  <joint name="slide_b" type="prismatic">
    <parent link="world"/><child link="body_b"/>
    <origin xyz="0.5 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.6" effort="1" velocity="1"/>
  </joint>
</robot>
