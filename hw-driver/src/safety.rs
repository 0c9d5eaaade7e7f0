//! The safety layer, between the controller and the robot. Every torque the driver writes
//! passes [`SafetyLayer::filter`], whose last stage is a clamp to the torque limits (non-finite
//! values become 0): whatever the plan or the controller say, the written torque is within
//! its limit.
//!
//! Per cycle, in this order:
//! 1. Latched faults: e-stop ([`SafetyLayer::estop`]), communication loss, watchdog safe stop,
//!    joint over-speed, non-finite state, robot fault. Once latched, a fault stays until
//!    [`SafetyLayer::reset`] (which refuses while the cause persists).
//! 2. Communication loss: no fresh state sample for [`SafetyConfig::comm_timeout`] (5 ms) is a
//!    comm loss: counted, logged, the MPC is no longer fed, the controller goes on from the last
//!    estimate; if no fresh sample arrives within [`SafetyConfig::comm_torque_off_after`] (20 ms,
//!    the robot side's own command timeout; set it equal to `comm_timeout` for an immediate
//!    stop), safe torque off (zero torque, motors disabled) and the fault latches. (At 10 %
//!    packet loss, 5 consecutive lost states happen every few tens of seconds: an immediate stop
//!    at 5 ms would drop the robot for a glitch the next state repairs.)
//! 3. Watchdog on the plan: no fresh plan for [`SafetyConfig::plan_timeout`]: hold the last
//!    plan's end state with damping (the controller's hold law) for
//!    [`SafetyConfig::hold_duration`]; a fresh plan in that time resumes normal control;
//!    otherwise a safe stop: damping-only torques for [`SafetyConfig::stop_duration`], then
//!    the motors are disabled (fault `Watchdog` latched).
//! 4. Joint position soft limits: within [`SafetyConfig::soft_margin`] of a limit, the part of
//!    the torque that pushes further towards the limit fades out linearly (to 0 at the limit)
//!    and a spring-damper pushes back.
//! 5. Joint speed limit: above the limit, torque that accelerates the joint further is removed
//!    and damping acts on the excess; beyond `overspeed_factor` times the limit the safe stop
//!    latches (fault `OverSpeed`).
//! 6. Saturation at the torque limits.
//!
//! Everything per joint is an array of the robot's `NJ` joints (AMBER-3M's four by default), in
//! the model's joint order.

use crate::robot::NUM_JOINTS;

/// Set-up of the [`SafetyLayer`] of a robot of `NJ` joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyConfig<const NJ: usize = NUM_JOINTS> {
    /// Torque limits per joint (N m, symmetric, > 0).
    pub torque_limits: [f64; NJ],
    /// Joint position limits per joint, [lower, upper] (rad).
    pub position_limits: [[f64; 2]; NJ],
    /// Width of the soft zone inside each position limit (rad).
    pub soft_margin: f64,
    /// Push-back stiffness in the soft zone (N m/rad of penetration).
    pub soft_stiffness: f64,
    /// Damping of motion towards the limit in the soft zone (N m s/rad).
    pub soft_damping: f64,
    /// Joint speed limit per joint (rad/s).
    pub speed_limits: [f64; NJ],
    /// Damping on the speed in excess of the limit (N m s/rad).
    pub overspeed_damping: f64,
    /// Safe stop when |speed| exceeds `overspeed_factor * limit`.
    pub overspeed_factor: f64,
    /// Watchdog: a plan older than this (s, robot time since its start time) is stale.
    pub plan_timeout: f64,
    /// How long the end state of the last plan is held before the safe stop (s).
    pub hold_duration: f64,
    /// Damping gain of the safe stop (N m s/rad).
    pub stop_damping: f64,
    /// Duration of the damping-only safe stop before the motors are disabled (s).
    pub stop_duration: f64,
    /// Communication loss: no fresh state sample for this long (s).
    pub comm_timeout: f64,
    /// Safe torque off (latched) when no fresh state sample arrived for this long (s),
    /// >= `comm_timeout`.
    pub comm_torque_off_after: f64,
}

