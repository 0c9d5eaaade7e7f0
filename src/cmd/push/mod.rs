//! `amber eval push`: push recovery, Table II. The five controllers of the paper (MPC without
//! terminal cost, MPC with the heuristic terminal cost, MPC with the HZD reference, lumped-mass
//! MPC, HZD + PD tracking) walk AMBER-3M in MuJoCo (mu = 0.6) at the gait's speed, the MPC at
//! 100 Hz in lock-step; a forward push on the torso for 1 s; a trial fails when the hip falls
//! below a height or the torso tilts past an angle before the end of the watch time after the
//! push, or when the driver's safety layer latches a fault. Forces go up in coarse steps until a
//! failure, then in 1 N steps from the last force survived; the table reports the largest force
//! survived and the step range (largest minus smallest step length from the push on) of that
//! trial, beside the paper's numbers, as CSV and as plots (states, torques and contact forces
//! around the push, like the paper's Fig. 5; a stick-figure strip of the walk).
//!
//! Every trial starts walking: MuJoCo is reset to the gait's post-impact state (stance foot at
//! the origin) and the controller starts in its walking mode, so a trial is `--push-at` s of
//! walking, the push, and the watch time. Configurations run in parallel, one per core.

mod eval;
mod plots;
mod report;

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use clap::{Args, ValueEnum};
use hw_driver::campaign::push::{PushController, PushSetup, PushSpec};
use hw_driver::{MujocoConfig, MujocoRobot};
use models::gait::GaitLibrary;
use mpc_runtime::MpcSettings;

use eval::{sweep, Outcome, Progress};

/// The controllers of Table II.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Controller {
    /// Whole-body MPC, heuristic reference, no terminal cost.
    NoTerminal,
    /// Whole-body MPC, heuristic reference, LQR terminal cost (rho = 1).
    Heuristic,
    /// Whole-body MPC, HZD reference (running and terminal, rho = `HZD_RHO` = 0.1).
    Hzd,
    /// As `heuristic`, with the lumped-mass planning model.
    Lumped,
    /// The gait tracked by joint PD (phase-based), no MPC.
    HzdPd,
}

impl Controller {
    const ALL: [Controller; 5] =
        [Controller::Lumped, Controller::NoTerminal, Controller::Heuristic, Controller::Hzd, Controller::HzdPd];

    fn label(self) -> &'static str {
        match self {
            Controller::NoTerminal => "MPC, no terminal",
            Controller::Heuristic => "MPC, heuristic terminal",
            Controller::Hzd => "MPC + HZD reference",
            Controller::Lumped => "lumped-mass MPC",
            Controller::HzdPd => "HZD + PD",
        }
    }

    /// The trial's controller.
    fn push(self) -> PushController {
        match self {
            Controller::NoTerminal => PushController::NoTerminal,
            Controller::Heuristic => PushController::Heuristic,
            Controller::Hzd => PushController::Hzd,
            Controller::Lumped => PushController::Lumped,
            Controller::HzdPd => PushController::HzdPd,
        }
    }

    fn key(self) -> &'static str {
        self.push().key()
    }

    /// Table II of the paper (`../shared/amber3m.md`): largest force at 2 / 0.5 / 0.2 s (None:
    /// failed), step range at 2 s.
    fn paper(self) -> ([Option<f64>; 3], Option<f64>) {
        match self {
            Controller::Lumped => ([Some(2.0), None, None], None),
            Controller::NoTerminal => ([Some(22.0), None, None], Some(0.63)),
            Controller::Heuristic => ([Some(22.0), Some(22.0), None], Some(0.67)),
            Controller::Hzd => ([Some(22.0), Some(22.0), Some(20.0)], Some(1.10)),
            Controller::HzdPd => ([Some(30.0), None, None], Some(0.14)),
        }
    }

    fn uses_mpc(self) -> bool {
        self.push().mpc_variant().is_some()
    }
}

