//! # gait-synth: offline HZD gait synthesis for the AMBER-3M planar biped (or any planar
//! point-foot biped of one to four revolute joints per leg)
//!
//! What it is for: the offline half of the pipeline. It synthesizes periodic walking gaits on the
//! Hybrid Zero Dynamics (HZD) of the full-order model by direct collocation over Ipopt, writes
//! them as a gait library ([`models::gait`]), and validates their stability by Poincare analysis
//! of the closed-loop hybrid system.
//!
//! - [`ipopt`]: the safe Ipopt 3.11 wrapper (FFI).
//! - [`collocation`]: options, scheme (Hermite-Simpson or trapezoidal) and variable layout.
//! - [`constraints`]: every residual of the NLP, generic over the scalar.
//! - [`nlp`]: the NLP with exact sparse first derivatives (forward-mode AD per block).
//! - [`initial_guess`]: the default guess (no hand-tuned file) and continuation warm starts.
//! - [`library`]: solving, conversion to library records, speed sweeps.
//! - [`poincare`]: closed-loop hybrid simulation (HZD input-output linearization, or joint PD),
//!   touchdown by root finding, Poincare map, fixed point, eigenvalues, zero dynamics.
//!
//! This crate links `libipopt` and is offline tooling only; it must not be linked by the runtime
//! crates (`mpc-runtime`, `hw-driver`).

pub mod collocation;
pub mod constraints;
pub mod initial_guess;
pub mod ipopt;
pub mod library;
pub mod nlp;
pub mod poincare;
