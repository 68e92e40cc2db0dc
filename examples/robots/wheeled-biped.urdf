<?xml version="1.0"?>
<!-- A 5 kg wheeled biped with its legs locked, written for twip's import examples
     (docs/robots.md). Its CoM sits 2 cm behind the axle when the torso frame stands
     upright (com_pitch_offset < 0). The driver lists the left wheel first, and the
     left motor is mounted mirrored (its axis points right): the importer reports
     wheel_order = [1, 0] and axis_sign = [1, -1]. The knee joints are locked at the
     posture given to the importer (default 0). The torso frame sits at the hips,
     0.32 m above the axle. -->
<robot name="wheeled-biped">
  <link name="torso">
    <inertial>
      <origin xyz="-0.0293 0 0.10"/>
      <mass value="3.0"/>
      <inertia ixx="0.040" iyy="0.034" izz="0.012" ixy="0" ixz="0.001" iyz="0"/>
    </inertial>
    <collision><origin xyz="0 0 0.10"/><geometry><box size="0.12 0.2 0.2"/></geometry></collision>
  </link>
  <link name="left_thigh">
    <inertial><origin xyz="0 0 -0.08"/><mass value="0.4"/>
      <inertia ixx="0.0012" iyy="0.0012" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="right_thigh">
    <inertial><origin xyz="0 0 -0.08"/><mass value="0.4"/>
      <inertia ixx="0.0012" iyy="0.0012" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="left_shin">
    <inertial><origin xyz="0 0 -0.08"/><mass value="0.3"/>
      <inertia ixx="0.0008" iyy="0.0008" izz="0.0001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="right_shin">
    <inertial><origin xyz="0 0 -0.08"/><mass value="0.3"/>
      <inertia ixx="0.0008" iyy="0.0008" izz="0.0001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="left_wheel_link">
    <inertial><mass value="0.3"/>
      <inertia ixx="0.00055" iyy="0.00096" izz="0.00055" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.08" length="0.03"/></geometry></collision>
  </link>
  <link name="right_wheel_link">
    <inertial><mass value="0.3"/>
      <inertia ixx="0.00055" iyy="0.00096" izz="0.00055" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.08" length="0.03"/></geometry></collision>
  </link>
  <joint name="left_hip" type="fixed">
    <parent link="torso"/><child link="left_thigh"/><origin xyz="0 0.13 0"/>
  </joint>
  <joint name="right_hip" type="fixed">
    <parent link="torso"/><child link="right_thigh"/><origin xyz="0 -0.13 0"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_thigh"/><child link="left_shin"/><origin xyz="0 0 -0.16"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="10" velocity="10"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_thigh"/><child link="right_shin"/><origin xyz="0 0 -0.16"/>
    <axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" effort="10" velocity="10"/>
  </joint>
  <joint name="left_wheel_joint" type="continuous">
    <parent link="left_shin"/><child link="left_wheel_link"/><origin xyz="0 0 -0.16"/>
    <axis xyz="0 -1 0"/><limit effort="4" velocity="30"/><dynamics damping="0.01"/>
  </joint>
  <joint name="right_wheel_joint" type="continuous">
    <parent link="right_shin"/><child link="right_wheel_link"/><origin xyz="0 0 -0.16"/>
    <axis xyz="0 1 0"/><limit effort="4" velocity="30"/><dynamics damping="0.01"/>
  </joint>
</robot>
