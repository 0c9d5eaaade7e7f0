//! The nominal closed loop in lock-step simulated time: the MPC replans at a fixed rate from the
//! simulator's state, the tracking law runs at the control rate, and the nominal simulator
//! integrates the model's own contact dynamics. Deterministic, and faster than real time when
//! the solver allows.

use models::{Model, NJ, NX};
use serde::Serialize;

use crate::mpc::Mpc;
use crate::nominal::{NominalSim, SimError};
use crate::schedule::Mode;
use crate::tracking::{tracking_torque, TrackingGains};

/// How to run the loop.
#[derive(Clone, Debug)]
pub struct ClosedLoopConfig {
    /// Simulated duration, s.
    pub duration: f64,
    /// MPC rate, Hz (paper: 100).
    pub mpc_rate: f64,
    /// Control period, s (1 kHz).
    pub control_dt: f64,
    /// Tracking gains.
    pub gains: TrackingGains,
    /// Mode changes (time, mode), in order.
    pub mode_changes: Vec<(f64, Mode)>,
    /// Record every n-th control step.
    pub record_every: usize,
}

impl Default for ClosedLoopConfig {
    fn default() -> Self {
        ClosedLoopConfig {
            duration: 5.0,
            mpc_rate: 100.0,
            control_dt: 0.001,
            gains: TrackingGains::default(),
            mode_changes: Vec::new(),
            record_every: 10,
        }
    }
}

/// What happened.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ClosedLoopResult {
    /// Recorded times.
    pub t: Vec<f64>,
    /// Recorded states.
    pub x: Vec<[f64; NX]>,
    /// Recorded torques (as applied by the actuators).
    pub tau: Vec<[f64; NJ]>,
    /// Number of MPC solves.
    pub solves: usize,
    /// Failed solves (the last good plan was used).
    pub failures: usize,
    /// Mean and largest solve time, s.
    pub mean_solve_time: f64,
    /// Largest solve time, s.
    pub max_solve_time: f64,
    /// Time of a fall, if any.
    pub fell_at: Option<f64>,
    /// Peak |tau| applied over the run.
    pub peak_torque: f64,
    /// Touchdowns (time, foot, x).
    pub footholds: Vec<(f64, usize, f64)>,
    /// Smallest stance normal force, N.
    pub min_normal_force: f64,
    /// When, and on which foot.
    pub min_normal_force_at: (f64, usize),
    /// Largest |f_x| / f_z on a loaded stance foot.
    pub max_friction_ratio: f64,
    /// Stance feet that lifted off before the schedule because the ground would have pulled.
    pub early_liftoffs: usize,
    /// Largest dynamics defect of any plan.
    pub max_defect: f64,
    /// Largest equality residual of any plan.
    pub max_equality: f64,
    /// Mean of (measured - predicted) state at each replanning, over the previous plan, for the
    /// replanning intervals without a touchdown (the model and tracking mismatch the MPC must
    /// absorb besides the impacts).
    pub mean_prediction_error: Vec<f64>,
}

impl ClosedLoopResult {
    /// Mean forward speed over `[t_from, end]`.
    pub fn mean_speed(&self, t_from: f64) -> f64 {
        let i = self.t.iter().position(|&t| t >= t_from).unwrap_or(0);
        let (Some(a), Some(b)) = (self.x.get(i), self.x.last()) else { return 0.0 };
        let dt = self.t.last().copied().unwrap_or(0.0) - self.t[i];
        if dt > 0.0 {
            (b[0] - a[0]) / dt
        } else {
            0.0
        }
    }
}

