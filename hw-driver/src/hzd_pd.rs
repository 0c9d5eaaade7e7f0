//! The "HZD + PD" controller of Table II: a gait of the library tracked without any online
//! optimization. Phase-based: the phase is the state's own s(q) = (theta(q) - theta^-) /
//! (theta^+ - theta^-), theta = x_hip - x_stance_foot (the gait's phase variable), the desired
//! joint angles are the gait's Bezier outputs y_d(s) and their rates dy_d/ds * s_dot; a touchdown
//! of the swing foot (seen in the kinematics, late in the step) swaps the legs. A disturbance
//! therefore speeds up or slows down the gait along its path instead of being planned against
//! (the paper: "stability via implicit modification of the contact times").
//!
//! It is a [`Planner`], so the driver, its 1 kHz controller (eq. 23: eq. 14 feed-forward + joint
//! PD), its estimator and its safety layer run it exactly as they run the MPC: at every fresh
//! state it publishes a short two-node plan from the gait at the current phase (joints from the
//! virtual constraints, the base as estimated, the input u = (qdd_j, lambda) of the gait at that
//! phase). Give the controller stiff joint gains (the Poincare analysis of `gait-synth` uses
//! kp = 300, kd = 20).

use std::sync::Arc;
use std::time::{Duration, Instant};

use models::gait::Gait;
use models::kinematics::{foot_velocity, forward_kinematics, forward_velocities};
use models::{Model, NB, NJ, NQ, NU, NX};
use mpc_runtime::plan::Plan;
use mpc_runtime::runner::MpcCommand;
use mpc_runtime::stats::SolveStats;
use nalgebra::SMatrix;

use crate::driver::{Planner, PlannerSummary};

/// Set-up of the [`HzdPdPlanner`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HzdPdConfig {
    /// A touchdown counts only after this phase (s), so that lift-off scuffing does not swap
    /// the legs.
    pub touchdown_phase: f64,
    /// The swing foot is down when it is at most this high above the stance foot (m; negative:
    /// below). Default -1 mm: in MuJoCo a loaded point foot sinks into the ground by about a
    /// millimetre, and swapping the legs before the new foot carries load (measured with +3 mm)
    /// pushes off with the trailing leg: the 0.5 m/s gait then walks at 0.67 m/s; with -1 mm it
    /// walks at 0.4995 m/s. The default suits the simulated robot; on the real one (rigid feet
    /// and ground) set it from its own touchdown data.
    pub touchdown_height: f64,
    /// Time of the plan's second node (s): the plan runs on at the current phase rate.
    pub lookahead: f64,
}

impl Default for HzdPdConfig {
    fn default() -> Self {
        HzdPdConfig { touchdown_phase: 0.6, touchdown_height: -0.001, lookahead: 0.02 }
    }
}

/// The HZD + PD controller as a planner (see the module docs).
pub struct HzdPdPlanner {
    model: Model,
    gait: Gait,
    cfg: HzdPdConfig,
    /// Gait time against phase (from the samples; the phase grows monotonically in a gait).
    time_of_phase: Vec<(f64, f64)>,
    stance: usize,
    plan: Option<Arc<Plan>>,
    seq: u64,
    touchdowns: u64,
    /// Plans built, their total and largest build time (s).
    built: (usize, f64, f64),
}

impl HzdPdPlanner {
    /// Track `gait`, starting with leg `first_stance` in stance.
    pub fn new(model: &Model, gait: Gait, first_stance: usize, cfg: HzdPdConfig) -> Self {
        let time_of_phase =
            gait.samples.t.iter().zip(&gait.samples.x).map(|(&t, x)| (gait.phase.normalise(x[0]), t)).collect();
        HzdPdPlanner {
            model: model.clone(),
            gait,
            cfg,
            time_of_phase,
            stance: first_stance.min(1),
            plan: None,
            seq: 0,
            touchdowns: 0,
            built: (0, 0.0, 0.0),
        }
    }

    /// Touchdowns seen (leg swaps).
    pub fn touchdowns(&self) -> u64 {
        self.touchdowns
    }

    /// Gait time at phase `s` (linear between samples, clamped).
    fn gait_time(&self, s: f64) -> f64 {
        let p = &self.time_of_phase;
        let k = p.partition_point(|v| v.0 < s).clamp(1, p.len() - 1);
        let (a, b) = (p[k - 1], p[k]);
        let w = if b.0 > a.0 { ((s - a.0) / (b.0 - a.0)).clamp(0.0, 1.0) } else { 0.0 };
        (1.0 - w) * a.1 + w * b.1
    }

