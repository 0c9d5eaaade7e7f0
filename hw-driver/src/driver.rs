//! The driver loop (Fig. 3): estimator -> MPC -> low-level controller -> safety layer -> robot,
//! one loop generic over the [`Robot`] (MuJoCo, the real robot over UDP), the [`Clock`] and the
//! [`Planner`], so that the same code runs the simulator and the hardware.
//!
//! Two ways to run:
//! - **Lock-step** ([`LockStepClock`] + [`SyncPlanner`]): simulated time only. Each cycle the
//!   robot advances one control period (MuJoCo: one step), and the MPC is solved synchronously
//!   every `mpc_period` (10 ms) of robot time, inside the loop. Deterministic and reproducible,
//!   and faster than real time whenever the solver is.
//! - **Wall clock** ([`WallClock`] + [`ThreadedPlanner`]): real time. The control loop runs at
//!   1 kHz on absolute deadlines (or paced by the robot's own ticks, for a networked robot),
//!   the MPC runs in its own thread (`mpc_runtime::runner::MpcThread`, >= 100 Hz). The two share
//!   only the latest estimated state (posted by the control loop) and the latest plan (published
//!   by the MPC thread). Jitter and deadline misses are measured ([`TimingStats`]).
//!
//! The estimator runs in the control thread at the control rate, before the controller, and
//! its estimate is what the MPC is given. All times in the loop are robot time (the sensor
//! sample's stamp): plans are made for and interpolated at robot time.
//!
//! One cycle ([`Driver::cycle`]):
//! 1. read the freshest sample (a stale one, or [`RobotError::StaleState`], counts towards comm
//!    loss); 2. estimate with the scheduled contact of the latest plan; 3. apply due mode changes,
//!    post the estimate to the planner (lock-step: solve when due); 4. the safety layer decides
//!    the torque source (track, hold, damping, off); 5. the controller computes it; 6. the safety
//!    layer limits it; 7. write (or disable); 8. log; 9. `robot.wait_next_cycle()` and
//!    `clock.tick()`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use models::{Model, NB};
use models::{NJ as AMBER_NJ, NQ as AMBER_NQ, NU as AMBER_NU, NX as AMBER_NX};
use mpc_runtime::runner::MpcCommand;
use mpc_runtime::{ContactEvent, Mode, Plan};

pub use crate::clock::{Clock, LockStepClock, TimingStats, WallClock};
pub use crate::planner::{Planner, PlannerSummary, SyncPlanner, ThreadedPlanner};

use crate::contact::{ContactDetector, ContactDetectorConfig, ContactStats};
use crate::control::{ControlOutput, ControllerConfig, LowLevelController};
use crate::error::RobotError;
use crate::estimator::{Estimate, Estimator, EstimatorConfig};
use crate::imu_calibration::{ImuCalibration, ImuCalibrationConfig};
use crate::log::driver::{CycleEntry, DriverEntry, DriverEvent, DriverLog};
use crate::log::LogHandle;
use crate::realtime::{CpuLatencyGuard, RealtimeConfig, RealtimeStatus};
use crate::robot::{Robot, RobotMode, SensorSample};
use crate::safety::{
    Candidate, SafetyConfig, SafetyFault, SafetyInput, SafetyLayer, SafetyOutput, SafetyState, TorqueSource,
};

