//! The low-level controller of Sec. III-E (eq. 23), run at the control rate (1 kHz):
//!
//! `tau = tau_MPC + tau_PD + tau_FC`, where
//! - `tau_MPC` is the latest plan interpolated at the current time and converted to joint
//!   torques by eq. 14, optionally with the plan's Riccati feedback `u = u* + K (x - x*)`
//!   (eq. 14 then at the estimated state);
//! - `tau_PD` is joint PD on the planned joint trajectory;
//! - `tau_FC` is friction compensation, Coulomb and viscous, per joint.
//!
//! The eq. 14 + PD part is `mpc_runtime::tracking::tracking_torque_at`; this module adds the friction
//! compensation and a hold law used by the safety watchdog. The torque is not limited here:
//! the safety layer saturates it, in one place ([`crate::safety::SafetyLayer::filter`]).
//! Nothing here panics on bad input: a non-finite term makes that joint's requested torque
//! non-finite (the safety layer writes 0 for it), and is counted.

use models::{dynamics, Model, NB, NJ, NQ, NX};
use mpc_runtime::tracking::{tracking_torque_at, TrackingGains};
use mpc_runtime::Plan;

use crate::robot::NUM_JOINTS;

/// Friction compensation `tau_FC = c * tanh(v / v_eps) + b * v` per joint: Coulomb torque `c`
/// (N m) with a smooth sign of width `v_eps` (rad/s), viscous coefficient `b` (N m s/rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionCompensation {
    /// Coulomb friction torque per joint (N m), >= 0.
    pub coulomb: [f64; NUM_JOINTS],
    /// Viscous friction coefficient per joint (N m s/rad), >= 0.
    pub viscous: [f64; NUM_JOINTS],
    /// Width of the smooth sign (rad/s), > 0: below it the Coulomb term fades linearly-ish to 0,
    /// so that a joint at rest does not chatter.
    pub velocity_epsilon: f64,
    /// Which velocity the compensation is evaluated at.
    pub source: FrictionVelocity,
}

/// Velocity the friction compensation uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrictionVelocity {
    /// The plan's joint velocity (no feedback of encoder noise; the usual choice).
    Planned,
    /// The measured (estimated) joint velocity.
    Measured,
}

impl FrictionCompensation {
    /// No compensation (ideal joints, e.g. MuJoCo's default MJCF).
    pub fn none() -> Self {
        FrictionCompensation {
            coulomb: [0.0; NUM_JOINTS],
            viscous: [0.0; NUM_JOINTS],
            velocity_epsilon: 0.05,
            source: FrictionVelocity::Planned,
        }
    }

    /// Compensation of the given Coulomb and viscous friction, evaluated at the planned velocity.
    pub fn new(coulomb: [f64; NUM_JOINTS], viscous: [f64; NUM_JOINTS]) -> Self {
        FrictionCompensation { coulomb, viscous, ..Self::none() }
    }

    /// The compensation torque at joint velocity `v`.
    pub fn torque(&self, v: &[f64; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        core::array::from_fn(|j| self.coulomb[j] * (v[j] / self.velocity_epsilon).tanh() + self.viscous[j] * v[j])
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        for j in 0..NUM_JOINTS {
            for (name, v) in [("coulomb", self.coulomb[j]), ("viscous", self.viscous[j])] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("friction compensation {name}[{j}] = {v} (must be finite, >= 0)"));
                }
            }
        }
        if !(self.velocity_epsilon.is_finite() && self.velocity_epsilon > 0.0) {
            return Err(format!("friction velocity_epsilon = {} (must be > 0)", self.velocity_epsilon));
        }
        Ok(())
    }
}

impl Default for FrictionCompensation {
    fn default() -> Self {
        Self::none()
    }
}

/// Set-up of the low-level controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    /// Joint PD gains and whether the plan's Riccati feedback is added (mpc-runtime's).
    pub kp: f64,
    /// Joint PD damping (N m s/rad).
    pub kd: f64,
    /// Add the plan's Riccati feedback before eq. 14.
    pub riccati_feedback: bool,
    /// Friction compensation.
    pub friction: FrictionCompensation,
    /// Torque limits per joint (N m, symmetric) for the safety layer, which saturates at the
    /// smaller of these and its own; `None` = the model's.
    pub torque_limits: Option<[f64; NUM_JOINTS]>,
    /// Hold law of the watchdog: PD stiffness towards the held joint positions (N m/rad).
    pub hold_kp: f64,
    /// Hold law damping (N m s/rad).
    pub hold_kd: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        let g = TrackingGains::default();
        ControllerConfig {
            kp: g.kp,
            kd: g.kd,
            riccati_feedback: g.riccati_feedback,
            friction: FrictionCompensation::none(),
            torque_limits: None,
            hold_kp: 60.0,
            hold_kd: 8.0,
        }
    }
}

impl ControllerConfig {
    /// The mpc-runtime gains.
    pub fn gains(&self) -> TrackingGains {
        TrackingGains { kp: self.kp, kd: self.kd, riccati_feedback: self.riccati_feedback }
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("kp", self.kp), ("kd", self.kd), ("hold_kp", self.hold_kp), ("hold_kd", self.hold_kd)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("controller {name} = {v} (must be finite, >= 0)"));
            }
        }
        if let Some(l) = self.torque_limits {
            if let Some(v) = l.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
                return Err(format!("torque limit {v} (must be finite, > 0)"));
            }
        }
        self.friction.validate()
    }
}

