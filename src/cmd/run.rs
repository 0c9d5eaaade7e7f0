//! `amber run`: the whole-body MPC on a robot through the driver (hw_driver::driver): the
//! simulated AMBER-3M (MuJoCo, `--robot sim`) or a robot behind the UDP protocol
//! (`--robot udp://HOST:PORT`, e.g. `amber robotd`).
//!
//! The robot starts standing with its feet split (+-`--half-split` m, hip at 0.82 m). `--mode
//! walk` stands until `--stand-time`, steps in place for `--step-time` (default 0: none), then
//! walks at `--speed` (straight into the library's gait for it, or with the HZD reference
//! through a speed ramp from 0.1 m/s, `--ramp-time`); `--stop-at` stands again; `--mode step`
//! stands then steps in place; `--mode stand` stands. With `--robot
//! sim` the run is lock-step (MuJoCo, controller and MPC advance deterministically, the MPC
//! solved every 10 ms of simulated time, faster than real time when the solver allows) unless
//! `--realtime` (wall clock, MPC in its own thread); a UDP robot always runs in real time. A
//! status line on stderr shows t, x, speed, MPC rate, solve time, torque peak and faults. Ctrl-C
//! stops the run and finishes `--log`. `--live [ADDR]` streams the log's messages to Foxglove over
//! a WebSocket while the robot runs (hw_driver::log::live).

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use clap::{Args, ValueEnum};
use hw_driver::campaign::watch::TouchdownWatch;
use hw_driver::driver::{
    Clock, CycleRecord, Driver, DriverConfig, LockStepClock, Planner, RunSummary, SyncPlanner, ThreadedPlanner,
    WallClock,
};
use hw_driver::log::contacts::{ContactEntry, ContactLog};
use hw_driver::log::{LogHandle, McapLogger};
use hw_driver::net::{UdpConfig, UdpRobot};
use hw_driver::{MujocoRobot, Push, Robot};
use models::gait::GaitLibrary;
use models::robot_settings::RobotSettings;
use models::Model;
use mpc_runtime::reference::split_stance;
use mpc_runtime::{Mode, Mpc, MpcSettings, MpcSetup, ReferenceSetup};

use crate::with_running_sizes;

use crate::cmd::model::ModelArgs;
use crate::cmd::outcome::Outcome;
use crate::runplot::{response_figure, stick_strip, Trace};

/// Which reference the MPC tracks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ReferenceKind {
    /// HZD gait of the library (`--gait`); heuristic for standing and stepping in place.
    Hzd,
    /// Heuristic reference (Sec. III-C b).
    Heuristic,
}

/// Where the contact timing comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ContactSource {
    /// The MPC's contact schedule, on a fixed clock.
    Schedule,
    /// Detected on the robot; the schedule follows.
    Robot,
}

impl Default for ContactSource {
    /// The driver's default ([`hw_driver::driver::DriverConfig::contact`]).
    fn default() -> Self {
        if <hw_driver::driver::DriverConfig>::default().contact.is_some() {
            ContactSource::Robot
        } else {
            ContactSource::Schedule
        }
    }
}

impl ContactSource {
    /// The driver's contact detection for this source.
    pub fn detector(self) -> Option<hw_driver::contact::ContactDetectorConfig> {
        match self {
            ContactSource::Schedule => None,
            ContactSource::Robot => Some(hw_driver::contact::ContactDetectorConfig::default()),
        }
    }
}

/// The locomotion mode to end in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ModeKind {
    /// Double support.
    Stand,
    /// Step in place.
    Step,
    /// Walk at `--speed`.
    Walk,
}

