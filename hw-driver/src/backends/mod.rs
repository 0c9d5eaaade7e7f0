//! Robot backends: implementations of [`crate::Robot`].
//!
//! - [`mujoco`] (feature `mujoco`): the simulated robot, MuJoCo 3.17 over the robot's MJCF
//!   (`models/amber3m.xml`, `models/rabbit.xml`, or any made by `amber model mjcf`), with
//!   ground-truth access for tests and logs: its configuration and names, its dynamics
//!   oracle and the robot in three files;
//!   [`consistency`]: its MJCF checked against the controller's model (limits, gravity, D and h).
//! - [`nominal`]: the controller's own model as the plant (the nominal closed loop), with
//!   physical contacts.
//! - [`plant`] (feature `mujoco`): perturbations of the simulated robot's links and contacts
//!   (the randomized campaign's plants).
//!
//! The hardware backend (the real robot's motor drivers and IMU) goes next to it.

#[cfg(feature = "mujoco")]
pub mod consistency;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod nominal;
#[cfg(feature = "mujoco")]
pub mod plant;