/// The torque of one control cycle, term by term.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// Time the torque is for (s, robot clock).
    pub t: f64,
    /// tau_MPC (eq. 14 on the plan, with the Riccati feedback if enabled).
    pub feedforward: [f64; NUM_JOINTS],
    /// tau_PD.
    pub pd: [f64; NUM_JOINTS],
    /// tau_FC.
    pub friction: [f64; NUM_JOINTS],
    /// The sum, what the safety layer is asked for (may be non-finite when the plan is).
    pub requested: [f64; NUM_JOINTS],
    /// Sequence number of the plan used.
    pub plan_seq: u64,
}

/// What the controller asked for over a run (the safety layer counts the saturation).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ControlStats {
    /// Control cycles computed.
    pub cycles: u64,
    /// Cycles in which a joint's requested torque was not finite.
    pub non_finite: u64,
    /// Largest |requested| torque per joint (finite ones).
    pub peak_requested: [f64; NUM_JOINTS],
}

/// The low-level controller (eq. 23).
#[derive(Clone, Debug)]
pub struct LowLevelController {
    model: Model,
    cfg: ControllerConfig,
    limits: [f64; NUM_JOINTS],
    stats: ControlStats,
}

impl LowLevelController {
    /// A controller for `model` (the planning model's dynamics give eq. 14).
    pub fn new(model: &Model, cfg: ControllerConfig) -> Result<Self, String> {
        cfg.validate()?;
        let limits = cfg.torque_limits.unwrap_or_else(|| model.torque_limits());
        Ok(LowLevelController { model: model.clone(), cfg, limits, stats: ControlStats::default() })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// Torque limits in force (N m).
    pub fn torque_limits(&self) -> [f64; NUM_JOINTS] {
        self.limits
    }

    /// The model (eq. 14).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The statistics so far.
    pub fn stats(&self) -> &ControlStats {
        &self.stats
    }

    fn finish(&mut self, mut out: ControlOutput) -> ControlOutput {
        for j in 0..NUM_JOINTS {
            out.requested[j] = out.feedforward[j] + out.pd[j] + out.friction[j];
        }
        self.stats.cycles += 1;
        if out.requested.iter().any(|v| !v.is_finite()) {
            self.stats.non_finite += 1;
        }
        for j in 0..NUM_JOINTS {
            if out.requested[j].is_finite() {
                self.stats.peak_requested[j] = self.stats.peak_requested[j].max(out.requested[j].abs());
            }
        }
        out
    }

    /// Eq. 23 at time `t` and estimated state `x`, tracking `plan`.
    pub fn compute(&mut self, plan: &Plan, t: f64, x: &[f64; NX]) -> ControlOutput {
        let s = plan.sample(t);
        let tt = tracking_torque_at::<NQ, NJ, NX, { models::NU }>(&self.model, plan, &s, x, &self.cfg.gains());
        let v: [f64; NJ] = match self.cfg.friction.source {
            FrictionVelocity::Planned => core::array::from_fn(|j| s.x[NQ + NB + j]),
            FrictionVelocity::Measured => core::array::from_fn(|j| x[NQ + NB + j]),
        };
        let out = ControlOutput {
            t,
            feedforward: tt.feedforward,
            pd: tt.pd,
            friction: self.cfg.friction.torque(&v),
            plan_seq: plan.seq,
            ..Default::default()
        };
        self.finish(out)
    }

    /// The hold law of the watchdog: the last plan's end state held with damping, i.e. eq. 14
    /// at the plan's last node (static: zero joint accelerations, the plan's last contact
    /// forces) plus PD towards the end state's joint positions at zero velocity (`hold_kp`,
    /// `hold_kd`) plus friction compensation at the measured velocity.
    pub fn hold(&mut self, plan: &Plan, t: f64, x: &[f64; NX]) -> ControlOutput {
        let n = plan.x.len();
        let (xe, ue) = match (plan.x.last(), plan.u.last()) {
            (Some(xe), Some(ue)) if n > 0 => (*xe, *ue),
            _ => return self.damping_only(t, x),
        };
        let mut xs = xe;
        for v in &mut xs[NQ..] {
            *v = 0.0;
        }
        let mut u = ue;
        for a in &mut u[..NJ] {
            *a = 0.0;
        }
        let (ff, _) = dynamics::joint_torques(&self.model, &xs, &u);
        let v: [f64; NJ] = core::array::from_fn(|j| x[NQ + NB + j]);
        let pd = core::array::from_fn(|j| self.cfg.hold_kp * (xe[NB + j] - x[NB + j]) - self.cfg.hold_kd * v[j]);
        let out = ControlOutput {
            t,
            feedforward: ff,
            pd,
            friction: self.cfg.friction.torque(&v),
            plan_seq: plan.seq,
            ..Default::default()
        };
        self.finish(out)
    }

    /// Damping only: `-hold_kd * qdot_j` (the safe stop, and the hold when no plan exists).
    pub fn damping_only(&mut self, t: f64, x: &[f64; NX]) -> ControlOutput {
        let pd = core::array::from_fn(|j| -self.cfg.hold_kd * x[NQ + NB + j]);
        self.finish(ControlOutput { t, pd, ..Default::default() })
    }
}