/// Run the MPC on a robot.
#[derive(Args)]
pub struct RunArgs {
    /// Gait library (for `--reference hzd`); default gaits/NAME.json of the robot.
    #[arg(long)]
    pub gait: Option<PathBuf>,
    /// Walking speed (m/s).
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// Duration (s: simulated in lock-step, wall in real time).
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// `sim` (MuJoCo) or `udp://HOST:PORT`.
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Pushes on the torso (sim only): FORCE@START:DURATION in N, s, s (x direction); repeatable.
    #[arg(long)]
    pub push: Vec<String>,
    /// MPC horizon (s).
    #[arg(long, default_value_t = 0.5)]
    pub horizon: f64,
    /// Reference of the MPC: the HZD gait of `--gait` (walking straight from standing into the
    /// gait of `--speed`), or the heuristic one.
    #[arg(long, value_enum, default_value_t = ReferenceKind::Hzd)]
    pub reference: ReferenceKind,
    /// Final locomotion mode.
    #[arg(long, value_enum, default_value_t = ModeKind::Walk)]
    pub mode: ModeKind,
    /// Standing time before stepping (s).
    #[arg(long, default_value_t = 1.0)]
    pub stand_time: f64,
    /// Stepping in place before walking (s; 0 = walk straight from standing).
    #[arg(long, default_value_t = 0.0)]
    pub step_time: f64,
    /// Stop walking (or stepping) at this robot time and stand (s; default: walk to the end).
    #[arg(long)]
    pub stop_at: Option<f64>,
    /// The outer speed loop's gain (MpcSettings::speed_loop_gain; 0 = off, 0.3 measured on soft
    /// ground).
    #[arg(long, default_value_t = mpc_runtime::MpcSettings::default().speed_loop_gain)]
    pub speed_loop_gain: f64,
    /// Contacts: `schedule` (the MPC's fixed clock, the paper's) or `robot` (touchdowns and
    /// lift-offs detected from the measured state re-time the schedule; hw_driver::contact).
    #[arg(long, value_enum, default_value_t = ContactSource::default())]
    pub contacts: ContactSource,
    /// Step duration of the heuristic gait and of stepping in place (s); default the robot's
    /// (0.35 s for AMBER-3M, scaled by the square root of the leg length: `amber settings`).
    #[arg(long)]
    pub step_duration: Option<f64>,
    /// HZD: walk through the library's gaits from 0.1 m/s up to `--speed`, this many seconds
    /// each (0 = straight to `--speed`).
    #[arg(long, default_value_t = 0.0)]
    pub ramp_time: f64,
    /// HZD: blend from the heuristic reference into the gait over this many steps when walking
    /// begins (from standing or stepping in place).
    #[arg(long, default_value_t = 2.0)]
    pub blend_steps: f64,
    /// HZD: the foothold speed feedback gain (s; the next foothold moves by this times the
    /// measured minus the gait's base speed; 0 = the plain gait); default the robot's (0.3 s for
    /// AMBER-3M, scaled by the square root of the leg length: `amber settings`).
    #[arg(long)]
    pub foothold_gain: Option<f64>,
    /// Half the foot split of the standing pose (m); default the robot's (0.1 m for AMBER-3M,
    /// scaled by the leg length: `amber settings`).
    #[arg(long)]
    pub half_split: Option<f64>,
    /// Terminal weight rho (default: 0.1 for HZD, 1 for heuristic; see `mpc_runtime::settings::HZD_RHO`).
    #[arg(long)]
    pub rho: Option<f64>,
    /// Add the plan's Riccati feedback in the controller.
    #[arg(long)]
    pub riccati: bool,
    /// MCAP log (state, estimate, plan, torques, contact forces, MPC statistics, events, and the
    /// 3D view: the robot's frames and body, the plan's paths, contact-force arrows), in
    /// Foxglove's schemas: open it in Foxglove with foxglove/amber.json as the layout.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Serve the same messages live to Foxglove while the robot runs (a Foxglove WebSocket on
    /// ADDR, default 127.0.0.1:8765; port 0 picks a free one). In Foxglove: Open connection,
    /// Foxglove WebSocket, ws://ADDR. With or without --log.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub live: Option<String>,
    /// Simulation in real time (wall clock, MPC in its own thread) instead of lock-step.
    #[arg(long)]
    pub realtime: bool,
    /// The robot's MJCF (sim); default: the robot's (models/NAME.xml, or FILE.xml beside --urdf FILE).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Log every n-th cycle's state, estimate and torques.
    #[arg(long, default_value_t = 1)]
    pub log_every: u64,
    /// Plots of the run (sim): FILE.svg (states, torques, contact forces; the pushes marked,
    /// as the paper's Fig. 5) and FILE_sticks.svg (a stick-figure strip); around the first push,
    /// or the last 6 s without one. The run keeps its trace in bounded memory: the last 60 s
    /// and each push's plot window (2 s before it to 5 s after it), sampled every 10 ms.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Summary of the run as JSON (distance, speeds, peak torque, MPC rate, lowest hip, fell,
    /// faults).
    #[arg(long)]
    pub summary_json: Option<PathBuf>,
    /// Real-time priority (SCHED_FIFO 1..99) of the control thread in real-time runs, the MPC
    /// thread 10 below; 0 = normal scheduling.
    #[arg(long, default_value_t = 0)]
    pub rt_priority: i32,
    /// UDP robot: authenticate every datagram (HMAC-SHA-256) with the key in this file, the
    /// same file as `amber robotd --key`.
    #[arg(long)]
    pub robot_key: Option<PathBuf>,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// The robot's settings ([`ModelArgs::settings`]) with this run's overrides.
struct RobotSetup {
    robot: RobotSettings,
    half_split: f64,
    step_duration: f64,
}

fn parse_push(s: &str) -> Result<Push, String> {
    let bad = || format!("--push {s}: expected FORCE@START:DURATION, e.g. 20@3:1");
    let (f, rest) = s.split_once('@').ok_or_else(bad)?;
    let (t, d) = rest.split_once(':').ok_or_else(bad)?;
    let num = |v: &str| v.trim().parse::<f64>().map_err(|_| bad());
    Ok(Push { force: [num(f)?, 0.0], start: num(t)?, duration: num(d)?, point: None })
}

/// The MPC of `a` for `model` (of these sizes) and the gait's step duration (HZD).
fn build_mpc<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>(
    a: &RunArgs,
    model: &Model,
    r: &RobotSetup,
) -> Result<(Mpc<NQ, NJ, NX, NU, NA, NS>, Option<f64>), String> {
    let height = r.robot.stand_height;
    // The heuristic reference's standing posture (two joints per leg; it is refused otherwise).
    let posture = if NQ == models::NQ {
        Some((split_stance(model, r.half_split, height).ok_or("the standing pose is out of reach")?, height))
    } else {
        None
    };
    let reference = match a.reference {
        ReferenceKind::Heuristic => ReferenceSetup::Heuristic,
        ReferenceKind::Hzd => {
            let gait = a.model.gait(a.gait.as_deref(), model);
            let library = GaitLibrary::load(&gait, model).map_err(|e| format!("{}: {e}", gait.display()))?;
            ReferenceSetup::Hzd { library, blend_steps: a.blend_steps, foothold_gain: a.foothold_gain }
        }
    };
    let mut settings = MpcSettings { horizon: a.horizon, ..MpcSettings::for_robot(model, &r.robot) };
    settings.speed_loop_gain = a.speed_loop_gain;
    let setup = MpcSetup {
        settings,
        reference,
        speed: a.speed,
        posture,
        rho: a.rho,
        heuristic_step: r.step_duration,
        ..MpcSetup::heuristic(a.horizon)
    };
    setup.build_n(model, &r.robot)
}

fn mode_changes(a: &RunArgs, r: &RobotSetup, gait_step: Option<f64>) -> Vec<(f64, Mode)> {
    let step = Mode::StepInPlace { step_duration: r.step_duration };
    let walk = |speed| Mode::Walk { speed, step_duration: gait_step.unwrap_or(r.step_duration) };
    let mut changes = match a.mode {
        ModeKind::Stand => vec![],
        ModeKind::Step => vec![(a.stand_time, step)],
        ModeKind::Walk => {
            // Straight from standing into walking when there is no time of stepping in place.
            let mut v = if a.step_time > 0.0 { vec![(a.stand_time, step)] } else { vec![] };
            let mut t = a.stand_time + a.step_time;
            // HZD: through the library's gaits from 0.1 m/s up, `--ramp-time` s each.
            if a.reference == ReferenceKind::Hzd && a.ramp_time > 0.0 {
                let mut speed = 0.1;
                while speed < a.speed - 1e-9 {
                    v.push((t, walk(speed)));
                    t += a.ramp_time;
                    speed += 0.1;
                }
            }
            v.push((t, walk(a.speed)));
            v
        }
    };
    if let Some(t) = a.stop_at {
        changes.retain(|c| c.0 < t);
        changes.push((t, Mode::Stand));
    }
    changes
}

/// The live status line and its rates.
struct Status {
    last: Instant,
    last_t: f64,
    last_x: f64,
    last_solves: usize,
    speed: f64,
    rate: f64,
    peak: f64,
}

impl Status {
    fn new() -> Self {
        Status { last: Instant::now(), last_t: 0.0, last_x: 0.0, last_solves: 0, speed: 0.0, rate: 0.0, peak: 0.0 }
    }

