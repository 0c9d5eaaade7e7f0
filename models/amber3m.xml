<?xml version="1.0"?>
<!--
  AMBER-3M, 5-link planar biped, MuJoCo model (MJCF). Loaded by hw-driver's MujocoRobot.

  Source of truth: models/amber3m.urdf (same masses, COMs, inertias, lengths, limits). Written from
  shared/amber3m.md. Any change there must be made here too; hw-driver/tests/mujoco_model.rs checks
  the mass matrix and bias forces of this file against an independent planar model built from the
  URDF numbers (relative error < 1e-8 on 100 random states).

  Coordinates. Sagittal plane = x forward / z up; every joint turns about +y (hinge axis "0 1 0").
  The torso body frame sits at the hip axis and carries three root joints, in this order:
      root_x (slide x), root_z (slide z), root_pitch (hinge y)
  then the actuated joints left_hip, left_knee, right_hip, right_knee. So MuJoCo's
      qpos = (x, z, pitch, left_hip, left_knee, right_hip, right_knee) = our q      (nq = 7)
      qvel = d/dt qpos                                                   = our qdot (nv = 7)
  exactly, with the same signs: a positive hip angle swings the leg backward, a positive knee angle
  folds the shin backward, a positive pitch tilts the torso forward. At q = 0 the torso is upright,
  the legs hang straight down and the hip is at the world origin.

  Inertia. inertiafromgeom="false": every body's mass and inertia come from its <inertial> element
  (the URDF's values); geoms carry no mass, so the foot spheres and the visual capsules change
  neither the total mass (21.55652 kg) nor the mass matrix. Torso COM 0.28507 m ABOVE the hip (the
  URDF's default; see its header). Only I_yy is known; I_xx = I_zz = I_yy as in the URDF.

  Reflected rotor inertia. armature = N^2 I_rotor = 91.4286^2 * 5.1e-5 = 0.42631863379596 kg m^2
  (exactly; "0.4263186" rounded) on each actuated joint (class "actuated"). Written to full
  precision so that the mass matrix agrees with one computed from the URDF's transmissions to
  double precision (the rounded value alone is a 1.6e-9 relative difference in D). It adds to the
  diagonal of the mass matrix, as in the models crate. MujocoConfig::armature can override it at
  load time (0 switches it off).

  Joint friction and damping: damping = frictionloss = 0 here (ideal joints); MujocoConfig sets them
  per joint at load time or later.

  Actuators: one torque motor per actuated joint, gear 1 (ctrl = joint torque in N m), ctrlrange
  +-100 N m = the torque limit (the URDF's effort, FROST's RABBIT value; not published for AMBER-3M).

  Contact. Only the feet collide, and only with the ground: the foot spheres have contype 1 /
  conaffinity 0, the floor contype 0 / conaffinity 1, every link geom 0 / 0. The legs pass through
  each other (planar robot). Point feet: spheres of radius 0.005 m centred at the shin ends (sites
  left_foot / right_foot = the foot points of the rigid model). The floor plane is lowered by the
  radius (z = -0.005), so a foot point in contact is at z = 0 (less the sub-millimetre penetration
  of the soft contact), as in the rigid model.
  Friction mu = 0.6 (the paper's), condim 3, elliptic friction cone, impratio 10 (makes the
  friction constraint harder than the normal one, which removes most of the slow creep of a loaded
  soft friction constraint; the cone is exact for the planar x-direction).
  Contact softness solref = "0.002 1" (time constant 2 ms = 2 timesteps, the stiffest MuJoCo
  recommends at dt = 1 ms; critically damped), solimp = MuJoCo default "0.9 0.95 0.001".
  Why: with MuJoCo's default solref 0.02 a touchdown keeps only about two thirds of the angular
  momentum about the new stance foot that the rigid impact map leaves (shared/amber3m.md), so an HZD
  gait walks slower than designed; 0.002 reproduces the designed gait. Joint limits use the same
  stiff solref (mechanical stops). State these contact parameters beside every closed-loop result
  (MujocoRobot::contact_params() returns them).

  Integration. timestep 1 ms, integrator "implicitfast" (MuJoCo's recommended default: semi-implicit
  Euler with the velocity derivatives of passive damping and actuator forces taken implicitly, no RNE
  derivative). With zero joint damping and pure torque motors it coincides with semi-implicit Euler;
  with a large joint damping it stays stable. MujocoConfig::integrator can select Euler or RK4
  (RK4 conserves momentum to O(dt^4) in flight; the push-impulse test uses it). Gravity 9.81 m/s^2.
-->
<mujoco model="amber3m">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <option timestep="0.001" gravity="0 0 -9.81" integrator="implicitfast"
          cone="elliptic" impratio="10" solver="Newton" iterations="100" tolerance="1e-10"/>

  <default>
    <!-- no geom collides unless its class says so -->
    <geom contype="0" conaffinity="0" group="1" rgba="0.6 0.6 0.7 1"/>
    <joint damping="0" frictionloss="0" armature="0"/>
    <default class="actuated">
      <joint type="hinge" axis="0 1 0" armature="0.42631863379596" damping="0" frictionloss="0"
             solreflimit="0.002 1"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.005" contype="1" conaffinity="0" condim="3"
            friction="0.6 0.005 0.0001" solref="0.002 1" solimp="0.9 0.95 0.001" group="2"
            rgba="0.9 0.2 0.2 1"/>
    </default>
    <motor gear="1" ctrlrange="-100 100"/>
  </default>

  <worldbody>
    <light name="sun" pos="0 -2 3" dir="0 1 -1" directional="true"/>
    <geom name="floor" type="plane" pos="0 0 -0.005" size="50 2 0.1" contype="0" conaffinity="1"
          condim="3" friction="0.6 0.005 0.0001" solref="0.002 1" solimp="0.9 0.95 0.001"
          group="0" rgba="0.8 0.8 0.8 1"/>

    <body name="torso" pos="0 0 0">
      <joint name="root_x" type="slide" axis="1 0 0" pos="0 0 0" limited="false"/>
      <joint name="root_z" type="slide" axis="0 0 1" pos="0 0 0" limited="false"/>
      <joint name="root_pitch" type="hinge" axis="0 1 0" pos="0 0 0" limited="false"/>
      <inertial pos="0 0 0.28507" mass="13.0" diaginertia="0.1940 0.1940 0.1940"/>
      <geom name="torso_vis" type="capsule" fromto="0 0 0 0 0 0.4999" size="0.04"/>

      <body name="left_thigh" pos="0 0 0">
        <joint name="left_hip" class="actuated" pos="0 0 0" range="-1.6 1.6"/>
        <inertial pos="0 0 -0.1494" mass="3.4261" diaginertia="0.0389 0.0389 0.0389"/>
        <geom name="left_thigh_vis" type="capsule" fromto="0 0.05 0 0 0.05 -0.4064" size="0.025"/>
        <body name="left_shin" pos="0 0 -0.4064">
          <joint name="left_knee" class="actuated" pos="0 0 0" range="0 1.5"/>
          <inertial pos="0 0 -0.171885" mass="0.85216"
                    diaginertia="0.019286025 0.019286025 0.019286025"/>
          <geom name="left_shin_vis" type="capsule" fromto="0 0.05 0 0 0.05 -0.4667" size="0.02"/>
          <geom name="left_foot" class="foot" pos="0 0 -0.4667"/>
          <site name="left_foot" pos="0 0 -0.4667" size="0.006"/>
        </body>
      </body>

      <body name="right_thigh" pos="0 0 0">
        <joint name="right_hip" class="actuated" pos="0 0 0" range="-1.6 1.6"/>
        <inertial pos="0 0 -0.1494" mass="3.4261" diaginertia="0.0389 0.0389 0.0389"/>
        <geom name="right_thigh_vis" type="capsule" fromto="0 -0.05 0 0 -0.05 -0.4064" size="0.025"/>
        <body name="right_shin" pos="0 0 -0.4064">
          <joint name="right_knee" class="actuated" pos="0 0 0" range="0 1.5"/>
          <inertial pos="0 0 -0.171885" mass="0.85216"
                    diaginertia="0.019286025 0.019286025 0.019286025"/>
          <geom name="right_shin_vis" type="capsule" fromto="0 -0.05 0 0 -0.05 -0.4667" size="0.02"/>
          <geom name="right_foot" class="foot" pos="0 0 -0.4667"/>
          <site name="right_foot" pos="0 0 -0.4667" size="0.006"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="left_hip_motor" joint="left_hip"/>
    <motor name="left_knee_motor" joint="left_knee"/>
    <motor name="right_hip_motor" joint="right_hip"/>
    <motor name="right_knee_motor" joint="right_knee"/>
  </actuator>
</mujoco>
