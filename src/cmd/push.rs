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

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use clap::{Args, ValueEnum};
use hw_driver::campaign::controllers::{load_robot, MpcBuild, MpcVariant, Start};
use hw_driver::campaign::watch::{FallCheck, Touchdown, TouchdownWatch};
use hw_driver::control::ControllerConfig;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, Planner, SyncPlanner};
use hw_driver::hzd_pd::{HzdPdConfig, HzdPdPlanner};
use hw_driver::{MujocoConfig, MujocoRobot, Push};
use models::gait::{Gait, GaitLibrary};
use models::{Model, NQ};
use mpc_runtime::{Mpc, MpcSettings};

use crate::plot::{Figure, PALETTE};
use crate::runplot::{range_of, response_figure, stick_strip, Trace};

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

    fn key(self) -> &'static str {
        match self {
            Controller::NoTerminal => "no_terminal",
            Controller::Heuristic => "heuristic",
            Controller::Hzd => "hzd",
            Controller::Lumped => "lumped",
            Controller::HzdPd => "hzd_pd",
        }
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
        self != Controller::HzdPd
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
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// Walking time before the push, s.
    #[arg(long, default_value_t = 4.0)]
    pub push_at: f64,
    /// Push duration, s.
    #[arg(long, default_value_t = 1.0)]
    pub push_duration: f64,
    /// Watch time after the push ends, s.
    #[arg(long, default_value_t = 5.0)]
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
    #[arg(long, default_value_t = 0.55)]
    pub fall_height: f64,
    /// A fall: torso pitch beyond this angle, rad.
    #[arg(long, default_value_t = 0.7)]
    pub fall_tilt: f64,
    /// Step duration of the heuristic reference's walk, s.
    #[arg(long, default_value_t = 0.35)]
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
    /// Foothold speed-feedback gain of the HZD reference, s (default: the reference's, 0.2; 0:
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

/// The outcome of one trial.
#[derive(Clone, Debug)]
struct Trial {
    force: f64,
    survived: bool,
    /// Why it failed.
    reason: Option<String>,
    steps: Vec<Touchdown>,
    trace: Trace,
    /// Mean speed over the walk before the push, m/s.
    speed_before: f64,
    wall: f64,
    mpc_rate: f64,
    peak_torque: f64,
}

impl Trial {
    /// Step lengths from `t0` on: (min, max).
    fn step_extremes(&self, t0: f64) -> Option<(f64, f64)> {
        let v: Vec<f64> = self.steps.iter().filter(|s| s.t >= t0).map(|s| s.length).collect();
        if v.is_empty() {
            return None;
        }
        Some((v.iter().copied().fold(f64::INFINITY, f64::min), v.iter().copied().fold(f64::NEG_INFINITY, f64::max)))
    }
}

/// The sweep of one configuration.
#[derive(Clone, Debug)]
struct Outcome {
    config: Config,
    trials: Vec<Trial>,
    error: Option<String>,
}