    /// Phase, phase rate and swing-foot height above the stance foot at state `x`.
    fn phase_of(&self, x: &[f64; NX]) -> (f64, f64, f64) {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let kin = forward_kinematics(&self.model, &q);
        let vel = forward_velocities(&self.model, &kin, &qd);
        let st = self.stance;
        let theta = -kin.feet[st][0];
        let theta_dot = qd[0] - foot_velocity(&self.model, &kin, &vel, st)[0];
        let dth = self.gait.phase.theta_plus - self.gait.phase.theta_minus;
        let swing_height = kin.feet[1 - st][1] - kin.feet[st][1];
        (self.gait.phase.normalise(theta), theta_dot / dth, swing_height)
    }

    /// The desired state and input at phase `s` moving at `sd`, the base taken from `x`.
    fn desired(&self, x: &[f64; NX], s: f64, sd: f64) -> ([f64; NX], [f64; NU]) {
        let s = s.clamp(0.0, 1.0);
        let (mut y, mut dy, _) = self.gait.outputs_at(s);
        if self.stance != self.gait.stance_leg {
            for v in [&mut y, &mut dy] {
                v.swap(0, 2);
                v.swap(1, 3);
            }
        }
        // The gait's state and input u = (qdd_j, lambda) at this phase, legs as in stance now:
        // eq. 14 on them is the gait's own torque at this phase (the feed-forward).
        let r = self.gait.reference_with(&self.model, self.gait_time(s), self.stance, 0.0);
        let mut xd = r.x;
        xd[0] = x[0];
        for j in 0..NJ {
            xd[NB + j] = y[j];
            xd[NQ + NB + j] = dy[j] * sd;
        }
        (xd, r.u)
    }
}

impl Planner for HzdPdPlanner {
    fn observe(&mut self, t: f64, x: &[f64; NX]) {
        let started = Instant::now();
        if !x.iter().all(|v| v.is_finite()) {
            return;
        }
        let (mut s, mut sd, swing_height) = self.phase_of(x);
        if s >= self.cfg.touchdown_phase && swing_height <= self.cfg.touchdown_height {
            self.stance = 1 - self.stance;
            self.touchdowns += 1;
            (s, sd, _) = self.phase_of(x);
        }
        let sd = if sd.is_finite() { sd } else { 0.0 };
        let h = self.cfg.lookahead;
        let (x0, u0) = self.desired(x, s, sd);
        let mut x_next = *x;
        for i in 0..NB {
            x_next[i] += h * x[NQ + i];
        }
        let (x1, u1) = self.desired(&x_next, s + sd * h, sd);
        let mut contact = [false; 2];
        contact[self.stance] = true;
        self.seq += 1;
        let stats = SolveStats { total_time: started.elapsed().as_secs_f64(), ..Default::default() };
        self.built = (self.built.0 + 1, self.built.1 + stats.total_time, self.built.2.max(stats.total_time));
        self.plan = Some(Arc::new(Plan {
            t0: t,
            dt: h,
            // Two intervals, u interpolated over the first; the second holds x1 and u1, so that
            // a plan read after its lookahead (no new plan came: a non-finite state) is read
            // within its bounds.
            times: vec![t, t + h, t + 2.0 * h],
            x: vec![x0, x1, x1],
            u: vec![u0, u1],
            gains: vec![SMatrix::zeros(); 2],
            phase: vec![contact; 3],
            stats,
            seq: self.seq,
        }));
    }

    fn latest(&self) -> Option<Arc<Plan>> {
        self.plan.clone()
    }

    /// Mode and speed commands do not apply: the controller walks its one gait.
    fn command(&mut self, _t: f64, _c: MpcCommand) {}

    fn prime(&mut self, t: f64, x: &[f64; NX], _timeout: Duration) -> bool {
        self.observe(t, x);
        self.plan.is_some()
    }

    fn summary(&self) -> PlannerSummary {
        let (n, sum, max) = self.built;
        PlannerSummary {
            solves: n,
            failures: 0,
            mean_solve_time: if n > 0 { sum / n as f64 } else { 0.0 },
            max_solve_time: max,
            p99_solve_time: f64::NAN,
            mean_iterations: 0.0,
        }
    }

    fn last_failure(&self) -> Option<String> {
        None
    }
}