/// Set-up of the [`Driver`] of a robot of `NJ` joints.
#[derive(Clone, Debug)]
pub struct DriverConfig<const NJ: usize = AMBER_NJ> {
    /// The low-level controller.
    pub controller: ControllerConfig<NJ>,
    /// The estimator.
    pub estimator: EstimatorConfig,
    /// The safety layer; `None` = [`SafetyConfig::from_model`].
    pub safety: Option<SafetyConfig<NJ>>,
    /// World x of the base at the start (the estimator's origin).
    pub initial_x: f64,
    /// Mode changes (seconds after the run's first sample, mode), in time order: a robot whose
    /// measurement clock does not start at 0 gets them at the same moments of the run.
    pub mode_changes: Vec<(f64, Mode)>,
    /// Log every n-th control cycle's state, estimate and torques (plans and MPC statistics:
    /// every new plan; events: all).
    pub log_every: u64,
    /// How long to wait for the first plan before enabling (wall).
    pub first_plan_timeout: Duration,
    /// Contact detection (the default): the estimator takes the detected contact and the planner
    /// is told of early and late touchdowns ([`crate::contact`]); `None` = the plan's contact, as
    /// scheduled (the paper's fixed clock). Measured on `amber eval robust` (200 randomized
    /// plants, MPC + HZD 0.5 s, README): with detection and the outer speed loop more trials
    /// survive than on the fixed clock, the +40 N push on the shipped MJCF included.
    pub contact: Option<ContactDetectorConfig>,
    /// [`Driver::run`] ends this long (s) after communication with the robot was lost (at
    /// least the safety layer's torque-off time; [`COMM_LOST_RUN_END`]); `None`: it runs on,
    /// waiting for the link to come back.
    pub end_on_comm_loss: Option<f64>,
    /// The IMU's pitch offset and rate bias, calibrated while standing still on flat ground
    /// ([`crate::imu_calibration`]); `None`: the IMU as it reads.
    pub imu_calibration: Option<ImuCalibrationConfig>,
    /// The control thread's real-time policy, applied at the start on the thread that runs the
    /// loop, on the wall clock only (a lock-step run has no deadlines); what it got is in
    /// [`RunSummary::realtime`] and the log's events. `None`: the thread's policy as it is.
    pub realtime: Option<RealtimeConfig>,
}

impl<const NJ: usize> Default for DriverConfig<NJ> {
    fn default() -> Self {
        DriverConfig {
            controller: ControllerConfig::default(),
            estimator: EstimatorConfig::default(),
            safety: None,
            initial_x: 0.0,
            mode_changes: Vec::new(),
            log_every: 1,
            first_plan_timeout: Duration::from_secs(5),
            contact: Some(ContactDetectorConfig::default()),
            end_on_comm_loss: Some(COMM_LOST_RUN_END),
            imu_calibration: Some(ImuCalibrationConfig::default()),
            realtime: None,
        }
    }
}

/// Why the driver could not go on.
#[derive(Clone, Debug, PartialEq)]
pub enum DriverError {
    /// A configuration value is invalid.
    Config(String),
    /// The robot cannot run any more (e.g. the simulation diverged), or would not enable.
    Robot(RobotError),
    /// No first plan within the timeout.
    NoPlan(String),
    /// No state sample to start from.
    NoState(String),
}

impl std::fmt::Display for DriverError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DriverError::Config(s) => write!(f, "driver configuration: {s}"),
            DriverError::Robot(e) => write!(f, "robot: {e}"),
            DriverError::NoPlan(s) => write!(f, "no plan: {s}"),
            DriverError::NoState(s) => write!(f, "no state: {s}"),
        }
    }
}

impl std::error::Error for DriverError {}

/// What happened in one control cycle (a robot of `NQ` coordinates, `NJ` joints, `NX` states).
#[derive(Clone, Copy, Debug)]
pub struct CycleRecord<const NQ: usize = AMBER_NQ, const NJ: usize = AMBER_NJ, const NX: usize = AMBER_NX> {
    /// Cycle number.
    pub k: u64,
    /// Robot time of the cycle (the sample's stamp, or the last one's when stale).
    pub t: f64,
    /// Loop clock time (s since start).
    pub clock: f64,
    /// The sample used (None when no fresh sample was readable).
    pub sample: Option<SensorSample<NJ>>,
    /// True when the sample is new since the last cycle.
    pub fresh: bool,
    /// The estimate.
    pub estimate: Option<Estimate<NQ, NX>>,
    /// The plan's sequence number (0 = none).
    pub plan_seq: u64,
    /// The plan's age at this cycle (s).
    pub plan_age: Option<f64>,
    /// The controller's torques, when computed.
    pub control: Option<ControlOutput<NJ>>,
    /// What the torque was computed as.
    pub source: TorqueSource,
    /// What the safety layer let through.
    pub output: SafetyOutput<NJ>,
    /// The safety state after the cycle.
    pub safety: SafetyState,
}

/// How [`RunSummary::stopped`] begins when [`Driver::run`] ended because the robot was lost.
pub const COMM_LOST_STOP: &str = "communication with the robot lost";
/// [`Driver::run`] ends the run when no fresh state arrived for this long (s; at least the
/// safety layer's torque-off time).
pub const COMM_LOST_RUN_END: f64 = 0.1;

