//! Direct multiple shooting with SQP and a Gauss-Newton Hessian (Sec. II-B, the paper's ref. \[32\]).
//!
//! Each iteration linearizes every stage, solves the structured QP (Riccati by default), and
//! globalises the step with a filter line search on (cost, constraint violation), the OCS2
//! scheme: a trial step is accepted when it reduces the violation or the cost by a margin, and,
//! once the iterate is feasible, when it satisfies Armijo's condition on the cost. Nothing here
//! knows about robots: the problem comes through [`ShootingProblem`].
//!
//! The work of an iteration runs on a persistent team of threads ([`crate::parallel::Team`]),
//! each owning fixed parts of the horizon (`Partition`), in rounds: linearize and run the
//! Riccati backward recursion part by part; roll the policy out part by part (with the step's
//! slope and size, and the full-step trial point; the gains are then exchanged, not copied);
//! then the line search. As the full step is nearly always accepted in receding-horizon use, it
//! is linearized right away — the next iteration's first round, whose stage values are the
//! trial's merit — and the line search backtracks (evaluating trial points in parallel) only if
//! that merit is not acceptable.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};

use crate::error::MpcError;
use crate::parallel::{wait_until, Parts, Team, TeamSettings, ThreadChoice, MAX_PARTS};
use crate::qp::{
    solve_clarabel, ClarabelOptions, HardConstraints, OcpQp, QpError, QpSolution, RiccatiSolver, SolutionSegment,
};
use crate::settings::{QpSolverKind, SqpSettings};
use crate::shooting::{NodeValue, ShootingProblem};
use crate::stats::{SolveStats, Termination};

/// Horizons shorter than this run on the calling thread alone (a part of the horizon per
/// thread must be worth a hand-over of a few microseconds).
pub const PARALLEL_MIN: usize = 8;

/// How the horizon is cut into contiguous parts, which thread owns which, and how the cut is
/// balanced. With `T` threads the horizon has `2T` parts, dealt to the threads from the end
/// backwards (for two threads: parts 3 and 1 to the caller, 2 and 0 to the worker). A thread
/// linearizes its parts from the last to the first and, after each, runs the Riccati backward
/// recursion over it as soon as the part after it is done (the last part starts from the
/// terminal cost). Each part's stages stay in its thread's cache; while one thread runs the
/// recursion over a part, the other linearizes the next-earlier one, so that only the recursion
/// over the small first part is left when the last stage is linearized. The line search
/// evaluates the same parts. The cut changes no arithmetic (each stage and each Riccati step is
/// computed the same way whichever thread does it), only the timing.
#[derive(Clone, Debug)]
struct Partition {
    threads: usize,
    parts: usize,
    bounds: [usize; MAX_PARTS + 1],
}

/// Largest move of a boundary per iteration, stages (a stall of the machine must not throw the
/// cut far off).
const MAX_SHIFT: f64 = 3.0;

impl Partition {
    fn new(n: usize, threads: usize) -> Self {
        let threads = if n < PARALLEL_MIN { 1 } else { threads.clamp(1, MAX_PARTS / 2) };
        let parts = if threads == 1 { 1 } else { 2 * threads };
        let mut p = Partition { threads, parts, bounds: [0; MAX_PARTS + 1] };
        // First guess, for a Riccati step about a third of a stage's linearization (rho):
        // with two threads the ideal sizes from the last part down are 1, 1 + rho,
        // rho (1 + rho), rho^2 (1 + rho) ...; `balance` corrects them from measured times.
        let rho: f64 = 0.35;
        // A fixed array: `ensure_team` builds a partition at every solve, which must not allocate.
        let weights: [f64; MAX_PARTS] = core::array::from_fn(|i| match parts.checked_sub(i + 1) {
            None => 0.0,
            Some(0) => 1.0,
            Some(1) => 1.0 + rho,
            Some(j) => rho.powi(j as i32 - 1) * (1.0 + rho),
        });
        let total: f64 = weights.iter().sum();
        let mut acc = 0.0;
        for i in 0..parts {
            acc += weights[i];
            p.bounds[i + 1] = if i + 1 == parts { n } else { ((acc / total) * n as f64).round() as usize };
        }
        p
    }