    fn update<R, C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
        &mut self,
        d: &Driver<R, C, P, NQ, NJ, NX, NU>,
        rec: &CycleRecord<NQ, NJ, NX>,
        force: bool,
    ) where
        R: Robot<NJ>,
        C: Clock,
        P: Planner<NX, NU>,
    {
        let m = rec.output.torque.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        self.peak = self.peak.max(m);
        if !force && self.last.elapsed() < Duration::from_millis(200) {
            return;
        }
        self.last = Instant::now();
        let x = rec.estimate.map(|e| e.q[0]).unwrap_or(f64::NAN);
        let solves = d.planner.summary().solves;
        let dt = rec.t - self.last_t;
        if dt > 0.0 {
            self.speed = (x - self.last_x) / dt;
            self.rate = (solves - self.last_solves.min(solves)) as f64 / dt;
        }
        self.last_t = rec.t;
        self.last_x = x;
        self.last_solves = solves;
        let solve_ms = d.planner.latest().map(|p| p.stats.total_time * 1e3).unwrap_or(f64::NAN);
        let faults: Vec<&str> = d.safety().faults().iter().map(|f| f.name()).collect();
        let faults = if faults.is_empty() { "-".to_string() } else { faults.join(",") };
        eprint!(
            "\rt {:7.3} s  x {:+7.3} m  v {:+.3} m/s  MPC {:5.1} Hz  solve {:5.2} ms  tau peak {:5.1} N m  {}  faults {}   ",
            rec.t,
            x,
            self.speed,
            self.rate,
            solve_ms,
            self.peak,
            rec.safety.name(),
            faults
        );
    }
}

fn print_summary<const NJ: usize>(s: &RunSummary<NJ>, contact: Option<String>) {
    eprintln!();
    if let Some(c) = contact {
        eprintln!("{c}");
    }
    eprintln!(
        "ran {:.3} s of robot time in {:.2} s wall ({} cycles){}",
        s.t_end - s.t_start,
        s.wall,
        s.cycles,
        s.stopped.as_ref().map(|w| format!(", stopped: {w}")).unwrap_or_default()
    );
    eprintln!("MPC: {}", s.planner_line());
    if let Some(rt) = &s.realtime {
        eprintln!("control thread: {rt}");
    }
    eprintln!(
        "torques: peak written {:?} N m, peak requested {:?} N m, saturated cycles {:?}",
        s.peak_torque.map(|v| (v * 10.0).round() / 10.0),
        s.peak_requested.map(|v| (v * 10.0).round() / 10.0),
        s.saturated_cycles
    );
    if s.timing.cycles > 0 && s.timing.mean_work > 0.0 {
        let t = &s.timing;
        eprintln!(
            "timing: {} deadline misses of {} cycles; |start - deadline| mean {:.1} us p99 {:.1} us max {:.1} us; work mean {:.1} us max {:.1} us",
            t.deadline_misses,
            t.cycles,
            t.mean_abs_jitter * 1e6,
            t.p99_abs_jitter * 1e6,
            t.max_abs_jitter * 1e6,
            t.mean_work * 1e6,
            t.max_work * 1e6
        );
    }
    eprintln!(
        "safety: final state {}, faults {:?}, hold cycles {}, stop cycles {}, stale cycles {}",
        s.final_state.map(|f| f.name()).unwrap_or("?"),
        s.faults,
        s.hold_cycles,
        s.stop_cycles,
        s.stale_cycles
    );
}

