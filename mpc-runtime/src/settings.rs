//! Settings of the MPC as plain data with documented defaults (serde; a JSON configuration file
//! may give any subset of the fields).

use models::{Model, NB};
use serde::{Deserialize, Serialize};

pub use ocp_core::settings::{QpSolverKind, SqpSettings};

/// Everything that configures one MPC.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcSettings {
    /// Shooting interval, s (paper: 15 ms).
    pub dt: f64,
    /// Prediction horizon, s (paper: 0.2, 0.5, 1.0, 2.0).
    pub horizon: f64,
    /// The SQP.
    pub sqp: SqpSettings,
    /// Cost weights of eq. 17.
    pub weights: Weights,
    /// Constraints of Sec. III-D.
    pub constraints: ConstraintSettings,
    /// Terminal cost, eq. 18.
    pub terminal: TerminalCost,
    /// Which QP solver.
    pub qp_solver: QpSolverKind,
    /// Whole-body or lumped-mass planning model (the paper's comparison).
    pub model_variant: ModelVariant,
    /// Predict touchdowns with the impact map of eqs. 6-8 (true, our default) or with the
    /// identity as in the paper (false).
    pub impact_map: bool,
    /// How the contact schedule follows the robot's touchdowns.
    pub contact_timing: ContactTiming,
    /// Outer speed loop (our addition): after each step, the speed the reference is asked for
    /// moves by this gain times the commanded speed minus the step's measured mean speed, so
    /// that a plant unlike the model (soft ground, other masses) still walks at the command
    /// (0: off, the reference walks at the command as given). Measured (README, issue 11): with
    /// 0.3 the MPC + HZD walks 0.487 m/s on the shipped MJCF and 0.496 m/s on MuJoCo's default
    /// soft contact at a 0.5 m/s command, where without it the soft ground walked 0.416.
    pub speed_loop_gain: f64,
}

/// How the contact schedule follows the robot ([`crate::schedule::ContactSchedule::touchdown`],
/// [`crate::schedule::ContactSchedule::extend_swing`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ContactTiming {
    /// Re-time the schedule from the robot's touchdowns (false: the fixed clock of the paper).
    pub follow_robot: bool,
    /// A touchdown that has not come is expected this much later, s (one shooting interval:
    /// the plan keeps a swing foot it can still bring down).
    pub late_lead: f64,
    /// A swing is extended at most this much beyond its scheduled duration, s.
    pub max_extension: f64,
}

impl Default for ContactTiming {
    fn default() -> Self {
        ContactTiming { follow_robot: true, late_lead: 0.015, max_extension: 0.15 }
    }
}

impl Default for MpcSettings {
    fn default() -> Self {
        MpcSettings {
            dt: 0.015,
            horizon: 1.0,
            sqp: SqpSettings::default(),
            weights: Weights::default(),
            constraints: ConstraintSettings::default(),
            terminal: TerminalCost::Lqr { rho: 1.0 },
            qp_solver: QpSolverKind::Riccati,
            model_variant: ModelVariant::WholeBody,
            impact_map: true,
            contact_timing: ContactTiming::default(),
            speed_loop_gain: 0.3,
        }
    }
}

impl MpcSettings {
    /// The defaults for `model` with the robot-dependent numbers of `robot` (the weights sized
    /// for its joints, [`Weights::for_model`]; the force and torque barrier relaxations and the
    /// contact-force input weights scaled from AMBER-3M's by mass and torque limit:
    /// [`models::robot_settings`]); AMBER-3M's are the defaults.
    pub fn for_robot(model: &Model, robot: &models::robot_settings::RobotSettings) -> Self {
        let mut s = MpcSettings { weights: Weights::for_model(model), ..MpcSettings::default() };
        s.constraints.barrier_delta_force = robot.barrier_delta_force;
        s.constraints.barrier_delta_torque = robot.barrier_delta_torque;
        let nj = model.nj();
        s.weights.input[nj..].fill(robot.force_weight);
        s
    }

    /// Number of shooting intervals N = round(horizon / dt) (at least 1).
    pub fn intervals(&self) -> usize {
        ((self.horizon / self.dt).round() as usize).max(1)
    }

