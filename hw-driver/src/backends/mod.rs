//! Robot backends: implementations of [`crate::Robot`].
//!
//! - [`mujoco`] (feature `mujoco`): the simulated AMBER-3M, MuJoCo 3.17 over
//!   `models/amber3m.xml`, with ground-truth access for tests and logs;
//!   [`consistency`]: its MJCF checked against the controller's model.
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
