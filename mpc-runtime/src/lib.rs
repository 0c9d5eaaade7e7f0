//! Online whole-body NMPC for the AMBER-3M biped (multiple-shooting SQP,
//! Gauss-Newton).
//!
//! This crate runs on the robot's control computer: it must never link Ipopt
//! nor depend on `gait-synth` or `hw-driver`.

pub mod qp;

pub mod barrier;
pub mod error;
pub mod mpc;
pub mod parallel;
pub mod plan;
pub mod problem;
pub mod reference;
pub mod schedule;
pub mod settings;
pub mod sqp;
pub mod stats;
pub mod terminal;
pub mod terms;

pub use error::MpcError;
pub use mpc::{Mpc, SolveFailure};
pub use plan::{Plan, PlanSlot};
pub use reference::{HeuristicReference, NodeReference, Reference};
pub use schedule::{ContactSchedule, Mode};
pub use settings::MpcSettings;
pub mod bench;
pub mod closed_loop;
pub mod hzd;
pub mod nominal;
pub mod runner;
pub mod tracking;