/// Run the MPC against the nominal simulator.
pub fn run_nominal(model: &Model, mpc: &mut Mpc, sim: &mut NominalSim, cfg: &ClosedLoopConfig) -> ClosedLoopResult {
    let mut res = ClosedLoopResult { min_normal_force: f64::INFINITY, ..Default::default() };
    let steps = (cfg.duration / cfg.control_dt).round() as usize;
    let per_solve = ((1.0 / cfg.mpc_rate) / cfg.control_dt).round().max(1.0) as usize;
    let mut plan: Option<std::sync::Arc<crate::plan::Plan>> = None;
    let mut changes = cfg.mode_changes.iter().peekable();
    let mut total_solve = 0.0;
    let mut touchdowns_at_last_solve = sim.touchdowns;
    let mut clean_solves = 0usize;
    for i in 0..steps {
        let t = sim.t;
        while let Some((tc, mode)) = changes.peek() {
            if *tc <= t + 1e-12 {
                mpc.set_mode(*mode, t);
                changes.next();
            } else {
                break;
            }
        }
        let x = sim.state();
        if i % per_solve == 0 {
            if let Some(p) = plan.as_ref() {
                let pred = p.sample(t).x;
                if res.mean_prediction_error.is_empty() {
                    res.mean_prediction_error = vec![0.0; NX];
                }
                if sim.touchdowns == touchdowns_at_last_solve {
                    for k in 0..NX {
                        res.mean_prediction_error[k] += x[k] - pred[k];
                    }
                    clean_solves += 1;
                }
            }
            touchdowns_at_last_solve = sim.touchdowns;
            match mpc.solve(t, &x) {
                Ok(p) => {
                    total_solve += p.stats.total_time;
                    res.max_solve_time = res.max_solve_time.max(p.stats.total_time);
                    res.max_defect = res.max_defect.max(p.stats.max_defect);
                    res.max_equality = res.max_equality.max(p.stats.max_equality);
                    plan = Some(p);
                }
                Err(f) => {
                    res.failures += 1;
                    plan = f.last_plan;
                }
            }
            res.solves += 1;
        }
        let Some(p) = plan.as_ref() else { break };
        let tt = tracking_torque(model, p, t, &x, &cfg.gains);
        let (now, after) = (mpc.schedule().contact_at(t), mpc.schedule().contact_at(t + cfg.control_dt));
        let stepped = sim.step(&tt.total, cfg.control_dt, now, after);
        for v in &sim.applied {
            res.peak_torque = res.peak_torque.max(v.abs());
        }
        if i % cfg.record_every.max(1) == 0 {
            res.t.push(t);
            res.x.push(x);
            res.tau.push(sim.applied);
        }
        match stepped {
            Ok(()) => {}
            Err(SimError::Fell { t }) => {
                res.fell_at = Some(t);
                break;
            }
            Err(SimError::Singular) => {
                res.fell_at = Some(sim.t);
                break;
            }
        }
    }
    let n = clean_solves.max(1) as f64;
    res.mean_prediction_error.iter_mut().for_each(|v| *v /= n);
    res.mean_solve_time = if res.solves > 0 { total_solve / res.solves as f64 } else { 0.0 };
    res.footholds = sim.footholds.clone();
    res.min_normal_force = sim.min_normal_force;
    res.min_normal_force_at = sim.min_normal_force_at;
    res.max_friction_ratio = sim.max_friction_ratio;
    res.early_liftoffs = sim.early_liftoffs;
    res
}

/// The Poincare analysis of the MPC closed loop itself (issue "One pipeline"): the step-to-step
/// map of the nominal closed loop on the touchdown section, estimated from finite perturbations.
#[derive(Clone, Debug, Serialize)]
pub struct ClosedLoopPoincare {
    /// Steps walked before the section state settled.
    pub settle_steps: usize,
    /// Largest step-to-step change of the section state at the end of settling (fixed-point
    /// residual, inf-norm).
    pub fixed_point_residual: f64,
    /// The section state at the fixed point (stance-foot frame, stance leg as leg 0).
    pub fixed_point: Vec<f64>,
    /// Eigenvalues (re, im) of the estimated step-to-step Jacobian.
    pub eigenvalues: Vec<(f64, f64)>,
    /// Largest modulus.
    pub max_modulus: f64,
    /// Perturbation experiments used.
    pub experiments: usize,
}

/// The section state just after a touchdown: base x relative to the new stance foot, legs
/// relabelled so that the stance leg is leg 0.
fn section_state(x: &[f64; NX], stance: usize, stance_x: f64) -> [f64; NX] {
    let mut s = *x;
    s[0] -= stance_x;
    if stance == 1 {
        s = models::impact::relabel(&s);
    }
    s
}

