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
//!
//! Generic over the robot's sizes (`NQ = 3 + NJ` coordinates, `NJ` joints, `NX = 2 NQ` states,
//! `NU = NJ + 4` inputs), AMBER-3M's by default.

use models::kinematics::{forward_kinematics, forward_velocities};
use models::{dynamics, Model, NB};
use mpc_runtime::tracking::{tracking_torque_at, TrackingGains};
use mpc_runtime::Plan;

use crate::robot::NUM_JOINTS;

/// Friction compensation `tau_FC = c * tanh(v / v_eps) + b * v` per joint: Coulomb torque `c`
/// (N m) with a smooth sign of width `v_eps` (rad/s), viscous coefficient `b` (N m s/rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionCompensation<const NJ: usize = NUM_JOINTS> {
    /// Coulomb friction torque per joint (N m), >= 0.
    pub coulomb: [f64; NJ],
    /// Viscous friction coefficient per joint (N m s/rad), >= 0.
    pub viscous: [f64; NJ],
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

impl<const NJ: usize> FrictionCompensation<NJ> {
    /// No compensation (ideal joints, e.g. MuJoCo's default MJCF).
    pub fn none() -> Self {
        FrictionCompensation {
            coulomb: [0.0; NJ],
            viscous: [0.0; NJ],
            velocity_epsilon: 0.05,
            source: FrictionVelocity::Planned,
        }
    }

    /// Compensation of the given Coulomb and viscous friction, evaluated at the planned velocity.
    pub fn new(coulomb: [f64; NJ], viscous: [f64; NJ]) -> Self {
        FrictionCompensation { coulomb, viscous, ..Self::none() }
    }