/// Summary of a run (a robot of `NJ` joints).
#[derive(Clone, Debug)]
pub struct RunSummary<const NJ: usize = AMBER_NJ> {
    /// Control cycles run.
    pub cycles: u64,
    /// Robot time at the start and at the end (s).
    pub t_start: f64,
    /// See `t_start`.
    pub t_end: f64,
    /// Wall time of the run (s).
    pub wall: f64,
    /// Planner statistics.
    pub planner: PlannerSummary,
    /// Loop timing.
    pub timing: TimingStats,
    /// Largest |torque| written, per joint (N m).
    pub peak_torque: [f64; NJ],
    /// Largest |torque| the controller requested, per joint (before any limiting).
    pub peak_requested: [f64; NJ],
    /// Cycles saturated at the final stage, per joint.
    pub saturated_cycles: [u64; NJ],
    /// Faults latched (time, fault).
    pub faults: Vec<(f64, SafetyFault)>,
    /// The safety state at the end.
    pub final_state: Option<SafetyState>,
    /// Cycles without a fresh sample.
    pub stale_cycles: u64,
    /// Cycles whose freshest state was older than the comm timeout.
    pub comm_lost_cycles: u64,
    /// Cycles in hold / safe stop.
    pub hold_cycles: u64,
    /// See `hold_cycles`.
    pub stop_cycles: u64,
    /// Joint-cycles in a joint position soft zone (summed over the joints).
    pub soft_limit_cycles: u64,
    /// Joint-cycles above a joint speed limit (summed over the joints).
    pub speed_limit_cycles: u64,
    /// Why the run ended early, if it did.
    pub stopped: Option<String>,
    /// The control thread's real-time policy ([`DriverConfig::realtime`]), when one was asked for.
    pub realtime: Option<RealtimeStatus>,
}

// By hand: `[T; NJ]` has no `Default` for a generic length.
impl<const NJ: usize> Default for RunSummary<NJ> {
    fn default() -> Self {
        RunSummary {
            cycles: 0,
            t_start: 0.0,
            t_end: 0.0,
            wall: 0.0,
            planner: PlannerSummary::default(),
            timing: TimingStats::default(),
            peak_torque: [0.0; NJ],
            peak_requested: [0.0; NJ],
            saturated_cycles: [0; NJ],
            faults: Vec::new(),
            final_state: None,
            stale_cycles: 0,
            comm_lost_cycles: 0,
            hold_cycles: 0,
            stop_cycles: 0,
            soft_limit_cycles: 0,
            speed_limit_cycles: 0,
            stopped: None,
            realtime: None,
        }
    }
}

impl<const NJ: usize> RunSummary<NJ> {
    /// MPC solves per second of robot time.
    pub fn mpc_rate(&self) -> f64 {
        let d = self.t_end - self.t_start;
        if d > 0.0 {
            self.planner.solves as f64 / d
        } else {
            0.0
        }
    }

    /// Largest of `peak_torque`.
    pub fn max_torque(&self) -> f64 {
        self.peak_torque.iter().copied().fold(0.0, f64::max)
    }

    /// One line on the planner: solves, rate, failures, solve times, SQP iterations.
    pub fn planner_line(&self) -> String {
        let p = &self.planner;
        format!(
            "{} solves ({:.1} Hz), {} failures, solve mean {:.2} ms max {:.2} ms, {:.2} SQP iterations",
            p.solves,
            self.mpc_rate(),
            p.failures,
            p.mean_solve_time * 1e3,
            p.max_solve_time * 1e3,
            p.mean_iterations
        )
    }
}

/// The driver: one loop over any robot, clock and planner, for a robot of `NQ` coordinates, `NJ`
/// joints, `NX` states and `NU` inputs (AMBER-3M's by default). See the module doc.
pub struct Driver<
    R: Robot<NJ>,
    C: Clock,
    P: Planner<NX, NU>,
    const NQ: usize = AMBER_NQ,
    const NJ: usize = AMBER_NJ,
    const NX: usize = AMBER_NX,
    const NU: usize = AMBER_NU,