    fn bounds(&self) -> &[usize] {
        &self.bounds[..=self.parts]
    }

    /// The bounds for the per-node vectors with an entry at `N` too (states, costates, step
    /// terms): entry `N` goes with the last part. Slice the result with `..=parts`.
    fn state_bounds(&self, n: usize) -> [usize; MAX_PARTS + 1] {
        let mut b = self.bounds;
        b[self.parts] = n + 1;
        b
    }

    /// The thread that owns part `p`.
    fn owner(&self, p: usize) -> usize {
        (self.parts - 1 - p) % self.threads
    }

    /// Move the boundaries after one round so that the linearization of part `p - 1` ends when
    /// the recursion over part `p` (on the other thread) ends, so neither thread waits: a
    /// boundary moves by the time mismatch over the measured costs per stage of the two parts,
    /// damped and capped.
    fn balance(&mut self, reports: &[RoundReport]) {
        for p in (1..self.parts).rev() {
            let (before, after) = (&reports[p - 1], &reports[p]);
            let (n_before, n_after) = (self.bounds[p] - self.bounds[p - 1], self.bounds[p + 1] - self.bounds[p]);
            if n_before == 0 || n_after == 0 || before.linearized_at <= 0.0 || after.finished_at <= 0.0 {
                continue;
            }
            let cost_before = before.linearize / n_before as f64;
            let cost_after = (after.linearize + after.riccati) / n_after as f64;
            let mismatch = after.finished_at - before.linearized_at;
            let shift = (0.5 * mismatch / (cost_before + cost_after)).clamp(-MAX_SHIFT, MAX_SHIFT).round() as isize;
            // Positive mismatch: part p finishes late, so it gets fewer stages.
            let b = self.bounds[p] as isize + shift;
            let lo = self.bounds[p - 1] as isize + 1;
            let hi = self.bounds[p + 1] as isize - 1;
            if lo <= hi {
                self.bounds[p] = b.clamp(lo, hi) as usize;
            }
        }
    }
}

/// The hand-over between the parts of a round that runs as a chain over the horizon (the
/// Riccati recursion from the last part to the first, its forward pass from the first to the
/// last): which parts are done, whether one failed, and the first error.
struct Chain {
    done: [AtomicBool; MAX_PARTS],
    failed: AtomicBool,
    first_error: Mutex<Option<QpError>>,
}

impl Chain {
    fn new() -> Self {
        Chain {
            done: core::array::from_fn(|_| AtomicBool::new(false)),
            failed: AtomicBool::new(false),
            first_error: Mutex::new(None),
        }
    }

    /// A link that marks part `p` done when dropped.
    fn link(&self, p: usize) -> ChainLink<'_> {
        ChainLink { chain: self, part: p }
    }

    /// Wait until part `p` is done.
    fn wait_for(&self, p: usize) {
        wait_until(|| self.done[p].load(Ordering::Acquire));
    }

    fn failed(&self) -> bool {
        self.failed.load(Ordering::Acquire)
    }

    /// Fail the chain with `e` (the first error is kept).
    fn fail(&self, e: QpError) {
        self.failed.store(true, Ordering::Release);
        self.first_error.lock().expect("error").get_or_insert(e);
    }

    fn into_result(self) -> Result<(), QpError> {
        match self.first_error.into_inner().expect("error") {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

/// Marks a part of a [`Chain`] as done when dropped, also when the thread unwinds from a panic
/// (which then fails the chain), so that a waiting thread is never left spinning.
struct ChainLink<'a> {
    chain: &'a Chain,
    part: usize,
}

impl Drop for ChainLink<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.chain.failed.store(true, Ordering::Release);
        }
        self.chain.done[self.part].store(true, Ordering::Release);
    }
}

