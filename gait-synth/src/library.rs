//! Solving the gait NLP, turning a solution into a [`models::gait::Gait`], and sweeps over speeds
//! with continuation (each gait starts from its neighbour's solution).
//!
//! A sweep runs in one thread (Ipopt solves are serialised process-wide); to use several cores,
//! run independent chains in separate processes (the `amber synth` command does) and merge the
//! gaits with [`merge_gaits`].
//!
//! Speed (2-core machine, Debian's Ipopt 3.11.9 / MUMPS 5.5 with OpenBLAS, package
//! `libopenblas0-serial`; medians of 3): one gait at 0.5 m/s from the default guess in 28
//! iterations, 0.25 s ([`default_settings`]); a continuation step in 4..8 iterations, 0.05..0.1 s
//! ([`warm_start_settings`]); `amber synth` (10 speeds, two chains, Poincare analysis included)
//! 1.3 s wall. With the reference BLAS: 0.36 s and 1.6 s. Before these settings: 0.88 s (27
//! iterations) and 7.5 s with the reference BLAS, 0.72 s and 6.5 s with OpenBLAS. Most of a
//! solve is MUMPS (factorizations and solves with the KKT matrix); Ipopt's CPU time in the NLP's
//! callbacks is 9 % of the whole from the default guess (constraints and Jacobian 0.6 ms an
//! iterate), a third in a continuation step (the exact Hessian 3.2 ms an evaluation).

use std::ops::ControlFlow;
use std::time::Instant;

use models::gait::{
    CoordRow, Failure, Gait, JointRow, PhaseVariable, Samples, SolverStats, StateRow, PHASE_DEFINITION,
};
use models::impact::impact_map;
use models::{with_nq, Model, NB, NJ, NLAMBDA, NQ};

use crate::collocation::{GaitOptions, Layout};
use crate::constraints::{olam, oqd, oqdd, otau, OQ, STANCE, SWING};
use crate::initial_guess::{continuation_guess, default_guess};
use crate::ipopt::{
    self, ApplicationReturnStatus, HessianMode, IpoptError, IpoptSettings, IterStats, MuStrategy, Multipliers,
};
use crate::nlp::GaitNlp;

/// Ipopt settings tuned for the gait NLP from the default guess. Measured on the 10 speeds
/// 0.1..1.0 m/s (steps of at most 0.5 s), each from its default guess, CPU time with OpenBLAS:
/// 2.4 s and 293 iterations in all with these settings.
///
/// - Ipopt's limited-memory Hessian with a history of 2 (each stored pair costs two more solves
///   with the KKT factorization per iteration; histories 1, 3, 6: 2.4, 2.6, 3.1 s for about the
///   same number of iterations). The exact Hessian: 5.9 s, 406 iterations (it pays off near the
///   solution, [`warm_start_settings`]).
/// - MUMPS without its permuting scaling (`mumps_permuting_scaling 0`; with it the solves are so
///   inaccurate that iterative refinement fails, Ipopt raises the pivot tolerance and the iterates
///   wander: 11.2 s, 737 iterations) and with the SCOTCH ordering (`mumps_pivot_order 3`; the
///   automatic choice, AMF: 3.8 s, a factorization 5.8 ms against 3.5 ms, 261k doubles in the
///   factor against 209k; AMD: 3.2 s).
/// - Adaptive barrier, at most 500 iterations, overall tolerance 1e-4 (the cost to 5 digits),
///   constraint violation 1e-8 also for an acceptable point, and no relaxation of the bounds
///   (`bound_relax_factor 0`): the gaits satisfy every bound exactly (a step of at most 0.5 s is
///   at most 0.5 s) and every constraint to 1e-8, at no measurable cost. With the relaxed bounds
///   Ipopt projects the iterate back onto them at the end, which left the 0.1 m/s gait's output
///   rates 1.2e-6 off.
pub fn default_settings() -> IpoptSettings {
    IpoptSettings {
        tol: 1e-4,
        acceptable_tol: 1e-3,
        max_iter: 500,
        mu_strategy: MuStrategy::Adaptive,
        hessian: HessianMode::LimitedMemory,
        ..IpoptSettings::default()
    }
    .with_option("constr_viol_tol", 1e-8)
    .with_option("acceptable_constr_viol_tol", 1e-8)
    .with_option("acceptable_iter", 10)
    .with_option("bound_relax_factor", 0.0)
    .with_option("limited_memory_max_history", 2)
    .with_option("mumps_permuting_scaling", 0)
    .with_option("mumps_pivot_order", 3)
}