> {
    /// The robot.
    pub robot: R,
    /// The clock.
    pub clock: C,
    /// The planner.
    pub planner: P,
    controller: LowLevelController<NQ, NJ, NX, NU>,
    estimator: Estimator<NQ, NJ, NX>,
    detector: Option<ContactDetector<NQ, NJ>>,
    imu: Option<ImuCalibration<NQ, NJ>>,
    /// The torques applied in the last cycle (the detector's eq. 12).
    applied: [f64; NJ],
    safety: SafetyLayer<NJ>,
    cfg: DriverConfig<NJ>,
    log: Option<LogHandle>,
    /// The driver's own records, built and encoded on the log writer's thread.
    dlog: Option<DriverLog<NQ, NJ, NX, NU>>,
    next_change: usize,
    k: u64,
    last_stamp: Option<f64>,
    last_fresh_clock: Option<f64>,
    last_t: f64,
    last_sample: Option<SensorSample<NJ>>,
    last_plan_seq: u64,
    disabled_by_safety: bool,
    started: Option<(f64, Instant)>,
    stale_cycles: u64,
    peak_torque: [f64; NJ],
    faults_logged: usize,
    last_state_name: &'static str,
    estop_request: Option<Arc<AtomicBool>>,
    realtime: Option<RealtimeStatus>,
    /// Held while the driver lives ([`crate::realtime::CpuLatencyGuard`]).
    _cpu_latency: Option<CpuLatencyGuard>,
}

impl<R: Robot, C: Clock, P: Planner> Driver<R, C, P> {
    /// A driver of AMBER-3M's sizes; `model` is the planning model (eq. 14 and the estimator's
    /// kinematics).
    pub fn new(robot: R, clock: C, planner: P, model: &Model, cfg: DriverConfig) -> Result<Self, DriverError> {
        Self::with_sizes(robot, clock, planner, model, cfg)
    }
}

