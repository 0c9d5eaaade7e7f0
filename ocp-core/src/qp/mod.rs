//! The QP layer of the SQP: one iteration's structured (optimal-control) QP in
//! deviations `dx_k`, `du_k`, its fast Riccati solver and a Clarabel reference.
//!
//! The QP is
//!
//! ```text
//! min  sum_{k<N} [ 1/2 dx_k' Q_k dx_k + dx_k' S_k' du_k + 1/2 du_k' R_k du_k + q_k' dx_k + r_k' du_k ]
//!      + 1/2 dx_N' Q_N dx_N + q_N' dx_N
//! s.t. dx_0 = dx0,   dx_{k+1} = A_k dx_k + B_k du_k + b_k,   C_k dx_k + D_k du_k + e_k = 0,
//! ```
//!
//! plus, for the Clarabel path only, stage inequalities `G_k dx_k + H_k du_k <= h_k` and
//! friction cones on input pairs ([`HardConstraints`]).
//!
//! Sign convention of the multipliers (shared by both solvers): the Lagrangian is
//!
//! ```text
//! L = J + lambda_0'(dx0 - dx_0) + sum_k lambda_{k+1}'(A_k dx_k + B_k du_k + b_k - dx_{k+1})
//!       + sum_k nu_k'(C_k dx_k + D_k du_k + e_k),
//! ```
//!
//! so that the costates are `lambda_k = P_k dx_k + p_k` (the gradient of the cost-to-go).
//!
//! Modules:
//! - [`problem`]: the per-stage QP data ([`OcpQp`], [`Stage`], [`StageEqualities`]).
//! - [`solution`]: the primal-dual solution in per-stage form ([`QpSolution`]).
//! - [`error`]: the typed error ([`QpError`]).
//! - [`riccati`]: the projected Riccati solver ([`RiccatiSolver`]).
//! - [`kkt`]: KKT residual of a candidate solution ([`kkt_residual`]).
//! - [`clarabel_ref`]: the same QP (plus inequalities and cones) solved by Clarabel.
//! - [`testgen`]: random QPs of the MPC's shape, for tests and benchmarks.
//! - [`bench`](mod@bench): timing of both solvers, callable from a bench target or the CLI.
//! - [`kernels`] (and [`simd`] on x86-64): the small dense products of the recursion for each
//!   instruction set, public for problems that form their QP data with the same kernels.

pub mod bench;
pub mod clarabel_ref;
pub mod error;
pub mod kernels;
pub mod kkt;
pub mod problem;
pub mod riccati;
#[cfg(target_arch = "x86_64")]
pub mod simd;
pub mod solution;
pub mod testgen;

pub use clarabel_ref::{
    solve_clarabel, ClarabelOptions, ClarabelSolution, FrictionCone, HardConstraints, StageHardConstraints,
};
pub use error::QpError;
pub use kkt::{kkt_residual, KktResidual};
pub use problem::{DrivenVelocityRows, OcpQp, Stage, StageEqualities};
pub use riccati::{RiccatiSolver, SimdLevel, SolutionSegment};
pub use solution::QpSolution;

/// State dimension of the benchmark's and the tests' QPs: that of a 5-link planar biped's MPC
/// (7 coordinates and their rates).
pub const BENCH_NX: usize = 14;
/// Input dimension of the benchmark's and the tests' QPs (4 joint accelerations, 2 planar
/// contact forces).
pub const BENCH_NU: usize = 8;

/// A QP of the benchmark's shape.
pub type BenchQp = OcpQp<BENCH_NX, BENCH_NU>;
/// The Riccati solver for it.
pub type BenchRiccati = RiccatiSolver<BENCH_NX, BENCH_NU>;
/// Its solution.
pub type BenchQpSolution = QpSolution<BENCH_NX, BENCH_NU>;
