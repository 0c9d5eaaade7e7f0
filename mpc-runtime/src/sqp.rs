//! Direct multiple shooting with SQP and a Gauss-Newton Hessian (Sec. II-B, the paper's ref. [32]).
//!
//! Each iteration linearizes every stage, solves the structured QP (Riccati by default), and
//! globalises the step with a filter line search on (cost, constraint violation), the OCS2
//! scheme: a trial step is accepted when it reduces the violation or the cost by a margin, and,
//! once the iterate is feasible, when it satisfies Armijo's condition on the cost. Nothing here
//! knows about robots: the problem comes through [`ShootingProblem`].

use std::time::Instant;

use nalgebra::{SMatrix, SVector};

use crate::error::MpcError;
use crate::problem::{NodeValue, ShootingProblem};
use crate::qp::{solve_clarabel, ClarabelOptions, HardConstraints, OcpQp, QpSolution, RiccatiSolver};
use crate::settings::{QpSolverKind, SqpSettings};
use crate::stats::{SolveStats, Termination};

/// Run `f(first_index, chunk)` over `items` split into `threads` contiguous chunks, the first on
/// the calling thread and the others on scoped threads (no work is shared between chunks). Below
/// [`PARALLEL_MIN`] items everything runs on the calling thread: a thread costs more than it saves.
fn for_each_chunk<T: Send, F: Fn(usize, &mut [T]) + Sync>(items: &mut [T], threads: usize, f: F) {
    let n = items.len();
    if threads <= 1 || n < PARALLEL_MIN {
        f(0, items);
        return;
    }
    let per = n.div_ceil(threads);
    std::thread::scope(|s| {
        let mut rest = items;
        let mut k0 = 0;
        let mut first: Option<(usize, &mut [T])> = None;
        while !rest.is_empty() {
            let take = per.min(rest.len());
            let (chunk, tail) = rest.split_at_mut(take);
            if first.is_none() {
                first = Some((k0, chunk));
            } else {
                let f = &f;
                s.spawn(move || f(k0, chunk));
            }
            k0 += take;
            rest = tail;
        }
        if let Some((k, c)) = first {
            f(k, c);
        }
    });
}

/// Horizons shorter than this are linearized on one thread.
pub const PARALLEL_MIN: usize = 40;

/// The SQP solver and its trajectories (kept between solves for warm starts).
pub struct SqpSolver<const NX: usize, const NU: usize> {
    /// Settings.
    pub settings: SqpSettings,
    /// The QP solver used.
    pub qp_solver: QpSolverKind,
    /// States x_0..x_N of the current iterate.
    pub xs: Vec<SVector<f64, NX>>,
    /// Inputs u_0..u_{N-1}.
    pub us: Vec<SVector<f64, NU>>,
    qp: OcpQp<NX, NU>,
    riccati: RiccatiSolver<NX, NU>,
    sol: QpSolution<NX, NU>,
    trial_x: Vec<SVector<f64, NX>>,
    trial_u: Vec<SVector<f64, NU>>,
    values: Vec<NodeValue>,
    /// Feedback gains of the last QP (du = K dx).
    pub gains: Vec<SMatrix<f64, NU, NX>>,
    /// The iterations of the last solve.
    pub log: Vec<IterationLog>,
}

/// One SQP iteration, for diagnostics.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct IterationLog {
    /// Merit before the step: cost.
    pub cost: f64,
    /// Merit before the step: violation (defects + equalities, L1).
    pub violation: f64,
    /// Accepted step length (0 if none).
    pub alpha: f64,
    /// Cost after the step.
    pub new_cost: f64,
    /// Violation after the step.
    pub new_violation: f64,
    /// Directional derivative of the cost along the QP step.
    pub slope: f64,
}

/// Cost and violation of a whole trajectory.
#[derive(Clone, Copy, Debug)]
struct Merit {
    cost: f64,
    violation: f64,
    max_defect: f64,
    max_equality: f64,
}