/// One part's times in a linearization round, s; `*_at` from the round's start.
#[derive(Clone, Copy, Debug, Default)]
struct RoundReport {
    linearize: f64,
    riccati: f64,
    linearized_at: f64,
    finished_at: f64,
}

/// Run a round's job on the team, or on the calling thread alone when the cut has one part (the
/// workers are then not woken: a preempted worker must not delay a solve that does not need it).
fn run_round<F: Fn(usize) + Sync>(team: &Team, partition: &Partition, job: F) {
    if partition.threads == 1 {
        job(0)
    } else {
        team.run(job)
    }
}

/// The linearization rounds of one solve, summed ([`SolveStats::round_time`] and the two after
/// it).
#[derive(Clone, Copy, Debug, Default)]
struct RoundTotals {
    round_time: f64,
    round_busy: f64,
    recursion_chain: f64,
}

/// What a linearization round leaves besides the QP data: the backward recursion's outcome, the
/// times, and the terminal cost at the point.
struct LinearizedPoint {
    backward: Result<(), QpError>,
    reports: [RoundReport; MAX_PARTS],
    /// Wall time, s, from the round's start to the end of the caller's own linearization.
    caller_linearized: f64,
    /// Wall time of the round, s.
    round: f64,
    terminal_cost: f64,
}

impl Merit {
    /// The merit of an iterate from its stages' values (with their defects), the initial-state
    /// defect and the terminal cost.
    fn of<const NX: usize>(values: &[NodeValue], initial_defect: &SVector<f64, NX>, terminal_cost: f64) -> Merit {
        let mut m = Merit {
            cost: 0.0,
            violation: initial_defect.lp_norm(1),
            max_defect: initial_defect.amax(),
            max_equality: 0.0,
        };
        for v in values {
            m.cost += v.cost;
            m.violation += v.defect_l1 + v.eq_violation;
            m.max_defect = m.max_defect.max(v.defect_max);
            m.max_equality = m.max_equality.max(v.eq_violation);
        }
        m.cost += terminal_cost;
        m
    }
}

/// `sum |x_k|^2 + sum |u_k|^2`, the states' sizes as the problem measures them
/// ([`ShootingProblem::state_size_squared`]).
fn trajectory_size<const NX: usize, const NU: usize, P: ShootingProblem<NX, NU>>(
    problem: &P,
    xs: &[SVector<f64, NX>],
    us: &[SVector<f64, NU>],
) -> f64 {
    xs.iter().map(|x| problem.state_size_squared(x)).sum::<f64>() + us.iter().map(|u| u.norm_squared()).sum::<f64>()
}

/// A line-search trial point: `x + alpha dx`, `u + alpha du`, written into the trial buffers.
struct TrialStep<'a, const NX: usize, const NU: usize> {
    sol: &'a QpSolution<NX, NU>,
    alpha: f64,
    trial_x: &'a mut [SVector<f64, NX>],
    trial_u: &'a mut [SVector<f64, NU>],
}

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
    team: Team,
    /// The cut for the team and for the calling thread alone (one part); `use_team` says which
    /// the current solve uses (each keeps its balance while the other is in use).
    partitions: [Partition; 2],
    use_team: bool,
    choice: ThreadChoice,
    /// Per stage, the terms of the step's slope and size (summed in stage order).
    step_terms: Vec<StepTerms>,
    /// The current solve's linearization rounds.
    rounds: RoundTotals,
}

/// One stage's share of the QP step's directional derivative and squared norm.
#[derive(Clone, Copy, Debug, Default)]
struct StepTerms {
    /// `q_k' dx_k + r_k' du_k` (`q_N' dx_N` at `N`).
    slope: f64,
    dx_squared: f64,
    /// 0 at `N`.
    du_squared: f64,
}

/// A run of stages `k0..` of a QP step (with entry `N` when the run ends there: `dx` one longer
/// than `du`), and where its step terms and full-step trial point go.
struct StepSlices<'a, const NX: usize, const NU: usize> {
    dx: &'a [SVector<f64, NX>],
    du: &'a [SVector<f64, NU>],
    terms: &'a mut [StepTerms],
    trial_x: &'a mut [SVector<f64, NX>],
    trial_u: &'a mut [SVector<f64, NU>],
}

