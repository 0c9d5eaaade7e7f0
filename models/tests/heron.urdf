<?xml version="1.0"?>
<!-- A made-up 7-link planar biped with three joints per leg (hip, knee, ankle; 14 kg, 0.72 m legs, 60 N m): the test robot of other leg lengths (issue 14). The ankle turns about -y and its joint frame is pitched, to exercise both. -->
<robot name="heron">
  <link name="torso">
    <inertial>
      <origin xyz="0.01 0 0.14" rpy="0 0 0"/>
      <mass value="7.0"/>
      <inertia ixx="0.25" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.25"/>
    </inertial>
  </link>
  <link name="left_femur">
    <inertial>
      <origin xyz="0.0 0 -0.11" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.025" ixy="0" ixz="0" iyy="0.025" iyz="0" izz="0.025"/>
    </inertial>
  </link>
  <link name="left_tibia">
    <inertial>
      <origin xyz="0.0 0 -0.13" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>
  <link name="left_tarsus">
    <inertial>
      <origin xyz="0.005 0 -0.07" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/>
    </inertial>
  </link>
  <link name="left_foot"/>
  <link name="right_femur">
    <inertial>
      <origin xyz="0.0 0 -0.11" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.025" ixy="0" ixz="0" iyy="0.025" iyz="0" izz="0.025"/>
    </inertial>
  </link>
  <link name="right_tibia">
    <inertial>
      <origin xyz="0.0 0 -0.13" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.012"/>
    </inertial>
  </link>
  <link name="right_tarsus">
    <inertial>
      <origin xyz="0.005 0 -0.07" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.003"/>
    </inertial>
  </link>
  <link name="right_foot"/>
  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_femur"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="60" velocity="6"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_femur"/>
    <child link="left_tibia"/>
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.8" effort="60" velocity="6"/>
  </joint>
  <joint name="left_ankle" type="revolute">
    <parent link="left_tibia"/>
    <child link="left_tarsus"/>
    <origin xyz="0 0 -0.3" rpy="0 0.1 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.2" upper="1.2" effort="60" velocity="6"/>
  </joint>
  <joint name="left_foot_fixed" type="fixed">
    <parent link="left_tarsus"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/>
  </joint>
  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_femur"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="60" velocity="6"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_femur"/>
    <child link="right_tibia"/>
    <origin xyz="0 0 -0.3" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.8" effort="60" velocity="6"/>
  </joint>
  <joint name="right_ankle" type="revolute">
    <parent link="right_tibia"/>
    <child link="right_tarsus"/>
    <origin xyz="0 0 -0.3" rpy="0 0.1 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.2" upper="1.2" effort="60" velocity="6"/>
  </joint>
  <joint name="right_foot_fixed" type="fixed">
    <parent link="right_tarsus"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.12" rpy="0 0 0"/>
  </joint>
  <transmission name="left_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_hip_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="left_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_knee_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="left_ankle_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_ankle"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_ankle_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="right_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_hip_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="right_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_knee_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
  <transmission name="right_ankle_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_ankle"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_ankle_motor"><mechanicalReduction>30</mechanicalReduction><rotorInertia>0.0001</rotorInertia></actuator>
  </transmission>
</robot>