impl<const NJ: usize> SafetyConfig<NJ> {
    /// Limits from the model (torque, position, speed; `model.joints[j]`), default margins and
    /// timeouts: 0.05 rad soft zone, 300 N m/rad, 10 N m s/rad; 1.5x over-speed; plan watchdog
    /// 50 ms, hold 0.5 s, stop 0.5 s at 8 N m s/rad; comm timeout 5 ms. A model of another joint
    /// count than `NJ` gives NaN limits, which [`SafetyConfig::validate`] (and so
    /// [`SafetyLayer::new`]) refuses.
    pub fn from_model(model: &models::Model) -> Self {
        let joint = |j: usize| model.joints.get(j).filter(|_| model.joints.len() == NJ);
        SafetyConfig {
            torque_limits: core::array::from_fn(|j| joint(j).map_or(f64::NAN, |jt| jt.torque_limit)),
            position_limits: core::array::from_fn(|j| joint(j).map_or([f64::NAN; 2], |jt| [jt.lower, jt.upper])),
            soft_margin: 0.05,
            soft_stiffness: 300.0,
            soft_damping: 10.0,
            speed_limits: core::array::from_fn(|j| joint(j).map_or(f64::NAN, |jt| jt.velocity_limit)),
            overspeed_damping: 10.0,
            overspeed_factor: 1.5,
            plan_timeout: 0.05,
            hold_duration: 0.5,
            stop_damping: 8.0,
            stop_duration: 0.5,
            comm_timeout: 0.005,
            comm_torque_off_after: 0.02,
        }
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("safety {n} = {v} (must be finite, > 0)"))
            }
        };
        for j in 0..NJ {
            pos("torque limit", self.torque_limits[j])?;
            pos("speed limit", self.speed_limits[j])?;
            let [lo, hi] = self.position_limits[j];
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!("safety position limits [{lo}, {hi}] of joint {j}"));
            }
            if 2.0 * self.soft_margin >= hi - lo {
                return Err(format!("soft margin {} too wide for joint {j}", self.soft_margin));
            }
        }
        pos("soft_margin", self.soft_margin)?;
        pos("overspeed_factor", self.overspeed_factor)?;
        pos("plan_timeout", self.plan_timeout)?;
        pos("comm_timeout", self.comm_timeout)?;
        if !(self.comm_torque_off_after.is_finite() && self.comm_torque_off_after >= self.comm_timeout) {
            return Err(format!(
                "safety comm_torque_off_after = {} (must be >= comm_timeout = {})",
                self.comm_torque_off_after, self.comm_timeout
            ));
        }
        for (n, v) in [
            ("soft_stiffness", self.soft_stiffness),
            ("soft_damping", self.soft_damping),
            ("overspeed_damping", self.overspeed_damping),
            ("hold_duration", self.hold_duration),
            ("stop_damping", self.stop_damping),
            ("stop_duration", self.stop_duration),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("safety {n} = {v} (must be finite, >= 0)"));
            }
        }
        if self.overspeed_factor < 1.0 {
            return Err("safety overspeed_factor must be >= 1".into());
        }
        Ok(())
    }
}

/// A latched fault of the safety layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SafetyFault {
    /// E-stop requested.
    EStop,
    /// No fresh state sample within the comm timeout.
    CommLoss,
    /// No fresh plan: the hold ran out and the safe stop was entered.
    Watchdog,
    /// A joint exceeded `overspeed_factor` times its speed limit.
    OverSpeed,
    /// The state given to the layer was not finite.
    NonFiniteState,
    /// The robot reported a fault (or refused a command).
    Robot,
}