/// The settings of a continuation step (a warm start from the solution at a neighbouring speed,
/// with its multipliers): `settings` with the exact Hessian (Newton's method converges in 4..8
/// iterations from there, the limited-memory Hessian needed 15..40), Ipopt's warm start
/// (`warm_start_init_point yes`, initial barrier parameter 1e-6, pushes off the bounds 1e-6) and
/// the AMD ordering (`mumps_pivot_order 0`; with the Hessian's entries SCOTCH's analysis costs
/// more than it saves).
pub fn warm_start_settings(settings: &IpoptSettings) -> IpoptSettings {
    let mut s = settings.clone();
    s.hessian = HessianMode::Exact;
    s.with_option("warm_start_init_point", "yes")
        .with_option("mu_init", 1e-6)
        .with_option("warm_start_bound_push", 1e-6)
        .with_option("warm_start_bound_frac", 1e-6)
        .with_option("warm_start_slack_bound_push", 1e-6)
        .with_option("warm_start_slack_bound_frac", 1e-6)
        .with_option("warm_start_mult_bound_push", 1e-6)
        .with_option("mumps_pivot_order", 0)
}

/// A converged gait NLP.
#[derive(Clone, Debug)]
pub struct SolvedGait {
    /// The options it was solved for.
    pub options: GaitOptions,
    /// The variable layout.
    pub layout: Layout,
    /// The solution vector.
    pub x: Vec<f64>,
    /// Ipopt's status.
    pub status: ApplicationReturnStatus,
    /// Iterations.
    pub iterations: usize,
    /// Wall time of the solve (including setting up the NLP), s.
    pub time_s: f64,
    /// Objective value.
    pub objective: f64,
    /// Largest constraint / bound violation.
    pub max_violation: f64,
    /// Hessian mode used.
    pub hessian: HessianMode,
    /// Torque limits in force.
    pub torque_limits: Vec<f64>,
    /// The multipliers of the solution (to warm-start a neighbouring speed).
    pub multipliers: Multipliers,
}

/// Why a gait could not be synthesized.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthError {
    /// Speed asked for.
    pub speed: f64,
    /// Ipopt's status, when Ipopt ran.
    pub status: Option<ApplicationReturnStatus>,
    /// Iterations done.
    pub iterations: usize,
    /// The message.
    pub message: String,
}

impl std::fmt::Display for SynthError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "gait at {} m/s: {}", self.speed, self.message)
    }
}

impl std::error::Error for SynthError {}

impl SynthError {
    /// The library-file record of this failure.
    pub fn to_failure(&self) -> Failure {
        Failure {
            speed: self.speed,
            status: self.status.map(|s| s.ipopt_name().to_string()).unwrap_or_else(|| "not run".into()),
            message: self.message.clone(),
        }
    }
}

/// Solve the gait NLP for `opts` from the initial point `x0` (`None`: the default guess),
/// calling `on_iter` every Ipopt iteration.
pub fn solve_gait(
    model: &Model,
    opts: &GaitOptions,
    x0: Option<Vec<f64>>,
    settings: &IpoptSettings,
    on_iter: impl FnMut(&IterStats) -> ControlFlow<()>,
) -> Result<SolvedGait, SynthError> {
    solve_gait_warm(model, opts, x0, None, settings, on_iter)
}