/// What was seen of the robot during the run (MuJoCo's ground truth in simulation, the
/// estimator's over UDP): the lowest and highest hip height, the last `q` and a trace every
/// 10 ms, bounded over long runs: the last [`TRACE_WINDOW`] seconds and every push's plot window.
struct SimRecord<const NQ: usize, const NJ: usize> {
    /// "mujoco" or "estimator".
    source: &'static str,
    min_z: f64,
    max_z: f64,
    q: [f64; NQ],
    trace: Trace<NQ, NJ>,
    /// MuJoCo's touchdowns and step lengths.
    steps: TouchdownWatch,
}

/// Seconds of the trace kept before its end (the plot without pushes shows the last 6 s, the
/// summary's speed is over the last 5 s).
pub const TRACE_WINDOW: f64 = 60.0;

/// The part of the run the plot shows around a push (s before its start, after its end).
const PUSH_PLOT: (f64, f64) = (2.0, 5.0);

impl<const NQ: usize, const NJ: usize> SimRecord<NQ, NJ> {
    fn new(source: &'static str, pushes: &[Push]) -> SimTruth<NQ, NJ> {
        let pinned = pushes.iter().map(|p| (p.start - PUSH_PLOT.0, p.start + p.duration + PUSH_PLOT.1)).collect();
        Rc::new(RefCell::new(SimRecord {
            source,
            min_z: f64::INFINITY,
            max_z: f64::NEG_INFINITY,
            q: [0.0; NQ],
            trace: Trace::windowed(TRACE_WINDOW, pinned),
            steps: TouchdownWatch::default(),
        }))
    }

    fn see(&mut self, q: [f64; NQ]) {
        self.min_z = self.min_z.min(q[1]);
        // A NaN hip height is a diverged simulation (or estimate), not a missing sample.
        self.max_z = if q[1].is_finite() { self.max_z.max(q[1]) } else { f64::INFINITY };
        self.q = q;
    }

    /// Lowest and highest hip height, (NaN, NaN) before any sample.
    fn hip_range(&self) -> (f64, f64) {
        if self.min_z > self.max_z {
            (f64::NAN, f64::NAN)
        } else {
            (self.min_z, self.max_z)
        }
    }
}

type SimTruth<const NQ: usize, const NJ: usize> = Rc<RefCell<SimRecord<NQ, NJ>>>;

/// Per-cycle work of a simulated robot: MuJoCo's contact forces into the log (handed to the
/// log's writer, which encodes them), the ground truth.
fn sim_extra<C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    contacts: Option<ContactLog<NQ>>,
    truth: SimTruth<NQ, NJ>,
) -> impl FnMut(&mut Driver<MujocoRobot<NQ, NJ>, C, P, NQ, NJ, NX, NU>, &CycleRecord<NQ, NJ, NX>)
where
    C: Clock,
    P: Planner<NX, NU>,
{
    move |d, rec| {
        let q = d.robot.q();
        if let Some(l) = &contacts {
            if rec.k.is_multiple_of(d.config().log_every) {
                let r = &d.robot;
                l.send(ContactEntry { t: rec.t, q, forces: r.foot_contact_forces(), in_contact: r.foot_in_contact() });
            }
        }
        let mut t = truth.borrow_mut();
        t.see(q);
        t.steps.update(rec.t, &d.robot);
        if rec.k.is_multiple_of(10) {
            t.trace.record(rec.t, q, d.robot.qdot(), rec.output.torque, d.robot.foot_contact_forces());
        }
    }
}

/// Per-cycle work over UDP: the estimator's view of the robot (it has no ground truth).
fn udp_extra<R, C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    truth: SimTruth<NQ, NJ>,
) -> impl FnMut(&mut Driver<R, C, P, NQ, NJ, NX, NU>, &CycleRecord<NQ, NJ, NX>)
where
    R: Robot<NJ>,
    C: Clock,
    P: Planner<NX, NU>,
{
    move |_, rec| {
        if let Some(e) = rec.estimate {
            let mut t = truth.borrow_mut();
            t.see(e.q);
            if rec.k.is_multiple_of(10) {
                t.trace.record(rec.t, e.q, e.qdot, rec.output.torque, [[0.0; 2]; 2]);
            }
        }
    }
}

