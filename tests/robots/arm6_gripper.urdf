<?xml version="1.0"?>
<!-- A 6-DOF arm with a two-finger gripper (the second finger mimics the first): the tests' UR-like arm.
     Collision geometry: primitives and one STL (package://, beside this file); the visual meshes
     reference a Collada file MuJoCo cannot read. -->
<robot name="arm6_gripper">
  <link name="world_base"/>
  <joint name="base_fixed" type="fixed"><parent link="world_base"/><child link="base_link"/><origin xyz="0 0 0.05"/></joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.03"/><mass value="4.0"/><inertia ixx="0.0061" iyy="0.0061" izz="0.0056" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://arm6_description/meshes/base.dae"/></geometry></visual>
    <collision><geometry><cylinder radius="0.06" length="0.06"/></geometry></collision>
  </link>
  <joint name="shoulder_pan" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/><origin xyz="0 0 0.089"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="150" velocity="3.15"/><dynamics damping="0.2" friction="0.5"/>
  </joint>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.7"/><inertia ixx="0.0103" iyy="0.0103" izz="0.0067" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="shoulder_lift" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/><origin xyz="0 0.136 0" rpy="0 1.5708 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="150" velocity="3.15"/><dynamics damping="0.2"/>
  </joint>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.21"/><mass value="8.39"/><inertia ixx="0.134" iyy="0.134" izz="0.0151" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/><origin xyz="0 -0.12 0.425"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="150" velocity="3.15"/><dynamics damping="0.1"/>
  </joint>
  <link name="forearm_link">
    <inertial><origin xyz="0 0 0.196"/><mass value="2.33"/><inertia ixx="0.0312" iyy="0.0312" izz="0.0041" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="wrist_1" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/><origin xyz="0 0 0.392" rpy="0 1.5708 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14" upper="3.14" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.22"/><inertia ixx="0.0022" iyy="0.0022" izz="0.0021" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/><origin xyz="0 0.093 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.14" upper="3.14" effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.22"/><inertia ixx="0.0022" iyy="0.0022" izz="0.0021" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="wrist_3" type="continuous">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/><origin xyz="0 0 0.095"/><axis xyz="0 1 0"/>
    <limit effort="28" velocity="3.2"/>
  </joint>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0.02 0"/><mass value="0.19"/><inertia ixx="0.00013" iyy="0.00018" izz="0.00013" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0.08 0" rpy="-1.5708 0 0"/><geometry><mesh filename="package://arm6_description/meshes/flange.stl"/></geometry></collision>
  </link>
  <joint name="tool0_fixed" type="fixed"><parent link="wrist_3_link"/><child link="tool0"/><origin xyz="0 0.082 0" rpy="-1.5708 0 0"/></joint>
  <link name="tool0"/>
  <joint name="hand_fixed" type="fixed"><parent link="tool0"/><child link="hand"/></joint>
  <link name="hand">
    <inertial><origin xyz="0 0 0.04"/><mass value="0.6"/><inertia ixx="0.0008" iyy="0.0006" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="finger_left" type="prismatic">
    <parent link="hand"/><child link="finger_left_link"/><origin xyz="0 0 0.06"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/>
  </joint>
  <link name="finger_left_link">
    <inertial><mass value="0.02"/><inertia ixx="2e-6" iyy="2e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="finger_right" type="prismatic">
    <parent link="hand"/><child link="finger_right_link"/><origin xyz="0 0 0.06"/><axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.2"/><mimic joint="finger_left"/>
  </joint>
  <link name="finger_right_link">
    <inertial><mass value="0.02"/><inertia ixx="2e-6" iyy="2e-6" izz="2e-6" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
</robot>
