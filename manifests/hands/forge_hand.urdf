<?xml version="1.0"?>
<!-- forge_hand: contactforge's built-in hand, made of primitives so the demo needs no mesh files.
     Palm disc of radius 4.5 cm facing +z; three fingers at 120 deg, each a proximal, middle and
     distal phalanx. The distal joint mimics the middle one (multiplier 0.8), as in human fingers. -->
<robot name="forge_hand">
  <link name="palm"><visual><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.045" length="0.02"/></geometry></visual>
    <collision><origin xyz="0 0 0.01"/><geometry><cylinder radius="0.045" length="0.02"/></geometry></collision></link>
  <link name="finger_a_proximal">
    <visual><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></visual>
    <collision><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></collision>
  </link>
  <joint name="finger_a_joint_0" type="revolute"><parent link="palm"/><child link="finger_a_proximal"/>
    <origin xyz="0.03500 0.00000 0.02" rpy="0 0 0.000000"/><axis xyz="0 -1 0"/><limit lower="-0.4" upper="1.5" effort="5" velocity="3"/>
  </joint>
  <link name="finger_a_middle">
    <visual><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></visual>
    <collision><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></collision>
  </link>
  <joint name="finger_a_joint_1" type="revolute"><parent link="finger_a_proximal"/><child link="finger_a_middle"/>
    <origin xyz="0 0 0.0400"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger_a_distal">
    <visual><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></visual>
    <collision><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></collision>
  </link>
  <joint name="finger_a_joint_2" type="revolute"><parent link="finger_a_middle"/><child link="finger_a_distal"/>
    <origin xyz="0 0 0.0300"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.3" effort="5" velocity="3"/>
    <mimic joint="finger_a_joint_1" multiplier="0.8"/>
  </joint>
  <link name="finger_a_tip"><visual><geometry><sphere radius="0.009"/></geometry></visual>
    <collision><geometry><sphere radius="0.009"/></geometry></collision></link>
  <joint name="finger_a_tip_joint" type="fixed"><parent link="finger_a_distal"/><child link="finger_a_tip"/><origin xyz="0 0 0.0250"/></joint>
  <link name="finger_b_proximal">
    <visual><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></visual>
    <collision><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></collision>
  </link>
  <joint name="finger_b_joint_0" type="revolute"><parent link="palm"/><child link="finger_b_proximal"/>
    <origin xyz="-0.01750 0.03031 0.02" rpy="0 0 2.094395"/><axis xyz="0 -1 0"/><limit lower="-0.4" upper="1.5" effort="5" velocity="3"/>
  </joint>
  <link name="finger_b_middle">
    <visual><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></visual>
    <collision><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></collision>
  </link>
  <joint name="finger_b_joint_1" type="revolute"><parent link="finger_b_proximal"/><child link="finger_b_middle"/>
    <origin xyz="0 0 0.0400"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger_b_distal">
    <visual><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></visual>
    <collision><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></collision>
  </link>
  <joint name="finger_b_joint_2" type="revolute"><parent link="finger_b_middle"/><child link="finger_b_distal"/>
    <origin xyz="0 0 0.0300"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.3" effort="5" velocity="3"/>
    <mimic joint="finger_b_joint_1" multiplier="0.8"/>
  </joint>
  <link name="finger_b_tip"><visual><geometry><sphere radius="0.009"/></geometry></visual>
    <collision><geometry><sphere radius="0.009"/></geometry></collision></link>
  <joint name="finger_b_tip_joint" type="fixed"><parent link="finger_b_distal"/><child link="finger_b_tip"/><origin xyz="0 0 0.0250"/></joint>
  <link name="finger_c_proximal">
    <visual><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></visual>
    <collision><origin xyz="0 0 0.0200"/><geometry><cylinder radius="0.008" length="0.0400"/></geometry></collision>
  </link>
  <joint name="finger_c_joint_0" type="revolute"><parent link="palm"/><child link="finger_c_proximal"/>
    <origin xyz="-0.01750 -0.03031 0.02" rpy="0 0 4.188790"/><axis xyz="0 -1 0"/><limit lower="-0.4" upper="1.5" effort="5" velocity="3"/>
  </joint>
  <link name="finger_c_middle">
    <visual><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></visual>
    <collision><origin xyz="0 0 0.0150"/><geometry><cylinder radius="0.008" length="0.0300"/></geometry></collision>
  </link>
  <joint name="finger_c_joint_1" type="revolute"><parent link="finger_c_proximal"/><child link="finger_c_middle"/>
    <origin xyz="0 0 0.0400"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.6" effort="5" velocity="3"/>
  </joint>
  <link name="finger_c_distal">
    <visual><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></visual>
    <collision><origin xyz="0 0 0.0125"/><geometry><cylinder radius="0.008" length="0.0250"/></geometry></collision>
  </link>
  <joint name="finger_c_joint_2" type="revolute"><parent link="finger_c_middle"/><child link="finger_c_distal"/>
    <origin xyz="0 0 0.0300"/><axis xyz="0 -1 0"/><limit lower="0.0" upper="1.3" effort="5" velocity="3"/>
    <mimic joint="finger_c_joint_1" multiplier="0.8"/>
  </joint>
  <link name="finger_c_tip"><visual><geometry><sphere radius="0.009"/></geometry></visual>
    <collision><geometry><sphere radius="0.009"/></geometry></collision></link>
  <joint name="finger_c_tip_joint" type="fixed"><parent link="finger_c_distal"/><child link="finger_c_tip"/><origin xyz="0 0 0.0250"/></joint>
</robot>