impl<const NX: usize, const NU: usize> SqpSolver<NX, NU> {
    /// A solver for horizon `n` (allocates every buffer once).
    pub fn new(n: usize, settings: SqpSettings, qp_solver: QpSolverKind) -> Self {
        SqpSolver {
            settings,
            qp_solver,
            xs: vec![SVector::zeros(); n + 1],
            us: vec![SVector::zeros(); n],
            qp: OcpQp::zeros(n),
            riccati: RiccatiSolver::new(n),
            sol: QpSolution::zeros(n),
            trial_x: vec![SVector::zeros(); n + 1],
            trial_u: vec![SVector::zeros(); n],
            values: vec![NodeValue::default(); n],
            gains: vec![SMatrix::zeros(); n],
            log: Vec::with_capacity(64),
        }
    }

    /// Horizon N.
    pub fn horizon(&self) -> usize {
        self.us.len()
    }

    fn evaluate<P: ShootingProblem<NX, NU>>(
        problem: &P,
        x0: &SVector<f64, NX>,
        xs: &[SVector<f64, NX>],
        us: &[SVector<f64, NU>],
        values: &mut [NodeValue],
        threads: usize,
    ) -> Merit {
        // Per node: (value, L1 defect, inf-norm defect), computed in parallel chunks.
        for_each_chunk(values, threads, |k0, chunk| {
            for (i, v) in chunk.iter_mut().enumerate() {
                let k = k0 + i;
                let (succ, val) = problem.evaluate_stage(k, &xs[k], &us[k]);
                let defect = succ - xs[k + 1];
                *v = val;
                v.defect_l1 = defect.lp_norm(1);
                v.defect_max = defect.amax();
            }
        });
        let mut m = Merit { cost: 0.0, violation: 0.0, max_defect: 0.0, max_equality: 0.0 };
        m.violation += (x0 - xs[0]).lp_norm(1);
        m.max_defect = (x0 - xs[0]).amax();
        for v in values.iter() {
            m.cost += v.cost;
            m.violation += v.defect_l1 + v.eq_violation;
            m.max_defect = m.max_defect.max(v.defect_max);
            m.max_equality = m.max_equality.max(v.eq_violation);
        }
        m.cost += problem.terminal_cost(&xs[us.len()]);
        m
    }