/// [`solve_gait`] with initial multipliers as well (of a solution of the same layout; Ipopt uses
/// them when `settings` set `warm_start_init_point yes`, see [`warm_start_settings`]).
pub fn solve_gait_warm(
    model: &Model,
    opts: &GaitOptions,
    x0: Option<Vec<f64>>,
    multipliers: Option<Multipliers>,
    settings: &IpoptSettings,
    on_iter: impl FnMut(&IterStats) -> ControlFlow<()>,
) -> Result<SolvedGait, SynthError> {
    let start = Instant::now();
    opts.validate().map_err(|message| SynthError { speed: opts.speed, status: None, iterations: 0, message })?;
    let x0 = x0.unwrap_or_else(|| default_guess(model, opts));
    solve_nlp(GaitNlp::new(model, opts, x0), multipliers, settings, on_iter, start)
}

/// Solve a built NLP (timed from `start`).
fn solve_nlp(
    mut nlp: GaitNlp,
    multipliers: Option<Multipliers>,
    settings: &IpoptSettings,
    on_iter: impl FnMut(&IterStats) -> ControlFlow<()>,
    start: Instant,
) -> Result<SolvedGait, SynthError> {
    let opts = nlp.options().clone();
    if let Some(m) = multipliers {
        nlp.set_initial_multipliers(m);
    }
    let err = |status, iterations, message: String| SynthError { speed: opts.speed, status, iterations, message };
    match ipopt::solve_with_callback(&mut nlp, settings, on_iter) {
        Ok(sol) => {
            let viol = nlp.max_violation(&sol.x);
            Ok(SolvedGait {
                options: opts.clone(),
                layout: *nlp.layout(),
                objective: sol.obj,
                status: sol.status,
                iterations: sol.stats.iterations,
                time_s: start.elapsed().as_secs_f64(),
                max_violation: viol,
                hessian: sol.stats.hessian,
                torque_limits: nlp.torque_limits().to_vec(),
                multipliers: sol.multipliers(),
                x: sol.x,
            })
        }
        Err(e) => {
            let (status, it) = (e.status(), e.iterate().map(|s| s.stats.iterations).unwrap_or(0));
            let msg = match &e {
                IpoptError::Status { status, iterate } => format!(
                    "Ipopt: {} after {} iterations (constraint violation {:.2e})",
                    status.ipopt_name(),
                    iterate.stats.iterations,
                    iterate.stats.last_iter.map(|s| s.inf_pr).unwrap_or(f64::NAN)
                ),
                other => other.to_string(),
            };
            Err(err(status, it, msg))
        }
    }
}

impl SolvedGait {
    /// Configuration at point k (any leg length).
    pub fn q_slice(&self, k: usize) -> &[f64] {
        let z = self.layout.z(k) + OQ;
        &self.x[z..z + self.layout.nq]
    }
    /// Velocity at point k.
    pub fn qd_slice(&self, k: usize) -> &[f64] {
        let z = self.layout.z(k) + oqd(self.layout.nq);
        &self.x[z..z + self.layout.nq]
    }
    /// Acceleration at point k.
    pub fn qdd_slice(&self, k: usize) -> &[f64] {
        let z = self.layout.z(k) + oqdd(self.layout.nq);
        &self.x[z..z + self.layout.nq]
    }
    /// Torques at point k.
    pub fn tau_slice(&self, k: usize) -> &[f64] {
        let z = self.layout.z(k) + otau(self.layout.nq);
        &self.x[z..z + self.layout.nj()]
    }
    /// Configuration at point k as an array of `N` (the robot's coordinate count).
    ///
    /// # Panics
    /// If the robot does not have `N` coordinates.
    pub fn q_of<const N: usize>(&self, k: usize) -> [f64; N] {
        to_array(self.q_slice(k))
    }
    /// Velocity at point k as an array of `N` (see [`SolvedGait::q_of`]).
    pub fn qd_of<const N: usize>(&self, k: usize) -> [f64; N] {
        to_array(self.qd_slice(k))
    }
    /// Configuration at point k (the two-joint class; [`SolvedGait::q_slice`] for any).
    pub fn q(&self, k: usize) -> [f64; NQ] {
        self.q_of(k)
    }
    /// Velocity at point k (the two-joint class).
    pub fn qd(&self, k: usize) -> [f64; NQ] {
        self.qd_of(k)
    }
    /// Acceleration at point k (the two-joint class).
    pub fn qdd(&self, k: usize) -> [f64; NQ] {
        to_array(self.qdd_slice(k))
    }
    /// Torques at point k (the two-joint class).
    pub fn tau(&self, k: usize) -> [f64; NJ] {
        to_array(self.tau_slice(k))
    }
    /// Stance force at point k.
    pub fn lambda(&self, k: usize) -> [f64; 2] {
        let z = self.layout.z(k) + olam(self.layout.nq);
        [self.x[z], self.x[z + 1]]
    }
    /// Step duration.
    pub fn duration(&self) -> f64 {
        self.x[self.layout.t()]
    }
    /// Bezier coefficients of output j.
    pub fn alpha(&self, j: usize) -> Vec<f64> {
        (0..=self.layout.degree).map(|i| self.x[self.layout.alpha(j, i)]).collect()
    }