/// Arguments of `amber eval push`.
#[derive(Args, Clone)]
pub struct PushArgs {
    /// Gait library (the gait at `--speed` is the HZD reference, the start state and the HZD + PD
    /// controller's gait); default gaits/NAME.json of the robot.
    #[arg(long)]
    pub gait: Option<PathBuf>,
    #[command(flatten)]
    pub model: crate::cmd::model::ModelArgs,
    /// Controllers (default: all five of Table II).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub controllers: Vec<Controller>,
    /// MPC horizons, s (HZD + PD has none: it runs once).
    #[arg(long, value_delimiter = ',', default_values_t = [2.0, 0.5, 0.2])]
    pub horizons: Vec<f64>,
    /// Walking speed, m/s.
    #[arg(long, default_value_t = PushSpec::DEFAULT.speed)]
    pub speed: f64,
    /// Walking time before the push, s.
    #[arg(long, default_value_t = PushSpec::DEFAULT.push_at)]
    pub push_at: f64,
    /// Push duration, s.
    #[arg(long, default_value_t = PushSpec::DEFAULT.push_duration)]
    pub push_duration: f64,
    /// Watch time after the push ends, s.
    #[arg(long, default_value_t = PushSpec::DEFAULT.watch)]
    pub watch: f64,
    /// Coarse force step of the sweep, N (then 1 N steps from the last force survived).
    #[arg(long, default_value_t = 5.0)]
    pub coarse: f64,
    /// Largest force tried, N.
    #[arg(long, default_value_t = 80.0)]
    pub max_force: f64,
    /// Test exactly these forces (N) instead of the sweep.
    #[arg(long, value_delimiter = ',')]
    pub forces: Vec<f64>,
    /// A fall: hip below this height, m.
    #[arg(long, default_value_t = PushSpec::DEFAULT.fall_height)]
    pub fall_height: f64,
    /// A fall: torso pitch beyond this angle, rad.
    #[arg(long, default_value_t = PushSpec::DEFAULT.fall_tilt)]
    pub fall_tilt: f64,
    /// Step duration of the heuristic reference's walk, s.
    #[arg(long, default_value_t = PushSpec::DEFAULT.heuristic_step)]
    pub heuristic_step: f64,
    /// Parallel workers (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder: table2.csv, trials.csv, plots.
    #[arg(long, default_value = "out/push")]
    pub out: PathBuf,
    /// The robot's MJCF; default: the robot's (models/NAME.xml, or FILE.xml beside --urdf FILE).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// MPC settings (JSON, `MpcSettings`: weights, constraints, solver; missing fields take
    /// their defaults); the horizon, terminal cost and planning model are set per controller.
    #[arg(long)]
    pub mpc_settings: Option<PathBuf>,
    /// Terminal weight rho of the MPC variants with the LQR terminal cost (default: 0.1 with the
    /// HZD reference, measured best here, the paper's 10 with its own weights; 1 with the
    /// heuristic one, the paper's).
    #[arg(long)]
    pub rho: Option<f64>,
    /// Joint PD stiffness of the HZD + PD controller, N m/rad (measured: 1000 with kd 40 survives
    /// 21 N, gait-synth's 300 with kd 20 only 5 N).
    /// Default: the robot's (`amber settings`: AMBER-3M's 1000, scaled by the joint-space inertia).
    #[arg(long)]
    pub pd_kp: Option<f64>,
    /// Joint PD damping of the HZD + PD controller, N m s/rad.
    /// Default: the robot's (AMBER-3M's 40, scaled as --pd-kp).
    #[arg(long)]
    pub pd_kd: Option<f64>,
    /// Foothold speed-feedback gain of the HZD reference, s (default: the reference's, 0.3; 0:
    /// the plain gait, as the paper).
    #[arg(long)]
    pub hzd_foothold_gain: Option<f64>,
}

/// One configuration: a controller at a horizon.
#[derive(Clone, Copy, Debug)]
struct Config {
    controller: Controller,
    /// MPC horizon, s (`None` for HZD + PD).
    horizon: Option<f64>,
}

impl Config {
    fn name(&self) -> String {
        match self.horizon {
            Some(h) => format!("{} at {h} s", self.controller.label()),
            None => self.controller.label().to_string(),
        }
    }

