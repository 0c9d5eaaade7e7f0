<?xml version="1.0"?>
<!-- rabbit: made by `amber model mjcf` from its URDF (model hash f4a129e962e9024b); the contact, solver and integration settings are the project's, documented in models/src/mjcf.rs. -->
<mujoco model="rabbit">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic" impratio="10" solver="Newton" iterations="100" tolerance="1e-10"/>
  <default>
    <geom contype="0" conaffinity="0" group="1" rgba="0.6 0.6 0.7 1"/>
    <joint damping="0" frictionloss="0" armature="0"/>
    <default class="actuated">
      <joint type="hinge" axis="0 1 0" solreflimit="0.002 1.0"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.005" contype="1" conaffinity="0" condim="3" friction="0.6 0.005 0.0001" solref="0.002 1.0" solimp="0.9 0.95 0.001" group="2" rgba="0.9 0.2 0.2 1"/>
    </default>
    <motor gear="1"/>
  </default>
  <worldbody>
    <light name="sun" pos="0 -2 3" dir="0 1 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.005" size="50 2 0.1" contype="0" conaffinity="1" condim="3" friction="0.6 0.005 0.0001" solref="0.002 1.0" solimp="0.9 0.95 0.001" group="0" rgba="0.8 0.8 0.8 1"/>
    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0" pos="0 0 0" limited="false"/>
      <joint name="root_z" type="slide" axis="0 0 1" pos="0 0 0" limited="false"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" pos="0 0 0" limited="false"/>
      <inertial pos="0.0 0 0.2" mass="12.0" diaginertia="1.33 1.33 1.33"/>
      <geom name="torso_vis" type="capsule" fromto="0 0 0 0 0 0.4" size="0.04"/>
      <body name="left_femur" pos="0.0 0 0.0">
        <joint name="left_hip" class="actuated" axis="0 1 0" pos="0 0 0" range="-1.6 1.6" armature="0.83"/>
        <inertial pos="0.0 0 -0.163" mass="6.8" diaginertia="0.47 0.47 0.47"/>
        <geom name="left_femur_vis" type="capsule" fromto="0 0.05 0 0.0 0.05 -0.4" size="0.025"/>
        <body name="left_tibia" pos="0.0 0 -0.4">
          <joint name="left_knee" class="actuated" axis="0 1 0" pos="0 0 0" range="0.0 1.5" armature="0.83"/>
          <inertial pos="0.0 0 -0.128" mass="3.2" diaginertia="0.2 0.2 0.2"/>
          <geom name="left_tibia_vis" type="capsule" fromto="0 0.05 0 0.0 0.05 -0.4" size="0.02"/>
          <geom name="left_foot" class="foot" pos="0.0 0 -0.4"/>
          <site name="left_foot" pos="0.0 0 -0.4" size="0.006"/>
        </body>
      </body>
      <body name="right_femur" pos="0.0 0 0.0">
        <joint name="right_hip" class="actuated" axis="0 1 0" pos="0 0 0" range="-1.6 1.6" armature="0.83"/>
        <inertial pos="0.0 0 -0.163" mass="6.8" diaginertia="0.47 0.47 0.47"/>
        <geom name="right_femur_vis" type="capsule" fromto="0 -0.05 0 0.0 -0.05 -0.4" size="0.025"/>
        <body name="right_tibia" pos="0.0 0 -0.4">
          <joint name="right_knee" class="actuated" axis="0 1 0" pos="0 0 0" range="0.0 1.5" armature="0.83"/>
          <inertial pos="0.0 0 -0.128" mass="3.2" diaginertia="0.2 0.2 0.2"/>
          <geom name="right_tibia_vis" type="capsule" fromto="0 -0.05 0 0.0 -0.05 -0.4" size="0.02"/>
          <geom name="right_foot" class="foot" pos="0.0 0 -0.4"/>
          <site name="right_foot" pos="0.0 0 -0.4" size="0.006"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_hip_motor" joint="left_hip" ctrlrange="-150.0 150.0"/>
    <motor name="left_knee_motor" joint="left_knee" ctrlrange="-150.0 150.0"/>
    <motor name="right_hip_motor" joint="right_hip" ctrlrange="-150.0 150.0"/>
    <motor name="right_knee_motor" joint="right_knee" ctrlrange="-150.0 150.0"/>
  </actuator>
</mujoco>
