<?xml version="1.0"?>
<!-- heron: made by `amber model mjcf` from its URDF (model hash 6b58c5212cb3ec26); the contact, solver and integration settings are the project's, documented in models/src/mjcf.rs. -->
<mujoco model="heron">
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
      <inertial pos="0.01 0 0.14" mass="7.0" diaginertia="0.25 0.25 0.25"/>
      <geom name="torso_vis" type="capsule" fromto="0 0 0 0 0 0.28" size="0.04"/>
      <body name="left_femur" pos="0.0 0 0.0">
        <joint name="left_hip" class="actuated" axis="0 1 0" pos="0 0 0" range="-1.6 1.6" armature="0.09000000000000001"/>
        <inertial pos="0.0 0 -0.11" mass="2.0" diaginertia="0.025 0.025 0.025"/>
        <geom name="left_femur_vis" type="capsule" fromto="0 0.05 0 0.0 0.05 -0.3" size="0.025"/>
        <body name="left_tibia" pos="0.0 0 -0.3">
          <joint name="left_knee" class="actuated" axis="0 1 0" pos="0 0 0" range="0.0 1.8" armature="0.09000000000000001"/>
          <inertial pos="0.0 0 -0.13" mass="1.0" diaginertia="0.012 0.012 0.012"/>
          <geom name="left_tibia_vis" type="capsule" fromto="0 0.05 0 0.0 0.05 -0.3" size="0.025"/>
          <body name="left_tarsus" pos="0.0 0 -0.3" euler="0 0.1 0">
            <joint name="left_ankle" class="actuated" axis="0 -1 0" pos="0 0 0" range="-1.2 1.2" armature="0.09000000000000001"/>
            <inertial pos="0.005 0 -0.07" mass="0.5" diaginertia="0.003 0.003 0.003"/>
            <geom name="left_tarsus_vis" type="capsule" fromto="0 0.05 0 0.0 0.05 -0.12" size="0.02"/>
            <geom name="left_foot" class="foot" pos="0.0 0 -0.12"/>
            <site name="left_foot" pos="0.0 0 -0.12" size="0.006"/>
          </body>
        </body>
      </body>
      <body name="right_femur" pos="0.0 0 0.0">
        <joint name="right_hip" class="actuated" axis="0 1 0" pos="0 0 0" range="-1.6 1.6" armature="0.09000000000000001"/>
        <inertial pos="0.0 0 -0.11" mass="2.0" diaginertia="0.025 0.025 0.025"/>
        <geom name="right_femur_vis" type="capsule" fromto="0 -0.05 0 0.0 -0.05 -0.3" size="0.025"/>
        <body name="right_tibia" pos="0.0 0 -0.3">
          <joint name="right_knee" class="actuated" axis="0 1 0" pos="0 0 0" range="0.0 1.8" armature="0.09000000000000001"/>
          <inertial pos="0.0 0 -0.13" mass="1.0" diaginertia="0.012 0.012 0.012"/>
          <geom name="right_tibia_vis" type="capsule" fromto="0 -0.05 0 0.0 -0.05 -0.3" size="0.025"/>
          <body name="right_tarsus" pos="0.0 0 -0.3" euler="0 0.1 0">
            <joint name="right_ankle" class="actuated" axis="0 -1 0" pos="0 0 0" range="-1.2 1.2" armature="0.09000000000000001"/>
            <inertial pos="0.005 0 -0.07" mass="0.5" diaginertia="0.003 0.003 0.003"/>
            <geom name="right_tarsus_vis" type="capsule" fromto="0 -0.05 0 0.0 -0.05 -0.12" size="0.02"/>
            <geom name="right_foot" class="foot" pos="0.0 0 -0.12"/>
            <site name="right_foot" pos="0.0 0 -0.12" size="0.006"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="left_hip_motor" joint="left_hip" ctrlrange="-60.0 60.0"/>
    <motor name="left_knee_motor" joint="left_knee" ctrlrange="-60.0 60.0"/>
    <motor name="left_ankle_motor" joint="left_ankle" ctrlrange="-60.0 60.0"/>
    <motor name="right_hip_motor" joint="right_hip" ctrlrange="-60.0 60.0"/>
    <motor name="right_knee_motor" joint="right_knee" ctrlrange="-60.0 60.0"/>
    <motor name="right_ankle_motor" joint="right_ankle" ctrlrange="-60.0 60.0"/>
  </actuator>
</mujoco>