    /// Read settings from a JSON file; missing fields take their defaults.
    pub fn from_json_file(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let s: MpcSettings = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        s.validate()?;
        Ok(s)
    }

    /// Check the settings for values that cannot work.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{name} must be positive and finite, is {v}"))
            }
        };
        pos("dt", self.dt)?;
        pos("horizon", self.horizon)?;
        pos("constraints.friction_coefficient", self.constraints.friction_coefficient)?;
        pos("constraints.barrier_mu", self.constraints.barrier_mu)?;
        pos("constraints.barrier_delta_force", self.constraints.barrier_delta_force)?;
        pos("constraints.barrier_delta_joint", self.constraints.barrier_delta_joint)?;
        pos("constraints.barrier_delta_torque", self.constraints.barrier_delta_torque)?;
        if self.sqp.max_iterations == 0 {
            return Err("sqp.max_iterations must be at least 1".into());
        }
        let w = &self.weights;
        for (name, v) in w
            .state
            .iter()
            .chain(&w.input)
            .chain(&w.foot_position)
            .chain(&w.foot_velocity)
            .chain(&w.foot_acceleration)
            .enumerate()
            .map(|(i, v)| (i, *v))
        {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("weight #{name} must be non-negative, is {v}"));
            }
        }
        if let TerminalCost::Lqr { rho } = self.terminal {
            pos("terminal.rho", rho)?;
        }
        if !(self.speed_loop_gain.is_finite() && (0.0..=1.0).contains(&self.speed_loop_gain)) {
            return Err(format!("speed_loop_gain must be within 0..1, is {}", self.speed_loop_gain));
        }
        let ct = &self.contact_timing;
        for (name, v) in
            [("contact_timing.late_lead", ct.late_lead), ("contact_timing.max_extension", ct.max_extension)]
        {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(format!("{name} must be within 0..1 s, is {v}"));
            }
        }
        Ok(())
    }
}

/// Diagonal weights of eq. 17: Q (state), R (input), W (feet position, velocity, acceleration).
/// Q and R have one entry per state and input of the robot (AMBER-3M's 14 and 8 by default;
/// [`Weights::for_model`] for another robot, [`Weights::check_sizes`]).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Weights {
    /// Q: x, z, pitch, the joints (leg 0's from the hip down, then leg 1's), then their rates.
    pub state: Vec<f64>,
    /// R: the joint accelerations, then fx0, fz0, fx1, fz1.
    pub input: Vec<f64>,
    /// W, foot position (x, z), applied to swing feet.
    pub foot_position: [f64; 2],
    /// W, foot velocity (x, z).
    pub foot_velocity: [f64; 2],
    /// W, foot acceleration (x, z).
    pub foot_acceleration: [f64; 2],
}

impl Default for Weights {
    fn default() -> Self {
        Self::for_joints(models::NJ)
    }
}

impl Weights {
    /// The weights of a robot of `nj` joints: AMBER-3M's per kind of coordinate (base x, z, pitch
    /// 300, 200, 300 and their rates 10, 5, 10; every joint 10 and its rate 0.5; joint
    /// accelerations 1e-3, contact forces 1e-4).
    pub fn for_joints(nj: usize) -> Self {
        let state = [300.0, 200.0, 300.0]
            .into_iter()
            .chain(std::iter::repeat_n(10.0, nj))
            .chain([10.0, 5.0, 10.0])
            .chain(std::iter::repeat_n(0.5, nj))
            .collect();
        Weights {
            state,
            input: std::iter::repeat_n(1e-3, nj).chain([1e-4; 4]).collect(),
            foot_position: [200.0, 200.0],
            foot_velocity: [2.0, 2.0],
            foot_acceleration: [1e-4, 1e-4],
        }
    }

    /// [`Weights::for_joints`] for `model`'s joints.
    pub fn for_model(model: &Model) -> Self {
        Self::for_joints(model.nj())
    }

    /// Whether Q and R have one entry per state (`nx`) and input (`nu`), with the reason if not.
    pub fn check_sizes(&self, nx: usize, nu: usize) -> Result<(), String> {
        if self.state.len() != nx || self.input.len() != nu {
            return Err(format!(
                "weights.state has {} entries and weights.input {}, the robot has {nx} states and {nu} inputs \
                 ({} joints: give {nx} and {nu}, or leave them out for the defaults)",
                self.state.len(),
                self.input.len(),
                nx / 2 - NB,
            ));
        }
        Ok(())
    }
}

