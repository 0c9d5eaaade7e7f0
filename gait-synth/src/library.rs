//! Solving the gait NLP, turning a solution into a [`models::gait::Gait`], and sweeps over speeds
//! with continuation (each gait starts from its neighbour's solution).
//!
//! A sweep runs in one thread (Ipopt solves are serialised process-wide); to use several cores,
//! run independent chains in separate processes (the `amber synth` command does) and merge the
//! gaits with [`merge_gaits`].

use std::ops::ControlFlow;
use std::time::Instant;

use models::gait::{Failure, Gait, PhaseVariable, Samples, SolverStats, PHASE_DEFINITION};
use models::impact::impact_map;
use models::{Model, NB, NJ, NLAMBDA, NQ, NX};

use crate::collocation::{GaitOptions, Layout};
use crate::constraints::{OLAM, OQ, OQD, OQDD, OTAU, STANCE, SWING};
use crate::initial_guess::{continuation_guess, default_guess};
use crate::ipopt::{self, ApplicationReturnStatus, HessianMode, IpoptError, IpoptSettings, IterStats, MuStrategy};
use crate::nlp::GaitNlp;

/// Ipopt settings tuned for the gait NLP: Ipopt's limited-memory Hessian (measured faster than the
/// exact Hessian on this NLP: the 10-speed library in 9.3 s against 23.5 s wall on 2 cores; the
/// exact one is available with `hessian: HessianMode::Exact`), adaptive barrier, at most 500
/// iterations; constraint violation 1e-7, overall tolerance 1e-4 (from the default guess at
/// 0.5 m/s: 23 iterations against 31 at 1e-6, the cost equal to 5 digits).
pub fn default_settings() -> IpoptSettings {
    IpoptSettings {
        tol: 1e-4,
        acceptable_tol: 1e-3,
        max_iter: 500,
        mu_strategy: MuStrategy::Adaptive,
        hessian: HessianMode::LimitedMemory,
        ..IpoptSettings::default()
    }
    .with_option("constr_viol_tol", 1e-7)
    .with_option("acceptable_constr_viol_tol", 1e-6)
    .with_option("acceptable_iter", 10)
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
    pub torque_limits: [f64; NJ],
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
    let start = Instant::now();
    let x0 = x0.unwrap_or_else(|| default_guess(model, opts));
    let mut nlp = GaitNlp::new(model, opts, x0);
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
                torque_limits: nlp.torque_limits(),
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
    /// Configuration at point k.
    pub fn q(&self, k: usize) -> [f64; NQ] {
        let z = self.layout.z(k) + OQ;
        core::array::from_fn(|i| self.x[z + i])
    }
    /// Velocity at point k.
    pub fn qd(&self, k: usize) -> [f64; NQ] {
        let z = self.layout.z(k) + OQD;
        core::array::from_fn(|i| self.x[z + i])
    }
    /// Acceleration at point k.
    pub fn qdd(&self, k: usize) -> [f64; NQ] {
        let z = self.layout.z(k) + OQDD;
        core::array::from_fn(|i| self.x[z + i])
    }
    /// Torques at point k.
    pub fn tau(&self, k: usize) -> [f64; NJ] {
        let z = self.layout.z(k) + OTAU;
        core::array::from_fn(|i| self.x[z + i])
    }
    /// Stance force at point k.
    pub fn lambda(&self, k: usize) -> [f64; 2] {
        let z = self.layout.z(k) + OLAM;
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
            let (q, qd) = (self.q(k), self.qd(k));
            let mut x = [0.0; NX];
            x[..NQ].copy_from_slice(&q);
            x[NQ..].copy_from_slice(&qd);
            samples.t.push(l.tau(k) * dur);
            samples.x.push(x);
            samples.qdd.push(self.qdd(k));
            let tau = self.tau(k);
            samples.tau.push(tau);
            let lam = self.lambda(k);
            let mut lam4 = [0.0; NLAMBDA];
            lam4[2 * STANCE] = lam[0];
            lam4[2 * STANCE + 1] = lam[1];
            samples.lambda.push(lam4);
            for j in 0..NJ {
                peak = peak.max(tau[j].abs());
                work += w[k] * dur * (tau[j] * qd[NB + j]).abs();
            }
        }
        let kin = models::kinematics::forward_kinematics(model, &self.q(last));
        let step_length = kin.feet[SWING][0] + self.q(last)[0];
        let impulse = impact_map(model, &self.q(last), &self.qd(last), SWING).map(|i| i.impulse).unwrap_or([0.0; 2]);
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
            alpha: (0..NJ).map(|j| self.alpha(j)).collect(),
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

/// One entry of a sweep.
pub type SweepResult = Result<SolvedGait, SynthError>;

/// Solve `speeds` (in the order given) by continuation: the first from the default guess, every
/// next one from the nearest converged solution so far (time-rescaled to the new speed); if a
/// warm start fails the default guess is tried as well. `base` supplies every option but the
/// speed. `progress(speed_index, iter_stats)` is called every Ipopt iteration.
pub fn sweep(
    model: &Model,
    base: &GaitOptions,
    speeds: &[f64],
    settings: &IpoptSettings,
    mut progress: impl FnMut(usize, &IterStats),
) -> Vec<SweepResult> {
    let mut out: Vec<SweepResult> = Vec::new();
    let mut solved: Vec<(f64, Vec<f64>)> = Vec::new();
    for (i, &v) in speeds.iter().enumerate() {
        let opts = GaitOptions { speed: v, ..base.clone() };
        let warm = solved
            .iter()
            .min_by(|a, b| (a.0 - v).abs().total_cmp(&(b.0 - v).abs()))
            .map(|(pv, x)| continuation_guess(x, *pv, &opts));
        let t0 = Instant::now();
        let tried_warm = warm.is_some();
        let mut r = solve_gait(model, &opts, warm, settings, |s| {
            progress(i, s);
            ControlFlow::Continue(())
        });
        if r.is_err() && tried_warm {
            r = solve_gait(model, &opts, None, settings, |s| {
                progress(i, s);
                ControlFlow::Continue(())
            });
        }
        if let Ok(g) = &mut r {
            g.time_s = t0.elapsed().as_secs_f64();
            solved.push((v, g.x.clone()));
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
