<?xml version="1.0"?>
<robot name="door">
  <link name="post"><collision><origin xyz="0 0 0.3"/><geometry><box size="0.05 0.05 0.6"/></geometry></collision></link>
  <link name="slab"><collision><origin xyz="0.17 0 0"/><geometry><box size="0.3 0.03 0.55"/></geometry></collision></link>
  <joint name="hinge" type="revolute">
    <parent link="post"/><child link="slab"/>
    <origin xyz="0.035 0 0.3" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="1" velocity="1"/>
  </joint>
</robot>