    /// The gait-library record of this solution (without stability; see [`crate::poincare`]).
    pub fn to_gait(&self, model: &Model) -> Gait {
        let l = &self.layout;
        let last = l.points - 1;
        let dur = self.duration();
        let mut samples =
            Samples { t: Vec::new(), x: Vec::new(), qdd: Vec::new(), tau: Vec::new(), lambda: Vec::new() };
        let mut peak: f64 = 0.0;
        let mut work = 0.0;
        let w = l.weights();
        for k in 0..l.points {
            let (q, qd) = (self.q_slice(k), self.qd_slice(k));
            let x: Vec<f64> = q.iter().chain(qd).copied().collect();
            samples.t.push(l.tau(k) * dur);
            samples.x.push(StateRow::from_slice(&x));
            samples.qdd.push(CoordRow::from_slice(self.qdd_slice(k)));
            let tau = self.tau_slice(k);
            samples.tau.push(JointRow::from_slice(tau));
            let lam = self.lambda(k);
            let mut lam4 = [0.0; NLAMBDA];
            lam4[2 * STANCE] = lam[0];
            lam4[2 * STANCE + 1] = lam[1];
            samples.lambda.push(lam4);
            for j in 0..l.nj() {
                peak = peak.max(tau[j].abs());
                work += w[k] * dur * (tau[j] * qd[NB + j]).abs();
            }
        }
        let (step_length, impulse) = with_nq!(l.nq, N => {
            let (q, qd) = (self.q_of::<N>(last), self.qd_of::<N>(last));
            let kin = models::kinematics::forward_kinematics(model, &q);
            let impulse = impact_map(model, &q, &qd, SWING).map(|i| i.impulse).unwrap_or([0.0; 2]);
            (kin.feet[SWING][0] + q[0], impulse)
        });
        Gait {
            speed: self.options.speed,
            step_length,
            step_duration: dur,
            stance_leg: STANCE,
            phase: PhaseVariable {
                definition: PHASE_DEFINITION.into(),
                theta_minus: self.x[l.theta()],
                theta_plus: self.x[l.theta() + 1],
            },
            bezier_degree: l.degree,
            outputs: model.joints.iter().map(|j| j.name.clone()).collect(),
            alpha: (0..l.nj()).map(|j| self.alpha(j)).collect(),
            samples,
            impact_impulse: impulse,
            peak_torque: peak,
            torque_limit: self.torque_limits.iter().cloned().fold(f64::INFINITY, f64::min),
            cost_of_transport: work / (model.total_mass() * model.gravity * step_length),
            objective: self.options.cost.name().into(),
            objective_value: self.objective,
            solver: SolverStats {
                status: self.status.ipopt_name().into(),
                iterations: self.iterations,
                time_s: self.time_s,
                hessian: match self.hessian {
                    HessianMode::Exact => "exact".into(),
                    HessianMode::LimitedMemory => "limited-memory".into(),
                },
                scheme: l.scheme.name().into(),
                intervals: l.intervals,
                max_violation: self.max_violation,
            },
            stability: None,
        }
    }
}

