<?xml version="1.0"?>
<!--
  RABBIT, 5-link planar biped (torso, two femurs, two tibias, point feet), in the project's URDF
  format (the conventions of models/amber3m.urdf: sagittal plane x forward / z up, every joint
  turns about +y, a positive hip angle swings the leg backward, a positive knee angle folds the
  tibia backward; the torso frame sits at the hip axis; the planar floating base is added by the
  loader).

  Parameters: C. Chevallereau et al., "RABBIT: a testbed for advanced control theory", IEEE
  Control Systems Magazine 23(5), 2003 (Table 1):
    torso  0.625 m, 12.0 kg, COM 0.200 m above the hip,  I = 1.33 kg m^2
    femur  0.400 m,  6.8 kg, COM 0.163 m below the hip,  I = 0.47 kg m^2
    tibia  0.400 m,  3.2 kg, COM 0.128 m below the knee, I = 0.20 kg m^2
  total 32 kg, 62.5 % of it in the legs. (Westervelt, Grizzle, Koditschek, IEEE TAC 48(1) 2003,
  Table I, give the COMs of the prototype as 0.24 / 0.11 / 0.24 m; this file follows the CSM
  paper.) Only I_yy is known; I_xx = I_zz = I_yy, which play no part in planar motion.
  Actuators: gear ratio 50, rotor inertia 3.32e-4 kg m^2 (motor side): reflected 50^2 * 3.32e-4 =
  0.83 kg m^2 at each joint, in each <transmission> as for AMBER-3M. Torque limit 150 N m.
  Not published, chosen: joint ranges as AMBER-3M's (hips +-1.6 rad, knees 0..1.5 rad: the
  knee folds one way) and a speed limit of 6 rad/s.
-->
<robot name="rabbit">
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="1.33" ixy="0" ixz="0" iyy="1.33" iyz="0" izz="1.33"/>
    </inertial>
  </link>

  <link name="left_femur">
    <inertial>
      <origin xyz="0 0 -0.163" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0.47"/>
    </inertial>
  </link>
  <link name="left_tibia">
    <inertial>
      <origin xyz="0 0 -0.128" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
  </link>
  <link name="left_foot"/>

  <link name="right_femur">
    <inertial>
      <origin xyz="0 0 -0.163" rpy="0 0 0"/>
      <mass value="6.8"/>
      <inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0.47"/>
    </inertial>
  </link>
  <link name="right_tibia">
    <inertial>
      <origin xyz="0 0 -0.128" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.2" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
  </link>
  <link name="right_foot"/>

  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_femur"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="150" velocity="6"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_femur"/>
    <child link="left_tibia"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.5" effort="150" velocity="6"/>
  </joint>
  <joint name="left_foot_fixed" type="fixed">
    <parent link="left_tibia"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
  </joint>

  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_femur"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="150" velocity="6"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_femur"/>
    <child link="right_tibia"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.5" effort="150" velocity="6"/>
  </joint>
  <joint name="right_foot_fixed" type="fixed">
    <parent link="right_tibia"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/>
  </joint>

  <transmission name="left_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_hip_motor"><mechanicalReduction>50</mechanicalReduction><rotorInertia>3.32e-4</rotorInertia></actuator>
  </transmission>
  <transmission name="left_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_knee_motor"><mechanicalReduction>50</mechanicalReduction><rotorInertia>3.32e-4</rotorInertia></actuator>
  </transmission>
  <transmission name="right_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_hip_motor"><mechanicalReduction>50</mechanicalReduction><rotorInertia>3.32e-4</rotorInertia></actuator>
  </transmission>
  <transmission name="right_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_knee_motor"><mechanicalReduction>50</mechanicalReduction><rotorInertia>3.32e-4</rotorInertia></actuator>
  </transmission>
</robot>