impl<R, C, P, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> Driver<R, C, P, NQ, NJ, NX, NU>
where
    R: Robot<NJ>,
    C: Clock,
    P: Planner<NX, NU>,
{
    /// A driver for a robot of these sizes (`Driver::<_, _, _, NQ, NJ, NX, NU>::with_sizes`);
    /// `model` is the planning model (eq. 14 and the estimator's kinematics). Errors when a part
    /// refuses the configuration or the model has other sizes.
    pub fn with_sizes(
        robot: R,
        clock: C,
        planner: P,
        model: &Model,
        cfg: DriverConfig<NJ>,
    ) -> Result<Self, DriverError> {
        for (t, mode) in &cfg.mode_changes {
            if !t.is_finite() {
                return Err(DriverError::Config(format!("mode change at t = {t}: the time must be finite")));
            }
            mode.validate().map_err(|e| DriverError::Config(format!("mode change at t = {t} s: {e}")))?;
        }
        let controller = LowLevelController::with_sizes(model, cfg.controller).map_err(DriverError::Config)?;
        let estimator = Estimator::with_sizes(model, cfg.estimator, cfg.initial_x).map_err(DriverError::Config)?;
        let detector =
            cfg.contact.map(|c| ContactDetector::with_sizes(model, c)).transpose().map_err(DriverError::Config)?;
        let imu = cfg
            .imu_calibration
            .map(|c| ImuCalibration::with_sizes(model, c))
            .transpose()
            .map_err(DriverError::Config)?;
        let mut scfg = cfg.safety.unwrap_or_else(|| SafetyConfig::from_model(model));
        // One set of torque limits: the controller's.
        for j in 0..NJ {
            scfg.torque_limits[j] = scfg.torque_limits[j].min(controller.torque_limits()[j]);
        }
        let safety = SafetyLayer::new(scfg).map_err(DriverError::Config)?;
        Ok(Driver {
            robot,
            clock,
            planner,
            controller,
            estimator,
            detector,
            imu,
            applied: [0.0; NJ],
            safety,
            cfg,
            log: None,
            dlog: None,
            next_change: 0,
            k: 0,
            last_stamp: None,
            last_fresh_clock: None,
            last_t: 0.0,
            last_sample: None,
            last_plan_seq: 0,
            disabled_by_safety: false,
            started: None,
            stale_cycles: 0,
            peak_torque: [0.0; NJ],
            faults_logged: 0,
            last_state_name: "normal",
            estop_request: None,
            realtime: None,
            _cpu_latency: None,
        })
    }

    /// Log to an MCAP log (state, estimate, plan, torques, MPC statistics, events). The control
    /// loop hands plain data to the writer's thread, which builds and encodes the records
    /// ([`crate::log::driver`]). Errors when the log is finished already.
    pub fn with_log(mut self, log: LogHandle) -> Result<Self, DriverError> {
        let dlog = DriverLog::attach(&log, self.controller.model(), self.clock.is_lockstep())
            .map_err(|e| DriverError::Config(format!("log: {e}")))?;
        self.dlog = Some(dlog);
        self.log = Some(log);
        Ok(self)
    }

    /// An e-stop flag another thread may set (e.g. a keyboard or a network command).
    pub fn with_estop_flag(mut self, flag: Arc<AtomicBool>) -> Self {
        self.estop_request = Some(flag);
        self
    }

    /// The controller.
    pub fn controller(&self) -> &LowLevelController<NQ, NJ, NX, NU> {
        &self.controller
    }

    /// The estimator.
    pub fn estimator(&self) -> &Estimator<NQ, NJ, NX> {
        &self.estimator
    }

    /// The safety layer.
    pub fn safety(&self) -> &SafetyLayer<NJ> {
        &self.safety
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig<NJ> {
        &self.cfg
    }

    /// The log handle, if logging.
    pub fn log(&self) -> Option<&LogHandle> {
        self.log.as_ref()
    }

    fn event(&self, t: f64, event: DriverEvent) {
        if let Some(l) = &self.dlog {
            l.send(DriverEntry::Event { t, event });
        }
    }

    /// E-stop now: torque off and motors disabled in this call; latched until
    /// [`Driver::reset_faults`].
    pub fn estop(&mut self) {
        let t = self.last_t;
        self.safety.estop(t);
        let _ = self.robot.disable();
        self.disabled_by_safety = true;
        self.event(t, DriverEvent::Text { level: "error", kind: "estop", text: "e-stop" });
    }

    /// End a run in order: the safety layer's damping-only safe stop for its stop duration,
    /// then the motors off (no fault). Runs the loop until then (at most `stop_duration` + 0.1 s
    /// by the loop's clock).
    pub fn stop_safely(&mut self) -> Result<(), DriverError> {
        let now = self.clock.now();
        self.safety.request_stop(now);
        self.event(self.last_t, DriverEvent::Text { level: "info", kind: "stop", text: "safe stop requested" });
        let limit = self.safety.config().stop_duration + 0.1;
        let end = now + limit;
        while self.safety.state() != SafetyState::Off && self.clock.now() < end {
            self.cycle()?;
        }
        if self.safety.state() != SafetyState::Off {
            let _ = self.robot.disable();
        }
        Ok(())
    }

    /// Queue a command to the MPC (mode, speed) at the current robot time.
    pub fn command(&mut self, c: MpcCommand) {
        let t = self.last_t;
        self.planner.command(t, c);
        self.event(t, DriverEvent::Command(c));
    }

    /// Clear the safety layer's faults (refused while a cause persists), clear the robot's
    /// fault and enable it again.
    pub fn reset_faults(&mut self) -> Result<(), DriverError> {
        let age = self.state_age();
        let v = self.last_sample.map(|s| s.joint_vel).unwrap_or([f64::NAN; NJ]);
        self.safety.reset(age, &v).map_err(DriverError::Config)?;
        if self.robot.fault().is_some() {
            self.robot.clear_fault().map_err(DriverError::Robot)?;
        }
        self.robot.enable().map_err(DriverError::Robot)?;
        self.disabled_by_safety = false;
        self.faults_logged = 0;
        self.event(
            self.last_t,
            DriverEvent::Text { level: "info", kind: "reset", text: "faults cleared, motors enabled" },
        );
        Ok(())
    }

    fn state_age(&self) -> Option<f64> {
        self.last_fresh_clock.map(|c| (self.clock.now() - c).max(0.0))
    }

    /// Take the real-time policy ([`DriverConfig::realtime`]), read the first sample, estimate,
    /// get a first plan, enable the motors and start the clock.
    pub fn start(&mut self) -> Result<(), DriverError> {
        // The policy first: locking the memory takes tens of milliseconds.
        if let (Some(rc), false) = (self.cfg.realtime, self.clock.is_lockstep()) {
            let (st, guard) = RealtimeStatus::apply_holding(&rc);
            self._cpu_latency = guard;
            let (level, text) = match (st.granted(), rc.priority) {
                (true, Some(_)) => ("info", "control thread at SCHED_FIFO"),
                (true, None) => ("info", "control thread at the normal policy"),
                (false, _) => ("warn", "control thread at the normal policy: SCHED_FIFO refused"),
            };
            self.event(self.last_t, DriverEvent::Text { level, kind: "realtime", text });
            self.realtime = Some(st);
        }
        let s = self.robot.read_sample().map_err(|e| DriverError::NoState(e.to_string()))?;
        if !s.is_finite() {
            return Err(DriverError::NoState("the first sample is not finite".into()));
        }
        let contact = [true, true];
        let corrected = self.imu.as_ref().map(|c| c.correct(&s)).unwrap_or(s);
        let est = self.estimator.update(&corrected, contact).ok_or_else(|| DriverError::NoState("estimator".into()))?;
        self.apply_mode_changes(s.stamp);
        if !self.planner.prime(s.stamp, &est.x(), self.cfg.first_plan_timeout) {
            let why = self.planner.last_failure().unwrap_or_else(|| "timeout".into());
            return Err(DriverError::NoPlan(why));
        }
        self.robot.enable().map_err(DriverError::Robot)?;
        self.clock.start();
        self.last_fresh_clock = Some(self.clock.now());
        // The first cycle takes this sample again as a fresh one (estimate, MPC, control).
        self.last_stamp = None;
        self.last_sample = Some(s);
        self.last_t = s.stamp;
        self.started = Some((s.stamp, Instant::now()));
        self.event(s.stamp, DriverEvent::Text { level: "info", kind: "start", text: "motors enabled" });
        Ok(())
    }

    /// The contact detector's step ([`crate::contact`]): its events go to the planner.
    fn detect_contact(&mut self, s: &SensorSample<NJ>, plan: Option<&Plan<NX, NU>>, scheduled: [bool; 2]) -> [bool; 2] {
        let Some(d) = &mut self.detector else { return scheduled };
        let v = self.estimator.last().map(|e| [e.qdot[0], e.qdot[1]]).unwrap_or([0.0; 2]);
        let lookahead = self.cfg.contact.map(|c| c.late_lookahead).unwrap_or(0.0);
        let planned = plan.map(|p| (scheduled, p.phase_at(s.stamp + lookahead)));
        let applied = if self.robot.mode() == RobotMode::Enabled { self.applied } else { [0.0; NJ] };
        let reading = d.update(s, v, &applied, planned);
        for e in reading.events.iter().flatten() {
            self.planner.command(s.stamp, MpcCommand::Contact(*e));
            if let ContactEvent::Touchdown { leg, .. } = *e {
                self.event(s.stamp, DriverEvent::TouchdownEarly { leg });
            }
        }
        reading.stance()
    }

    /// What the contact detector has seen (`None` without one).
    pub fn contact_stats(&self) -> Option<ContactStats> {
        self.detector.as_ref().map(|d| d.stats())
    }

    fn apply_mode_changes(&mut self, t: f64) {
        let origin = self.started.map(|s| s.0).unwrap_or(t);
        while let Some(&(tc, mode)) = self.cfg.mode_changes.get(self.next_change) {
            if origin + tc > t + 1e-9 {
                break;
            }
            self.planner.command(t, MpcCommand::SetMode(mode));
            self.event(t, DriverEvent::Mode(mode));
            self.next_change += 1;
        }
    }

    /// One control cycle. Errors only when the robot can no longer run.
    pub fn cycle(&mut self) -> Result<CycleRecord<NQ, NJ, NX>, DriverError> {
        if self.started.is_none() {
            self.start()?;
        }
        if let Some(f) = &self.estop_request {
            if f.swap(false, Ordering::AcqRel) {
                self.estop();
            }
        }
        // 1. The freshest sample.
        let (sample, fresh) = match self.robot.read_sample() {
            Ok(s) if s.is_finite() => {
                let fresh = self.last_stamp.is_none_or(|l| s.stamp > l);
                if fresh {
                    self.last_stamp = Some(s.stamp);
                    self.last_fresh_clock = Some(self.clock.now());
                    self.last_sample = Some(s);
                }
                (Some(s), fresh)
            }
            Ok(_) | Err(RobotError::StaleState { .. }) => (None, false),
            Err(RobotError::Faulted(_)) => (self.last_sample, false),
            Err(e) => return Err(DriverError::Robot(e)),
        };
        if !fresh {
            self.stale_cycles += 1;
        }
        let t = sample.map(|s| s.stamp).unwrap_or(self.last_t);
        self.last_t = t;
        // 2. Contact and estimate: the detected contact (the plan's, without a detector); the
        //    planner hears of early and late touchdowns.
        let plan = self.planner.latest();
        let scheduled = plan.as_ref().map(|p| p.phase_at(t)).unwrap_or([true, true]);
        let estimate = match (sample, fresh) {
            (Some(raw), true) => {
                let standing = scheduled == [true, true];
                let s = self.imu.as_mut().map(|c| c.observe(&raw, standing)).unwrap_or(raw);
                let contact = self.detect_contact(&s, plan.as_deref(), scheduled);
                self.estimator.update(&s, contact)
            }
            _ => self.estimator.last().copied(),
        };
        // 3. Mode changes, the planner.
        self.apply_mode_changes(t);
        // The MPC is fed every fresh state while the safety layer tracks or holds: a hold waits
        // for a fresh plan, and only a solve from a fresh state makes one.
        if let (Some(e), true) = (estimate, fresh) {
            if matches!(self.safety.state(), SafetyState::Normal | SafetyState::Hold { .. }) {
                self.planner.observe(t, &e.x());
            }
        }
        let plan = self.planner.latest();
        let plan_age = plan.as_ref().map(|p| t - p.t0);
        if let Some(p) = &plan {
            if p.seq != self.last_plan_seq {
                self.last_plan_seq = p.seq;
                if let Some(l) = &self.dlog {
                    l.send(DriverEntry::Plan(p.clone()));
                }
            }
        }
        // 4. The safety layer decides.
        let (jp, jv) = match estimate {
            Some(e) => (core::array::from_fn(|j| e.q[NB + j]), core::array::from_fn(|j| e.qdot[NB + j])),
            None => ([f64::NAN; NJ], [f64::NAN; NJ]),
        };
        let robot_fault = self.robot.mode() == RobotMode::Faulted && !self.disabled_by_safety;
        let input = SafetyInput {
            now: self.clock.now(),
            state_age: self.state_age(),
            joint_pos: jp,
            joint_vel: jv,
            plan_age,
            robot_fault,
        };
        let was_lost = self.safety.comm_lost();
        let source = self.safety.decide(&input);
        if self.safety.comm_lost() != was_lost {
            let text = if was_lost { "fresh states again" } else { "no fresh state within the comm timeout" };
            self.event(t, DriverEvent::Text { level: "warn", kind: "comm_loss", text });
        }
        // 5. The controller.
        let x = estimate.map(|e| e.x());
        let control = match (source, &plan, x) {
            (TorqueSource::Track, Some(p), Some(x)) => Some(self.controller.compute(p, t, &x)),
            (TorqueSource::Hold, Some(p), Some(x)) => Some(self.controller.hold(p, t, &x)),
            _ => None,
        };
        let candidate = match (source, control) {
            (TorqueSource::Track | TorqueSource::Hold, Some(c)) => Candidate { torque: c.requested, source },
            (TorqueSource::Off, _) => Candidate { torque: [0.0; NJ], source },
            _ => Candidate { torque: self.safety.damping_torque(&jv), source: TorqueSource::Damping },
        };
        // 6. Limits.
        let output = self.safety.filter(&input, &candidate);
        // 7. The robot.
        if output.enable {
            match self.robot.write_torques(&output.torque) {
                Ok(()) => {
                    self.applied = output.torque;
                    for j in 0..NJ {
                        self.peak_torque[j] = self.peak_torque[j].max(output.torque[j].abs());
                    }
                }
                Err(RobotError::Faulted(f)) => self.event(t, DriverEvent::RobotFault(f)),
                Err(RobotError::NotEnabled) => {}
                Err(e) => self.event(t, DriverEvent::WriteError(e)),
            }
        } else if !self.disabled_by_safety {
            let _ = self.robot.disable();
            self.disabled_by_safety = true;
            self.event(t, DriverEvent::TorqueOff(self.safety.fault_set()));
        }
        // 8. Logs.
        let state = self.safety.state();
        if state.name() != self.last_state_name {
            self.event(t, DriverEvent::SafetyState { from: self.last_state_name, to: state.name() });
            self.last_state_name = state.name();
        }
        let hist = self.safety.history().len();
        if hist > self.faults_logged {
            for &(tf, f) in &self.safety.history()[self.faults_logged..] {
                self.event(tf, DriverEvent::Fault(f));
            }
            self.faults_logged = hist;
        }
        if self.dlog.is_some() && self.k.is_multiple_of(self.cfg.log_every.max(1)) {
            self.log_cycle(t, sample.filter(|_| fresh), estimate, control, &output);
        }
        let rec = CycleRecord {
            k: self.k,
            t,
            clock: self.clock.now(),
            sample,
            fresh,
            estimate,
            plan_seq: plan.as_ref().map(|p| p.seq).unwrap_or(0),
            plan_age,
            control,
            source: candidate.source,
            output,
            safety: state,
        };
        self.k += 1;
        // 9. Next cycle.
        self.clock.work_done();
        match self.robot.wait_next_cycle() {
            Ok(()) => {}
            Err(RobotError::Faulted(f)) => {
                self.clock.tick();
                return Err(DriverError::Robot(RobotError::Faulted(f)));
            }
            Err(e) => return Err(DriverError::Robot(e)),
        }
        self.clock.tick();
        Ok(rec)
    }

    /// Hand the cycle's data to the log writer (which builds the records).
    fn log_cycle(
        &self,
        t: f64,
        sample: Option<SensorSample<NJ>>,
        estimate: Option<Estimate<NQ, NX>>,
        control: Option<ControlOutput<NJ>>,
        out: &SafetyOutput<NJ>,
    ) {
        let Some(l) = &self.dlog else { return };
        let code = if self.safety.fault_set().is_empty() { 0 } else { 5 };
        let (feedforward, feedback) = match control {
            Some(c) => (c.feedforward, core::array::from_fn(|j| c.pd[j] + c.friction[j])),
            None => ([0.0; NJ], out.torque),
        };
        l.send(DriverEntry::Cycle(CycleEntry {
            t,
            sample: sample.map(|s| (s, self.robot.mode(), code)),
            estimate,
            commanded: out.torque,
            feedforward,
            feedback,
            saturated: out.saturated,
        }));
    }

    /// Run for `duration` seconds by the loop's clock (lock-step: simulated time; wall clock:
    /// real time), or until `stop` is set, or the robot can no longer run. `hook` sees the
    /// driver and every cycle's record (status lines, ground-truth comparisons, fault
    /// injection); it returns `false` to end the run. May be called again to go on.
    pub fn run(
        &mut self,
        duration: f64,
        stop: Option<&AtomicBool>,
        mut hook: impl FnMut(&mut Self, &CycleRecord<NQ, NJ, NX>) -> bool,
    ) -> Result<RunSummary<NJ>, DriverError> {
        if self.started.is_none() {
            self.start()?;
        }
        let wall0 = Instant::now();
        let t_begin = self.last_t;
        let clock_end = self.clock.now() + duration;
        let mut stopped = None;
        // Robot time since which no fresh state arrived (comm loss), if it is lost.
        let mut lost_since: Option<f64> = None;
        let give_up = self.cfg.end_on_comm_loss.map(|t| t.max(self.safety.config().comm_torque_off_after));
        while self.clock.now() < clock_end - 1e-9 {
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                stopped = Some("stop requested".to_string());
                break;
            }
            match self.cycle() {
                Ok(rec) => {
                    if !hook(self, &rec) {
                        stopped = Some("ended by the hook".into());
                        break;
                    }
                    // The safety layer has switched the motors off; nothing more will come.
                    let now = self.clock.now();
                    lost_since = if self.safety.comm_lost() { lost_since.or(Some(now)) } else { None };
                    if let Some(t0) = lost_since.filter(|&t0| give_up.is_some_and(|g| now - t0 >= g)) {
                        stopped = Some(format!(
                            "{COMM_LOST_STOP} at {t0:.3} s: no fresh state for {:.0} ms more, motors switched off",
                            (now - t0) * 1e3
                        ));
                        break;
                    }
                }
                Err(e) => {
                    stopped = Some(e.to_string());
                    break;
                }
            }
        }
        Ok(self.summary(t_begin, wall0, stopped))
    }

    /// Summary of the run so far. The run ended for comm loss when `stopped` starts with
    /// [`COMM_LOST_STOP`].
    pub fn summary(&self, t_start: f64, wall0: Instant, stopped: Option<String>) -> RunSummary<NJ> {
        let ss = self.safety.stats();
        let cs = self.controller.stats();
        RunSummary {
            cycles: self.k,
            t_start,
            t_end: self.last_t,
            wall: wall0.elapsed().as_secs_f64(),
            planner: self.planner.summary(),
            timing: self.clock.timing(),
            peak_torque: self.peak_torque,
            peak_requested: cs.peak_requested,
            saturated_cycles: ss.saturated,
            faults: self.safety.history().to_vec(),
            final_state: Some(self.safety.state()),
            stale_cycles: self.stale_cycles,
            comm_lost_cycles: ss.comm_lost_cycles,
            hold_cycles: ss.hold_cycles,
            stop_cycles: ss.stop_cycles,
            soft_limit_cycles: ss.soft_limited.iter().sum(),
            speed_limit_cycles: ss.speed_limited.iter().sum(),
            stopped,
            realtime: self.realtime.clone(),
        }
    }
}
