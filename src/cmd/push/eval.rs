//! `amber eval push`'s evaluation: one trial (MuJoCo reset to the gait's post-impact state, the
//! controller walking, the push, the watch time), and the sweep of forces of one configuration.

use std::io::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use hw_driver::campaign::controllers::{load_robot, MpcBuild, MpcVariant, Start};
use hw_driver::campaign::watch::{FallCheck, Touchdown, TouchdownWatch};
use hw_driver::control::ControllerConfig;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, Planner, SyncPlanner};
use hw_driver::hzd_pd::{HzdPdConfig, HzdPdPlanner};
use hw_driver::{MujocoConfig, MujocoRobot, Push};
use models::gait::{Gait, GaitLibrary};
use models::{Model, NQ};
use mpc_runtime::{Mpc, MpcSettings};

use super::{Config, Controller, PushArgs};
use crate::runplot::Trace;

/// The outcome of one trial.
#[derive(Clone, Debug)]
pub(super) struct Trial {
    pub(super) force: f64,
    pub(super) survived: bool,
    /// Why it failed.
    pub(super) reason: Option<String>,
    pub(super) steps: Vec<Touchdown>,
    pub(super) trace: Trace,
    /// Mean speed over the walk before the push, m/s.
    pub(super) speed_before: f64,
    pub(super) wall: f64,
    pub(super) mpc_rate: f64,
    pub(super) peak_torque: f64,
}