impl<const NX: usize, const NU: usize> StepSlices<'_, NX, NU> {
    /// Each stage's step terms, and the full step `x + dx`, `u + du` (the same bits as the line
    /// search's `x + alpha dx` at `alpha = 1`: `dx * 1.0 == dx` exactly).
    fn fill(self, qp: &OcpQp<NX, NU>, xs: &[SVector<f64, NX>], us: &[SVector<f64, NU>], k0: usize) {
        for (j, t) in self.terms.iter_mut().enumerate() {
            let (k, dx) = (k0 + j, &self.dx[j]);
            *t = match self.du.get(j) {
                // Entry N: the terminal state.
                None => StepTerms { slope: qp.q_N.dot(dx), dx_squared: dx.norm_squared(), du_squared: 0.0 },
                Some(du) => {
                    let st = &qp.stages[k];
                    self.trial_u[j] = us[k] + du;
                    StepTerms {
                        slope: st.q.dot(dx) + st.r.dot(du),
                        dx_squared: dx.norm_squared(),
                        du_squared: du.norm_squared(),
                    }
                }
            };
            self.trial_x[j] = xs[k] + dx;
        }
    }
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
    /// A solver for horizon `n` (allocates every buffer once; the worker threads start at the
    /// first solve, from the solving thread).
    pub fn new(n: usize, settings: SqpSettings, qp_solver: QpSolverKind) -> Self {
        SqpSolver {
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
            team: Team::new(TeamSettings { threads: 1, ..TeamSettings::default() }),
            partitions: [Partition::new(n, 1), Partition::new(n, 1)],
            use_team: true,
            choice: ThreadChoice::default(),
            step_terms: vec![StepTerms::default(); n + 1],
            rounds: RoundTotals::default(),
            settings,
            qp_solver,
        }
    }

    /// (Re)start the worker team when `settings.threads` asks for another size, or when the
    /// solves now run on another thread than the one that started the workers: workers are
    /// spawned by the solving thread so that they inherit its scheduling policy and priority
    /// (the driver runs the MPC thread at a real-time priority; a worker left at normal priority
    /// would be starved by the real-time threads while the MPC thread waits for it).
    fn ensure_team(&mut self) {
        let n = self.horizon();
        let wanted = Partition::new(n, self.settings.threads).threads;
        let here = std::thread::current().id();
        if self.team.threads() != wanted || (wanted > 1 && self.team.owner() != here) {
            let spin = Duration::from_secs_f64(self.settings.worker_spin.max(0.0));
            self.team = Team::new(TeamSettings { threads: wanted, spin });
            self.partitions[1] = Partition::new(n, wanted);
            self.choice = ThreadChoice::default();
        }
        self.use_team = wanted == 1 || !self.settings.adaptive_threads || self.choice.next_uses_team();
    }

    /// The cut the current solve uses.
    fn partition(&self) -> &Partition {
        &self.partitions[self.use_team as usize]
    }

    /// Horizon N.
    pub fn horizon(&self) -> usize {
        self.us.len()
    }

    /// Cost and violation of the trial point `xs + alpha dx`, `us + alpha du` of a line search,
    /// which is also written into the [`TrialStep`]'s buffers; stage by stage in the partition's
    /// parts.
    fn evaluate<P: ShootingProblem<NX, NU>>(
        team: &Team,
        partition: &Partition,
        problem: &P,
        x0: &SVector<f64, NX>,
        (xs, us): (&[SVector<f64, NX>], &[SVector<f64, NU>]),
        step: TrialStep<'_, NX, NU>,
        values: &mut [NodeValue],
    ) -> Merit {
        let n = us.len();
        let (sol, a) = (step.sol, step.alpha);
        // The point along the step, computed identically wherever it is needed (the defect of
        // the last stage of a part reads the first state of the next part).
        let at_x = |k: usize| xs[k] + sol.dx[k] * a;
        let at_u = |k: usize| us[k] + sol.du[k] * a;
        let bounds = partition.bounds();
        let last = partition.parts - 1;
        let xb = partition.state_bounds(n);
        let (trial_x, trial_u) = (Parts::new(step.trial_x, &xb[..=last + 1]), Parts::new(step.trial_u, bounds));
        {
            let value_parts = Parts::new(values, bounds);
            run_round(team, partition, |thread| {
                for p in (0..=last).rev().filter(|&p| partition.owner(p) == thread) {
                    let (k0, vals) = value_parts.take(p);
                    let (tx, tu) = (trial_x.take(p).1, trial_u.take(p).1);
                    for (j, v) in vals.iter_mut().enumerate() {
                        let k = k0 + j;
                        let (x, u) = (at_x(k), at_u(k));
                        let (succ, val) = problem.evaluate_stage(k, &x, &u);
                        let defect = succ - at_x(k + 1);
                        *v = val;
                        v.defect_l1 = defect.lp_norm(1);
                        v.defect_max = defect.amax();
                        tx[j] = x;
                        tu[j] = u;
                    }
                    if p == last {
                        tx[vals.len()] = at_x(n);
                    }
                }
            });
        }
        Merit::of(values, &(x0 - xs[0]), problem.terminal_cost(&at_x(n)))
    }

    /// One linearization round at the current iterate: every thread linearizes its part of the
    /// stages (their values, with the dynamics defects, go into `values`) and, with the Riccati
    /// solver, runs the backward recursion over it after the next part's (the chain of
    /// [`Partition`]).
    fn linearize_round<P: ShootingProblem<NX, NU>>(&mut self, problem: &P, chain_riccati: bool) -> LinearizedPoint {
        let point = self.linearize_parts(problem, chain_riccati);
        let parts = &point.reports[..self.partition().parts];
        self.rounds.round_time += point.round;
        self.rounds.round_busy += parts.iter().map(|r| r.linearize + r.riccati).sum::<f64>();
        self.rounds.recursion_chain += parts.iter().map(|r| r.riccati).sum::<f64>();
        if chain_riccati {
            self.partitions[self.use_team as usize].balance(&point.reports);
        }
        point
    }

    /// [`linearize_round`](Self::linearize_round) without the balancing of the cut.
    fn linearize_parts<P: ShootingProblem<NX, NU>>(&mut self, problem: &P, chain_riccati: bool) -> LinearizedPoint {
        let n = self.horizon();
        let partition = &self.partitions[self.use_team as usize];
        let value_parts = Parts::new(&mut self.values, partition.bounds());
        let last = partition.parts - 1;
        let (xs, us) = (&self.xs, &self.us);
        let OcpQp { stages, Q_N, q_N, .. } = &mut self.qp;
        let stage_parts = Parts::new(stages, partition.bounds());
        // The terminal cost's model and value (written by the last part's thread).
        let terminal = Mutex::new((Q_N, q_N, 0.0));
        let riccati = Mutex::new(&mut self.riccati);
        let chain = Chain::new();
        let reports: [Mutex<RoundReport>; MAX_PARTS] = core::array::from_fn(|_| Mutex::new(RoundReport::default()));
        let start = Instant::now();
        run_round(&self.team, partition, |thread| {
            for p in (0..=last).rev().filter(|&p| partition.owner(p) == thread) {
                let link = chain.link(p);
                let t = Instant::now();
                let (k0, part) = stage_parts.take(p);
                let (_, vals) = value_parts.take(p);
                for (j, (st, v)) in part.iter_mut().zip(vals.iter_mut()).enumerate() {
                    let k = k0 + j;
                    *v = problem.linearize_stage(k, &xs[k], &us[k], st);
                    st.b -= xs[k + 1];
                    v.defect_l1 = st.b.lp_norm(1);
                    v.defect_max = st.b.amax();
                }
                let mut term = None;
                if p == last {
                    let mut guard = terminal.lock().expect("terminal");
                    let (qn, pn, cost) = &mut *guard;
                    *cost = problem.linearize_terminal(&xs[n], qn, pn);
                    term = Some((**qn, **pn));
                }
                let lin = t.elapsed().as_secs_f64();
                let linearized_at = start.elapsed().as_secs_f64();
                let mut ric = 0.0;
                if chain_riccati {
                    // Wait for the part after this one (the last part starts at once).
                    if p < last {
                        chain.wait_for(p + 1);
                    }
                    if !chain.failed() {
                        let t = Instant::now();
                        let r = riccati.lock().expect("riccati").backward_segment(
                            k0,
                            part,
                            term.as_ref().map(|(a, b)| (a, b)),
                        );
                        ric = t.elapsed().as_secs_f64();
                        if let Err(e) = r {
                            chain.fail(e);
                        }
                    }
                }
                drop(link);
                *reports[p].lock().expect("report") = RoundReport {
                    linearize: lin,
                    riccati: ric,
                    linearized_at,
                    finished_at: start.elapsed().as_secs_f64(),
                };
            }
        });
        let reports = reports.map(|r| r.into_inner().expect("report"));
        let result = chain.into_result();
        // The caller's linearization ends with that of its earliest part.
        let caller_linearized =
            (0..partition.parts).find(|&p| partition.owner(p) == 0).map_or(0.0, |p| reports[p].linearized_at);
        LinearizedPoint {
            backward: result,
            reports,
            caller_linearized,
            round: start.elapsed().as_secs_f64(),
            terminal_cost: terminal.into_inner().expect("terminal").2,
        }
    }

    /// The Riccati forward pass, part by part on the thread that owns the part (first part to
    /// last, each starting from the state the one before it ended with), so that every stage's
    /// data, gains and solution stay in one core's cache; each thread then forms its stages'
    /// step terms and the full-step trial point. On success the plan's gains are exchanged with
    /// the recursion's.
    fn forward_round(&mut self) -> Result<(), QpError> {
        let n = self.horizon();
        let partition = &self.partitions[self.use_team as usize];
        let bounds = partition.bounds();
        let last = partition.parts - 1;
        let xb = partition.state_bounds(n);
        let xb = &xb[..=last + 1];
        let QpSolution { dx, du, lambda, nu } = &mut self.sol;
        let (dx_p, du_p, lambda_p, nu_p) =
            (Parts::new(dx, xb), Parts::new(du, bounds), Parts::new(lambda, xb), Parts::new(nu, bounds));
        let terms_p = Parts::new(&mut self.step_terms, xb);
        let (trial_x_p, trial_u_p) = (Parts::new(&mut self.trial_x, xb), Parts::new(&mut self.trial_u, bounds));
        let (riccati, qp, xs, us) = (&self.riccati, &self.qp, &self.xs, &self.us);
        let x_at: [Mutex<SVector<f64, NX>>; MAX_PARTS + 1] = core::array::from_fn(|_| Mutex::new(qp.dx0));
        let chain = Chain::new();
        run_round(&self.team, partition, |thread| {
            for p in (0..=last).filter(|&p| partition.owner(p) == thread) {
                let link = chain.link(p);
                if p > 0 {
                    chain.wait_for(p - 1);
                }
                let (k0, dx) = dx_p.take(p);
                let (_, du) = du_p.take(p);
                let (_, lambda) = lambda_p.take(p);
                let (_, nu) = nu_p.take(p);
                if chain.failed() {
                    continue;
                }
                let stages = &qp.stages[k0..k0 + du.len()];
                let x_lo = *x_at[p].lock().expect("hand-over");
                let seg = SolutionSegment { dx: &mut *dx, du: &mut *du, lambda, nu };
                match riccati.forward_segment(k0, stages, &x_lo, seg) {
                    Ok(x_hi) => *x_at[p + 1].lock().expect("hand-over") = x_hi,
                    Err(e) => {
                        chain.fail(e);
                        continue;
                    }
                }
                drop(link);
                // The rest of the part needs only its own results.
                let step = StepSlices {
                    dx,
                    du,
                    terms: terms_p.take(p).1,
                    trial_x: trial_x_p.take(p).1,
                    trial_u: trial_u_p.take(p).1,
                };
                step.fill(qp, xs, us, k0);
            }
        });
        chain.into_result()?;
        // `gains` must stay those of the last QP solved (a speculative linearization's backward
        // pass rewrites the workspace's): exchanged, not copied (119 kB per iteration at N = 133).
        self.riccati.swap_feedback_gains(&mut self.gains)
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
        self.ensure_team();
        self.riccati.set_multipliers(self.settings.qp_multipliers);
        let mut stats = SolveStats::default();
        self.rounds = RoundTotals::default();
        let iterations = if self.settings.real_time_iteration { 1 } else { self.settings.max_iterations };
        stats.termination = Some(Termination::MaxIterations);
        self.log.clear();
        let riccati = self.qp_solver == QpSolverKind::Riccati;
        // The linearization at the current iterate, made ahead of its iteration: the first one
        // here (its stage values are the starting merit), later ones by the line search (a full
        // step linearized before its acceptance, below).
        let first = self.linearize_round(problem, riccati);
        let mut merit = Merit::of(&self.values, &(x0 - self.xs[0]), first.terminal_cost);
        // Squared norm of the current iterate (for the step tolerance).
        let mut size = trajectory_size(problem, &self.xs, &self.us);
        let mut linearized = Some(first);
        for it in 0..iterations {
            // 1. Linearize (dynamics, cost model, equalities) and, with the Riccati solver, run
            //    its backward recursion part by part behind the linearization.
            let point = match linearized.take() {
                Some(point) => point,
                None => self.linearize_round(problem, riccati),
            };
            self.qp.dx0 = x0 - self.xs[0];
            stats.linearization_time += point.caller_linearized;

            // 2. The QP (the rest of the Riccati recursion, or Clarabel).
            let t = Instant::now();
            match self.qp_solver {
                QpSolverKind::Riccati => {
                    point.backward.map_err(MpcError::Qp)?;
                    self.forward_round().map_err(MpcError::Qp)?;
                }
                QpSolverKind::Clarabel => {
                    let s = solve_clarabel(&self.qp, None::<&HardConstraints<NX, NU>>, &ClarabelOptions::default())
                        .map_err(MpcError::Qp)?;
                    self.sol = s.sol;
                    // Gains are not available from an interior-point solve.
                    self.gains.iter_mut().for_each(|g| g.fill(0.0));
                    let step = StepSlices {
                        dx: &self.sol.dx,
                        du: &self.sol.du,
                        terms: &mut self.step_terms,
                        trial_x: &mut self.trial_x,
                        trial_u: &mut self.trial_u,
                    };
                    step.fill(&self.qp, &self.xs, &self.us, 0);
                }
            }
            stats.qp_time += (point.round - point.caller_linearized) + t.elapsed().as_secs_f64();

            // 3. Line search (filter on cost and violation; Armijo once feasible).
            let t = Instant::now();
            // Sums in stage order (whatever thread computed the terms).
            let slope: f64 = self.step_terms.iter().map(|t| t.slope).sum();
            let step: f64 = self.step_terms.iter().map(|t| t.dx_squared).sum::<f64>()
                + self.step_terms[..n].iter().map(|t| t.du_squared).sum::<f64>();
            let s = self.settings.clone();
            let acceptable = |trial: &Merit, alpha: f64| {
                let ok = if trial.violation < s.violation_tolerance && merit.violation < s.violation_tolerance {
                    trial.cost <= merit.cost + s.armijo * alpha * slope.min(0.0)
                } else {
                    trial.violation < (1.0 - s.armijo) * merit.violation
                        || trial.cost < merit.cost - s.armijo * merit.violation
                };
                ok && trial.cost.is_finite()
            };
            // The full step is almost always accepted in receding-horizon use (99.9 % of the
            // iterations of the Table I benchmark): then the next iteration's linearization at
            // x + dx yields the trial's merit (its stage values and defects) at no extra cost.
            // So, unless this is the last iteration or the step is small enough to end the
            // solve, linearize at the full step right away and backtrack only if it fails.
            let may_converge = !s.fixed_iterations && step.sqrt() <= s.step_tolerance * (1.0 + size.sqrt());
            let mut alpha = 1.0;
            let mut accepted = None;
            let mut speculated = 0.0;
            if it + 1 < iterations && !may_converge {
                // The trial buffers hold x + dx, u + du (from the forward round).
                std::mem::swap(&mut self.xs, &mut self.trial_x);
                std::mem::swap(&mut self.us, &mut self.trial_u);
                let point = self.linearize_round(problem, riccati);
                let trial = Merit::of(&self.values, &(x0 - self.xs[0]), point.terminal_cost);
                if acceptable(&trial, alpha) {
                    accepted = Some((alpha, trial));
                    // Its time counts as the next iteration's linearization and QP.
                    speculated = point.round;
                    linearized = Some(point);
                } else {
                    // Back to the iterate; the next linearization is made afresh.
                    std::mem::swap(&mut self.xs, &mut self.trial_x);
                    std::mem::swap(&mut self.us, &mut self.trial_u);
                    alpha *= 0.5;
                }
            }
            if accepted.is_none() {
                while alpha >= s.min_step {
                    let trial = Self::evaluate(
                        &self.team,
                        &self.partitions[self.use_team as usize],
                        problem,
                        x0,
                        (&self.xs, &self.us),
                        TrialStep { sol: &self.sol, alpha, trial_x: &mut self.trial_x, trial_u: &mut self.trial_u },
                        &mut self.values,
                    );
                    if acceptable(&trial, alpha) {
                        accepted = Some((alpha, trial));
                        break;
                    }
                    alpha *= 0.5;
                }
                if accepted.is_some() {
                    std::mem::swap(&mut self.xs, &mut self.trial_x);
                    std::mem::swap(&mut self.us, &mut self.trial_u);
                }
            }
            stats.line_search_time += t.elapsed().as_secs_f64() - speculated;
            stats.iterations = it + 1;
            self.log.push(IterationLog {
                cost: merit.cost,
                violation: merit.violation,
                alpha: accepted.map(|a| a.0).unwrap_or(0.0),
                new_cost: accepted.map(|a| a.1.cost).unwrap_or(f64::NAN),
                new_violation: accepted.map(|a| a.1.violation).unwrap_or(f64::NAN),
                slope,
            });
            let Some((alpha, trial)) = accepted else {
                stats.termination = Some(Termination::LineSearchFailed);
                break;
            };
            size = trajectory_size(problem, &self.xs, &self.us);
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
        if self.settings.adaptive_threads && self.team.threads() > 1 && stats.iterations > 0 {
            self.choice.record(self.use_team, start.elapsed().as_secs_f64() / stats.iterations as f64);
        }
        stats.round_time = self.rounds.round_time;
        stats.round_busy = self.rounds.round_busy;
        stats.recursion_chain = self.rounds.recursion_chain;
        stats.threads = self.partition().threads;
        stats.cost = merit.cost;
        stats.constraint_violation = merit.violation;
        stats.max_defect = merit.max_defect;
        stats.max_equality = merit.max_equality;
        stats.total_time = start.elapsed().as_secs_f64();
        Ok(stats)
    }

    /// The QP of the last iteration and its solution (for tests and diagnostics; its costates
    /// and multipliers are NaN unless [`SqpSettings::qp_multipliers`] is on). When the solve
    /// ended in a failed line search whose full step had been linearized ahead, the stages hold
    /// that linearization, not the one the solution belongs to.
    pub fn last_qp(&self) -> (&OcpQp<NX, NU>, &QpSolution<NX, NU>) {
        (&self.qp, &self.sol)
    }
}
