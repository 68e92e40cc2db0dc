<!-- A 1 kg hobby balance bot with 4 cm wheels (radius), written for twip's import
     examples (docs/robots.md). Its masses and inertias come from the geometry
     (MuJoCo computes them from the geoms' masses). The right wheel's hinge axis points
     right (-y): a positive joint angle rolls it backwards, which the importer reports as
     axis_sign = -1. MJCF has no motor speed limit: give it with - -max-motor-speed. -->
<mujoco model="balance-bot">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <body name="chassis" pos="0 0 0.04">
      <!-- the body frame sits on the axle, z along the chassis -->
      <geom name="frame" type="box" size="0.03 0.05 0.06" pos="0 0 0.07" mass="0.5"/>
      <geom name="battery" type="box" size="0.025 0.04 0.012" pos="0 0 0.145" mass="0.2"/>
      <geom name="board" type="box" size="0.03 0.045 0.004" pos="0 0 0.02" mass="0.1"
            contype="0" conaffinity="0"/>
      <body name="right_wheel_link" pos="0 -0.08 0">
        <joint name="right_wheel" type="hinge" axis="0 -1 0" damping="0.002"/>
        <geom name="right_tyre" type="cylinder" size="0.04 0.01" zaxis="0 1 0" mass="0.1"/>
      </body>
      <body name="left_wheel_link" pos="0 0.08 0">
        <joint name="left_wheel" type="hinge" axis="0 1 0" damping="0.002"/>
        <geom name="left_tyre" type="cylinder" size="0.04 0.01" zaxis="0 1 0" mass="0.1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="right_motor" joint="right_wheel" gear="1" ctrlrange="-0.5 0.5"/>
    <motor name="left_motor" joint="left_wheel" gear="1" ctrlrange="-0.5 0.5"/>
  </actuator>
</mujoco>