    /// Solve from the measured initial state `x0`, starting at the current trajectories (warm
    /// start: the caller shifts them). On error the trajectories hold the last accepted iterate.
    pub fn solve<P: ShootingProblem<NX, NU>>(
        &mut self,
        problem: &P,
        x0: &SVector<f64, NX>,
    ) -> Result<SolveStats, MpcError> {
        let start = Instant::now();
        let n = self.horizon();
        if problem.horizon() != n {
            return Err(MpcError::HorizonMismatch { problem: problem.horizon(), solver: n });
        }
        let mut stats = SolveStats::default();
        let iterations = if self.settings.real_time_iteration { 1 } else { self.settings.max_iterations };
        let threads = self.settings.threads;
        let mut merit = Self::evaluate(problem, x0, &self.xs, &self.us, &mut self.values, threads);
        stats.termination = Some(Termination::MaxIterations);
        self.log.clear();
        for it in 0..iterations {
            // 1. Linearize: dynamics, cost model, equalities.
            let t = Instant::now();
            let mut grad_dot_step_parts = 0.0;
            {
                let (xs, us) = (&self.xs, &self.us);
                let threads = self.settings.threads;
                for_each_chunk(&mut self.qp.stages, threads, |k0, chunk| {
                    for (i, st) in chunk.iter_mut().enumerate() {
                        let k = k0 + i;
                        problem.linearize_stage(k, &xs[k], &us[k], st);
                        st.b -= xs[k + 1];
                    }
                });
            }
            problem.linearize_terminal(&self.xs[n], &mut self.qp.Q_N, &mut self.qp.q_N);
            self.qp.dx0 = x0 - self.xs[0];
            stats.linearization_time += t.elapsed().as_secs_f64();

            // 2. The QP.
            let t = Instant::now();
            match self.qp_solver {
                QpSolverKind::Riccati => {
                    self.riccati.solve(&self.qp, &mut self.sol).map_err(MpcError::Qp)?;
                    self.gains.copy_from_slice(self.riccati.feedback_gains());
                }
                QpSolverKind::Clarabel => {
                    let s = solve_clarabel(&self.qp, None::<&HardConstraints<NX, NU>>, &ClarabelOptions::default())
                        .map_err(MpcError::Qp)?;
                    self.sol = s.sol;
                    // Gains are not available from an interior-point solve.
                    self.gains.iter_mut().for_each(|g| g.fill(0.0));
                }
            }
            stats.qp_time += t.elapsed().as_secs_f64();

            // 3. Line search (filter on cost and violation; Armijo once feasible).
            let t = Instant::now();
            for k in 0..n {
                let st = &self.qp.stages[k];
                grad_dot_step_parts += st.q.dot(&self.sol.dx[k]) + st.r.dot(&self.sol.du[k]);
            }
            grad_dot_step_parts += self.qp.q_N.dot(&self.sol.dx[n]);
            let s = &self.settings;
            let mut alpha = 1.0;
            let mut accepted = None;
            while alpha >= s.min_step {
                for k in 0..=n {
                    self.trial_x[k] = self.xs[k] + self.sol.dx[k] * alpha;
                }
                for k in 0..n {
                    self.trial_u[k] = self.us[k] + self.sol.du[k] * alpha;
                }
                let trial = Self::evaluate(problem, x0, &self.trial_x, &self.trial_u, &mut self.values, threads);
                let ok = if trial.violation < s.violation_tolerance && merit.violation < s.violation_tolerance {
                    trial.cost <= merit.cost + s.armijo * alpha * grad_dot_step_parts.min(0.0)
                } else {
                    trial.violation < (1.0 - s.armijo) * merit.violation
                        || trial.cost < merit.cost - s.armijo * merit.violation
                };
                if ok && trial.cost.is_finite() {
                    accepted = Some((alpha, trial));
                    break;
                }
                alpha *= 0.5;
            }
            stats.line_search_time += t.elapsed().as_secs_f64();
            stats.iterations = it + 1;
            self.log.push(IterationLog {
                cost: merit.cost,
                violation: merit.violation,
                alpha: accepted.map(|a| a.0).unwrap_or(0.0),
                new_cost: accepted.map(|a| a.1.cost).unwrap_or(f64::NAN),
                new_violation: accepted.map(|a| a.1.violation).unwrap_or(f64::NAN),
                slope: grad_dot_step_parts,
            });
            let Some((alpha, trial)) = accepted else {
                stats.termination = Some(Termination::LineSearchFailed);
                break;
            };
            std::mem::swap(&mut self.xs, &mut self.trial_x);
            std::mem::swap(&mut self.us, &mut self.trial_u);
            let step: f64 = self.sol.dx.iter().map(|d| d.norm_squared()).sum::<f64>()
                + self.sol.du.iter().map(|d| d.norm_squared()).sum::<f64>();
            let size: f64 = self.xs.iter().map(|d| d.norm_squared()).sum::<f64>()
                + self.us.iter().map(|d| d.norm_squared()).sum::<f64>();
            stats.step_norm = alpha * step.sqrt();
            stats.step_length = alpha;
            let cost_change = (merit.cost - trial.cost).abs();
            let old_cost = merit.cost;
            merit = trial;
            if !self.settings.fixed_iterations
                && stats.step_norm <= s.step_tolerance * (1.0 + size.sqrt())
                && cost_change <= s.cost_tolerance * (1.0 + old_cost.abs())
            {
                stats.termination = Some(Termination::Converged);
                break;
            }
        }
        stats.cost = merit.cost;
        stats.constraint_violation = merit.violation;
        stats.max_defect = merit.max_defect;
        stats.max_equality = merit.max_equality;
        stats.total_time = start.elapsed().as_secs_f64();
        Ok(stats)
    }

    /// The QP solution of the last iteration (for tests and diagnostics).
    pub fn last_qp(&self) -> (&OcpQp<NX, NU>, &QpSolution<NX, NU>) {
        (&self.qp, &self.sol)
    }
}