/// The plots (`--plot`) and the JSON summary (`--summary-json`) of a run, with its outcome;
/// the first failure to write is the error (every output is tried).
fn outputs<const NQ: usize, const NJ: usize>(
    a: &RunArgs,
    model: &Model,
    truth: &SimTruth<NQ, NJ>,
    s: &RunSummary<NJ>,
    pushes: &[Push],
    outcome: &Outcome,
) -> Result<(), String> {
    let mut first_error: Option<String> = None;
    let mut write = |p: &std::path::Path, bytes: &[u8], what: &str| match models::files::write_atomic(p, bytes) {
        Ok(()) => eprintln!("{what}: {}", p.display()),
        Err(e) => {
            eprintln!("{what}: {e}");
            first_error.get_or_insert(e);
        }
    };
    let rec = truth.borrow();
    let tr = &rec.trace;
    let end = tr.end();
    let windows: Vec<(f64, f64)> = pushes.iter().map(|p| (p.start, p.start + p.duration)).collect();
    if let Some(path) = &a.plot {
        let window = match pushes.first() {
            Some(p) => ((p.start - PUSH_PLOT.0).max(0.0), (p.start + p.duration + PUSH_PLOT.1).min(end)),
            None => ((end - 6.0).max(0.0), end),
        };
        let what = if pushes.is_empty() { String::new() } else { format!(", push {} N", pushes[0].force[0]) };
        let title = format!("amber run: {:?} reference, horizon {} s{what}", a.reference, a.horizon);
        for (p, svg) in [
            (path.clone(), response_figure(model, &title, tr, window, &windows).to_svg()),
            (sticks_path(path), stick_strip(model, &title, tr, window, 0.2, &windows).to_svg()),
        ] {
            write(&p, svg.as_bytes(), "plot");
        }
    }
    if let Some(path) = &a.summary_json {
        // Walking speed over the last 5 s (or the whole run when shorter).
        let x_at = |t: f64| tr.t.iter().position(|&ti| ti >= t).map(|i| tr.q[i][0]);
        let t_from = (end - 5.0).max(tr.first.map(|(t, _)| t).unwrap_or(0.0));
        let speed_end = match (x_at(t_from), tr.q.last()) {
            (Some(x0), Some(q)) if end > t_from => (q[0] - x0) / (end - t_from),
            _ => f64::NAN,
        };
        let fell = matches!(outcome, Outcome::Fell(_));
        let (lo, hi) = rec.hip_range();
        let (step_mean, limp) = rec.steps.step_stats(t_from);
        let v = serde_json::json!({
            "outcome": outcome.name(),
            "outcome_detail": outcome.describe(),
            "exit_status": outcome.exit_status(),
            "robot": a.robot,
            "hip_height_source": rec.source,
            "highest_hip_m": hi,
            "step_length_last_5s_m": {"left": step_mean[0], "right": step_mean[1]},
            "step_length_asymmetry_last_5s_m": limp,
            "touchdowns": rec.steps.steps.iter().map(|s| serde_json::json!({"t_s": s.t, "foot": s.foot, "step_m": s.length})).collect::<Vec<_>>(),
            "duration_s": s.t_end - s.t_start,
            "wall_s": s.wall,
            "distance_m": rec.q[0] - tr.first.map(|(_, q)| q[0]).unwrap_or(0.0),
            "speed_last_5s_m_s": speed_end,
            "commanded_speed_m_s": a.speed,
            "peak_torque_nm": s.max_torque(),
            "mpc_rate_hz": s.mpc_rate(),
            "mpc_mean_solve_ms": s.planner.mean_solve_time * 1e3,
            "mpc_failures": s.planner.failures,
            "lowest_hip_m": lo,
            "stopped": s.stopped,
            "fell": fell,
            "faults": s.faults.iter().map(|(t, f)| format!("{} at {t:.3} s", f.name())).collect::<Vec<_>>(),
            "pushes": pushes.iter().map(|p| serde_json::json!({"force_n": p.force[0], "start_s": p.start, "duration_s": p.duration})).collect::<Vec<_>>(),
            "push_survived": !pushes.is_empty() && !fell && s.faults.is_empty(),
        });
        let text = serde_json::to_string_pretty(&v).unwrap_or_default() + "\n";
        write(path, text.as_bytes(), "summary");
    }
    first_error.map_or(Ok(()), Err)
}

/// The stick-figure strip written beside `--plot FILE.svg`: FILE_sticks.svg.
fn sticks_path(path: &std::path::Path) -> PathBuf {
    path.with_file_name(format!("{}_sticks.svg", path.file_stem().map(|s| s.to_string_lossy()).unwrap_or_default()))
}

/// MuJoCo's ground truth at the end of a simulated run (before the final safe stop).
fn sim_truth<const NQ: usize, const NJ: usize>(truth: &SimTruth<NQ, NJ>, s: &RunSummary<NJ>) -> String {
    let t = truth.borrow();
    let (min_z, q) = (t.min_z, t.q);
    let dt = s.t_end - s.t_start;
    let (steps, limp) = t.steps.step_stats(s.t_end - 5.0);
    format!(
        "MuJoCo truth at the end of the run: x {:.3} m (mean speed {:.3} m/s), hip z {:.3} m (lowest {:.3} m{}), pitch {:+.3} rad\n\
         steps over the last 5 s: left {:.3} m, right {:.3} m, mean |difference of consecutive steps| {:.3} m",
        q[0],
        if dt > 0.0 { q[0] / dt } else { 0.0 },
        q[1],
        min_z,
        if min_z < 0.5 { ": fell" } else { "" },
        q[2],
        steps[0],
        steps[1],
        limp
    )
}

