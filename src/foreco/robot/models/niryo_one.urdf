<?xml version="1.0" encoding="utf-8"?>
<!--
  Niryo One kinematic chain for foreco (no meshes, no inertias: kinematics only).

  Geometry and position limits follow the "without_mesh" Niryo One description
  (niryo_one_description/urdf/v2/without_mesh_niryo_one.urdf.xacro in
  NiryoRobotics/niryo_one_ros): lengths in metres, angles in radians, every
  revolute joint turns about its local z axis. Multiples of pi are written to
  full double precision (pi/2 = 1.5707963267948966) instead of the 3.14159265359
  that the xacro file uses.

  Velocity and effort limits.
  Niryo's published URDFs give every joint <limit effort="1" velocity="1.0"/>,
  i.e. 1.0 rad/s for all six axes; we keep exactly those published values so
  that this file matches the manufacturer's description. Context for the choice:
    * the MoveIt configuration of the same repository (joint_limits.yaml)
      overrides the planning limit to max_velocity 2 rad/s for all joints;
    * the FoReCo paper quotes 0.4 m/s for the stepper axes (joints 1-3) and
      90 deg/s (1.5707963267948966 rad/s) for the Dynamixel servo axes (joints 4-6).
  1.0 rad/s is therefore the most conservative of the three sources; a user
  who wants the paper's servo speed can edit joints 4-6 to 1.5707963267948966.
  effort="1" is Niryo's placeholder value too (no dynamics are modelled here).
-->
<robot name="niryo_one">

  <link name="base_link"/>
  <link name="shoulder_link"/>
  <link name="arm_link"/>
  <link name="elbow_link"/>
  <link name="forearm_link"/>
  <link name="wrist_link"/>
  <link name="hand_link"/>
  <link name="tool_link"/>

  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.103" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05433" upper="3.05433" velocity="1.0" effort="1"/>
  </joint>

  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="arm_link"/>
    <origin xyz="0 0 0.08" rpy="1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.570796" upper="0.628319" velocity="1.0" effort="1"/>
  </joint>

  <joint name="joint_3" type="revolute">
    <parent link="arm_link"/>
    <child link="elbow_link"/>
    <origin xyz="0.21004 0 0" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.401" upper="0.994838" velocity="1.0" effort="1"/>
  </joint>

  <joint name="joint_4" type="revolute">
    <parent link="elbow_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.037 0.032 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.61799" upper="2.61799" velocity="1.0" effort="1"/>
  </joint>

  <joint name="joint_5" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_link"/>
    <origin xyz="0 0 0.180" rpy="0 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.26893" upper="2.26893" velocity="1.0" effort="1"/>
  </joint>

  <joint name="joint_6" type="revolute">
    <parent link="wrist_link"/>
    <child link="hand_link"/>
    <origin xyz="0.018 0 0" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" velocity="1.0" effort="1"/>
  </joint>

  <joint name="hand_tool_joint" type="fixed">
    <parent link="hand_link"/>
    <child link="tool_link"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
  </joint>

</robot>
