//! # mpc-runtime: online whole-body NMPC for planar point-foot bipeds (AMBER-3M, RABBIT, ...)
//!
//! What it is for: the biped layer of the online planner. It loads a gait (or uses the heuristic
//! reference), builds the optimal control problem of eq. 9 for the whole-body dynamics of
//! eq. 16 (inputs: joint accelerations and contact forces, eq. 15) of the robot its `models::Model`
//! describes, and runs it on `ocp-core`'s solver (multiple-shooting Gauss-Newton SQP, Riccati QP)
//! and planner thread, publishing plans with their Riccati gains and the feet's contact.
//!
//! What it must not depend on: Ipopt or `gait-synth` (it runs on the robot's control computer),
//! `hw-driver` or any simulator. It uses `models` for the dynamics, the Bezier outputs and the
//! gait library format, and `ocp-core` for everything that knows nothing of robots (re-exported
//! here as [`qp`], [`sqp`], [`parallel`], [`stats`], [`error`]).
//!
//! Layers, top down (OCS2's split: the robot above, the solver below):
//! - [`mpc`]: the user-facing MPC: problem + schedule + reference + solver; [`runner`] runs it in
//!   the core's planner thread (Fig. 3) and [`plan`] (the core's plan with the feet's contact as
//!   each node's phase) is all it shares with the controller ([`tracking`]).
//! - [`problem`] and [`terms`]: the OCP as one plain struct of term collections (costs eq. 17,
//!   terminal cost eq. 18 in [`terminal`], equalities eqs. 19-21, barriers eq. 22 in [`barrier`]),
//!   with a per-node pre-computation of the kinematics shared by every term; it implements the
//!   core's `ShootingProblem`.
//! - [`reference`](mod@reference), [`hzd`], [`schedule`]: the heuristic and HZD references (Sec. III-C) and the
//!   contact schedule of the locomotion modes.
//! - `ocp-core` below: [`sqp`] (with [`parallel`]), [`qp`], the generic plan and planner thread.
//! - [`settings`] (the core's `SqpSettings` inside), [`setup`]: plain-data settings with
//!   defaults, the one builder of an MPC from settings, for every command.
//! - [`bench`](mod@bench): the Table I benchmark's MPC and its rows. No closed loop lives here:
//!   every one (the nominal model's too) runs through `hw_driver`'s driver with a robot backend.

pub use ocp_core::{error, parallel, qp, sqp, stats};

pub mod barrier;
pub mod gram;
pub mod mpc;
pub mod plan;
pub mod problem;
pub mod reference;
pub mod schedule;
pub mod settings;
pub mod setup;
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