impl Trial {
    /// Step lengths from `t0` on: (min, max).
    pub(super) fn step_extremes(&self, t0: f64) -> Option<(f64, f64)> {
        let v: Vec<f64> = self.steps.iter().filter(|s| s.t >= t0).map(|s| s.length).collect();
        if v.is_empty() {
            return None;
        }
        Some((v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
    }
}

/// The sweep of one configuration.
#[derive(Clone, Debug)]
pub(super) struct Outcome {
    pub(super) config: Config,
    pub(super) trials: Vec<Trial>,
    pub(super) error: Option<String>,
}

impl Outcome {
    /// The largest force survived with every smaller force tried also survived.
    pub(super) fn best(&self) -> Option<&Trial> {
        let mut sorted: Vec<&Trial> = self.trials.iter().collect();
        sorted.sort_by(|a, b| a.force.total_cmp(&b.force));
        let mut best = None;
        for t in sorted {
            if !t.survived {
                break;
            }
            best = Some(t);
        }
        best
    }

    pub(super) fn first_failure(&self) -> Option<&Trial> {
        self.trials.iter().filter(|t| !t.survived).min_by(|a, b| a.force.total_cmp(&b.force))
    }
}

/// Everything a trial needs (shared by the workers).
pub(super) struct Setup {
    pub(super) model: Model,
    pub(super) settings: MpcSettings,
    pub(super) library: GaitLibrary,
    pub(super) gait: Gait,
    pub(super) args: PushArgs,
}

fn build_mpc(s: &Setup, c: Controller, horizon: f64, threads: usize) -> Result<Mpc, String> {
    let variant = match c {
        Controller::Hzd => MpcVariant::Hzd,
        Controller::NoTerminal => MpcVariant::NoTerminal,
        Controller::Heuristic => MpcVariant::Heuristic,
        Controller::Lumped => MpcVariant::Lumped,
        Controller::HzdPd => return Err("HZD + PD has no MPC".into()),
    };
    let a = &s.args;
    let build = MpcBuild {
        settings: s.settings.clone(),
        threads,
        rho: a.rho,
        hzd_foothold_gain: a.hzd_foothold_gain,
        heuristic_step: a.heuristic_step,
        ..MpcBuild::new(variant, horizon, a.speed, Start::Walking)
    };
    build.build(&s.model, &s.library)
}

/// Drive one trial to its end (or its fall) and record it.
fn simulate<P: Planner>(
    mut d: Driver<MujocoRobot, LockStepClock, P>,
    s: &Setup,
    force: f64,
    wall0: Instant,
) -> Result<Trial, String> {
    let a = &s.args;
    let push_end = a.push_at + a.push_duration;
    let duration = push_end + a.watch;
    let mut trace = Trace::default();
    let mut touchdowns = TouchdownWatch::default();
    let mut fell: Option<String> = None;
    let mut x_at_push = None;
    let fall = FallCheck { height: a.fall_height, tilt: a.fall_tilt };
    let x0 = d.robot.q()[0];
    let summary = d
        .run(duration, None, |d, rec| {
            let q = d.robot.q();
            if rec.k.is_multiple_of(10) {
                trace.record(rec.t, q, d.robot.qdot(), rec.output.torque, d.robot.foot_contact_forces());
            }
            if x_at_push.is_none() && rec.t >= a.push_at {
                x_at_push = Some(q[0]);
            }
            touchdowns.update(rec.t, &d.robot);
            fell = fall.check(rec.t, &q);
            fell.is_none()
        })
        .map_err(|e| e.to_string())?;
    let fault = (!summary.faults.is_empty()).then(|| {
        let names: Vec<&str> = summary.faults.iter().map(|(_, f)| f.name()).collect();
        format!("safety fault {}", names.join(","))
    });
    let stopped = summary.stopped.clone().filter(|w| !w.contains("hook"));
    let reason = fell.or(fault).or(stopped);
    let speed_before = x_at_push.map(|x| (x - x0) / a.push_at).unwrap_or(f64::NAN);
    Ok(Trial {
        force,
        survived: reason.is_none(),
        reason,
        steps: touchdowns.steps,
        trace,
        speed_before,
        wall: wall0.elapsed().as_secs_f64(),
        mpc_rate: summary.mpc_rate(),
        peak_torque: summary.max_torque(),
    })
}

fn trial(s: &Setup, cfg: Config, force: f64, threads: usize) -> Result<Trial, String> {
    let wall0 = Instant::now();
    let a = &s.args;
    let model = &s.model;
    let start = s.gait.reference_with(model, 0.0, 0, 0.0);
    let q0: [f64; NQ] = core::array::from_fn(|i| start.x[i]);
    let qd0: [f64; NQ] = core::array::from_fn(|i| start.x[NQ + i]);
    let mut robot = load_robot(MujocoConfig::for_mjcf(a.mjcf.as_deref()))?;
    robot.reset(&q0, &qd0).map_err(|e| e.to_string())?;
    if force != 0.0 {
        robot
            .schedule_push(Push { force: [force, 0.0], start: a.push_at, duration: a.push_duration, point: None })
            .map_err(|e| e.to_string())?;
    }
    let mut dcfg = DriverConfig { initial_x: q0[0], ..Default::default() };
    let clock = LockStepClock::new(0.001);
    match cfg.horizon {
        Some(h) if cfg.controller.uses_mpc() => {
            let mpc = build_mpc(s, cfg.controller, h, threads)?;
            let d = Driver::new(robot, clock, SyncPlanner::new(mpc, 0.01), model, dcfg).map_err(|e| e.to_string())?;
            simulate(d, s, force, wall0)
        }
        _ => {
            let [kp, kd] = [a.pd_kp, a.pd_kd].map(|g| g.unwrap_or(f64::NAN));
            dcfg.controller = ControllerConfig { kp, kd, ..Default::default() };
            let planner = HzdPdPlanner::new(model, s.gait.clone(), start.stance_leg, HzdPdConfig::default());
            let d = Driver::new(robot, clock, planner, model, dcfg).map_err(|e| e.to_string())?;
            simulate(d, s, force, wall0)
        }
    }
}

/// The live progress line.
pub(super) struct Progress {
    pub(super) started: Instant,
    pub(super) configs: usize,
    pub(super) done: AtomicUsize,
    pub(super) trials: AtomicUsize,
    pub(super) last: Mutex<String>,
}

impl Progress {
    pub(super) fn report(&self, what: String) {
        let done = self.done.load(Ordering::Relaxed);
        let width = 24;
        let filled = (width * done).checked_div(self.configs).unwrap_or(width);
        let bar: String = (0..width).map(|i| if i < filled { '#' } else { '.' }).collect();
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        *last = what;
        let el = self.started.elapsed().as_secs();
        eprint!(
            "\r[{bar}] {done}/{} configurations, {} trials, {}:{:02}  {:<60}",
            self.configs,
            self.trials.load(Ordering::Relaxed),
            el / 60,
            el % 60,
            truncate(&last, 60)
        );
        let _ = std::io::stderr().flush();
    }
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

/// The forces of a sweep: coarse steps up to the first failure, then 1 N steps from the last
/// force survived.
pub(super) fn sweep(s: &Setup, cfg: Config, threads: usize, progress: &Progress) -> Outcome {
    let a = &s.args;
    let mut out = Outcome { config: cfg, trials: Vec::new(), error: None };
    let run = |f: f64, out: &mut Outcome| -> Option<bool> {
        match trial(s, cfg, f, threads) {
            Ok(t) => {
                let ok = t.survived;
                progress.trials.fetch_add(1, Ordering::Relaxed);
                progress.report(format!("{}: {f} N {}", cfg.name(), if ok { "survived" } else { "failed" }));
                out.trials.push(t);
                Some(ok)
            }
            Err(e) => {
                out.error = Some(format!("{f} N: {e}"));
                None
            }
        }
    };
    if !a.forces.is_empty() {
        for &f in &a.forces {
            if run(f, &mut out).is_none() {
                break;
            }
        }
        return out;
    }
    let coarse = a.coarse.max(1.0);
    let mut last_ok: Option<f64> = None;
    let mut failed_at = None;
    let mut f = 0.0;
    while f <= a.max_force + 1e-9 {
        match run(f, &mut out) {
            None => return out,
            Some(true) => last_ok = Some(f),
            Some(false) => {
                failed_at = Some(f);
                break;
            }
        }
        f += coarse;
    }
    if let (Some(ok), Some(fail)) = (last_ok, failed_at) {
        let mut f = ok + 1.0;
        while f < fail - 1e-9 {
            if run(f, &mut out) != Some(true) {
                break;
            }
            f += 1.0;
        }
    }
    out
}