impl Outcome {
    /// The largest force survived with every smaller force tried also survived.
    fn best(&self) -> Option<&Trial> {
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

    fn first_failure(&self) -> Option<&Trial> {
        self.trials.iter().filter(|t| !t.survived).min_by(|a, b| a.force.total_cmp(&b.force))
    }
}

/// Everything a trial needs (shared by the workers).
struct Setup {
    model: Model,
    settings: MpcSettings,
    library: GaitLibrary,
    gait: Gait,
    args: PushArgs,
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
struct Progress {
    started: Instant,
    configs: usize,
    done: AtomicUsize,
    trials: AtomicUsize,
    last: Mutex<String>,
}

impl Progress {
    fn report(&self, what: String) {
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
fn sweep(s: &Setup, cfg: Config, threads: usize, progress: &Progress) -> Outcome {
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

/// Run `amber eval push`.
pub fn run(mut a: PushArgs) -> Result<(), String> {
    if a.controllers.is_empty() {
        a.controllers = Controller::ALL.to_vec();
    }
    if !(a.speed > 0.0 && a.push_at > 0.0 && a.push_duration > 0.0 && a.watch > 0.0) {
        return Err("--speed, --push-at, --push-duration and --watch must be positive".into());
    }
    if a.horizons.iter().any(|h| !(*h > 0.0 && h.is_finite())) {
        return Err("--horizons must be positive".into());
    }
    let model = a.model.load()?;
    a.mjcf = Some(a.model.mjcf(a.mjcf.as_deref())?);
    let robot = a.model.settings(&model)?;
    a.pd_kp = Some(a.pd_kp.unwrap_or(robot.hzd_pd[0]));
    a.pd_kd = Some(a.pd_kd.unwrap_or(robot.hzd_pd[1]));
    let gait_path = a.model.gait(a.gait.as_deref(), &model);
    let library = GaitLibrary::load(&gait_path, &model).map_err(|e| format!("{}: {e}", gait_path.display()))?;
    let gait = library.gait_for_speed(a.speed).map_err(|e| e.to_string())?;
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
    let settings = match &a.mpc_settings {
        Some(p) => MpcSettings::from_json_file(p)?,
        None => MpcSettings::for_robot(&robot),
    };
    let setup = Setup { model: model.clone(), settings, library, gait, args: a.clone() };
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
                let o = sweep(&setup, cfg, threads, &progress);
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
    report(&a, &setup, &results, &contact)
}

fn fmt_force(f: Option<f64>) -> String {
    f.map(|f| format!("{f:.0} N")).unwrap_or_else(|| "-".into())
}

fn report(a: &PushArgs, s: &Setup, results: &[Outcome], contact: &str) -> Result<(), String> {
    let push_t = a.push_at;
    // The table beside the paper's.
    let mut cols: Vec<f64> = a.horizons.clone();
    cols.dedup();
    println!("\nTable II: largest forward push survived (1 s on the torso, walking {} m/s), ours (paper)", a.speed);
    print!("{:<26}", "controller");
    for h in &cols {
        print!("{:>18}", format!("{h} s"));
    }
    println!("{:>26}", "step range (longest h)");
    for &c in &a.controllers {
        let (paper, paper_range) = c.paper();
        print!("{:<26}", c.label());
        let mine: Vec<&Outcome> = results.iter().filter(|o| o.config.controller == c).collect();
        for (i, h) in cols.iter().enumerate() {
            let o = mine.iter().find(|o| o.config.horizon == Some(*h) || (o.config.horizon.is_none() && i == 0));
            let p = [2.0, 0.5, 0.2].iter().position(|v| (v - h).abs() < 1e-9).and_then(|k| paper[k]);
            let paper_txt = if c.uses_mpc() || i == 0 { fmt_force(p) } else { String::new() };
            let cell = match o {
                Some(o) if o.error.is_some() && o.trials.is_empty() => "error".to_string(),
                Some(o) => fmt_force(o.best().map(|t| t.force)),
                None => String::new(),
            };
            let cell = if cell.is_empty() { String::new() } else { format!("{cell} ({paper_txt})") };
            print!("{cell:>18}");
        }
        let longest = mine.first();
        let range = longest.and_then(|o| o.best()).and_then(|t| t.step_extremes(push_t)).map(|(lo, hi)| hi - lo);
        let rt = format!(
            "{} ({})",
            range.map(|r| format!("{r:.2} m")).unwrap_or_else(|| "-".into()),
            paper_range.map(|r| format!("{r:.2} m")).unwrap_or_else(|| "-".into())
        );
        println!("{rt:>26}");
    }
    println!("({contact}; \"-\": fails without a push)");
    for o in results {
        if let Some(e) = &o.error {
            println!("{}: error: {e}", o.config.name());
        }
        if let Some(f) = o.first_failure() {
            println!("{}: first failure at {} N: {}", o.config.name(), f.force, f.reason.as_deref().unwrap_or("?"));
        }
    }
    // CSV.
    let mut csv = String::from(
        "controller,horizon_s,max_force_n,first_failed_n,failure,step_range_m,step_min_m,step_max_m,trials,paper_force_n,paper_step_range_m\n",
    );
    let mut trials_csv = String::from(
        "controller,horizon_s,force_n,survived,reason,speed_before_m_s,steps,step_min_m,step_max_m,peak_torque_nm,mpc_hz,wall_s\n",
    );
    for o in results {
        let c = o.config.controller;
        let (paper, paper_range) = c.paper();
        let h = o.config.horizon;
        let p = h.and_then(|h| [2.0, 0.5, 0.2].iter().position(|v| (v - h).abs() < 1e-9)).and_then(|k| paper[k]);
        let p = if c.uses_mpc() { p } else { paper[0] };
        let best = o.best();
        let ext = best.and_then(|t| t.step_extremes(push_t));
        let ff = o.first_failure();
        let opt = |v: Option<f64>| v.map(|v| format!("{v}")).unwrap_or_default();
        csv.push_str(&format!(
            "{},{},{},{},\"{}\",{},{},{},{},{},{}\n",
            c.key(),
            opt(h),
            opt(best.map(|t| t.force)),
            opt(ff.map(|t| t.force)),
            ff.and_then(|t| t.reason.clone()).or(o.error.clone()).unwrap_or_default().replace('"', "'"),
            opt(ext.map(|(lo, hi)| hi - lo)),
            opt(ext.map(|e| e.0)),
            opt(ext.map(|e| e.1)),
            o.trials.len(),
            opt(p),
            opt(if h == Some(2.0) || !c.uses_mpc() { paper_range } else { None }),
        ));
        for t in &o.trials {
            let e = t.step_extremes(push_t);
            trials_csv.push_str(&format!(
                "{},{},{},{},\"{}\",{:.4},{},{},{},{:.2},{:.1},{:.2}\n",
                c.key(),
                opt(h),
                t.force,
                t.survived,
                t.reason.clone().unwrap_or_default().replace('"', "'"),
                t.speed_before,
                t.steps.len(),
                opt(e.map(|e| e.0)),
                opt(e.map(|e| e.1)),
                t.peak_torque,
                t.mpc_rate,
                t.wall
            ));
        }
    }
    write(&a.out.join("table2.csv"), &csv)?;
    write(&a.out.join("trials.csv"), &trials_csv)?;
    // Plots: each configuration's response at its largest force survived (Fig. 5) and at the
    // first force it failed at; the summary; a stick-figure strip.
    let mut written =
        vec![a.out.join("table2.csv").display().to_string(), a.out.join("trials.csv").display().to_string()];
    for o in results {
        if let Some(t) = o.best() {
            let title = format!("{}: push of {} N (survived)", o.config.name(), t.force);
            let p = a.out.join(format!("fig5_{}.svg", o.config.file_stem()));
            let (w, pushes) = plot_window(t, a);
            write(&p, &response_figure(&title, &t.trace, w, &pushes).to_svg())?;
            written.push(p.display().to_string());
            let p = a.out.join(format!("walk_{}.svg", o.config.file_stem()));
            write(
                &p,
                &stick_strip(
                    &s.model,
                    &format!("{}: the walk around a {} N push", o.config.name(), t.force),
                    &t.trace,
                    ((a.push_at - 1.0).max(0.0), t.trace.end()),
                    0.2,
                    &[(a.push_at, a.push_at + a.push_duration)],
                )
                .to_svg(),
            )?;
            written.push(p.display().to_string());
        }
        if let Some(t) = o.first_failure() {
            let title =
                format!("{}: push of {} N ({})", o.config.name(), t.force, t.reason.as_deref().unwrap_or("failed"));
            let p = a.out.join(format!("fig5_{}_fail.svg", o.config.file_stem()));
            let (w, pushes) = plot_window(t, a);
            write(&p, &response_figure(&title, &t.trace, w, &pushes).to_svg())?;
            written.push(p.display().to_string());
        }
    }
    let p = a.out.join("table2.svg");
    write(&p, &summary_figure(a, results).to_svg())?;
    written.push(p.display().to_string());
    println!("wrote {}", written.join(", "));
    Ok(())
}

fn write(p: &Path, text: &str) -> Result<(), String> {
    std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))
}

/// The pushes of a trial, and the window of its response plot: from 1.5 s before the push (or
/// 3 s before the end of a trial that ended earlier) to its end.
fn plot_window(t: &Trial, a: &PushArgs) -> ((f64, f64), [(f64, f64); 1]) {
    let end = t.trace.end();
    (((a.push_at - 1.5).min(end - 3.0).max(0.0), end), [(a.push_at, a.push_at + a.push_duration)])
}

/// Largest force survived against the horizon, ours and the paper's.
fn summary_figure(a: &PushArgs, results: &[Outcome]) -> Figure {
    let mut fig = Figure::new("Table II: largest push survived", 1, 1);
    fig.width = 900.0;
    fig.row_height = 420.0;
    let ax = fig.axes(0, 0);
    ax.title = "solid: this project (MuJoCo), dashed: the paper; 0 = fails without a push".into();
    ax.xlabel = "MPC horizon (s)".into();
    ax.ylabel = "largest force survived (N)".into();
    // A line with a dot at every point.
    let dotted = |ax: &mut crate::plot::Axes, label: &str, x: &[f64], y: &[f64], color: &str, dashed: bool| {
        ax.line(label, x, y, Some(color)).dashed = dashed;
        ax.line("", x, y, Some(color)).markers = true;
    };
    for (i, &c) in a.controllers.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let mine: Vec<&Outcome> = results.iter().filter(|o| o.config.controller == c).collect();
        let (paper, _) = c.paper();
        if c.uses_mpc() {
            let mut pts: Vec<(f64, f64)> = mine
                .iter()
                .filter_map(|o| Some((o.config.horizon?, o.best().map(|t| t.force).unwrap_or(0.0))))
                .collect();
            pts.sort_by(|x, y| x.0.total_cmp(&y.0));
            let (x, y): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
            dotted(ax, c.label(), &x, &y, color, false);
            let (px, py): (Vec<f64>, Vec<f64>) =
                [2.0, 0.5, 0.2].iter().zip(paper).map(|(&h, p)| (h, p.unwrap_or(0.0))).rev().unzip();
            dotted(ax, "", &px, &py, color, true);
        } else if let Some(o) = mine.first() {
            let f = o.best().map(|t| t.force).unwrap_or(0.0);
            let (lo, hi) = range_of(a.horizons.iter());
            ax.line(&format!("{} (no horizon)", c.label()), &[lo, hi], &[f, f], Some(color));
            if let Some(p) = paper[0] {
                ax.line("", &[lo, hi], &[p, p], Some(color)).dashed = true;
            }
        }
    }
    // Head room for the legend (top right) above the highest force.
    let (_, top) = range_of(ax.series.iter().flat_map(|s| s.y.iter()));
    if top.is_finite() {
        ax.ylim = Some((-2.0, 1.4 * top.max(10.0)));
    }
    fig
}
