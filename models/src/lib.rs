//! # models: the robot (AMBER-3M, RABBIT, or any planar point-foot biped from its URDF, with one to
//! four revolute joints per leg) and its planar whole-body rigid-body dynamics
//!
//! What it is for: everything the rest of the pipeline needs to know about the robot — the
//! description files (`amber3m.urdf` / `.xml`, `rabbit.urdf` / `.xml`), the MJCF made from a
//! URDF ([`mjcf`]), the robot-dependent settings scaled from AMBER-3M's ([`robot_settings`]),
//! a validated immutable [`Model`], and the
//! algorithms on it: forward kinematics and contact Jacobians, the mass matrix by CRBA and the bias
//! forces by RNEA (eq. 2), the base/joint split of eqs. 12-16 (the MPC dynamics), the impact map of
//! eqs. 6-8, and their exact derivatives; and the limits on the files it and the pipeline read
//! and write ([`files`]: sizes, XML depth, outputs that are regular files).
//!
//! What it must not depend on: any solver (Ipopt, the QP), the MPC, the driver or a simulator.
//! It sits below both the offline half (`gait-synth`) and the online half (`mpc-runtime`).
//!
//! Design: every algorithm is written once, generic over the scalar [`Real`] and the coordinate
//! count (`const NQ`, see [`model`]; [`with_nq!`] turns a model's size into it), on fixed-size
//! stack arrays (no allocation). Derivatives are the same code run over the forward-mode [`Dual`],
//! except the MPC's node linearization, which is in closed form and tested against it (see
//! [`derivatives`]). Positions are relative to the base point; see [`spatial`] for the planar
//! spatial-algebra conventions.

pub mod contact;
pub mod derivatives;
pub mod dual;
pub mod dynamics;
pub mod files;
pub mod impact;
pub mod kinematics;
pub mod linalg;
pub mod mjcf;
pub mod model;
pub mod real;
pub mod robot_settings;
pub mod sampling;
pub mod spatial;
pub mod urdf;

pub use dual::Dual;
pub use model::{Model, ModelIdentity, NB, NFEET, NJ, NLAMBDA, NLINKS, NQ, NU, NX};
pub use real::Real;
pub use urdf::ModelError;

pub mod bezier;
pub mod gait;
pub mod hyperdual;
#[cfg(test)]
mod tests;
