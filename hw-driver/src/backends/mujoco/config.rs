//! Configuration of the simulated robot: which MJCF, how it is changed at load time, and the
//! names it uses for the robot's joints and feet ([`MjcfNames`]); the backend's errors.

use std::fmt;
use std::path::PathBuf;

use crate::error::RobotError;
use crate::robot::NUM_JOINTS;
use crate::sensors::SensorConfig;

use super::super::plant::PlantEdit;
use super::DEFAULT_MODEL_PATH;

/// MuJoCo's integrators (`<option integrator=...>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integrator {
    /// Semi-implicit Euler (MuJoCo's "Euler"; joint damping is integrated implicitly).
    Euler,
    /// 4th-order Runge-Kutta (four force evaluations per step).
    Rk4,
    /// Implicit in velocity, with the RNE derivative.
    Implicit,
    /// Implicit in velocity without the RNE derivative (the model's choice).
    ImplicitFast,
    /// MuJoCo 3.17's discrete step map (constraint solve in the effective metric).
    Discrete,
}

impl Integrator {
    pub(crate) fn to_mj(self) -> i32 {
        match self {
            Integrator::Euler => 0,
            Integrator::Rk4 => 1,
            Integrator::Implicit => 2,
            Integrator::ImplicitFast => 3,
            Integrator::Discrete => 4,
        }
    }

    pub(crate) fn from_mj(v: i32) -> Option<Self> {
        Some(match v {
            0 => Integrator::Euler,
            1 => Integrator::Rk4,
            2 => Integrator::Implicit,
            3 => Integrator::ImplicitFast,
            4 => Integrator::Discrete,
            _ => return None,
        })
    }

    /// The MJCF keyword.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Euler => "Euler",
            Integrator::Rk4 => "RK4",
            Integrator::Implicit => "implicit",
            Integrator::ImplicitFast => "implicitfast",
            Integrator::Discrete => "discrete",
        }
    }
}

/// The MJCF's names of the robot's parts: the actuated joints in the order of `q` (hip 0, knee 0,
/// hip 1, knee 1) and the feet (a geom and a site each), foot 0 then foot 1. By default the
/// URDF's names ([`MjcfNames::of_model`]); a user's MJCF of other names gives its own.
#[derive(Clone, Debug, PartialEq)]
pub struct MjcfNames {
    /// Hinge joints of the actuated joints, in the order of `q` (as many as the robot has).
    pub joints: Vec<String>,
    /// Foot geoms and sites, foot 0 then foot 1.
    pub feet: [String; 2],
}

impl MjcfNames {
    /// The names of `model`'s URDF (its joints and foot frames).
    pub fn of_model(model: &models::Model) -> Self {
        MjcfNames {
            joints: model.joints.iter().map(|j| j.name.clone()).collect(),
            feet: core::array::from_fn(|k| model.feet[k].name.clone()),
        }
    }
}

impl Default for MjcfNames {
    /// AMBER-3M's (and RABBIT's) names.
    fn default() -> Self {
        MjcfNames {
            joints: ["left_hip", "left_knee", "right_hip", "right_knee"].map(String::from).to_vec(),
            feet: ["left_foot", "right_foot"].map(String::from),
        }
    }
}

/// Set-up of the simulated robot. `Default` = the MJCF as written (ideal joints, ideal
/// sensors) from [`DEFAULT_MODEL_PATH`].
#[derive(Clone, Debug, PartialEq)]
pub struct MujocoConfig {
    /// The MJCF file.
    pub model_path: PathBuf,
    /// Its names of the joints and feet.
    pub names: MjcfNames,
    /// Viscous joint damping (N m s/rad) per actuated joint; replaces the MJCF's.
    pub joint_damping: [f64; NUM_JOINTS],
    /// Coulomb joint friction (N m) per actuated joint (MuJoCo `frictionloss`); replaces the MJCF's.
    pub joint_frictionloss: [f64; NUM_JOINTS],
    /// Reflected rotor inertia (kg m^2) per actuated joint; `None` = the MJCF's (0.4263186),
    /// `Some([0.0; 4])` = a robot without it. The MPC's model must agree.
    pub armature: Option<[f64; NUM_JOINTS]>,
    /// Integrator; `None` = the MJCF's (implicitfast).
    pub integrator: Option<Integrator>,
    /// Contact `solref` (time constant s, damping ratio) of feet and floor; `None` = the MJCF's
    /// (0.002, 1).
    pub contact_solref: Option<[f64; 2]>,
    /// Sliding friction coefficient of feet and floor; `None` = the MJCF's (0.6).
    pub friction: Option<f64>,
    /// Sensor noise, quantization, latency.
    pub sensors: SensorConfig,
    /// Watchdog: fault when enabled and no torque command arrived for this many cycles.
    pub command_timeout_cycles: Option<u64>,
    /// The control cycle (s): each [`MujocoRobot::step`] integrates this long, in MuJoCo steps
    /// of the MJCF's timestep, which must divide it.
    pub control_period: f64,
    /// Link masses, COMs, inertias, foot radius, contact solimp ([`PlantEdit`]).
    pub plant: PlantEdit,
}

