<?xml version="1.0"?>
<!-- A made-up 3-link planar compass biped, one hip joint per leg (12 kg, 0.8 m legs, 60 N m): the test robot of the shortest leg (issue 14). -->
<robot name="compass">
  <link name="torso">
    <inertial>
      <origin xyz="0.0 0 0.1" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
  </link>
  <link name="left_leg">
    <inertial>
      <origin xyz="0.0 0 -0.35" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.15" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.15"/>
    </inertial>
  </link>
  <link name="left_foot"/>
  <link name="right_leg">
    <inertial>
      <origin xyz="0.0 0 -0.35" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.15" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="0.15"/>
    </inertial>
  </link>
  <link name="right_foot"/>
  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="60" velocity="6"/>
  </joint>
  <joint name="left_foot_fixed" type="fixed">
    <parent link="left_leg"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.8" rpy="0 0 0"/>
  </joint>
  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_leg"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.2" effort="60" velocity="6"/>
  </joint>
  <joint name="right_foot_fixed" type="fixed">
    <parent link="right_leg"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.8" rpy="0 0 0"/>
  </joint>
  <transmission name="left_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_hip_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="right_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_hip_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
</robot>
