//! Solver statistics kept for every solve.

use serde::Serialize;

/// Why an SQP solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// Step and cost change below their tolerances.
    Converged,
    /// The iteration cap was reached.
    MaxIterations,
    /// The line search found no acceptable step (the last accepted iterate is kept).
    LineSearchFailed,
}

/// Statistics of one MPC solve.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct SolveStats {
    /// SQP iterations done.
    pub iterations: usize,
    /// Total solve time, s.
    pub total_time: f64,
    /// Time in linearization and cost/constraint assembly, s.
    pub linearization_time: f64,
    /// Time in the QP solver, s.
    pub qp_time: f64,
    /// Time in the line search, s.
    pub line_search_time: f64,
    /// Cost of the final iterate (running + terminal).
    pub cost: f64,
    /// Dynamics defects + equality violation (L1) of the final iterate.
    pub constraint_violation: f64,
    /// Largest dynamics defect (inf-norm).
    pub max_defect: f64,
    /// Largest equality residual (inf-norm-ish: L1 per node, max over nodes).
    pub max_equality: f64,
    /// Norm of the last accepted step (scaled by its step length).
    pub step_norm: f64,
    /// Last accepted line-search step length.
    pub step_length: f64,
    /// How the solve ended.
    pub termination: Option<Termination>,
}