/// Drive the simulated robot (either clock): log, record MuJoCo's truth; returns the run's
/// summary and the contact-and-truth text for it.
#[allow(clippy::too_many_arguments)]
fn drive_sim<C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    a: &RunArgs,
    mut d: Driver<MujocoRobot<NQ, NJ>, C, P, NQ, NJ, NX, NU>,
    model: &Model,
    log: Option<LogHandle>,
    stop: &AtomicBool,
    truth: &SimTruth<NQ, NJ>,
    contact: String,
) -> Result<(RunSummary<NJ>, Option<String>), String>
where
    C: Clock,
    P: Planner<NX, NU>,
{
    let mut contacts = None;
    if let Some(h) = log {
        contacts = Some(ContactLog::attach(&h, model).map_err(|e| format!("log: {e}"))?);
        d = d.with_log(h).map_err(|e| e.to_string())?;
    }
    let (s, _) = drive(d, a.duration, stop, sim_extra(contacts, truth.clone()))?;
    let text = format!("{contact}\n{}", sim_truth(truth, &s));
    Ok((s, Some(text)))
}

#[allow(clippy::type_complexity)]
fn drive<R, C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    mut d: Driver<R, C, P, NQ, NJ, NX, NU>,
    duration: f64,
    stop: &AtomicBool,
    mut extra: impl FnMut(&mut Driver<R, C, P, NQ, NJ, NX, NU>, &CycleRecord<NQ, NJ, NX>),
) -> Result<(RunSummary<NJ>, Driver<R, C, P, NQ, NJ, NX, NU>), String>
where
    R: Robot<NJ>,
    C: Clock,
    P: Planner<NX, NU>,
{
    let mut status = Status::new();
    let mut log_failure = None;
    let s = d
        .run(duration, Some(stop), |d, rec| {
            extra(d, rec);
            status.update(d, rec, false);
            // A log that can no longer be written (a full disk) ends the run now, not at its end.
            log_failure = d.log().and_then(|l| l.failure()).map(|f| format!("t = {:.3} s: {f}", rec.t));
            log_failure.is_none()
        })
        .map_err(|e| e.to_string())?;
    // End in order: damping-only safe stop, then the motors off.
    if let Err(e) = d.stop_safely() {
        eprintln!("\nsafe stop: {e}");
    }
    if let Some(f) = log_failure {
        return Err(format!("the log could not be written ({f}); the robot was stopped safely"));
    }
    Ok((s, d))
}

/// Largest commanded speed (m/s, either direction) seen to walk in MuJoCo with the heuristic
/// reference (2026-12-13: 2.0 m/s commanded walked, 1.6 m/s mean over the run; 3.0 fell).
const MEASURED_SPEED_LIMIT: f64 = 2.0;
/// Fastest speed accepted at all (m/s).
const MAX_SPEED: f64 = 5.0;
/// Longest run (s).
const MAX_DURATION: f64 = 86_400.0;

/// `value` within [lo, hi] (and finite), or an error naming the option and its range.
fn in_range(option: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!("--{option} {value}: must be in [{lo}, {hi}]{unit}"))
    }
}

/// Every option's range (also in `--help`), checked before any work.
fn check_options(a: &RunArgs) -> Result<(), String> {
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= MAX_DURATION) {
        return Err(format!("--duration {}: must be in (0, {MAX_DURATION}] s", a.duration));
    }
    in_range("speed", a.speed, -MAX_SPEED, MAX_SPEED, " m/s")?;
    in_range("horizon", a.horizon, 0.05, 5.0, " s")?;
    in_range("stand-time", a.stand_time, 0.0, MAX_DURATION, " s")?;
    in_range("step-time", a.step_time, 0.0, MAX_DURATION, " s")?;
    if let Some(s) = a.step_duration {
        in_range("step-duration", s, 0.1, 2.0, " s")?;
    }
    in_range("ramp-time", a.ramp_time, 0.0, MAX_DURATION, " s")?;
    in_range("blend-steps", a.blend_steps, 0.0, 100.0, "")?;
    if let Some(s) = a.half_split {
        in_range("half-split", s, 0.0, 0.4, " m")?;
    }
    if let Some(rho) = a.rho {
        if !(rho.is_finite() && rho > 0.0 && rho <= 1e6) {
            return Err(format!("--rho {rho}: must be in (0, 1e6]"));
        }
    }
    if !(1..=1_000_000).contains(&a.log_every) {
        return Err(format!("--log-every {}: must be in [1, 1000000]", a.log_every));
    }
    if !(0..=99).contains(&a.rt_priority) {
        return Err(format!("--rt-priority {}: must be in [0, 99]", a.rt_priority));
    }
    if a.speed.abs() > MEASURED_SPEED_LIMIT {
        eprintln!(
            "warning: --speed {} m/s is beyond what was measured to work (the heuristic reference walks at a {MEASURED_SPEED_LIMIT} m/s command in MuJoCo and falls at 3 m/s; the gait library ends at its fastest gait)",
            a.speed
        );
    }
    #[cfg(feature = "live")]
    if let Some(addr) = &a.live {
        hw_driver::log::live::parse_addr(addr).map_err(|e| format!("--live {e}"))?;
    }
    // Outputs: found unwritable now, not after the run.
    for p in [&a.log, &a.summary_json].into_iter().flatten() {
        models::files::check_output(p)?;
    }
    if let Some(p) = &a.plot {
        models::files::check_output(p)?;
        models::files::check_output(&sticks_path(p))?;
    }
    Ok(())
}

#[cfg(feature = "live")]
type LiveServer = hw_driver::log::live::LiveServer;
#[cfg(not(feature = "live"))]
type LiveServer = std::convert::Infallible;

