//! The solver's settings as plain data with documented defaults (serde: a JSON configuration
//! file may give any subset of the fields).

use serde::{Deserialize, Serialize};

/// The SQP (Sec. II-B, multiple shooting with Gauss-Newton Hessian).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SqpSettings {
    /// Iteration cap (paper: 10).
    pub max_iterations: usize,
    /// Stop when the step's norm (relative to the trajectory's) is below this.
    pub step_tolerance: f64,
    /// Stop when the merit changes by less than this (relative).
    pub cost_tolerance: f64,
    /// Run exactly `max_iterations` (for benchmarks): ignore the tolerances.
    pub fixed_iterations: bool,
    /// Real-time iteration: one SQP iteration per call (overrides max_iterations).
    pub real_time_iteration: bool,
    /// Smallest line-search step before the iteration is declared failed.
    pub min_step: f64,
    /// Armijo / filter margin.
    pub armijo: f64,
    /// Constraint violation below which only the cost decides (filter).
    pub violation_tolerance: f64,
    /// Threads for the linearization, the Riccati recursion's pipeline and the line search
    /// (the caller included; horizons of fewer than 8 stages use one).
    pub threads: usize,
    /// Let each solve choose between `threads` and the calling thread alone, by which was faster
    /// in recent solves ([`crate::parallel::ThreadChoice`]): on a machine that runs other work a
    /// team can be slower than one thread. The result of a solve does not depend on the choice.
    /// Off by default: its probes of the other count are slower solves, which on an idle
    /// machine show in the tail of the solve times.
    pub adaptive_threads: bool,
    /// How long, s, an idle worker thread spins for the next job before it sleeps (a wake-up
    /// from sleep costs tens of microseconds; the spin bridges the serial parts of an SQP
    /// iteration).
    pub worker_spin: f64,
    /// Compute the QP's costates and equality multipliers (the SQP uses only its primal step;
    /// on for diagnostics of the last QP, [`crate::sqp::SqpSolver::last_qp`]).
    pub qp_multipliers: bool,
}

impl Default for SqpSettings {
    fn default() -> Self {
        SqpSettings {
            max_iterations: 10,
            step_tolerance: 1e-4,
            cost_tolerance: 1e-6,
            fixed_iterations: false,
            real_time_iteration: false,
            min_step: 1e-3,
            armijo: 1e-4,
            violation_tolerance: 1e-6,
            threads: std::thread::available_parallelism().map(|n| n.get().min(2)).unwrap_or(1),
            adaptive_threads: false,
            worker_spin: 300e-6,
            qp_multipliers: false,
        }
    }
}

/// Which QP solver the SQP uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QpSolverKind {
    /// The structured Riccati recursion (fast; the default).
    Riccati,
    /// Clarabel on the same QP (reference; slow).
    Clarabel,
}