/// Walk with `make_mpc()` from `x0` (leg 0 in stance, schedule starting at t = 0) in the nominal
/// simulator and return the section states at successive touchdowns.
fn touchdown_states(
    model: &Model,
    make_mpc: &dyn Fn() -> Mpc,
    x0: &[f64; NX],
    steps: usize,
    step_duration: f64,
) -> Vec<[f64; NX]> {
    let mut mpc = make_mpc();
    let mut sim = NominalSim::new(model, x0, [true, false]);
    let cfg = ClosedLoopConfig {
        duration: step_duration * (steps as f64 + 0.5),
        record_every: usize::MAX,
        ..Default::default()
    };
    let r = run_nominal(model, &mut mpc, &mut sim, &cfg);
    if r.fell_at.is_some() {
        return Vec::new();
    }
    sim.section_states.iter().map(|(x, leg, fx)| section_state(x, *leg, *fx)).collect()
}

/// Estimate the eigenvalues of the closed loop's step-to-step map: settle on the periodic orbit,
/// then perturb each velocity direction (projected onto the stance constraint) at a touchdown,
/// walk a few steps, and fit the linear map between successive section-state deviations by least
/// squares (truncated SVD: directions the section does not excite have zero eigenvalues).
pub fn closed_loop_poincare(
    model: &Model,
    make_mpc: &dyn Fn() -> Mpc,
    x_start: &[f64; NX],
    step_duration: f64,
    settle_steps: usize,
    perturbation: f64,
) -> Option<ClosedLoopPoincare> {
    use nalgebra::DMatrix;
    let settled = touchdown_states(model, make_mpc, x_start, settle_steps, step_duration);
    if settled.len() < 3 {
        return None;
    }
    let n = settled.len();
    let star = settled[n - 1];
    let residual = (0..NX).map(|i| (settled[n - 1][i] - settled[n - 2][i]).abs()).fold(0.0, f64::max);
    // Start the experiments from the settled touchdown state, back in world coordinates with leg
    // 0 in stance at x = 0.
    let mut e0: Vec<Vec<f64>> = Vec::new();
    let mut e1: Vec<Vec<f64>> = Vec::new();
    let mut experiments = 0;
    for dir in 0..models::NQ {
        for sign in [-1.0, 1.0] {
            let mut x = star;
            x[models::NQ + dir] += sign * perturbation;
            // Keep the stance foot at rest: project the velocity (a zero-impulse "impact").
            let q: [f64; models::NQ] = core::array::from_fn(|i| x[i]);
            let v: [f64; models::NQ] = core::array::from_fn(|i| x[models::NQ + i]);
            let Some((vp, _)) = models::contact::impact(model, &q, &v, [true, false]) else { continue };
            x[models::NQ..].copy_from_slice(&vp);
            let states = touchdown_states(model, make_mpc, &x, 4, step_duration);
            if states.len() < 2 {
                continue;
            }
            experiments += 1;
            let mut prev: Vec<f64> = (0..NX).map(|i| x[i] - star[i]).collect();
            for s in &states {
                let cur: Vec<f64> = (0..NX).map(|i| s[i] - star[i]).collect();
                e0.push(prev);
                e1.push(cur.clone());
                prev = cur;
            }
        }
    }
    if e0.len() < 4 {
        return None;
    }
    let m = e0.len();
    let a = DMatrix::from_fn(NX, m, |r, c| e0[c][r]);
    let b = DMatrix::from_fn(NX, m, |r, c| e1[c][r]);
    let svd = a.clone().svd(true, true);
    let smax = svd.singular_values.max();
    let pinv = svd.pseudo_inverse(smax * 1e-3).ok()?;
    let j = &b * pinv;
    let eig = j.complex_eigenvalues();
    let eigenvalues: Vec<(f64, f64)> = eig.iter().map(|c| (c.re, c.im)).collect();
    let max_modulus = eig.iter().map(|c| c.norm()).fold(0.0, f64::max);
    Some(ClosedLoopPoincare {
        settle_steps,
        fixed_point_residual: residual,
        fixed_point: star.to_vec(),
        eigenvalues,
        max_modulus,
        experiments,
    })
}