    fn file_stem(&self) -> String {
        match self.horizon {
            Some(h) => format!("{}_{}s", self.controller.key(), h),
            None => self.controller.key().to_string(),
        }
    }
}

/// Run `amber eval push`.
pub fn run(mut a: PushArgs) -> Result<(), String> {
    if a.controllers.is_empty() {
        a.controllers = Controller::ALL.to_vec();
    }
    let mut spec = PushSpec {
        speed: a.speed,
        push_at: a.push_at,
        push_duration: a.push_duration,
        watch: a.watch,
        fall_height: a.fall_height,
        fall_tilt: a.fall_tilt,
        heuristic_step: a.heuristic_step,
        rho: a.rho,
        hzd_foothold_gain: a.hzd_foothold_gain,
        ..PushSpec::DEFAULT
    };
    spec.validate()?;
    if a.horizons.iter().any(|h| !(*h > 0.0 && h.is_finite())) {
        return Err("--horizons must be positive".into());
    }
    let model = a.model.load()?;
    a.mjcf = Some(a.model.mjcf(a.mjcf.as_deref())?);
    let robot = a.model.settings(&model)?;
    spec.mjcf = a.mjcf.clone();
    spec.pd_gains = [a.pd_kp.unwrap_or(robot.hzd_pd[0]), a.pd_kd.unwrap_or(robot.hzd_pd[1])];
    let gait_path = a.model.gait(a.gait.as_deref(), &model);
    let library = GaitLibrary::load(&gait_path, &model).map_err(|e| format!("{}: {e}", gait_path.display()))?;
    let settings = match &a.mpc_settings {
        Some(p) => MpcSettings::from_json_file(p)?,
        None => MpcSettings::for_robot(&model, &robot),
    };
    let setup = PushSetup::new(model, settings, library, spec)?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let mut configs = Vec::new();
    for &c in &a.controllers {
        if c.uses_mpc() {
            configs.extend(a.horizons.iter().map(|&h| Config { controller: c, horizon: Some(h) }));
        } else {
            configs.push(Config { controller: c, horizon: None });
        }
    }
    // Longest first, so the two cores finish together.
    configs.sort_by(|x, y| y.horizon.unwrap_or(0.1).total_cmp(&x.horizon.unwrap_or(0.1)));
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = a.jobs.unwrap_or(cores).clamp(1, configs.len().max(1));
    let threads = if jobs >= cores { 1 } else { (cores / jobs).max(1) };
    eprintln!(
        "amber eval push: {} configurations on {jobs} worker(s), walking at {} m/s, push at {} s for {} s, watch {} s; fall: hip < {} m or |pitch| > {} rad",
        configs.len(),
        a.speed,
        a.push_at,
        a.push_duration,
        a.watch,
        a.fall_height,
        a.fall_tilt
    );
    let contact = {
        let r = MujocoRobot::new(MujocoConfig::for_mjcf(a.mjcf.as_deref())).map_err(|e| e.to_string())?;
        r.contact_params().to_string()
    };
    eprintln!("{contact}");
    let progress = Progress {
        started: Instant::now(),
        configs: configs.len(),
        done: AtomicUsize::new(0),
        trials: AtomicUsize::new(0),
        last: Mutex::new(String::new()),
    };
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Outcome>> = Mutex::new(Vec::new());
    std::thread::scope(|sc| {
        for _ in 0..jobs {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(&cfg) = configs.get(i) else { break };
                let o = sweep(&setup, &a, cfg, threads, &progress);
                progress.done.fetch_add(1, Ordering::Relaxed);
                let best = o.best().map(|t| format!("{} N", t.force)).unwrap_or_else(|| "-".into());
                progress.report(format!("{} done: {best}", cfg.name()));
                results.lock().unwrap_or_else(|p| p.into_inner()).push(o);
            });
        }
    });
    eprintln!();
    let mut results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    let order = |o: &Outcome| {
        let c = Controller::ALL.iter().position(|&c| c == o.config.controller).unwrap_or(9);
        let h = a.horizons.iter().position(|&h| Some(h) == o.config.horizon).unwrap_or(0);
        (c, h)
    };
    results.sort_by_key(order);
    report::report(&a, &setup, &results, &contact)
}
