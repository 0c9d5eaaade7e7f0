<?xml version="1.0"?>
<!--
  AMBER-3M, 5-link planar biped (torso, two thighs, two shins, point feet).
  Written from the facts in shared/amber3m.md (the AMBER lab's MATLAB parameter file and URDF).

  Conventions
  - Sagittal plane = x (forward) / z (up); every joint turns about the pitch axis +y.
    A positive hip angle swings the leg backward, a positive knee angle folds the shin backward.
  - The torso frame sits at the hip axis. The planar floating base (x, z, pitch of this frame) is
    added by the loader, not written here.
  - Torso COM: 0.28507 m ABOVE the hip (the MATLAB file's distance from the hip, with the torso
    carried upright as in the paper). The lab's URDF instead puts a frame 0.4999 m above the hip and
    the COM 0.28507 m below it (0.215 m above the hip); we take the MATLAB figure as the default.
  - Only I_yy is known; I_xx and I_zz are set equal to it so that the inertia is physical. They
    play no part in planar motion.
  - Torque limits (effort) are not published: 100 N m is the documented default (FROST's 5-link
    RABBIT example uses |u| <= 100 N m). Velocity limit 4.5 rad/s (the lab's code: 4-5 rad/s).
  - Reflected rotor inertia: URDF has no field for it. Each actuated joint has a <transmission>
    whose <actuator> carries the standard <mechanicalReduction> (gear ratio N) and our element
    <rotorInertia> (I_rotor, kg m^2, motor side). The loader reads both; the joint-side reflected
    inertia N^2 I_rotor = 91.4286^2 * 5.1e-5 = 0.4263186 kg m^2 adds to the mass matrix diagonal.
-->
<robot name="amber3m">
  <link name="torso">
    <inertial>
      <origin xyz="0 0 0.28507" rpy="0 0 0"/>
      <mass value="13.0"/>
      <inertia ixx="0.1940" ixy="0" ixz="0" iyy="0.1940" iyz="0" izz="0.1940"/>
    </inertial>
  </link>

  <link name="left_thigh">
    <inertial>
      <origin xyz="0 0 -0.1494" rpy="0 0 0"/>
      <mass value="3.4261"/>
      <inertia ixx="0.0389" ixy="0" ixz="0" iyy="0.0389" iyz="0" izz="0.0389"/>
    </inertial>
  </link>
  <link name="left_shin">
    <inertial>
      <origin xyz="0 0 -0.171885" rpy="0 0 0"/>
      <mass value="0.85216"/>
      <inertia ixx="0.019286025" ixy="0" ixz="0" iyy="0.019286025" iyz="0" izz="0.019286025"/>
    </inertial>
  </link>
  <link name="left_foot"/>

  <link name="right_thigh">
    <inertial>
      <origin xyz="0 0 -0.1494" rpy="0 0 0"/>
      <mass value="3.4261"/>
      <inertia ixx="0.0389" ixy="0" ixz="0" iyy="0.0389" iyz="0" izz="0.0389"/>
    </inertial>
  </link>
  <link name="right_shin">
    <inertial>
      <origin xyz="0 0 -0.171885" rpy="0 0 0"/>
      <mass value="0.85216"/>
      <inertia ixx="0.019286025" ixy="0" ixz="0" iyy="0.019286025" iyz="0" izz="0.019286025"/>
    </inertial>
  </link>
  <link name="right_foot"/>

  <joint name="left_hip" type="revolute">
    <parent link="torso"/>
    <child link="left_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="100" velocity="4.5"/>
  </joint>
  <joint name="left_knee" type="revolute">
    <parent link="left_thigh"/>
    <child link="left_shin"/>
    <origin xyz="0 0 -0.4064" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.5" effort="100" velocity="4.5"/>
  </joint>
  <joint name="left_foot_fixed" type="fixed">
    <parent link="left_shin"/>
    <child link="left_foot"/>
    <origin xyz="0 0 -0.4667" rpy="0 0 0"/>
  </joint>

  <joint name="right_hip" type="revolute">
    <parent link="torso"/>
    <child link="right_thigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" effort="100" velocity="4.5"/>
  </joint>
  <joint name="right_knee" type="revolute">
    <parent link="right_thigh"/>
    <child link="right_shin"/>
    <origin xyz="0 0 -0.4064" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="1.5" effort="100" velocity="4.5"/>
  </joint>
  <joint name="right_foot_fixed" type="fixed">
    <parent link="right_shin"/>
    <child link="right_foot"/>
    <origin xyz="0 0 -0.4667" rpy="0 0 0"/>
  </joint>

  <transmission name="left_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_hip_motor"><mechanicalReduction>91.4286</mechanicalReduction><rotorInertia>5.1e-5</rotorInertia></actuator>
  </transmission>
  <transmission name="left_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="left_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="left_knee_motor"><mechanicalReduction>91.4286</mechanicalReduction><rotorInertia>5.1e-5</rotorInertia></actuator>
  </transmission>
  <transmission name="right_hip_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_hip"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_hip_motor"><mechanicalReduction>91.4286</mechanicalReduction><rotorInertia>5.1e-5</rotorInertia></actuator>
  </transmission>
  <transmission name="right_knee_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="right_knee"><hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface></joint>
    <actuator name="right_knee_motor"><mechanicalReduction>91.4286</mechanicalReduction><rotorInertia>5.1e-5</rotorInertia></actuator>
  </transmission>
</robot>