impl SafetyFault {
    /// Short name for logs and the status line.
    pub fn name(self) -> &'static str {
        match self {
            SafetyFault::EStop => "estop",
            SafetyFault::CommLoss => "comm_loss",
            SafetyFault::Watchdog => "watchdog",
            SafetyFault::OverSpeed => "overspeed",
            SafetyFault::NonFiniteState => "non_finite_state",
            SafetyFault::Robot => "robot_fault",
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }

    const ALL: [SafetyFault; 6] = [
        SafetyFault::EStop,
        SafetyFault::CommLoss,
        SafetyFault::Watchdog,
        SafetyFault::OverSpeed,
        SafetyFault::NonFiniteState,
        SafetyFault::Robot,
    ];
}

/// A set of [`SafetyFault`]s.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultSet(u8);

impl FaultSet {
    /// No fault in the set.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The faults, in [`SafetyFault`] order.
    pub fn iter(self) -> impl Iterator<Item = SafetyFault> {
        SafetyFault::ALL.into_iter().filter(move |f| self.0 & f.bit() != 0)
    }
}

/// What the layer is doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SafetyState {
    /// Passing the controller's torque (through limits and saturation).
    Normal,
    /// The plan is stale: holding the last plan's end state since `since` (s).
    Hold {
        /// Start of the hold (s).
        since: f64,
    },
    /// Damping-only safe stop since `since` (s); the motors go off after the stop duration.
    SafeStop {
        /// Start of the stop (s).
        since: f64,
    },
    /// Motors off (safe torque off).
    Off,
}

impl SafetyState {
    /// Short name.
    pub fn name(&self) -> &'static str {
        match self {
            SafetyState::Normal => "normal",
            SafetyState::Hold { .. } => "hold",
            SafetyState::SafeStop { .. } => "safe_stop",
            SafetyState::Off => "off",
        }
    }
}

/// What the layer wants the torques of this cycle to be computed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TorqueSource {
    /// The controller's tracking torque (eq. 23).
    Track,
    /// The controller's hold law on the last plan's end state.
    Hold,
    /// Damping only.
    Damping,
    /// No torque: the motors are to be switched off.
    Off,
}

/// The torques the controller offers for this cycle (the layer picks by [`TorqueSource`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate<const NJ: usize = NUM_JOINTS> {
    /// The torque requested (any value, NaN included).
    pub torque: [f64; NJ],
    /// What it was computed as.
    pub source: TorqueSource,
}

/// What the robot is to do this cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyOutput<const NJ: usize = NUM_JOINTS> {
    /// Torques to write (within the limits, finite).
    pub torque: [f64; NJ],
    /// Write them (true) or switch the motors off (false).
    pub enable: bool,
    /// Joints whose torque was clamped at the final saturation (or zeroed as non-finite).
    pub saturated: [bool; NJ],
    /// Joints in a position soft zone.
    pub soft_limited: [bool; NJ],
    /// Joints above their speed limit.
    pub speed_limited: [bool; NJ],
}

/// Counters of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyStats<const NJ: usize = NUM_JOINTS> {
    /// Cycles filtered.
    pub cycles: u64,
    /// Cycles with a final-stage saturation, per joint.
    pub saturated: [u64; NJ],
    /// Cycles with a non-finite requested torque.
    pub non_finite_requests: u64,
    /// Cycles in a position soft zone, per joint.
    pub soft_limited: [u64; NJ],
    /// Cycles above the speed limit, per joint.
    pub speed_limited: [u64; NJ],
    /// Cycles in hold.
    pub hold_cycles: u64,
    /// Cycles in safe stop.
    pub stop_cycles: u64,
    /// Cycles without a fresh state for longer than the comm timeout.
    pub comm_lost_cycles: u64,
    /// Largest |torque| written per joint.
    pub peak_torque: [f64; NJ],
}

