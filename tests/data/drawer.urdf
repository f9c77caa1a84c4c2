<?xml version="1.0"?>
<robot name="drawer">
  <link name="cabinet">
    <collision><origin xyz="-0.18 0 0"/><geometry><box size="0.02 0.3 0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0.11"/><geometry><box size="0.38 0.3 0.02"/></geometry></collision>
    <collision><origin xyz="0 0 -0.11"/><geometry><box size="0.38 0.3 0.02"/></geometry></collision>
  </link>
  <link name="box"><collision><geometry><box size="0.3 0.26 0.17"/></geometry></collision></link>
  <joint name="slide" type="prismatic">
    <parent link="cabinet"/><child link="box"/>
    <origin xyz="0.05 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.25" effort="1" velocity="1"/>
  </joint>
</robot>
