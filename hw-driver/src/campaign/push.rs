//! One push trial of `amber eval push` (Table II): MuJoCo reset to the gait's post-impact state
//! (stance foot at the origin), a controller walking in lock-step (the MPC at 100 Hz), a
//! forward push on the torso, the watch time. A pure function of (setup, controller, horizon,
//! force): same inputs, same [`PushTrial`] bit for bit (but its wall time), so a sweep of
//! forces can run anywhere (the CLI's threads, Python, a cluster).
//!
//! A trial fails when the hip falls below a height or the torso tilts past an angle
//! ([`FallCheck`]) before the end of the watch time after the push, or when the driver's safety
//! layer latches a fault.

use std::path::PathBuf;
use std::time::Instant;

use models::gait::{Gait, GaitLibrary};
use models::{Model, NJ, NQ};
use mpc_runtime::MpcSettings;

use super::controllers::{load_robot, MpcBuild, MpcVariant, Start, HEURISTIC_STEP};
use super::watch::{FallCheck, Touchdown, TouchdownWatch};
use crate::backends::mujoco::{MujocoConfig, MujocoRobot};
use crate::control::ControllerConfig;
use crate::driver::{Driver, DriverConfig, LockStepClock, Planner, SyncPlanner};
use crate::hzd_pd::{HzdPdConfig, HzdPdPlanner};
use crate::Push;

/// The controllers of Table II.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PushController {
    /// Whole-body MPC, heuristic reference, no terminal cost.
    NoTerminal,
    /// Whole-body MPC, heuristic reference, LQR terminal cost.
    Heuristic,
    /// Whole-body MPC, HZD reference (running and terminal).
    Hzd,
    /// As `Heuristic`, with the lumped-mass planning model.
    Lumped,
    /// The gait tracked by joint PD (phase-based), no MPC.
    HzdPd,
}

impl PushController {
    /// Every controller, in Table II's order.
    pub const ALL: [PushController; 5] = [
        PushController::Lumped,
        PushController::NoTerminal,
        PushController::Heuristic,
        PushController::Hzd,
        PushController::HzdPd,
    ];

    /// The name in trials.csv and table2.csv.
    pub fn key(self) -> &'static str {
        match self {
            PushController::NoTerminal => "no_terminal",
            PushController::Heuristic => "heuristic",
            PushController::Hzd => "hzd",
            PushController::Lumped => "lumped",
            PushController::HzdPd => "hzd_pd",
        }
    }

    /// From [`Self::key`] or the CLI's `--controllers` spelling (`no-terminal`, `hzd-pd`).
    pub fn parse(s: &str) -> Result<Self, String> {
        let k = s.replace('-', "_");
        Self::ALL.into_iter().find(|c| c.key() == k).ok_or_else(|| {
            let names: Vec<&str> = Self::ALL.iter().map(|c| c.key()).collect();
            format!("unknown push controller {s:?} (one of {})", names.join(", "))
        })
    }

    /// Its MPC (`None`: HZD + PD).
    pub fn mpc_variant(self) -> Option<MpcVariant> {
        match self {
            PushController::NoTerminal => Some(MpcVariant::NoTerminal),
            PushController::Heuristic => Some(MpcVariant::Heuristic),
            PushController::Hzd => Some(MpcVariant::Hzd),
            PushController::Lumped => Some(MpcVariant::Lumped),
            PushController::HzdPd => None,
        }
    }
}

/// The fixed parts of a push experiment (`amber eval push`'s options; the defaults are its).
#[derive(Clone, Debug, PartialEq)]
pub struct PushSpec {
    /// Walking speed, m/s (the gait at this speed is the start state and the HZD reference).
    pub speed: f64,
    /// Walking time before the push, s.
    pub push_at: f64,
    /// Push duration, s.
    pub push_duration: f64,
    /// Watch time after the push ends, s.
    pub watch: f64,
    /// A fall: hip below this height, m.
    pub fall_height: f64,
    /// A fall: torso pitch beyond this angle, rad.
    pub fall_tilt: f64,
    /// Step duration of the heuristic reference's walk, s.
    pub heuristic_step: f64,
    /// Terminal weight rho of the LQR variants (`None`: the variant's default).
    pub rho: Option<f64>,
    /// Foothold speed-feedback gain of the HZD reference, s (`None`: the reference's).
    pub hzd_foothold_gain: Option<f64>,
    /// Joint PD gains (kp N m/rad, kd N m s/rad) of HZD + PD.
    pub pd_gains: [f64; 2],
    /// The plant's MJCF (`None`: MuJoCo's default, the shipped AMBER-3M).
    pub mjcf: Option<PathBuf>,
}