// Written out: arrays have `Default` only up to 32 entries, not for every `NJ`.
impl<const NJ: usize> Default for SafetyStats<NJ> {
    fn default() -> Self {
        SafetyStats {
            cycles: 0,
            saturated: [0; NJ],
            non_finite_requests: 0,
            soft_limited: [0; NJ],
            speed_limited: [0; NJ],
            hold_cycles: 0,
            stop_cycles: 0,
            comm_lost_cycles: 0,
            peak_torque: [0.0; NJ],
        }
    }
}

/// The inputs of one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SafetyInput<const NJ: usize = NUM_JOINTS> {
    /// Now (s, the driver's robot-time clock).
    pub now: f64,
    /// Age of the freshest state sample (s; `None` = no state ever).
    pub state_age: Option<f64>,
    /// Joint positions (rad) of the state used.
    pub joint_pos: [f64; NJ],
    /// Joint velocities (rad/s).
    pub joint_vel: [f64; NJ],
    /// Age of the freshest plan (s; `None` = no plan yet).
    pub plan_age: Option<f64>,
    /// The robot reports a fault.
    pub robot_fault: bool,
}

/// The safety layer of a robot of `NJ` joints. See the module doc.
#[derive(Clone, Debug)]
pub struct SafetyLayer<const NJ: usize = NUM_JOINTS> {
    cfg: SafetyConfig<NJ>,
    state: SafetyState,
    faults: u8,
    /// (time, fault) in the order latched.
    history: Vec<(f64, SafetyFault)>,
    stats: SafetyStats<NJ>,
    saw_plan: bool,
    comm_lost: bool,
}