/// The constraints of Sec. III-D.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConstraintSettings {
    /// Friction coefficient mu_c of eq. 22.
    pub friction_coefficient: f64,
    /// k_d of the stance-foot constraint eq. 20, 1/s.
    pub stance_kd: f64,
    /// k_p of the swing-foot constraint eq. 19, 1/s^2.
    pub swing_kp: f64,
    /// k_d of the swing-foot constraint eq. 19, 1/s.
    pub swing_kd: f64,
    /// Relaxed log-barrier weight (Feller and Ebenbauer).
    pub barrier_mu: f64,
    /// Relaxation delta for force constraints (friction cone), N.
    pub barrier_delta_force: f64,
    /// Relaxation delta for joint position and velocity limits, rad or rad/s.
    pub barrier_delta_joint: f64,
    /// Relaxation delta for torque limits, N m.
    pub barrier_delta_torque: f64,
    /// Impose joint position and velocity limits.
    pub joint_limits: bool,
    /// Impose torque limits through eq. 14.
    pub torque_limits: bool,
}

impl Default for ConstraintSettings {
    fn default() -> Self {
        ConstraintSettings {
            friction_coefficient: 0.6,
            stance_kd: 20.0,
            swing_kp: 400.0,
            swing_kd: 40.0,
            barrier_mu: 0.1,
            barrier_delta_force: 5.0,
            barrier_delta_joint: 0.05,
            barrier_delta_torque: 5.0,
            joint_limits: true,
            torque_limits: true,
        }
    }
}

/// Terminal weight rho of eq. 18 with the HZD reference. The paper uses 10 with its own Q and R
/// (the scale of S_LQR follows them); with this project's weights, measured in MuJoCo (`amber
/// eval push`, 0.5 s-step gait at 0.5 m/s), rho = 0.1 survives the largest pushes at the 0.5 s
/// and 0.2 s horizons (45 N and 34 N), rho = 1 survives 40 N at 0.5 s but falls without a push
/// at 0.2 s, and rho = 10 survives 9 N at 0.5 s and falls at 0.2 s (all without the HZD
/// reference's foothold feedback, which later raised rho = 0.1 to 50 N and 53 N).
pub const HZD_RHO: f64 = 0.1;

/// Terminal weight rho of eq. 18 with the heuristic reference (the paper's).
pub const HEURISTIC_RHO: f64 = 1.0;

/// The terminal cost of eq. 18.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerminalCost {
    /// No terminal cost (the paper's "MPC, no terminal").
    None,
    /// rho/2 e^T S_LQR e, S_LQR from a discrete LQR about the nominal stance (paper: rho = 1 for
    /// the heuristic reference, 10 for the HZD reference).
    Lqr {
        /// The weight rho.
        rho: f64,
    },
}

/// The planning model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelVariant {
    /// The whole-body model (eq. 16).
    WholeBody,
    /// All leg inertia moved into the torso (the paper's lumped-mass comparison).
    LumpedMass,
}

#[cfg(test)]
mod robot_tests {
    use super::*;
    use models::robot_settings::RobotSettings;

    #[test]
    fn amber3m_settings_are_the_defaults_and_rabbit_scales_the_force_and_torque_terms() {
        let json = |s: &MpcSettings| serde_json::to_value(s).unwrap();
        let amber = RobotSettings::for_model(&models::Model::amber3m());
        assert_eq!(json(&MpcSettings::for_robot(&models::Model::amber3m(), &amber)), json(&MpcSettings::default()));
        let rabbit_model = models::Model::shipped("rabbit").unwrap();
        let rabbit = RobotSettings::for_model(&rabbit_model);
        let s = MpcSettings::for_robot(&rabbit_model, &rabbit);
        assert!(s.constraints.barrier_delta_force > 7.0 && s.constraints.barrier_delta_torque == 7.5);
        assert!(s.weights.input[4] < 1e-4 && s.weights.input[0] == 1e-3);
        s.validate().unwrap();
    }
}
