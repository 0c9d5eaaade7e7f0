//! Shared set-up of the driver tests: the MuJoCo robot standing with its feet split, the MPC
//! (heuristic or HZD reference), the lock-step driver, and ground-truth bookkeeping.
#![allow(dead_code)]

use std::path::PathBuf;

use hw_driver::driver::{CycleRecord, Driver, DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::{MujocoConfig, MujocoRobot, Robot};
use models::gait::GaitLibrary;
use models::{Model, NQ};
use mpc_runtime::hzd::HzdReference;
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::settings::TerminalCost;
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

/// Hip height and half foot split of the standing start (as mpc-runtime's closed-loop test).
pub const HEIGHT: f64 = 0.82;
pub const HALF_SPLIT: f64 = 0.1;
/// Step duration of the heuristic gait (s).
pub const STEP: f64 = 0.35;

pub type SimDriver = Driver<MujocoRobot, LockStepClock, SyncPlanner>;

/// The standing start state (q, qdot = 0).
pub fn standing_q(model: &Model) -> [f64; NQ] {
    let joints = split_stance(model, HALF_SPLIT, HEIGHT).expect("reachable stance");
    let x0 = nominal_stance(model, 0.5, 0.0);
    let mut q = [0.0; NQ];
    q.copy_from_slice(&x0[..NQ]);
    q[1] = HEIGHT;
    q[3..7].copy_from_slice(&joints);
    q
}

pub fn gait_path() -> PathBuf {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../gaits/amber3m.json"));
    std::env::var("AMBER_GAITS").map(PathBuf::from).unwrap_or(p)
}

/// The MPC with the heuristic reference (rho = 1), starting in `Stand`.
pub fn heuristic_mpc(model: &Model, horizon: f64) -> Mpc {
    let joints = split_stance(model, HALF_SPLIT, HEIGHT).expect("reachable stance");
    let reference = HeuristicReference::for_model(model, 0.0).with_posture(joints, HEIGHT);
    let settings = MpcSettings { horizon, ..Default::default() };
    let schedule = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
    Mpc::new(model, settings, Box::new(reference), schedule).expect("valid settings")
}

/// The MPC with the HZD reference of the library at `speed` (rho = `HZD_RHO`; the heuristic reference
/// for standing and stepping in place), starting in `Stand`. `None` when the library is absent.
pub fn hzd_mpc(model: &Model, horizon: f64, speed: f64) -> Option<(Mpc, f64)> {
    hzd_mpc_with(model, horizon, speed, |_| {})
}

/// [`hzd_mpc`] with its settings changed by `edit`.
pub fn hzd_mpc_with(
    model: &Model,
    horizon: f64,
    speed: f64,
    edit: impl FnOnce(&mut MpcSettings),
) -> Option<(Mpc, f64)> {
    let path = gait_path();
    if !path.exists() {
        return None;
    }
    let lib = GaitLibrary::load(&path, model).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let joints = split_stance(model, HALF_SPLIT, HEIGHT).expect("reachable stance");
    let fallback = HeuristicReference::for_model(model, 0.0).with_posture(joints, HEIGHT);
    let reference = <HzdReference>::new(model, lib, speed, Box::new(fallback)).expect("gait for the speed");
    let step = reference.gait().step_duration;
    let mut settings = MpcSettings {
        horizon,
        terminal: TerminalCost::Lqr { rho: mpc_runtime::settings::HZD_RHO },
        ..Default::default()
    };
    edit(&mut settings);
    let schedule = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
    Some((Mpc::new(model, settings, Box::new(reference), schedule).expect("valid settings"), step))
}

/// The MuJoCo robot (the MJCF as shipped) standing in the start pose, at rest.
pub fn robot(model: &Model, cfg: MujocoConfig) -> MujocoRobot {
    let mut r = MujocoRobot::new(cfg).expect("MuJoCo robot");
    r.reset(&standing_q(model), &[0.0; NQ]).expect("start state");
    r
}

/// A lock-step driver of `mpc` on the robot, MPC every 10 ms.
pub fn driver(model: &Model, robot: MujocoRobot, mpc: Mpc, cfg: DriverConfig) -> SimDriver {
    Driver::new(robot, LockStepClock::new(0.001), SyncPlanner::new(mpc, 0.01), model, cfg).expect("driver")
}

/// Error statistics of one quantity.
#[derive(Clone, Copy, Debug, Default)]
pub struct ErrStat {
    pub n: usize,
    pub sum_sq: f64,
    pub max: f64,
}

impl ErrStat {
    pub fn add(&mut self, e: f64) {
        self.n += 1;
        self.sum_sq += e * e;
        self.max = self.max.max(e.abs());
    }
    pub fn rms(&self) -> f64 {
        if self.n == 0 {
            0.0
        } else {
            (self.sum_sq / self.n as f64).sqrt()
        }
    }
}

/// Ground truth of a closed-loop run, recorded by the hook.
#[derive(Clone, Debug, Default)]
pub struct Truth {
    /// (t, x, z, pitch) every 10 ms.
    pub trace: Vec<(f64, f64, f64, f64)>,
    /// Estimation errors (x, z, xdot, zdot) in the recorded windows.
    pub err: [ErrStat; 4],
    /// Time of a fall (hip below 0.5 m or |pitch| > 1 rad).
    pub fell_at: Option<f64>,
    /// Touchdowns (t, foot) seen by MuJoCo's contacts.
    pub touchdowns: Vec<(f64, usize)>,
    pub last_contact: [bool; 2],
    /// Largest |joint speed| (rad/s).
    pub max_joint_speed: f64,
    /// Cycles whose requested torque exceeded the limit: (t, largest |requested|).
    pub over_limit: Vec<(f64, f64)>,
    /// Sliding of feet in contact: total |dx| (m) per foot, and the (t, foot, dx) of the last
    /// cycle with |dx| > 0.5 mm.
    pub slip: [f64; 2],
    pub big_slips: Vec<(f64, usize, f64)>,
    last_feet: Option<[[f64; 2]; 2]>,
    /// x estimation error at the start and at the end of the error window.
    pub x_err_window: Option<(f64, f64)>,
}

impl Truth {
    /// Record one cycle; estimation errors are accumulated when `t` is in `[from, to)`.
    pub fn record(&mut self, r: &MujocoRobot, rec: &CycleRecord, err_window: (f64, f64)) -> bool {
        let (q, v) = (r.q(), r.qdot());
        let t = rec.t;
        if rec.k.is_multiple_of(10) {
            self.trace.push((t, q[0], q[1], q[2]));
        }
        if let Some(e) = rec.estimate {
            if t >= err_window.0 && t < err_window.1 {
                let ex = e.q[0] - q[0];
                self.x_err_window.get_or_insert((ex, ex)).1 = ex;
                self.err[0].add(e.q[0] - q[0]);
                self.err[1].add(e.q[1] - q[1]);
                self.err[2].add(e.qdot[0] - v[0]);
                self.err[3].add(e.qdot[1] - v[1]);
            }
        }
        let c = r.foot_in_contact();
        let feet = r.foot_positions();
        if let Some(last) = self.last_feet {
            for f in 0..2 {
                if c[f] && self.last_contact[f] {
                    let dx = feet[f][0] - last[f][0];
                    self.slip[f] += dx.abs();
                    if dx.abs() > 5e-4 {
                        self.big_slips.push((t, f, dx));
                    }
                }
            }
        }
        self.last_feet = Some(feet);
        for f in 0..2 {
            if c[f] && !self.last_contact[f] {
                self.touchdowns.push((t, f));
            }
        }
        self.last_contact = c;
        if let Some(c) = rec.control {
            let m = c.requested.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if m > 100.0 {
                self.over_limit.push((t, m));
                if std::env::var("OVER_LIMIT_DETAIL").is_ok() && m > 500.0 {
                    eprintln!(
                        "    t {t:.3} requested {:?} = ff {:?} + pd {:?} + fc {:?}; plan seq {} age {:?}; source {:?}",
                        c.requested.map(|v| v.round()),
                        c.feedforward.map(|v| v.round()),
                        c.pd.map(|v| v.round()),
                        c.friction.map(|v| v.round()),
                        rec.plan_seq,
                        rec.plan_age,
                        rec.source
                    );
                }
            }
        }
        for j in 3..7 {
            self.max_joint_speed = self.max_joint_speed.max(v[j].abs());
        }
        if self.fell_at.is_none() && (q[1] < 0.5 || q[2].abs() > 1.0) {
            self.fell_at = Some(t);
            return false;
        }
        true
    }

    /// Base x at time t (nearest recorded sample at or after t).
    pub fn x_at(&self, t: f64) -> f64 {
        self.trace.iter().find(|s| s.0 >= t - 1e-9).or(self.trace.last()).map(|s| s.1).unwrap_or(f64::NAN)
    }

    /// Mean forward speed over [a, b].
    pub fn speed(&self, a: f64, b: f64) -> f64 {
        (self.x_at(b) - self.x_at(a)) / (b - a)
    }
}

/// The contact parameters in force, for the test output.
pub fn contact_line(r: &MujocoRobot) -> String {
    r.contact_params().to_string()
}

/// Is the robot enabled?
pub fn enabled(r: &MujocoRobot) -> bool {
    r.mode() == hw_driver::RobotMode::Enabled
}

/// Why a real-time run failed, whether only a stall of the machine (a gap in the states or in
/// the control loop's schedule that no code of ours causes) ended it, and the host's steal time
/// over the run ([`Steal::report`]).
#[derive(Debug)]
pub struct Failure {
    pub why: String,
    pub stall: bool,
    pub steal: String,
}

/// Panic with why a real-time run failed, saying when a stall of the machine ended it and how
/// much time the host took from the virtual machine's CPUs meanwhile (measured on this 2-core
/// VM: stalls of 9-21 ms with a CPU that had no event at all, not even its timer tick, and
/// 1-30 % steal in the runs that failed). Real-time runs belong to `make test-realtime`, on an
/// idle machine and host.
pub fn check_real_time_run(r: Result<(), Failure>) {
    if let Err(f) = r {
        let stall = if f.stall { " (a stall of the machine: is it idle?)" } else { "" };
        panic!("{}{stall}; {}", f.why, f.steal);
    }
}

/// `CLOCK_MONOTONIC` (s): the clock of the kernel's scheduler trace with `trace_clock` `mono`,
/// so that the gaps below can be looked up there.
pub fn mono() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a valid out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// When a thread's cycles ran (monotonic s; preallocated, no allocation while recording): the
/// largest gaps between them tell which thread was late, and when.
pub struct Timeline {
    pub name: &'static str,
    pub at: Vec<f64>,
}

impl Timeline {
    pub fn new(name: &'static str, capacity: usize) -> Self {
        Timeline { name, at: Vec::with_capacity(capacity) }
    }

    pub fn mark(&mut self) {
        if self.at.len() < self.at.capacity() {
            self.at.push(mono());
        }
    }

    /// The `n` largest gaps between consecutive marks: (start, length), longest first.
    pub fn largest_gaps(&self, n: usize) -> Vec<(f64, f64)> {
        let mut g: Vec<(f64, f64)> = self.at.windows(2).map(|w| (w[0], w[1] - w[0])).collect();
        g.sort_by(|a, b| b.1.total_cmp(&a.1));
        g.truncate(n);
        g
    }

    /// Gaps longer than `min` (s).
    pub fn gaps_over(&self, min: f64) -> usize {
        self.at.windows(2).filter(|w| w[1] - w[0] > min).count()
    }

    /// "name: N marks, largest gaps 19.6 ms at +5.321 s (mono 1234.567890), ..." (times after
    /// `t0`, monotonic).
    pub fn report(&self, t0: f64, n: usize) -> String {
        let gaps: Vec<String> = self
            .largest_gaps(n)
            .iter()
            .map(|(s, l)| format!("{:.2} ms at +{:.3} s (mono {s:.6})", l * 1e3, s - t0))
            .collect();
        format!(
            "{}: {} marks, {} gaps over 5 ms; largest {}",
            self.name,
            self.at.len(),
            self.gaps_over(0.005),
            gaps.join(", ")
        )
    }
}

/// The MPC thread's policy in the real-time runs: SCHED_FIFO 10, below the control thread's 20;
/// `AMBER_RT_MPC=normal` (or a priority) to measure another.
pub fn mpc_policy() -> hw_driver::realtime::RealtimeConfig {
    let priority = match std::env::var("AMBER_RT_MPC").ok().as_deref() {
        Some("normal") => None,
        Some(p) => Some(p.parse().expect("AMBER_RT_MPC: normal or a priority")),
        None => Some(10),
    };
    hw_driver::realtime::RealtimeConfig::thread(priority)
}

/// The control thread's policy in the real-time runs: SCHED_FIFO 20, memory locked;
/// `AMBER_RT_IDLE_POLL=1` also keeps the CPUs polling when idle (no difference measured on this
/// VM, where the host's steal dominated).
pub fn control_policy() -> hw_driver::realtime::RealtimeConfig {
    let poll = std::env::var("AMBER_RT_IDLE_POLL").is_ok_and(|v| v == "1");
    hw_driver::realtime::RealtimeConfig { cpu_latency_zero: poll, ..hw_driver::realtime::RealtimeConfig::fifo(20) }
}

/// Steal time of the virtual machine's CPUs (`/proc/stat`, all CPUs): time the host ran
/// something else while a CPU of this machine had work. A real-time run's stalls on this VM
/// came with it (scripts/sched_gaps.py: a CPU with no event, not even its timer tick, for 9-20
/// ms); the runs report it, so that a failure the host caused is told from one of the loop.
#[derive(Clone, Copy, Debug)]
pub struct Steal {
    ticks: u64,
    at: f64,
}

impl Steal {
    pub fn now() -> Self {
        let ticks = std::fs::read_to_string("/proc/stat")
            .ok()
            .and_then(|s| s.lines().next().and_then(|l| l.split_whitespace().nth(8)).and_then(|v| v.parse().ok()))
            .unwrap_or(0);
        Steal { ticks, at: mono() }
    }

    /// Steal since `self` (s, summed over the CPUs; USER_HZ = 100 ticks a second) and its share
    /// of the CPUs' time.
    pub fn since(&self) -> (f64, f64) {
        let now = Steal::now();
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) as f64;
        let s = now.ticks.saturating_sub(self.ticks) as f64 / 100.0;
        (s, s / ((now.at - self.at) * cpus).max(1e-9))
    }

    /// "host steal 0.31 s (5.2 % of the CPUs' time)".
    pub fn report(&self) -> String {
        let (s, f) = self.since();
        format!("host steal {s:.2} s ({:.1} % of the CPUs' time)", 100.0 * f)
    }
}
