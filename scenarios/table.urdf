<?xml version="1.0"?>
<!-- A work table: a 80 x 60 cm top 2 cm thick at 40 cm, four cylindrical legs, a sphere knob. -->
<robot name="table">
  <link name="table">
    <collision><origin xyz="0 0 0.39"/><geometry><box size="0.8 0.6 0.02"/></geometry></collision>
    <collision><origin xyz="0.37 0.27 0.19"/><geometry><cylinder radius="0.02" length="0.38"/></geometry></collision>
    <collision><origin xyz="-0.37 0.27 0.19"/><geometry><cylinder radius="0.02" length="0.38"/></geometry></collision>
    <collision><origin xyz="0.37 -0.27 0.19"/><geometry><cylinder radius="0.02" length="0.38"/></geometry></collision>
    <collision><origin xyz="-0.37 -0.27 0.19"/><geometry><cylinder radius="0.02" length="0.38"/></geometry></collision>
    <collision><origin xyz="0.0 0.0 0.43"/><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
</robot>
