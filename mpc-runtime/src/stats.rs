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
    /// Wall time in linearization and cost/constraint assembly, s: each linearization round
    /// up to the end of the calling thread's own share (the threads linearize in parallel).
    pub linearization_time: f64,
    /// Wall time in the QP solver, s: the part of the Riccati backward recursion not hidden
    /// behind the linearization (the rest of the round), plus the forward pass.
    pub qp_time: f64,
    /// Wall time in the line search, s (trial evaluations; a full step linearized before its
    /// acceptance counts as the next iteration's linearization and QP).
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
