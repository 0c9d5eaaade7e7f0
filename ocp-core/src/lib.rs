//! # ocp-core: the generic optimal-control core under the MPC
//!
//! What it is for: solving a multiple-shooting optimal control problem of any dimensions by
//! Gauss-Newton SQP, and running such a solver as a receding-horizon planner in its own thread.
//! The problem comes in through one trait ([`shooting::ShootingProblem`]: per-stage
//! linearization and evaluation, terminal cost), the QP of each iteration is solved by a
//! structured Riccati recursion (or Clarabel, as a reference), and the result goes out as a
//! [`plan::Plan`] (trajectory, feedback gains, a per-node phase label). This is the layer OCS2
//! keeps apart from its robots: dimensions are const generics (`NX`, `NU`), chosen by the layer
//! above.
//!
//! What it must not depend on: any robot (`models`, the biped's problem, references or contact
//! schedule: those are `mpc-runtime`'s), Ipopt, a simulator or the driver. `mpc-runtime` re-exports
//! its modules, so code above uses them as `mpc_runtime::qp`, `mpc_runtime::sqp`, ...
//!
//! Modules:
//! - [`shooting`]: the problem interface the SQP sees ([`shooting::ShootingProblem`]).
//! - [`sqp`] (with [`parallel`]): the multiple-shooting SQP with its filter line search, the
//!   horizon's linearization and the Riccati recursion pipelined over a thread team.
//! - [`qp`]: the structured QP and its solvers.
//! - [`plan`]: what a receding-horizon planner publishes; [`runner`]: the planner's thread.
//! - [`settings`], [`stats`], [`error`]: the solver's settings, statistics (bounded) and errors.

pub mod error;
pub mod parallel;
pub mod plan;
pub mod qp;
pub mod runner;
pub mod settings;
pub mod shooting;
pub mod sqp;
pub mod stats;

pub use error::MpcError;
pub use plan::{Plan, PlanSample, PlanSlot};
pub use runner::{MpcThread, RecedingHorizon};
pub use shooting::{NodeValue, ShootingProblem};
pub use sqp::SqpSolver;