/// The live view's server on `addr`, if asked for.
fn start_live(addr: Option<&str>) -> Result<Option<LiveServer>, String> {
    let Some(addr) = addr else { return Ok(None) };
    #[cfg(feature = "live")]
    {
        use hw_driver::log::live;
        let (host, port) = live::parse_addr(addr).map_err(|e| format!("--live {e}"))?;
        let server = live::LiveServer::start(&host, port).map_err(|e| format!("--live: {e}"))?;
        eprintln!("live: Foxglove WebSocket at {} (Foxglove: Open connection, Foxglove WebSocket)", server.url());
        Ok(Some(server))
    }
    #[cfg(not(feature = "live"))]
    Err(format!("--live {addr}: this amber was built without the `live` feature (cargo build --features live)"))
}

/// The log writer: to `--log`'s file, and to the live view.
fn open_log(a: &RunArgs, live: Option<&LiveServer>) -> Result<Option<McapLogger>, String> {
    match (live, &a.log) {
        #[cfg(feature = "live")]
        (Some(server), path) => {
            McapLogger::with_live(path.as_deref(), Default::default(), server).map(Some).map_err(|e| e.to_string())
        }
        #[cfg(not(feature = "live"))]
        (Some(never), _) => match *never {},
        (None, Some(p)) => McapLogger::create(p).map(Some).map_err(|e| e.to_string()),
        (None, None) => Ok(None),
    }
}

/// `amber run`: the exit status of the run's outcome (see [`crate::cmd::outcome`]).
pub fn run(a: RunArgs) -> Result<i32, String> {
    check_options(&a)?;
    let stop = hw_driver::log::signal::install_stop_handler();
    let model = a.model.load_running("run")?;
    if a.robot == "sim" {
        with_running_sizes!(model, run_sim(&a, &model, stop))
    } else if let Some(addr) = a.robot.strip_prefix("udp://") {
        with_running_sizes!(model, run_udp(&a, &model, addr, stop))
    } else {
        Err(format!("--robot {}: expected sim or udp://HOST:PORT", a.robot))
    }
}

