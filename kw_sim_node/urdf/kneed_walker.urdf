<?xml version="1.0"?>
<robot name="kneed_walker">
  <link name="hip">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <geometry><box size="0.05 0.36 0.04"/></geometry>
      <material name="hip"><color rgba="0.5 0.5 0.5 1"/></material>
    </visual>
  </link>
  <link name="inner_thigh">
    <inertial>
      <origin xyz="0 0 -0.325"/>
      <mass value="0.5"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.04 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.04 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
  </link>
  <link name="inner_shank">
    <inertial>
      <origin xyz="0 0 -0.125"/>
      <mass value="0.05"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.04 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.04 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
  </link>
  <link name="inner_foot">
    <visual>
      <origin xyz="0 -0.04 0"/>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.04 0"/>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="inner"><color rgba="0.2 0.6 0.2 1"/></material>
    </visual>
  </link>
  <link name="outer_thigh">
    <inertial>
      <origin xyz="0 0 -0.325"/>
      <mass value="0.5"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.16 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.16 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
  </link>
  <link name="outer_shank">
    <inertial>
      <origin xyz="0 0 -0.125"/>
      <mass value="0.05"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.16 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.16 -0.25"/>
      <geometry><box size="0.03 0.02 0.5"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
  </link>
  <link name="outer_foot">
    <visual>
      <origin xyz="0 -0.16 0"/>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0.16 0"/>
      <geometry><sphere radius="0.015"/></geometry>
      <material name="outer"><color rgba="0.2 0.3 0.8 1"/></material>
    </visual>
  </link>
  <joint name="inner_hip" type="revolute">
    <parent link="hip"/>
    <child link="inner_thigh"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="1.5" effort="0" velocity="100"/>
  </joint>
  <joint name="inner_knee" type="revolute">
    <parent link="inner_thigh"/>
    <child link="inner_shank"/>
    <origin xyz="0 0 -0.5"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.5" effort="0" velocity="100"/>
  </joint>
  <joint name="inner_sole" type="fixed">
    <parent link="inner_shank"/>
    <child link="inner_foot"/>
    <origin xyz="0 0 -0.5"/>
  </joint>
  <joint name="outer_hip" type="revolute">
    <parent link="hip"/>
    <child link="outer_thigh"/>
    <origin xyz="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="1.5" effort="0" velocity="100"/>
  </joint>
  <joint name="outer_knee" type="revolute">
    <parent link="outer_thigh"/>
    <child link="outer_shank"/>
    <origin xyz="0 0 -0.5"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="2.5" effort="0" velocity="100"/>
  </joint>
  <joint name="outer_sole" type="fixed">
    <parent link="outer_shank"/>
    <child link="outer_foot"/>
    <origin xyz="0 0 -0.5"/>
  </joint>
</robot>