/// The numbers of `s` as an array (a panic naming both lengths if they differ).
fn to_array<const N: usize>(s: &[f64]) -> [f64; N] {
    assert_eq!(s.len(), N, "{} numbers read as {N} (another leg length)", s.len());
    core::array::from_fn(|i| s[i])
}

/// One entry of a sweep.
pub type SweepResult = Result<SolvedGait, SynthError>;

/// Solve `speeds` (in the order given) by continuation: the first from the default guess with
/// `settings`, every next one from the nearest converged solution so far ([`continuation_guess`],
/// with its multipliers) with [`warm_start_settings`]; if a warm start fails the default guess
/// is tried as well. `base` supplies every option but the speed. `progress(speed_index,
/// iter_stats)` is called every Ipopt iteration.
pub fn sweep(
    model: &Model,
    base: &GaitOptions,
    speeds: &[f64],
    settings: &IpoptSettings,
    progress: impl FnMut(usize, &IterStats),
) -> Vec<SweepResult> {
    sweep_with(model, base, speeds, settings, &warm_start_settings(settings), progress)
}

/// [`sweep`] with the settings of the continuation steps given.
pub fn sweep_with(
    model: &Model,
    base: &GaitOptions,
    speeds: &[f64],
    settings: &IpoptSettings,
    warm_settings: &IpoptSettings,
    mut progress: impl FnMut(usize, &IterStats),
) -> Vec<SweepResult> {
    let mut out: Vec<SweepResult> = Vec::new();
    // (speed, solution, multipliers) of every converged gait so far.
    let mut solved: Vec<(f64, Vec<f64>, Multipliers)> = Vec::new();
    // The NLP of the first warm start, whose structure (and exact Hessian's, built on first use)
    // the later ones reuse: only the speed changes along a sweep.
    let mut template: Option<GaitNlp> = None;
    for (i, &v) in speeds.iter().enumerate() {
        let opts = GaitOptions { speed: v, ..base.clone() };
        let mut progress_i = |s: &IterStats| {
            progress(i, s);
            ControlFlow::Continue(())
        };
        let nearest = solved.iter().min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()));
        let t0 = Instant::now();
        let mut r = match nearest {
            Some((pv, px, pm)) => {
                let x0 = continuation_guess(model, px, *pv, &opts);
                let nlp = template.get_or_insert_with(|| GaitNlp::new(model, &opts, x0.clone())).with_speed(v, x0);
                let r = solve_nlp(nlp, Some(pm.clone()), warm_settings, &mut progress_i, t0);
                r.or_else(|_| solve_gait(model, &opts, None, settings, &mut progress_i))
            }
            None => solve_gait(model, &opts, None, settings, &mut progress_i),
        };
        if let Ok(g) = &mut r {
            g.time_s = t0.elapsed().as_secs_f64();
            solved.push((v, g.x.clone(), g.multipliers.clone()));
        }
        out.push(r);
    }
    out
}

/// The order in which a chain over `speeds` (ascending) is best solved: from the middle outward,
/// so that continuation steps stay small and the default guess is used once, at a moderate speed.
pub fn chain_order(speeds: &[f64]) -> Vec<usize> {
    let n = speeds.len();
    if n == 0 {
        return Vec::new();
    }
    let mid = (n - 1) / 2;
    let mut order = vec![mid];
    let (mut lo, mut hi) = (mid as isize - 1, mid + 1);
    while lo >= 0 || hi < n {
        if hi < n {
            order.push(hi);
            hi += 1;
        }
        if lo >= 0 {
            order.push(lo as usize);
            lo -= 1;
        }
    }
    order
}

/// Merge gaits from several chains: sorted by speed, duplicates (same speed within 1e-9) dropped.
pub fn merge_gaits(mut gaits: Vec<Gait>) -> Vec<Gait> {
    gaits.sort_by(|a, b| a.speed.total_cmp(&b.speed));
    gaits.dedup_by(|a, b| (a.speed - b.speed).abs() < 1e-9);
    gaits
}
