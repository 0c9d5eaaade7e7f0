//! The problem interface of the SQP: a multiple-shooting optimal control problem seen stage by
//! stage. Nothing here knows of robots; `mpc-runtime`'s biped problem implements it.

use nalgebra::{SMatrix, SVector};

use crate::qp::Stage;

/// Cost and constraint violation of one node (for the line search).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodeValue {
    /// Stage cost (including barrier penalties).
    pub cost: f64,
    /// L1 norm of the equality-constraint residual.
    pub eq_violation: f64,
    /// L1 norm of the dynamics defect (filled by the solver).
    pub defect_l1: f64,
    /// Largest dynamics defect (filled by the solver).
    pub defect_max: f64,
}

/// What the SQP needs from a problem: nothing here knows of robots.
pub trait ShootingProblem<const NX_: usize, const NU_: usize>: Sync {
    /// Number of shooting intervals N.
    fn horizon(&self) -> usize;
    /// Linearize stage `k` at `(x, u)`: fill the dynamics (A, B, and `b = F(x, u)`, the discrete
    /// successor, from which the solver subtracts the next node), the quadratic cost model and
    /// the equalities of `stage`, and return the node's value — the same as
    /// [`evaluate_stage`](Self::evaluate_stage) gives at `(x, u)` (up to rounding): the SQP takes
    /// it as the merit of a full step that it linearizes before the line search has accepted it.
    fn linearize_stage(
        &self,
        k: usize,
        x: &SVector<f64, NX_>,
        u: &SVector<f64, NU_>,
        stage: &mut Stage<NX_, NU_>,
    ) -> NodeValue;
    /// Evaluate stage `k` (no derivatives): the discrete successor F(x, u) and the node's value.
    fn evaluate_stage(&self, k: usize, x: &SVector<f64, NX_>, u: &SVector<f64, NU_>) -> (SVector<f64, NX_>, NodeValue);
    /// Terminal cost with its Hessian and gradient (written into `hess`, `grad`).
    fn linearize_terminal(
        &self,
        x: &SVector<f64, NX_>,
        hess: &mut SMatrix<f64, NX_, NX_>,
        grad: &mut SVector<f64, NX_>,
    ) -> f64;
    /// Terminal cost.
    fn terminal_cost(&self, x: &SVector<f64, NX_>) -> f64;
    /// The squared size of a node's state for the SQP's relative step tolerance
    /// (`|dw| <= tol (1 + |w|)`, `w` all states and inputs). The default is `|x|^2`; a problem
    /// whose dynamics and costs do not depend on a coordinate (a walking robot's forward
    /// position) leaves it out, or the tolerance loosens as the robot walks away from the
    /// origin and the solves stop earlier the farther it has walked.
    fn state_size_squared(&self, x: &SVector<f64, NX_>) -> f64 {
        x.norm_squared()
    }
}