impl PushSpec {
    /// `amber eval push`'s defaults (the PD gains: AMBER-3M's).
    pub const DEFAULT: PushSpec = PushSpec {
        speed: 0.5,
        push_at: 4.0,
        push_duration: 1.0,
        watch: 5.0,
        fall_height: 0.55,
        fall_tilt: 0.7,
        heuristic_step: HEURISTIC_STEP,
        rho: None,
        hzd_foothold_gain: None,
        pd_gains: [super::controllers::HZD_PD_GAINS.0, super::controllers::HZD_PD_GAINS.1],
        mjcf: None,
    };

    /// A clear error for times and speeds that are not positive.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.speed > 0.0 && self.push_at > 0.0 && self.push_duration > 0.0 && self.watch > 0.0) {
            return Err("--speed, --push-at, --push-duration and --watch must be positive".into());
        }
        Ok(())
    }
}

impl Default for PushSpec {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Everything a trial needs besides its controller, horizon and force (shared by the workers).
pub struct PushSetup {
    /// The controllers' model.
    pub model: Model,
    /// Base MPC settings (horizon, terminal cost and planning model are set per controller).
    pub settings: MpcSettings,
    /// The gait library (the MPC's HZD reference).
    pub library: GaitLibrary,
    /// The gait at the spec's speed: start state, HZD + PD's gait.
    pub gait: Gait,
    /// The spec.
    pub spec: PushSpec,
}

impl PushSetup {
    /// The setup of `spec` (the gait picked from `library` at its speed).
    pub fn new(model: Model, settings: MpcSettings, library: GaitLibrary, spec: PushSpec) -> Result<Self, String> {
        spec.validate()?;
        let gait = library.gait_for_speed(spec.speed).map_err(|e| e.to_string())?;
        Ok(PushSetup { model, settings, library, gait, spec })
    }
}

/// One sample of a trial's ground truth, every 10 ms.
#[derive(Clone, Copy, Debug)]
pub struct PushSample {
    /// Time, s.
    pub t: f64,
    /// Generalized coordinates.
    pub q: [f64; NQ],
    /// Their rates.
    pub qd: [f64; NQ],
    /// Joint torques written to the robot, N m.
    pub tau: [f64; NJ],
    /// Contact forces (x, z) on the left and right foot, N.
    pub forces: [[f64; 2]; 2],
}

/// The outcome of one trial.
#[derive(Clone, Debug)]
pub struct PushTrial {
    /// Push force, N.
    pub force: f64,
    /// No fall and no safety fault to the end of the watch time.
    pub survived: bool,
    /// Why it failed.
    pub reason: Option<String>,
    /// The touchdowns.
    pub steps: Vec<Touchdown>,
    /// Mean speed over the walk before the push, m/s.
    pub speed_before: f64,
    /// Wall time of the trial, s (the one field that is not a function of the inputs).
    pub wall: f64,
    /// MPC solves per simulated second (1 kHz for HZD + PD's planner).
    pub mpc_rate: f64,
    /// Largest joint torque, N m.
    pub peak_torque: f64,
}

/// The header of `amber eval push`'s trials.csv (no newline).
pub const TRIALS_CSV_HEADER: &str =
    "controller,horizon_s,force_n,survived,reason,speed_before_m_s,steps,step_min_m,step_max_m,peak_torque_nm,mpc_hz,wall_s";

/// `v` as a CSV cell (empty when `None`).
pub fn csv_opt(v: Option<f64>) -> String {
    v.map(|v| format!("{v}")).unwrap_or_default()
}

impl PushTrial {
    /// Step lengths from `t0` on: (min, max).
    pub fn step_extremes(&self, t0: f64) -> Option<(f64, f64)> {
        let v: Vec<f64> = self.steps.iter().filter(|s| s.t >= t0).map(|s| s.length).collect();
        if v.is_empty() {
            return None;
        }
        Some((v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
    }

    /// Its trials.csv row (no newline) for `controller` at `horizon` (none for HZD + PD), the
    /// step extremes from `push_at` on.
    pub fn csv_row(&self, controller: PushController, horizon: Option<f64>, push_at: f64) -> String {
        let e = self.step_extremes(push_at);
        format!(
            "{},{},{},{},\"{}\",{:.4},{},{},{},{:.2},{:.1},{:.2}",
            controller.key(),
            csv_opt(horizon.filter(|_| controller.mpc_variant().is_some())),
            self.force,
            self.survived,
            self.reason.clone().unwrap_or_default().replace('"', "'"),
            self.speed_before,
            self.steps.len(),
            csv_opt(e.map(|e| e.0)),
            csv_opt(e.map(|e| e.1)),
            self.peak_torque,
            self.mpc_rate,
            self.wall
        )
    }
}

/// Drive one trial to its end (or its fall) and score it.
fn simulate<P: Planner>(
    mut d: Driver<MujocoRobot, LockStepClock, P>,
    spec: &PushSpec,
    force: f64,
    wall0: Instant,
    sample: &mut impl FnMut(PushSample),
) -> Result<PushTrial, String> {
    let duration = spec.push_at + spec.push_duration + spec.watch;
    let mut touchdowns = TouchdownWatch::default();
    let mut fell: Option<String> = None;
    let mut x_at_push = None;
    let fall = FallCheck { height: spec.fall_height, tilt: spec.fall_tilt };
    let x0 = d.robot.q()[0];
    let summary = d
        .run(duration, None, |d, rec| {
            let q = d.robot.q();
            if rec.k.is_multiple_of(10) {
                let forces = d.robot.foot_contact_forces();
                sample(PushSample { t: rec.t, q, qd: d.robot.qdot(), tau: rec.output.torque, forces });
            }
            if x_at_push.is_none() && rec.t >= spec.push_at {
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
    let speed_before = x_at_push.map(|x| (x - x0) / spec.push_at).unwrap_or(f64::NAN);
    Ok(PushTrial {
        force,
        survived: reason.is_none(),
        reason,
        steps: touchdowns.steps,
        speed_before,
        wall: wall0.elapsed().as_secs_f64(),
        mpc_rate: summary.mpc_rate(),
        peak_torque: summary.max_torque(),
    })
}

/// One trial: `controller` (at `horizon` s, which every MPC needs and HZD + PD ignores) walking
/// at the spec's speed, pushed forward with `force` N (0: no push) at `push_at` for
/// `push_duration` s; the MPC's SQP on `threads` threads. `sample` sees the ground truth every
/// 10 ms (the CLI's plots).
pub fn push_trial(
    s: &PushSetup,
    controller: PushController,
    horizon: Option<f64>,
    force: f64,
    threads: usize,
    mut sample: impl FnMut(PushSample),
) -> Result<PushTrial, String> {
    let wall0 = Instant::now();
    let a = &s.spec;
    if !force.is_finite() {
        return Err(format!("push force {force} N is not finite"));
    }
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
    match controller.mpc_variant() {
        Some(variant) => {
            let horizon = match horizon {
                Some(h) if h > 0.0 && h.is_finite() => h,
                _ => return Err(format!("{} needs a positive MPC horizon, got {horizon:?}", controller.key())),
            };
            let build = MpcBuild {
                settings: s.settings.clone(),
                threads,
                rho: a.rho,
                hzd_foothold_gain: a.hzd_foothold_gain,
                heuristic_step: a.heuristic_step,
                ..MpcBuild::new(variant, horizon, a.speed, Start::Walking)
            };
            let mpc = build.build(model, &s.library)?;
            let d = Driver::new(robot, clock, SyncPlanner::new(mpc, 0.01), model, dcfg).map_err(|e| e.to_string())?;
            simulate(d, a, force, wall0, &mut sample)
        }
        None => {
            let [kp, kd] = a.pd_gains;
            dcfg.controller = ControllerConfig { kp, kd, ..Default::default() };
            let planner = HzdPdPlanner::new(model, s.gait.clone(), start.stance_leg, HzdPdConfig::default());
            let d = Driver::new(robot, clock, planner, model, dcfg).map_err(|e| e.to_string())?;
            simulate(d, a, force, wall0, &mut sample)
        }
    }
}