impl<const NJ: usize> SafetyLayer<NJ> {
    /// A layer in `Normal` state, no fault.
    pub fn new(cfg: SafetyConfig<NJ>) -> Result<Self, String> {
        cfg.validate()?;
        Ok(SafetyLayer {
            cfg,
            state: SafetyState::Normal,
            faults: 0,
            history: Vec::new(),
            stats: SafetyStats::default(),
            saw_plan: false,
            comm_lost: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SafetyConfig<NJ> {
        &self.cfg
    }

    /// The current state.
    pub fn state(&self) -> SafetyState {
        self.state
    }

    /// True while the freshest state is older than the comm timeout (before the torque-off).
    pub fn comm_lost(&self) -> bool {
        self.comm_lost
    }

    /// The latched faults.
    pub fn faults(&self) -> Vec<SafetyFault> {
        self.fault_set().iter().collect()
    }

    /// The latched faults as a set (a copy, no allocation: for the 1 kHz thread's logs).
    pub fn fault_set(&self) -> FaultSet {
        FaultSet(self.faults)
    }

    /// True when `f` is latched.
    pub fn has_fault(&self, f: SafetyFault) -> bool {
        self.faults & f.bit() != 0
    }

    /// Every fault latched so far, with its time.
    pub fn history(&self) -> &[(f64, SafetyFault)] {
        &self.history
    }

    /// Counters.
    pub fn stats(&self) -> &SafetyStats<NJ> {
        &self.stats
    }

    fn latch(&mut self, now: f64, f: SafetyFault) {
        if self.faults & f.bit() == 0 {
            self.faults |= f.bit();
            self.history.push((now, f));
        }
    }

    /// E-stop: latches, the next [`SafetyLayer::filter`] switches the motors off at once.
    pub fn estop(&mut self, now: f64) {
        self.latch(now, SafetyFault::EStop);
        self.state = SafetyState::Off;
    }

    /// An orderly stop (end of a run): the damping-only safe stop from now, then the motors
    /// off; no fault is latched.
    pub fn request_stop(&mut self, now: f64) {
        if matches!(self.state, SafetyState::Normal | SafetyState::Hold { .. }) {
            self.state = SafetyState::SafeStop { since: now };
        }
    }

    /// Clear the latched faults and return to `Normal`, if the causes are gone: a fresh state
    /// (`state_age` within the comm timeout) and finite joint velocities within the limits.
    /// The caller re-enables the robot.
    pub fn reset(&mut self, state_age: Option<f64>, joint_vel: &[f64; NJ]) -> Result<(), String> {
        match state_age {
            Some(a) if a <= self.cfg.comm_timeout => {}
            _ => return Err("cannot reset: no fresh state (communication loss persists)".into()),
        }
        for j in 0..NJ {
            if !(joint_vel[j].is_finite() && joint_vel[j].abs() <= self.cfg.speed_limits[j]) {
                return Err(format!("cannot reset: joint {j} moves at {} rad/s", joint_vel[j]));
            }
        }
        self.faults = 0;
        self.state = SafetyState::Normal;
        self.saw_plan = false;
        Ok(())
    }

    /// What the torques of this cycle are to be computed from (call before computing them),
    /// updating the state machine. Comm loss, faults and the watchdog are decided here.
    pub fn decide(&mut self, input: &SafetyInput<NJ>) -> TorqueSource {
        let now = input.now;
        if input.robot_fault {
            self.latch(now, SafetyFault::Robot);
        }
        let comm_ok = matches!(input.state_age, Some(a) if a <= self.cfg.comm_timeout);
        self.comm_lost = !comm_ok;
        if !comm_ok {
            self.stats.comm_lost_cycles += 1;
        }
        if !matches!(input.state_age, Some(a) if a <= self.cfg.comm_torque_off_after) {
            self.latch(now, SafetyFault::CommLoss);
        }
        let finite = input.joint_pos.iter().chain(&input.joint_vel).all(|v| v.is_finite());
        if !finite {
            self.latch(now, SafetyFault::NonFiniteState);
        }
        for j in 0..NJ {
            if input.joint_vel[j].abs() > self.cfg.overspeed_factor * self.cfg.speed_limits[j] {
                self.latch(now, SafetyFault::OverSpeed);
            }
        }
        // Faults that switch the torque off at once.
        let sto = SafetyFault::EStop.bit()
            | SafetyFault::CommLoss.bit()
            | SafetyFault::NonFiniteState.bit()
            | SafetyFault::Robot.bit();
        if self.faults & sto != 0 {
            self.state = SafetyState::Off;
            return TorqueSource::Off;
        }
        // Faults that stop softly.
        if self.faults & (SafetyFault::OverSpeed.bit() | SafetyFault::Watchdog.bit()) != 0
            && !matches!(self.state, SafetyState::SafeStop { .. } | SafetyState::Off)
        {
            self.state = SafetyState::SafeStop { since: now };
        }
        let fresh = match input.plan_age {
            Some(a) => a.is_finite() && a <= self.cfg.plan_timeout,
            None => false,
        };
        if input.plan_age.is_some() {
            self.saw_plan = true;
        }
        match self.state {
            SafetyState::Off => TorqueSource::Off,
            SafetyState::SafeStop { since } => {
                if now - since >= self.cfg.stop_duration {
                    self.state = SafetyState::Off;
                    TorqueSource::Off
                } else {
                    TorqueSource::Damping
                }
            }
            SafetyState::Hold { since } => {
                if fresh {
                    self.state = SafetyState::Normal;
                    TorqueSource::Track
                } else if now - since >= self.cfg.hold_duration {
                    self.latch(now, SafetyFault::Watchdog);
                    self.state = SafetyState::SafeStop { since: now };
                    TorqueSource::Damping
                } else {
                    TorqueSource::Hold
                }
            }
            SafetyState::Normal => {
                if fresh {
                    TorqueSource::Track
                } else if !self.saw_plan {
                    // Before the first plan: damping (the driver waits for one before enabling).
                    TorqueSource::Damping
                } else {
                    self.state = SafetyState::Hold { since: now };
                    TorqueSource::Hold
                }
            }
        }
    }

    /// The damping-only torque of the safe stop: `-stop_damping * qdot_j` (0 for a non-finite
    /// velocity).
    pub fn damping_torque(&self, joint_vel: &[f64; NJ]) -> [f64; NJ] {
        core::array::from_fn(|j| if joint_vel[j].is_finite() { -self.cfg.stop_damping * joint_vel[j] } else { 0.0 })
    }

    /// Limit the candidate torque: soft position limits, speed limit, saturation. When the
    /// state is `Off` (or the candidate's source is `Off`) the output is zero torque with
    /// `enable = false`.
    pub fn filter(&mut self, input: &SafetyInput<NJ>, candidate: &Candidate<NJ>) -> SafetyOutput<NJ> {
        self.stats.cycles += 1;
        match self.state {
            SafetyState::Hold { .. } => self.stats.hold_cycles += 1,
            SafetyState::SafeStop { .. } => self.stats.stop_cycles += 1,
            _ => {}
        }
        let mut out = SafetyOutput {
            torque: [0.0; NJ],
            enable: false,
            saturated: [false; NJ],
            soft_limited: [false; NJ],
            speed_limited: [false; NJ],
        };
        if self.state == SafetyState::Off || candidate.source == TorqueSource::Off {
            return out;
        }
        if candidate.torque.iter().any(|v| !v.is_finite()) {
            self.stats.non_finite_requests += 1;
        }
        let c = &self.cfg;
        let mut tau = candidate.torque;
        for j in 0..NJ {
            let (q, v) = (input.joint_pos[j], input.joint_vel[j]);
            if !(q.is_finite() && v.is_finite()) {
                tau[j] = 0.0;
                continue;
            }
            let [lo, hi] = c.position_limits[j];
            // Soft zone at the upper limit: positive torque drives the joint towards it.
            let up = q - (hi - c.soft_margin);
            let down = (lo + c.soft_margin) - q;
            if up > 0.0 {
                out.soft_limited[j] = true;
                let fade = (1.0 - up / c.soft_margin).clamp(0.0, 1.0);
                if tau[j] > 0.0 {
                    tau[j] *= fade;
                }
                tau[j] -= c.soft_stiffness * up + c.soft_damping * v.max(0.0);
            } else if down > 0.0 {
                out.soft_limited[j] = true;
                let fade = (1.0 - down / c.soft_margin).clamp(0.0, 1.0);
                if tau[j] < 0.0 {
                    tau[j] *= fade;
                }
                tau[j] += c.soft_stiffness * down - c.soft_damping * v.min(0.0);
            }
            let vl = c.speed_limits[j];
            if v.abs() > vl {
                out.speed_limited[j] = true;
                if tau[j] * v > 0.0 {
                    tau[j] = 0.0;
                }
                tau[j] -= c.overspeed_damping * (v - vl * v.signum());
            }
        }
        // Final stage: saturation; non-finite -> 0.
        for j in 0..NJ {
            let l = c.torque_limits[j];
            let t = tau[j];
            let s = if t.is_finite() { t.clamp(-l, l) } else { 0.0 };
            out.saturated[j] = s != t;
            out.torque[j] = s;
            if out.saturated[j] {
                self.stats.saturated[j] += 1;
            }
            if out.soft_limited[j] {
                self.stats.soft_limited[j] += 1;
            }
            if out.speed_limited[j] {
                self.stats.speed_limited[j] += 1;
            }
            self.stats.peak_torque[j] = self.stats.peak_torque[j].max(s.abs());
        }
        out.enable = true;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_robots::{heron, HERON_NJ};

    fn input(now: f64, q: [f64; HERON_NJ], v: [f64; HERON_NJ]) -> SafetyInput<HERON_NJ> {
        SafetyInput { now, state_age: Some(0.0), joint_pos: q, joint_vel: v, plan_age: Some(0.0), robot_fault: false }
    }

    fn track(torque: [f64; HERON_NJ]) -> Candidate<HERON_NJ> {
        Candidate { torque, source: TorqueSource::Track }
    }

    #[test]
    fn the_heron_gets_its_six_joints_limits_from_its_model_and_each_acts() {
        let m = heron();
        let cfg = SafetyConfig::<HERON_NJ>::from_model(&m);
        assert_eq!(cfg.torque_limits, [60.0; HERON_NJ]);
        let urdf = [[-1.6, 1.6], [0.0, 1.8], [-1.2, 1.2]];
        assert_eq!(cfg.position_limits, [urdf[0], urdf[1], urdf[2], urdf[0], urdf[1], urdf[2]]);
        assert_eq!(cfg.speed_limits, [6.0; HERON_NJ]);
        assert_eq!(m.joints[5].name, "right_ankle");
        let mut s = SafetyLayer::new(cfg).unwrap();
        let mid = [0.0, 0.9, 0.0, 0.0, 0.9, 0.0];
        let i = input(0.0, mid, [0.0; HERON_NJ]);
        assert_eq!(s.decide(&i), TorqueSource::Track);
        let out = s.filter(&i, &track([1.0, -2.0, 3.0, -4.0, 5.0, 100.0]));
        assert!(out.enable);
        assert_eq!(out.torque, [1.0, -2.0, 3.0, -4.0, 5.0, 60.0]);
        assert_eq!(out.saturated, [false, false, false, false, false, true]);
        // The right ankle 0.03 rad into its upper soft zone: the pushing torque fades to
        // 1 - 0.03 / 0.05 of itself and the spring pushes back with 300 * 0.03.
        let mut q = mid;
        q[5] = 1.18;
        let out = s.filter(&input(0.001, q, [0.0; HERON_NJ]), &track([0.0, 0.0, 0.0, 0.0, 0.0, 10.0]));
        assert_eq!(out.soft_limited, [false, false, false, false, false, true]);
        assert!((out.torque[5] - (10.0 * 0.4 - 9.0)).abs() < 1e-9, "{:?}", out.torque);
        // The left ankle beyond its lower limit: no torque further down, the full push back.
        let mut q = mid;
        q[2] = -1.25;
        let out = s.filter(&input(0.002, q, [0.0; HERON_NJ]), &track([0.0, 0.0, -10.0, 0.0, 0.0, 0.0]));
        assert_eq!(out.soft_limited, [false, false, true, false, false, false]);
        assert!((out.torque[2] - 300.0 * 0.1).abs() < 1e-9, "{:?}", out.torque);
        // The right knee above its speed limit (6 rad/s): accelerating torque removed, damping.
        let mut v = [0.0; HERON_NJ];
        v[4] = 7.0;
        let out = s.filter(&input(0.003, mid, v), &track([0.0, 0.0, 0.0, 0.0, 5.0, 0.0]));
        assert_eq!(out.speed_limited, [false, false, false, false, true, false]);
        assert!((out.torque[4] + 10.0 * 1.0).abs() < 1e-9, "{:?}", out.torque);
        assert_eq!(s.stats().soft_limited, [0, 0, 1, 0, 0, 1]);
        assert_eq!(s.stats().speed_limited, [0, 0, 0, 0, 1, 0]);
        // Beyond 1.5 times the limit: over-speed, the safe stop with damping on all six.
        v[4] = 9.5;
        assert_eq!(s.decide(&input(0.004, mid, v)), TorqueSource::Damping);
        assert!(s.has_fault(SafetyFault::OverSpeed));
        assert_eq!(s.damping_torque(&v)[4], -8.0 * 9.5);
        assert!(s.reset(Some(0.0), &v).is_err(), "the joint still over-speeds");
        assert!(s.reset(Some(0.0), &[0.0; HERON_NJ]).is_ok());
        // AMBER-3M's model has four joints: no limits for six.
        let wrong = SafetyConfig::<HERON_NJ>::from_model(&models::Model::amber3m());
        assert!(SafetyLayer::new(wrong).is_err());
    }
}