    /// The compensation torque at joint velocity `v`.
    pub fn torque(&self, v: &[f64; NJ]) -> [f64; NJ] {
        core::array::from_fn(|j| self.coulomb[j] * (v[j] / self.velocity_epsilon).tanh() + self.viscous[j] * v[j])
    }

    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        for j in 0..NJ {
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

impl<const NJ: usize> Default for FrictionCompensation<NJ> {
    fn default() -> Self {
        Self::none()
    }
}

/// Set-up of the low-level controller of a robot of `NJ` joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig<const NJ: usize = NUM_JOINTS> {
    /// Joint PD gains and whether the plan's Riccati feedback is added (mpc-runtime's).
    pub kp: f64,
    /// Joint PD damping (N m s/rad).
    pub kd: f64,
    /// Add the plan's Riccati feedback before eq. 14.
    pub riccati_feedback: bool,
    /// Friction compensation.
    pub friction: FrictionCompensation<NJ>,
    /// Torque limits per joint (N m, symmetric) for the safety layer, which saturates at the
    /// smaller of these and its own; `None` = the model's.
    pub torque_limits: Option<[f64; NJ]>,
    /// Hold law of the watchdog: PD stiffness towards the held joint positions (N m/rad).
    pub hold_kp: f64,
    /// Hold law damping (N m s/rad).
    pub hold_kd: f64,
}

impl<const NJ: usize> Default for ControllerConfig<NJ> {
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

impl<const NJ: usize> ControllerConfig<NJ> {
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
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput<const NJ: usize = NUM_JOINTS> {
    /// Time the torque is for (s, robot clock).
    pub t: f64,
    /// tau_MPC (eq. 14 on the plan, with the Riccati feedback if enabled).
    pub feedforward: [f64; NJ],
    /// tau_PD.
    pub pd: [f64; NJ],
    /// tau_FC.
    pub friction: [f64; NJ],
    /// The sum, what the safety layer is asked for (may be non-finite when the plan is).
    pub requested: [f64; NJ],
    /// Sequence number of the plan used.
    pub plan_seq: u64,
}

// Written out: arrays have `Default` only up to 32 entries, not for every `NJ`.
impl<const NJ: usize> Default for ControlOutput<NJ> {
    fn default() -> Self {
        ControlOutput {
            t: 0.0,
            feedforward: [0.0; NJ],
            pd: [0.0; NJ],
            friction: [0.0; NJ],
            requested: [0.0; NJ],
            plan_seq: 0,
        }
    }
}

/// What the controller asked for over a run (the safety layer counts the saturation).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlStats<const NJ: usize = NUM_JOINTS> {
    /// Control cycles computed.
    pub cycles: u64,
    /// Cycles in which a joint's requested torque was not finite.
    pub non_finite: u64,
    /// Largest |requested| torque per joint (finite ones).
    pub peak_requested: [f64; NJ],
}

impl<const NJ: usize> Default for ControlStats<NJ> {
    fn default() -> Self {
        ControlStats { cycles: 0, non_finite: 0, peak_requested: [0.0; NJ] }
    }
}

/// The low-level controller (eq. 23) of a robot of `NQ` coordinates, `NJ` joints, `NX` states,
/// `NU` inputs.
#[derive(Clone, Debug)]
pub struct LowLevelController<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
> {
    model: Model,
    cfg: ControllerConfig<NJ>,
    limits: [f64; NJ],
    stats: ControlStats<NJ>,
}

impl LowLevelController {
    /// A controller for AMBER-3M's `model` (the planning model's dynamics give eq. 14;
    /// [`LowLevelController::with_sizes`] at AMBER-3M's sizes).
    pub fn new(model: &Model, cfg: ControllerConfig) -> Result<Self, String> {
        Self::with_sizes(model, cfg)
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> LowLevelController<NQ, NJ, NX, NU> {
    /// A controller for `model` of these sizes (`LowLevelController::<NQ, NJ, NX, NU>::with_sizes`;
    /// the planning model's dynamics give eq. 14). Errors on an invalid configuration or a model
    /// of other sizes.
    pub fn with_sizes(model: &Model, cfg: ControllerConfig<NJ>) -> Result<Self, String> {
        const {
            assert!(
                NQ == NB + NJ && NX == 2 * NQ && NU == NJ + models::NLAMBDA,
                "the sizes of one robot: NQ = 3 + NJ, NX = 2 NQ, NU = NJ + 4"
            )
        };
        cfg.validate()?;
        if model.nq() != NQ {
            return Err(format!("controller for {NQ} coordinates, model {} has {}", model.name, model.nq()));
        }
        let limits = cfg.torque_limits.unwrap_or_else(|| model.torque_limits());
        Ok(LowLevelController { model: model.clone(), cfg, limits, stats: ControlStats::default() })
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig<NJ> {
        &self.cfg
    }

    /// Torque limits in force (N m).
    pub fn torque_limits(&self) -> [f64; NJ] {
        self.limits
    }

    /// The model (eq. 14).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The statistics so far.
    pub fn stats(&self) -> &ControlStats<NJ> {
        &self.stats
    }

    fn finish(&mut self, mut out: ControlOutput<NJ>) -> ControlOutput<NJ> {
        for j in 0..NJ {
            out.requested[j] = out.feedforward[j] + out.pd[j] + out.friction[j];
        }
        self.stats.cycles += 1;
        if out.requested.iter().any(|v| !v.is_finite()) {
            self.stats.non_finite += 1;
        }
        for j in 0..NJ {
            if out.requested[j].is_finite() {
                self.stats.peak_requested[j] = self.stats.peak_requested[j].max(out.requested[j].abs());
            }
        }
        out
    }

    /// Eq. 23 at time `t` and estimated state `x`, tracking `plan`.
    pub fn compute(&mut self, plan: &Plan<NX, NU>, t: f64, x: &[f64; NX]) -> ControlOutput<NJ> {
        let s = plan.sample(t);
        let tt = tracking_torque_at::<NQ, NJ, NX, NU>(&self.model, plan, &s, x, &self.cfg.gains());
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
    pub fn hold(&mut self, plan: &Plan<NX, NU>, t: f64, x: &[f64; NX]) -> ControlOutput<NJ> {
        let n = plan.x.len();
        let (xe, ue) = match (plan.x.last(), plan.u.last()) {
            (Some(xe), Some(ue)) if n > 0 => (*xe, *ue),
            _ => return self.damping_only(t, x),
        };
        // Eq. 14 at (q_e, qdot = 0) with qdd_j = 0 and the last contact forces.
        let q: [f64; NQ] = core::array::from_fn(|i| xe[i]);
        let qd = [0.0; NQ];
        let lambda: [f64; models::NLAMBDA] = core::array::from_fn(|i| ue[NJ + i]);
        let kin = forward_kinematics(&self.model, &q);
        let vel = forward_velocities(&self.model, &kin, &qd);
        let (ff, _, _) = dynamics::joint_torques_of(&self.model, &kin, &vel, &qd, &[0.0; NJ], &lambda);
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
    pub fn damping_only(&mut self, t: f64, x: &[f64; NX]) -> ControlOutput<NJ> {
        let pd = core::array::from_fn(|j| -self.cfg.hold_kd * x[NQ + NB + j]);
        self.finish(ControlOutput { t, pd, ..Default::default() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_robots::{heron, heron_double_support, static_support, HERON_NJ, HERON_NQ, HERON_NU, HERON_NX};
    use mpc_runtime::stats::SolveStats;
    use nalgebra::SMatrix;

    type HeronController = LowLevelController<HERON_NQ, HERON_NJ, HERON_NX, HERON_NU>;

    /// A plan that stands still at `q` on both feet with the static contact forces.
    fn standing_plan(q: &[f64; HERON_NQ], fz: [f64; 2]) -> Plan<HERON_NX, HERON_NU> {
        let x: [f64; HERON_NX] = core::array::from_fn(|i| if i < HERON_NQ { q[i] } else { 0.0 });
        let mut u = [0.0; HERON_NU];
        u[HERON_NJ + 1] = fz[0];
        u[HERON_NJ + 3] = fz[1];
        Plan {
            t0: 0.0,
            dt: 0.02,
            times: vec![0.0, 0.02, 0.04],
            x: vec![x; 3],
            u: vec![u; 2],
            gains: vec![SMatrix::zeros(); 2],
            phase: vec![[true, true]; 3],
            stats: SolveStats::default(),
            seq: 7,
        }
    }

    #[test]
    fn the_heron_standing_gets_its_static_torques_and_pd_on_its_sixth_joint() {
        let m = heron();
        let q = heron_double_support(&m);
        let (fz, tau) = static_support::<HERON_NQ, HERON_NJ>(&m, &q);
        let plan = standing_plan(&q, fz);
        let friction = FrictionCompensation {
            coulomb: [0.0, 0.0, 0.0, 0.0, 0.0, 2.0],
            viscous: [0.0, 0.0, 0.0, 0.0, 0.0, 0.5],
            source: FrictionVelocity::Measured,
            ..FrictionCompensation::none()
        };
        let cfg = ControllerConfig { friction, riccati_feedback: false, ..ControllerConfig::default() };
        let mut c = HeronController::with_sizes(&m, cfg).unwrap();
        assert_eq!(c.torque_limits(), [60.0; HERON_NJ]);
        // At the plan's state: eq. 14 is the static torque (g_j - J_j^T lambda), no PD.
        let x = plan.x[0];
        let out = c.compute(&plan, 0.01, &x);
        for j in 0..HERON_NJ {
            assert!((out.feedforward[j] - tau[j]).abs() < 1e-9, "joint {j}: {} vs {}", out.feedforward[j], tau[j]);
            assert_eq!(out.pd[j], 0.0);
            assert_eq!(out.requested[j], out.feedforward[j]);
        }
        assert_eq!(out.plan_seq, 7);
        // The right ankle 0.01 rad off and moving at 0.2 rad/s: PD and friction on it alone.
        let mut xm = x;
        xm[8] += 0.01;
        xm[HERON_NQ + 8] = 0.2;
        let out = c.compute(&plan, 0.01, &xm);
        let pd = -cfg.kp * 0.01 - cfg.kd * 0.2;
        let fc = 2.0 * (0.2f64 / 0.05).tanh() + 0.5 * 0.2;
        assert!((out.pd[5] - pd).abs() < 1e-9 && out.pd[..5] == [0.0; 5], "{:?}", out.pd);
        assert!((out.friction[5] - fc).abs() < 1e-12 && out.friction[..5] == [0.0; 5], "{:?}", out.friction);
        assert!((out.requested[5] - (tau[5] + pd + fc)).abs() < 1e-9);
        // The hold law: the same static torque, PD towards the end state at zero velocity.
        let out = c.hold(&plan, 0.5, &xm);
        for j in 0..HERON_NJ {
            assert!((out.feedforward[j] - tau[j]).abs() < 1e-9, "hold, joint {j}");
        }
        let hold_pd = -cfg.hold_kp * 0.01 - cfg.hold_kd * 0.2;
        assert!((out.pd[5] - hold_pd).abs() < 1e-9, "{:?}", out.pd);
        let out = c.damping_only(0.6, &xm);
        assert_eq!(out.pd, [0.0, 0.0, 0.0, 0.0, 0.0, -cfg.hold_kd * 0.2]);
        assert_eq!(c.stats().cycles, 4);
        assert!(HeronController::with_sizes(&Model::amber3m(), cfg).is_err(), "a model of other sizes");
    }
}
