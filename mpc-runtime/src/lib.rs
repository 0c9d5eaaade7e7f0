//! # mpc-runtime: online whole-body NMPC for the AMBER-3M biped
//!
//! What it is for: the online planner of the pipeline. It loads a gait (or uses the heuristic
//! reference), builds the optimal control problem of eq. 9 for the whole-body dynamics of
//! eq. 16 (inputs: joint accelerations and contact forces, eq. 15), solves it by multiple-shooting
//! Gauss-Newton SQP with relaxed log barriers, and publishes plans with their Riccati gains.
//!
//! What it must not depend on: Ipopt or `gait-synth` (it runs on the robot's control computer),
//! `hw-driver` or any simulator. It uses `models` for the dynamics, the Bezier outputs and the
//! gait library format.
//!
//! Layers, each swappable (acados-style), top down:
//! - [`mpc`]: the user-facing MPC: problem + schedule + reference + solver; [`runner`] runs it in
//!   its own thread (Fig. 3) and [`plan`] is all it shares with the controller ([`tracking`]).
//! - [`problem`] and [`terms`]: the OCP as one plain struct of term collections (costs eq. 17,
//!   terminal cost eq. 18 in [`terminal`], equalities eqs. 19-21, barriers eq. 22 in [`barrier`]),
//!   with a per-node pre-computation of the kinematics shared by every term.
//! - [`reference`](mod@reference), [`hzd`], [`schedule`]: the heuristic and HZD references (Sec. III-C) and the
//!   contact schedule of the locomotion modes.
//! - [`sqp`] (with [`parallel`]): the solver, which knows nothing of robots: a
//!   `ShootingProblem` in, linearizations and steps out.
//! - [`qp`]: the structured QP and its solvers (Riccati with the stage equalities projected out;
//!   Clarabel as a reference).
//! - [`settings`], [`stats`], [`error`]: plain-data settings with defaults, solve statistics
//!   (bounded), typed errors; [`setup`]: the one builder of an MPC from settings, for every command.
//! - [`bench`](mod@bench): the Table I benchmark's MPC and its rows. No closed loop lives here:
//!   every one (the nominal model's too) runs through `hw_driver`'s driver with a robot backend.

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
pub mod setup;
pub mod sqp;
pub mod stats;
pub mod terminal;
pub mod terms;

pub use error::MpcError;
pub use mpc::{Mpc, SolveFailure};
pub use plan::{Plan, PlanSlot};
pub use reference::{HeuristicReference, NodeReference, Reference};
pub use schedule::{ContactEvent, ContactSchedule, Mode};
pub use settings::MpcSettings;
pub use setup::{MpcSetup, ReferenceSetup};
pub mod bench;
pub mod hzd;
pub mod runner;
pub mod tracking;
