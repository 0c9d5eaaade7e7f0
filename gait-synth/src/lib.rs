//! Offline HZD gait synthesis for the AMBER-3M planar biped: direct
//! collocation NLPs solved with Ipopt.
//!
//! This crate links `libipopt` and is offline tooling only; it must not be
//! linked by the runtime crates (`mpc-runtime`, `hw-driver`).

pub mod ipopt;