impl Default for MujocoConfig {
    fn default() -> Self {
        MujocoConfig {
            model_path: PathBuf::from(DEFAULT_MODEL_PATH),
            names: MjcfNames::default(),
            joint_damping: [0.0; NUM_JOINTS],
            joint_frictionloss: [0.0; NUM_JOINTS],
            armature: None,
            integrator: None,
            contact_solref: None,
            friction: None,
            sensors: SensorConfig::ideal(),
            command_timeout_cycles: None,
            control_period: 0.001,
            plant: PlantEdit::default(),
        }
    }
}

impl MujocoConfig {
    /// Default configuration for another MJCF file.
    pub fn with_model_path(path: impl Into<PathBuf>) -> Self {
        MujocoConfig { model_path: path.into(), ..Self::default() }
    }

    /// Default configuration for the MJCF `path` of `model`, its parts named as in the model's
    /// URDF.
    pub fn for_model(path: impl Into<PathBuf>, model: &models::Model) -> Self {
        MujocoConfig { model_path: path.into(), names: MjcfNames::of_model(model), ..Self::default() }
    }

    /// Default configuration for `path` if given, else for the shipped `models/amber3m.xml` (a
    /// command line's `--mjcf`).
    pub fn for_mjcf(path: Option<&std::path::Path>) -> Self {
        path.map(Self::with_model_path).unwrap_or_default()
    }

    /// Check every number.
    pub fn validate(&self) -> Result<(), MujocoError> {
        let bad = |what: &str, v: f64| MujocoError::InvalidConfig(format!("{what} = {v}"));
        for &v in &self.joint_damping {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad("joint_damping (must be finite, >= 0)", v));
            }
        }
        for &v in &self.joint_frictionloss {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad("joint_frictionloss (must be finite, >= 0)", v));
            }
        }
        if let Some(a) = &self.armature {
            for &v in a {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad("armature (must be finite, >= 0)", v));
                }
            }
        }
        if let Some([tc, dr]) = self.contact_solref {
            if !(tc.is_finite() && dr.is_finite() && tc > 0.0 && dr > 0.0) {
                return Err(MujocoError::InvalidConfig(format!(
                    "contact_solref = [{tc}, {dr}] (both must be finite and > 0)"
                )));
            }
        }
        if let Some(mu) = self.friction {
            if !(mu.is_finite() && mu >= 0.0) {
                return Err(bad("friction (must be finite, >= 0)", mu));
            }
        }
        if self.command_timeout_cycles == Some(0) {
            return Err(MujocoError::InvalidConfig("command_timeout_cycles must be >= 1".into()));
        }
        self.plant.validate().map_err(MujocoError::InvalidConfig)?;
        self.sensors.validate().map_err(MujocoError::InvalidConfig)
    }
}

/// Errors of the MuJoCo backend's set-up and simulator-only calls.
#[derive(Clone, Debug, PartialEq)]
pub enum MujocoError {
    /// The linked libmujoco is not the version mujoco-rs was generated for.
    VersionMismatch {
        /// `mj_version()` of the loaded library.
        linked: i32,
        /// What mujoco-rs expects (3017000 = 3.17.0).
        expected: i32,
    },
    /// The model file does not exist or its path is unusable.
    ModelNotFound(PathBuf),
    /// MuJoCo refused the model; its message is attached.
    Load {
        /// The file.
        path: PathBuf,
        /// MuJoCo's error message.
        message: String,
    },
    /// The model loads but lacks what this backend needs (see the module doc).
    ModelStructure(String),
    /// A configuration value is out of range.
    InvalidConfig(String),
    /// A state (q, qdot) is not finite or out of range.
    InvalidState(String),
    /// A push is malformed (non-finite, in the past, shorter than a step).
    InvalidPush(String),
    /// MuJoCo failed (allocation, incompatible model swap).
    Mujoco(String),
}

impl fmt::Display for MujocoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MujocoError::VersionMismatch { linked, expected } => write!(
                f,
                "libmujoco version {linked} is linked, mujoco-rs expects {expected} \
                 (run scripts/setup-mujoco.sh; MUJOCO_DYNAMIC_LINK_DIR must point at MuJoCo 3.17.0)"
            ),
            MujocoError::ModelNotFound(p) => write!(f, "model file not found: {}", p.display()),
            MujocoError::Load { path, message } => {
                write!(f, "MuJoCo could not load {}: {message}", path.display())
            }
            MujocoError::ModelStructure(s) => write!(f, "model structure: {s}"),
            MujocoError::InvalidConfig(s) => write!(f, "invalid configuration: {s}"),
            MujocoError::InvalidState(s) => write!(f, "invalid state: {s}"),
            MujocoError::InvalidPush(s) => write!(f, "invalid push: {s}"),
            MujocoError::Mujoco(s) => write!(f, "MuJoCo: {s}"),
        }
    }
}

impl std::error::Error for MujocoError {}

impl From<MujocoError> for RobotError {
    fn from(e: MujocoError) -> Self {
        RobotError::Backend(e.to_string())
    }
}