/// What every run is made of before its robot: the robot's settings, the MPC, the driver's
/// configuration and the log.
struct RunParts<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize> {
    setup: RobotSetup,
    cfg: DriverConfig<NJ>,
    /// Kept alive for the run (the live view's server).
    _live: Option<LiveServer>,
    logger: Option<McapLogger>,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    RunParts<NQ, NJ, NX, NU, NA, NS>
{
    /// The parts and the MPC.
    fn new(a: &RunArgs, model: &Model) -> Result<(Self, Mpc<NQ, NJ, NX, NU, NA, NS>), String> {
        let robot = a.model.settings(model)?;
        let setup = RobotSetup {
            half_split: a.half_split.unwrap_or(robot.foot_split),
            step_duration: a.step_duration.unwrap_or(robot.heuristic_step),
            robot,
        };
        let (mpc, gait_step) = build_mpc(a, model, &setup)?;
        let [kp, kd] = setup.robot.tracking_pd;
        let [hold_kp, hold_kd] = setup.robot.hold_pd;
        let realtime = a.realtime || a.robot != "sim";
        let cfg = DriverConfig {
            mode_changes: mode_changes(a, &setup, gait_step),
            log_every: a.log_every,
            controller: hw_driver::control::ControllerConfig {
                riccati_feedback: a.riccati,
                kp,
                kd,
                hold_kp,
                hold_kd,
                ..Default::default()
            },
            contact: a.contacts.detector(),
            // Real-time policies (with --rt-priority): the control thread (this one) at
            // SCHED_FIFO `rt_priority` with the memory locked, set by the driver at its start;
            // the MPC thread and its SQP workers 10 below. Refused (no permission): the normal
            // policy, said so.
            realtime: (realtime && a.rt_priority != 0)
                .then(|| hw_driver::realtime::RealtimeConfig::fifo(a.rt_priority)),
            ..Default::default()
        };
        let live = start_live(a.live.as_deref())?;
        let logger = open_log(a, live.as_ref())?;
        eprintln!(
            "amber run: {}, {:?} reference, horizon {} s, mode {:?}, speed {} m/s, robot {}{}",
            model.name,
            a.reference,
            a.horizon,
            a.mode,
            a.speed,
            a.robot,
            if a.robot == "sim" && !a.realtime { " (lock-step)" } else { " (real time)" }
        );
        Ok((RunParts { setup, cfg, _live: live, logger }, mpc))
    }

    fn handle(&self) -> Option<LogHandle> {
        self.logger.as_ref().map(|l| l.handle())
    }

    /// The MPC in its own thread, at the policy of `--rt-priority` (10 below the control thread's).
    fn spawn_mpc(
        a: &RunArgs,
        cfg: &DriverConfig<NJ>,
        mpc: Mpc<NQ, NJ, NX, NU, NA, NS>,
    ) -> ThreadedPlanner<NQ, NJ, NX, NU, NA, NS> {
        if cfg.realtime.is_none() {
            return ThreadedPlanner::spawn(mpc, Some(100.0));
        }
        let mpc_policy = hw_driver::realtime::RealtimeConfig::thread(Some((a.rt_priority - 10).max(1)));
        let (planner, status) = ThreadedPlanner::spawn_at(mpc, Some(100.0), &mpc_policy);
        eprintln!("MPC thread: {status}");
        planner
    }

    /// After the run: the log finished (whatever happened), the summary, the plots and the JSON
    /// summary; the exit status of the outcome.
    fn finish(
        mut self,
        a: &RunArgs,
        model: &Model,
        result: Result<(RunSummary<NJ>, Option<String>), String>,
        truth: &SimTruth<NQ, NJ>,
        pushes: &[Push],
    ) -> Result<i32, String> {
        let finished = self.logger.as_mut().map(|l| l.finish().map_err(|e| format!("log: {e}")));
        let (s, contact) = result?;
        print_summary(&s, contact);
        let fell_below = crate::cmd::outcome::fell_below(model);
        let outcome = Outcome::of(&s, truth.borrow().hip_range(), fell_below, hw_driver::log::signal::stop_signal());
        let written = outputs(a, model, truth, &s, pushes, &outcome);
        if let Some(done) = finished {
            let l = done?;
            match &a.log {
                Some(_) => eprintln!("log: {} messages ({} dropped) in {}", l.messages, l.dropped, l.path.display()),
                None => eprintln!("live: {} messages ({} dropped)", l.messages, l.dropped),
            }
        }
        written?;
        eprintln!("{}", outcome.describe());
        Ok(outcome.exit_status())
    }
}

/// `amber run --robot sim` for a robot of these sizes: MuJoCo, lock-step or in real time.
fn run_sim<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>(
    a: &RunArgs,
    model: &Model,
    stop: &AtomicBool,
) -> Result<i32, String> {
    let pushes = a.push.iter().map(|p| parse_push(p)).collect::<Result<Vec<Push>, _>>()?;
    let (parts, mpc) = RunParts::<NQ, NJ, NX, NU, NA, NS>::new(a, model)?;
    let truth = SimRecord::new("mujoco", &pushes);
    let handle = parts.handle();
    let result = (|| {
        let mcfg = a.model.mujoco_config(a.mjcf.as_deref(), model)?;
        let mut robot = MujocoRobot::<NQ, NJ>::with_sizes(mcfg).map_err(|e| e.to_string())?;
        hw_driver::backends::consistency::check_mjcf(robot.config(), model).map_err(|e| e.to_string())?;
        let r = &parts.setup;
        let q0 = hw_driver::campaign::controllers::standing_pose_n::<NQ>(
            model,
            r.half_split,
            r.robot.stand_height,
            r.robot.heuristic_knee,
        )?;
        robot.reset(&q0, &[0.0; NQ]).map_err(|e| e.to_string())?;
        for p in &pushes {
            robot.schedule_push(*p).map_err(|e| e.to_string())?;
        }
        let contact = robot.contact_params().to_string();
        let cfg = parts.cfg.clone();
        if a.realtime {
            let planner = RunParts::spawn_mpc(a, &cfg, mpc);
            let d = Driver::with_sizes(robot, WallClock::new(0.001, true), planner, model, cfg)
                .map_err(|e| e.to_string())?;
            drive_sim(a, d, model, handle.clone(), stop, &truth, contact)
        } else {
            let planner = SyncPlanner::new(mpc, 0.01);
            let d =
                Driver::with_sizes(robot, LockStepClock::new(0.001), planner, model, cfg).map_err(|e| e.to_string())?;
            drive_sim(a, d, model, handle.clone(), stop, &truth, contact)
        }
    })();
    parts.finish(a, model, result, &truth, &pushes)
}

/// `amber run --robot udp://HOST:PORT` for a robot of these sizes: a robot behind the UDP
/// protocol (of as many joints: another is refused by name), in real time (the estimator's view
/// of it in the summary and plots).
fn run_udp<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>(
    a: &RunArgs,
    model: &Model,
    addr: &str,
    stop: &AtomicBool,
) -> Result<i32, String> {
    if !a.push.is_empty() {
        return Err("--push needs --robot sim".into());
    }
    let addr = addr.parse().map_err(|e| format!("--robot {}: {e}", a.robot))?;
    let auth = match &a.robot_key {
        Some(p) => Some(hw_driver::net::AuthKey::from_file(p)?),
        None => None,
    };
    let (parts, mpc) = RunParts::<NQ, NJ, NX, NU, NA, NS>::new(a, model)?;
    let truth = SimRecord::new("estimator", &[]);
    let handle = parts.handle();
    let result = (|| {
        let robot =
            UdpRobot::<NJ>::connect_sized(UdpConfig { auth, ..UdpConfig::new(addr) }).map_err(|e| e.to_string())?;
        let planner = RunParts::spawn_mpc(a, &parts.cfg, mpc);
        let mut d = Driver::with_sizes(robot, WallClock::new(0.001, false), planner, model, parts.cfg.clone())
            .map_err(|e| e.to_string())?;
        if let Some(h) = handle.clone() {
            d = d.with_log(h).map_err(|e| e.to_string())?;
        }
        drive(d, a.duration, stop, udp_extra(truth.clone())).map(|(s, mut d)| {
            let _ = d.robot.disable();
            let l = d.robot.link_stats();
            eprintln!(
                "\nlink: {} states in order, {} lost, {} stale reads, largest state gap {:.2} ms",
                l.states,
                l.rx.lost,
                l.stale_reads,
                l.max_state_gap * 1e3
            );
            (s, None)
        })
    })();
    parts.finish(a, model, result, &truth, &[])
}
