//! The simulated AMBER-3M: MuJoCo 3.17 (through `mujoco-rs` 7.0) over `models/amber3m.xml`.
//!
//! [`MujocoRobot`] implements [`Robot`]: one control cycle of [`MujocoConfig::control_period`]
//! (1 ms) = as many MuJoCo steps of the model's timestep as fit in it (one for the shipped MJCF;
//! an MJCF whose timestep does not divide the period is rejected at load). On top of the interface it offers what only a simulator can: setting the full
//! state, pushes (a force on the torso for a duration, through `xfrc_applied`), joint friction
//! and damping, sensor noise / quantization / latency (see [`crate::sensors`]) and ground truth
//! (full `q`, `qdot`, foot positions, foot contact forces, mass matrix, momentum) for tests and
//! logs. [`MujocoDynamics`] evaluates MuJoCo's mass matrix and bias forces at arbitrary states.
//!
//! The MJCF must have the structure of `models/amber3m.xml` (checked at load): root joints
//! `root_x`, `root_z`, `root_pitch` and joints `left_hip`, `left_knee`, `right_hip`,
//! `right_knee` at qpos / qvel addresses 0..7 in that order (so MuJoCo's qpos/qvel are our
//! q/qdot), motors `left_hip_motor` ... `right_knee_motor` on those joints with gear 1, body
//! `torso`, foot geoms and sites `left_foot` / `right_foot`, geom `floor`.
//!
//! Timing of one [`MujocoRobot::step`] from time `t_k` to `t_{k+1} = t_k + dt`: the held torque
//! command (zero unless enabled) and the pushes active at step k act over the whole step;
//! MuJoCo integrates; the kinematics are refreshed at `q_{k+1}` (foot positions, COM); the
//! sensors measure `(q_{k+1}, qdot_{k+1})` stamped `t_{k+1}`. Contact forces are those the
//! constraint solver applied during the step just taken.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::mujoco_c::{mjVERSION_HEADER, mj_version};
use mujoco_rs::prelude::{MjData, MjModel, MjtObjBase, MjtWarning};

use crate::error::RobotError;
use crate::robot::{Fault, Robot, RobotMode, SensorSample, NQ, NUM_JOINTS};
use crate::sensors::{ActuationDelay, SensorConfig, SensorModel};

use super::plant::PlantEdit;

/// `models/amber3m.xml` of this workspace (absolute path fixed at compile time).
pub const DEFAULT_MODEL_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/amber3m.xml");

/// The MJCF's joints in qpos order.
pub const QPOS_JOINTS: [&str; NQ] =
    ["root_x", "root_z", "root_pitch", "left_hip", "left_knee", "right_hip", "right_knee"];
/// The MJCF's motors, in joint order.
pub const MOTORS: [&str; NUM_JOINTS] = ["left_hip_motor", "left_knee_motor", "right_hip_motor", "right_knee_motor"];
/// Foot geoms (and sites of the same names), left then right.
pub const FEET: [&str; 2] = ["left_foot", "right_foot"];

/// Largest |qpos| / |qvel| entry accepted as a state and before a step counts as diverged.
const STATE_BOUND: f64 = 1.0e6;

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
    fn to_mj(self) -> i32 {
        match self {
            Integrator::Euler => 0,
            Integrator::Rk4 => 1,
            Integrator::Implicit => 2,
            Integrator::ImplicitFast => 3,
            Integrator::Discrete => 4,
        }
    }

    fn from_mj(v: i32) -> Option<Self> {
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

/// Set-up of the simulated robot. `Default` = the MJCF as written (ideal joints, ideal
/// sensors) from [`DEFAULT_MODEL_PATH`].
#[derive(Clone, Debug, PartialEq)]
pub struct MujocoConfig {
    /// The MJCF file.
    pub model_path: PathBuf,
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

/// A push: a constant force on the torso over `[start, start + duration)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Push {
    /// World-frame force (N): (x, z).
    pub force: [f64; 2],
    /// Start time (s, simulation time); rounded to the nearest step.
    pub start: f64,
    /// Duration (s); rounded to a whole number of steps (at least one).
    pub duration: f64,
    /// Point of application in the torso frame (x, z; m, origin at the hip axis); `None` = the
    /// torso's centre of mass (a pure force). Elsewhere the push also carries the moment
    /// `r x F` about the torso COM.
    pub point: Option<[f64; 2]>,
}

#[derive(Clone, Copy, Debug)]
struct ScheduledPush {
    force: [f64; 2],
    /// Application point minus torso COM, torso frame (x, z).
    arm: [f64; 2],
    first_step: u64,
    end_step: u64,
}

/// Torque bookkeeping of a run (since the last reset). Requested = as written, applied = after
/// saturation to the torque limits.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct TorqueStats {
    /// Largest |requested torque| per joint (N m).
    pub peak_requested: [f64; NUM_JOINTS],
    /// Largest |applied torque| per joint (N m).
    pub peak_applied: [f64; NUM_JOINTS],
    /// Number of accepted writes that were saturated, per joint.
    pub saturated_writes: [u64; NUM_JOINTS],
    /// Number of accepted writes.
    pub writes: u64,
    /// Number of simulated steps.
    pub steps: u64,
}

/// The contact and integration parameters in force: state them beside every closed-loop result.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactParams {
    /// Effective contact solref of foot-floor pairs (solmix-weighted mix, as MuJoCo mixes).
    pub solref: [f64; 2],
    /// Effective contact solimp.
    pub solimp: [f64; 5],
    /// Sliding friction coefficient (max of the pair, as MuJoCo combines).
    pub friction: f64,
    /// Foot sphere radius (m).
    pub foot_radius: f64,
    /// Friction cone: "pyramidal" or "elliptic".
    pub cone: &'static str,
    /// impratio (friction-to-normal impedance ratio).
    pub impratio: f64,
    /// Timestep (s).
    pub timestep: f64,
    /// Integrator.
    pub integrator: Option<Integrator>,
    /// Gravity (m/s^2, positive down).
    pub gravity: f64,
}

impl fmt::Display for ContactParams {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "MuJoCo contact solref=({}, {}) solimp=({}, {}, {}, {}, {}) mu={} foot_r={} m cone={} \
             impratio={} dt={} s integrator={} g={}",
            self.solref[0],
            self.solref[1],
            self.solimp[0],
            self.solimp[1],
            self.solimp[2],
            self.solimp[3],
            self.solimp[4],
            self.friction,
            self.foot_radius,
            self.cone,
            self.impratio,
            self.timestep,
            self.integrator.map(Integrator::name).unwrap_or("?"),
            self.gravity
        )
    }
}

#[derive(Clone, Copy, Debug)]
struct Ids {
    torso: usize,
    floor: usize,
    foot_geoms: [usize; 2],
    foot_sites: [usize; 2],
}

fn check_version() -> Result<(), MujocoError> {
    // SAFETY: mj_version is a pure query of the loaded library.
    let linked = unsafe { mj_version() };
    let expected = mjVERSION_HEADER as i32;
    if linked != expected {
        return Err(MujocoError::VersionMismatch { linked, expected });
    }
    Ok(())
}

/// Load the MJCF and apply the configuration (before any MjData exists).
fn load_model(cfg: &MujocoConfig) -> Result<(Arc<MjModel>, Ids), MujocoError> {
    cfg.validate()?;
    check_version()?;
    let path = cfg.model_path.as_path();
    let path_str = path.to_str().ok_or_else(|| MujocoError::ModelNotFound(path.to_path_buf()))?;
    if path_str.contains('\0') || !path.is_file() {
        return Err(MujocoError::ModelNotFound(path.to_path_buf()));
    }
    // Size and nesting depth on the raw text: MuJoCo's XML parser recurses per level.
    models::files::read_text(path, models::files::MAX_DESCRIPTION_BYTES, "MJCF")
        .and_then(|t| models::files::check_xml_depth(&t, "MJCF"))
        .map_err(|message| MujocoError::Load { path: path.to_path_buf(), message })?;
    let mut model =
        MjModel::from_xml(path).map_err(|e| MujocoError::Load { path: path.to_path_buf(), message: e.to_string() })?;
    let ids = check_structure(&model)?;

    for j in 0..NUM_JOINTS {
        model.dof_damping_mut()[3 + j] = cfg.joint_damping[j];
        model.dof_frictionloss_mut()[3 + j] = cfg.joint_frictionloss[j];
        if let Some(a) = &cfg.armature {
            model.dof_armature_mut()[3 + j] = a[j];
        }
    }
    if let Some(i) = cfg.integrator {
        model.opt_mut().integrator = i.to_mj();
    }
    let contact_geoms = [ids.floor, ids.foot_geoms[0], ids.foot_geoms[1]];
    if let Some(sr) = cfg.contact_solref {
        for &g in &contact_geoms {
            model.geom_solref_mut()[g] = sr;
        }
    }
    if let Some(mu) = cfg.friction {
        for &g in &contact_geoms {
            model.geom_friction_mut()[g][0] = mu;
        }
    }
    cfg.plant.apply(&mut model, ids.floor, ids.foot_geoms).map_err(MujocoError::InvalidConfig)?;
    let dt = model.opt().timestep;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(MujocoError::ModelStructure(format!("timestep {dt} is not positive")));
    }
    Ok((Arc::new(model), ids))
}

/// The control period and the MuJoCo steps per cycle for an MJCF `timestep`: the timestep must
/// divide the period (a robot stepped once per cycle with a 0.5 ms timestep ran at half time).
fn substeps(timestep: f64, period: f64) -> Result<(f64, u32), MujocoError> {
    if !(period.is_finite() && period > 0.0) {
        return Err(MujocoError::InvalidConfig(format!("control period {period} s is not positive")));
    }
    let n = (period / timestep).round();
    if !((1.0..=1000.0).contains(&n) && (n * timestep - period).abs() <= 1e-9 * period) {
        return Err(MujocoError::ModelStructure(format!(
            "the MJCF's timestep {timestep} s does not divide the control period {period} s \
             (use a timestep of {period} s / n, n = 1..1000)"
        )));
    }
    Ok((period, n as u32))
}

fn check_structure(m: &MjModel) -> Result<Ids, MujocoError> {
    let s = |msg: String| MujocoError::ModelStructure(msg);
    let f = m.ffi();
    if f.nq != NQ as i64 || f.nv != NQ as i64 || f.nu != NUM_JOINTS as i64 {
        return Err(s(format!("need nq = nv = 7, nu = 4; got nq = {}, nv = {}, nu = {}", f.nq, f.nv, f.nu)));
    }
    let mut joint_ids = [0usize; NQ];
    for (i, name) in QPOS_JOINTS.iter().enumerate() {
        let id = m.name_to_id(MjtObjBase::mjOBJ_JOINT, name).ok_or_else(|| s(format!("no joint {name}")))?;
        let qadr = m.jnt_qposadr().get(id).copied().unwrap_or(-1);
        let dadr = m.jnt_dofadr().get(id).copied().unwrap_or(-1);
        if qadr != i as i32 || dadr != i as i32 {
            return Err(s(format!("joint {name} must be at qpos/qvel address {i} (is at {qadr}/{dadr})")));
        }
        joint_ids[i] = id;
    }
    for (j, name) in MOTORS.iter().enumerate() {
        let id = m.name_to_id(MjtObjBase::mjOBJ_ACTUATOR, name).ok_or_else(|| s(format!("no actuator {name}")))?;
        if id != j {
            return Err(s(format!("actuator {name} must be actuator number {j} (is {id})")));
        }
        let trn = m.actuator_trnid()[id][0];
        if trn != joint_ids[3 + j] as i32 {
            return Err(s(format!("actuator {name} must drive joint {}", QPOS_JOINTS[3 + j])));
        }
        let gear = m.actuator_gear()[id][0];
        if gear != 1.0 {
            return Err(s(format!("actuator {name} must have gear 1 (has {gear})")));
        }
        let [lo, hi] = m.actuator_ctrlrange()[id];
        if !(lo.is_finite() && hi.is_finite() && lo < 0.0 && hi > 0.0) {
            return Err(s(format!("actuator {name} needs a finite ctrlrange around 0 (has [{lo}, {hi}])")));
        }
    }
    let torso = m.name_to_id(MjtObjBase::mjOBJ_BODY, "torso").ok_or_else(|| s("no body torso".into()))?;
    let floor = m.name_to_id(MjtObjBase::mjOBJ_GEOM, "floor").ok_or_else(|| s("no geom floor".into()))?;
    let mut foot_geoms = [0usize; 2];
    let mut foot_sites = [0usize; 2];
    for (k, name) in FEET.iter().enumerate() {
        foot_geoms[k] = m.name_to_id(MjtObjBase::mjOBJ_GEOM, name).ok_or_else(|| s(format!("no geom {name}")))?;
        foot_sites[k] = m.name_to_id(MjtObjBase::mjOBJ_SITE, name).ok_or_else(|| s(format!("no site {name}")))?;
    }
    Ok(Ids { torso, floor, foot_geoms, foot_sites })
}

fn check_state(q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
    for (i, v) in q.iter().enumerate() {
        if !(v.is_finite() && v.abs() < STATE_BOUND) {
            return Err(MujocoError::InvalidState(format!("q[{i}] = {v}")));
        }
    }
    for (i, v) in qdot.iter().enumerate() {
        if !(v.is_finite() && v.abs() < STATE_BOUND) {
            return Err(MujocoError::InvalidState(format!("qdot[{i}] = {v}")));
        }
    }
    Ok(())
}

fn mat7(buf: &[f64; NQ * NQ]) -> [[f64; NQ]; NQ] {
    let mut m = [[0.0; NQ]; NQ];
    for (r, row) in m.iter_mut().enumerate() {
        row.copy_from_slice(&buf[r * NQ..(r + 1) * NQ]);
    }
    m
}

/// MuJoCo's rigid-body dynamics of the model at arbitrary states: mass matrix (`mj_fullM`
/// after `mj_forward`, armature included) and bias forces `qfrc_bias` = Coriolis, centrifugal
/// and gravity terms, i.e. `h(q, qdot)` of `D(q) qddot + h(q, qdot) = B tau + J^T lambda`.
pub struct MujocoDynamics {
    data: MjData<Arc<MjModel>>,
}

impl MujocoDynamics {
    /// Load `path` with the default configuration.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MujocoError> {
        Self::from_config(&MujocoConfig::with_model_path(path.as_ref()))
    }

    /// Load with a configuration (armature, damping ... as the robot would have them).
    pub fn from_config(cfg: &MujocoConfig) -> Result<Self, MujocoError> {
        let (model, _) = load_model(cfg)?;
        Self::from_model(model)
    }

    fn from_model(model: Arc<MjModel>) -> Result<Self, MujocoError> {
        let data = MjData::try_new(model).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        Ok(MujocoDynamics { data })
    }

    /// The MuJoCo model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.model().body_mass().iter().sum()
    }

    /// Gravity (m/s^2, positive = down).
    pub fn gravity(&self) -> f64 {
        -self.model().opt().gravity[2]
    }

    fn forward(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        check_state(q, qdot)?;
        self.data.qpos_mut().copy_from_slice(q);
        self.data.qvel_mut().copy_from_slice(qdot);
        self.data.ctrl_mut().fill(0.0);
        self.data.forward();
        Ok(())
    }

    fn full_m(&self) -> Result<[[f64; NQ]; NQ], MujocoError> {
        let mut buf = [0.0; NQ * NQ];
        self.data.full_m(&mut buf).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        Ok(mat7(&buf))
    }

    /// `D(q)` (7 x 7, row-major).
    pub fn mass_matrix(&mut self, q: &[f64; NQ]) -> Result<[[f64; NQ]; NQ], MujocoError> {
        self.forward(q, &[0.0; NQ])?;
        self.full_m()
    }

    /// `h(q, qdot)` (MuJoCo's `qfrc_bias`).
    pub fn bias_forces(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<[f64; NQ], MujocoError> {
        self.forward(q, qdot)?;
        let mut h = [0.0; NQ];
        h.copy_from_slice(self.data.qfrc_bias());
        Ok(h)
    }

    /// `(D(q), h(q, qdot))` from one `mj_forward`.
    pub fn dynamics(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<([[f64; NQ]; NQ], [f64; NQ]), MujocoError> {
        self.forward(q, qdot)?;
        let mut h = [0.0; NQ];
        h.copy_from_slice(self.data.qfrc_bias());
        Ok((self.full_m()?, h))
    }

    /// World (x, z) of the foot points (sites), left then right.
    pub fn foot_positions(&mut self, q: &[f64; NQ]) -> Result<[[f64; 2]; 2], MujocoError> {
        self.forward(q, &[0.0; NQ])?;
        let mut out = [[0.0; 2]; 2];
        for (k, name) in FEET.iter().enumerate() {
            let id = self
                .model()
                .name_to_id(MjtObjBase::mjOBJ_SITE, name)
                .ok_or_else(|| MujocoError::ModelStructure(format!("no site {name}")))?;
            let p = self.data.site_xpos()[id];
            out[k] = [p[0], p[2]];
        }
        Ok(out)
    }
}

/// The simulated AMBER-3M. See the module doc.
pub struct MujocoRobot {
    data: MjData<Arc<MjModel>>,
    scratch: MujocoDynamics,
    cfg: MujocoConfig,
    ids: Ids,
    /// The control period (s), `substeps` MuJoCo timesteps.
    dt: f64,
    substeps: u32,
    t0: f64,
    /// Control cycles since the last reset.
    steps: u64,
    limits: [[f64; 2]; NUM_JOINTS],
    command: [f64; NUM_JOINTS],
    stats: TorqueStats,
    mode: RobotMode,
    fault: Option<Fault>,
    pushes: Vec<ScheduledPush>,
    torso_com: [f64; 2],
    sensors: SensorModel,
    actuation: ActuationDelay,
    cycles_since_command: u64,
    warnings_seen: [i32; 3],
    /// Set when the simulation diverged; cleared by `set_state` / `reset`.
    needs_state: bool,
}

impl MujocoRobot {
    /// Load the model, apply the configuration, and start disabled, at time 0, in
    /// [`MujocoRobot::default_q`] at rest.
    pub fn new(cfg: MujocoConfig) -> Result<Self, MujocoError> {
        let (model, ids) = load_model(&cfg)?;
        let sensors = SensorModel::new(cfg.sensors.clone()).map_err(MujocoError::InvalidConfig)?;
        let actuation = ActuationDelay::new(cfg.sensors.actuation_latency_cycles);
        let scratch = MujocoDynamics::from_model(model.clone())?;
        let (dt, substeps) = substeps(model.opt().timestep, cfg.control_period)?;
        let mut limits = [[0.0; 2]; NUM_JOINTS];
        for (j, l) in limits.iter_mut().enumerate() {
            *l = model.actuator_ctrlrange()[j];
        }
        let ipos = model.body_ipos()[ids.torso];
        let torso_com = [ipos[0], ipos[2]];
        let data = MjData::try_new(model).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        let mut robot = MujocoRobot {
            data,
            scratch,
            cfg,
            ids,
            dt,
            substeps,
            t0: 0.0,
            steps: 0,
            limits,
            command: [0.0; NUM_JOINTS],
            stats: TorqueStats::default(),
            mode: RobotMode::Disabled,
            fault: None,
            pushes: Vec::new(),
            torso_com,
            actuation,
            sensors,
            cycles_since_command: 0,
            warnings_seen: [0; 3],
            needs_state: false,
        };
        let q = robot.default_q();
        robot.reset(&q, &[0.0; NQ])?;
        Ok(robot)
    }

    /// Standing straight with both feet at x = 0 on the floor: hip at z = thigh + shin length
    /// (taken from the model), all angles zero.
    pub fn default_q(&self) -> [f64; NQ] {
        let m = self.data.model();
        let site = m.site_pos()[self.ids.foot_sites[0]];
        let shin = m.name_to_id(MjtObjBase::mjOBJ_BODY, "left_shin").map(|b| m.body_pos()[b][2]).unwrap_or(0.0);
        let mut q = [0.0; NQ];
        q[1] = -(shin + site[2]);
        q
    }

    /// The configuration in force.
    pub fn config(&self) -> &MujocoConfig {
        &self.cfg
    }

    /// The MuJoCo model (read-only).
    pub fn mj_model(&self) -> &MjModel {
        self.data.model()
    }

    /// The MuJoCo data (read-only), for logs and tests.
    pub fn mj_data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }

    /// The control cycle (s), integrated in [`MujocoRobot::substeps`] MuJoCo steps.
    pub fn timestep(&self) -> f64 {
        self.dt
    }

    /// MuJoCo steps per control cycle (the control period over the MJCF's timestep).
    pub fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Simulation time (s): `t0 + steps * dt` (no accumulated rounding).
    pub fn time(&self) -> f64 {
        self.t0 + self.steps as f64 * self.dt
    }

    /// Steps taken since the last reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Start over: time 0, state `(q, qdot)`, disabled, no fault, no pushes, zero command,
    /// cleared torque statistics and sensor history.
    pub fn reset(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        check_state(q, qdot)?;
        self.data.reset();
        self.t0 = 0.0;
        self.steps = 0;
        self.mode = RobotMode::Disabled;
        self.fault = None;
        self.pushes.clear();
        self.command = [0.0; NUM_JOINTS];
        self.stats = TorqueStats::default();
        self.cycles_since_command = 0;
        self.actuation.reset();
        self.set_state(q, qdot)
    }

    /// Replace the state (time, mode, pushes and command are kept; the sensor history starts
    /// again from this state).
    pub fn set_state(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        check_state(q, qdot)?;
        self.data.qpos_mut().copy_from_slice(q);
        self.data.qvel_mut().copy_from_slice(qdot);
        self.data.qacc_warmstart_mut().fill(0.0);
        self.data.xfrc_applied_mut().iter_mut().for_each(|w| *w = [0.0; 6]);
        let t = self.time();
        self.data.set_time(t);
        self.data.forward();
        self.warnings_seen = self.warning_counts();
        self.needs_state = false;
        self.sensors.reset(t, q, qdot);
        Ok(())
    }

    fn warning_counts(&self) -> [i32; 3] {
        let w = self.data.warning();
        [
            w[MjtWarning::mjWARN_BADQACC as usize].number,
            w[MjtWarning::mjWARN_BADQPOS as usize].number,
            w[MjtWarning::mjWARN_BADQVEL as usize].number,
        ]
    }

    /// Advance one control cycle ([`MujocoRobot::substeps`] MuJoCo steps under the same
    /// command and pushes). Fails only when the simulation has diverged
    /// ([`Fault::SimulationDiverged`]; reset or set a state, then clear the fault).
    pub fn step(&mut self) -> Result<(), RobotError> {
        if self.needs_state {
            let f = self.fault.clone().unwrap_or(Fault::Backend("simulation diverged".into()));
            return Err(RobotError::Faulted(f));
        }
        if self.mode == RobotMode::Enabled {
            self.cycles_since_command += 1;
            if let Some(n) = self.cfg.command_timeout_cycles {
                if self.cycles_since_command > n {
                    self.set_fault(Fault::CommandTimeout { time: self.time(), cycles: self.cycles_since_command });
                }
            }
        }
        let ctrl = if self.mode == RobotMode::Enabled { self.command } else { [0.0; NUM_JOINTS] };
        let ctrl = self.actuation.apply(ctrl);
        self.data.ctrl_mut().copy_from_slice(&ctrl);
        let wrench = self.push_wrench(self.steps);
        self.data.xfrc_applied_mut()[self.ids.torso] = wrench;

        for _ in 0..self.substeps {
            self.data.step();
        }
        self.steps += 1;
        self.stats.steps += 1;
        let t = self.time();
        self.data.set_time(t);
        self.pushes.retain(|p| p.end_step > self.steps);

        if let Some(detail) = self.divergence() {
            let fault = Fault::SimulationDiverged { time: t, detail };
            self.needs_state = true;
            self.set_fault(fault.clone());
            return Err(RobotError::Faulted(fault));
        }
        // Kinematics at the new state (mj_step leaves them at the state before integration).
        self.data.forward_kinematics();
        let (q, qdot) = (self.q(), self.qdot());
        self.sensors.measure(t, &q, &qdot);
        Ok(())
    }

    /// Advance `n` steps (stops at the first error).
    pub fn step_n(&mut self, n: u64) -> Result<(), RobotError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    fn divergence(&mut self) -> Option<String> {
        let seen = self.warning_counts();
        let names = ["BADQACC", "BADQPOS", "BADQVEL"];
        for k in 0..3 {
            if seen[k] > self.warnings_seen[k] {
                self.warnings_seen = seen;
                return Some(format!("MuJoCo warning {} (MuJoCo reset the data)", names[k]));
            }
        }
        let bad = |v: &f64| !(v.is_finite() && v.abs() < STATE_BOUND);
        if self.data.qpos().iter().any(bad) || self.data.qvel().iter().any(bad) {
            return Some("non-finite or exploding state".into());
        }
        None
    }

    fn set_fault(&mut self, fault: Fault) {
        if self.fault.is_none() {
            self.fault = Some(fault);
        }
        self.mode = RobotMode::Faulted;
        self.command = [0.0; NUM_JOINTS];
    }

    fn push_wrench(&self, step: u64) -> [f64; 6] {
        let mut w = [0.0; 6];
        let pitch = self.data.qpos()[2];
        let (s, c) = pitch.sin_cos();
        for p in &self.pushes {
            if step >= p.first_step && step < p.end_step {
                let [fx, fz] = p.force;
                // Lever arm in the world: rotation about +y maps (x, z) to
                // (c x + s z, -s x + c z).
                let rx = c * p.arm[0] + s * p.arm[1];
                let rz = -s * p.arm[0] + c * p.arm[1];
                w[0] += fx;
                w[2] += fz;
                w[4] += rz * fx - rx * fz; // (r x F)_y
            }
        }
        w
    }

    /// Push the torso with `force` (world x, z; N) at its COM for `duration` seconds from now.
    pub fn push(&mut self, force: [f64; 2], duration: f64) -> Result<(), MujocoError> {
        self.schedule_push(Push { force, start: self.time(), duration, point: None })
    }

    /// Schedule a push. Its steps: from `round((start - t0) / dt)` for `round(duration / dt)`
    /// steps, so its impulse is exactly `force * steps * dt`.
    pub fn schedule_push(&mut self, push: Push) -> Result<(), MujocoError> {
        let bad = |s: String| MujocoError::InvalidPush(s);
        if !push.force.iter().all(|f| f.is_finite()) {
            return Err(bad(format!("force {:?} is not finite", push.force)));
        }
        if !(push.start.is_finite() && push.duration.is_finite() && push.duration > 0.0) {
            return Err(bad(format!("start {} / duration {} invalid", push.start, push.duration)));
        }
        let first = ((push.start - self.t0) / self.dt).round();
        if first < self.steps as f64 {
            return Err(bad(format!("start {} s is in the past (now {} s)", push.start, self.time())));
        }
        let n = (push.duration / self.dt).round();
        if n < 1.0 {
            return Err(bad(format!("duration {} s is shorter than half a step", push.duration)));
        }
        if first + n > 1e15 {
            return Err(bad("push too far in the future or too long".into()));
        }
        let point = push.point.unwrap_or(self.torso_com);
        if !point.iter().all(|v| v.is_finite()) {
            return Err(bad(format!("point {point:?} is not finite")));
        }
        let arm = [point[0] - self.torso_com[0], point[1] - self.torso_com[1]];
        let first_step = first as u64;
        self.pushes.push(ScheduledPush { force: push.force, arm, first_step, end_step: first_step + n as u64 });
        Ok(())
    }

    /// Cancel every push.
    pub fn clear_pushes(&mut self) {
        self.pushes.clear();
    }

    /// The push force (x, z) that acts during the next step.
    pub fn push_force(&self) -> [f64; 2] {
        let w = self.push_wrench(self.steps);
        [w[0], w[2]]
    }

    // ---- ground truth ----

    /// Full `q` (x, z, pitch, joints).
    pub fn q(&self) -> [f64; NQ] {
        let mut q = [0.0; NQ];
        q.copy_from_slice(self.data.qpos());
        q
    }

    /// Full `qdot`.
    pub fn qdot(&self) -> [f64; NQ] {
        let mut v = [0.0; NQ];
        v.copy_from_slice(self.data.qvel());
        v
    }

    /// World (x, z) of the foot points (shin ends = sphere centres), left then right.
    pub fn foot_positions(&self) -> [[f64; 2]; 2] {
        let xs = self.data.site_xpos();
        let mut out = [[0.0; 2]; 2];
        for (k, &s) in self.ids.foot_sites.iter().enumerate() {
            if let Some(p) = xs.get(s) {
                out[k] = [p[0], p[2]];
            }
        }
        out
    }

    /// Whole-robot centre of mass, world (x, z).
    pub fn com(&self) -> [f64; 2] {
        let c = self.data.subtree_com().get(self.ids.torso).copied().unwrap_or([0.0; 3]);
        [c[0], c[2]]
    }

    /// Ground reaction force on each foot, world frame (x, z; N), left then right: the sum over
    /// that foot's contacts of the force the constraint solver applied during the last step.
    pub fn foot_contact_forces(&self) -> [[f64; 2]; 2] {
        let mut out = [[0.0; 2]; 2];
        for (i, c) in self.data.contact().iter().enumerate() {
            if c.exclude != 0 {
                continue; // in the margin gap, not a constraint
            }
            for (k, &g) in self.ids.foot_geoms.iter().enumerate() {
                let sign = if c.geom2 == g as i32 {
                    1.0
                } else if c.geom1 == g as i32 {
                    -1.0
                } else {
                    continue;
                };
                let Ok(f) = self.data.try_contact_force(i) else {
                    continue;
                };
                // Contact frame rows: normal (from geom1 to geom2), tangent 1, tangent 2; the
                // force on geom2 in the world is frame^T f.
                let fr = &c.frame;
                for (axis, out_k) in [(0usize, 0usize), (2, 1)] {
                    out[k][out_k] += sign * (f[0] * fr[axis] + f[1] * fr[3 + axis] + f[2] * fr[6 + axis]);
                }
            }
        }
        out
    }

    /// Whether each foot has a contact (left, right).
    pub fn foot_in_contact(&self) -> [bool; 2] {
        let mut out = [false; 2];
        for c in self.data.contact().iter().filter(|c| c.exclude == 0) {
            for (k, &g) in self.ids.foot_geoms.iter().enumerate() {
                if c.geom1 == g as i32 || c.geom2 == g as i32 {
                    out[k] = true;
                }
            }
        }
        out
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.data.model().body_mass().iter().sum()
    }

    /// Gravity (m/s^2, positive down).
    pub fn gravity(&self) -> f64 {
        -self.data.model().opt().gravity[2]
    }

    /// `D(q)` at the current state (MuJoCo's, armature included).
    pub fn mass_matrix(&mut self) -> [[f64; NQ]; NQ] {
        let q = self.q();
        self.scratch.mass_matrix(&q).unwrap_or([[f64::NAN; NQ]; NQ])
    }

    /// `h(q, qdot)` at the current state (MuJoCo's `qfrc_bias`).
    pub fn bias_forces(&mut self) -> [f64; NQ] {
        let (q, v) = (self.q(), self.qdot());
        self.scratch.bias_forces(&q, &v).unwrap_or([f64::NAN; NQ])
    }

    /// Whole-robot linear momentum (x, z; kg m/s): rows x and z of `D(q) qdot`.
    pub fn linear_momentum(&mut self) -> [f64; 2] {
        let m = self.mass_matrix();
        let v = self.qdot();
        let row = |r: usize| (0..NQ).map(|c| m[r][c] * v[c]).sum::<f64>();
        [row(0), row(1)]
    }

    /// Torque limits (ctrlrange) per joint, [min, max] (N m).
    pub fn torque_limits(&self) -> [[f64; 2]; NUM_JOINTS] {
        self.limits
    }

    /// The torques acting now (saturated; zero unless enabled).
    pub fn applied_torques(&self) -> [f64; NUM_JOINTS] {
        if self.mode == RobotMode::Enabled {
            self.command
        } else {
            [0.0; NUM_JOINTS]
        }
    }

    /// Torque statistics since the last reset (peak torques against the limits).
    pub fn torque_stats(&self) -> &TorqueStats {
        &self.stats
    }

    /// Contact and integration parameters in force.
    pub fn contact_params(&self) -> ContactParams {
        let m = self.data.model();
        let (a, b) = (self.ids.floor, self.ids.foot_geoms[0]);
        let (ma, mb) = (m.geom_solmix()[a], m.geom_solmix()[b]);
        let wa = if ma + mb > 0.0 { ma / (ma + mb) } else { 0.5 };
        let mix = |x: f64, y: f64| wa * x + (1.0 - wa) * y;
        let (sa, sb) = (m.geom_solref()[a], m.geom_solref()[b]);
        let (ia, ib) = (m.geom_solimp()[a], m.geom_solimp()[b]);
        let mut solimp = [0.0; 5];
        for (k, v) in solimp.iter_mut().enumerate() {
            *v = mix(ia[k], ib[k]);
        }
        let opt = m.opt();
        ContactParams {
            solref: [mix(sa[0], sb[0]), mix(sa[1], sb[1])],
            solimp,
            friction: m.geom_friction()[a][0].max(m.geom_friction()[b][0]),
            foot_radius: m.geom_size()[b][0],
            cone: if opt.cone == 1 { "elliptic" } else { "pyramidal" },
            impratio: opt.impratio,
            timestep: opt.timestep,
            integrator: Integrator::from_mj(opt.integrator),
            gravity: -opt.gravity[2],
        }
    }

    /// Change the joint damping (N m s/rad) during a run.
    pub fn set_joint_damping(&mut self, damping: [f64; NUM_JOINTS]) -> Result<(), MujocoError> {
        let cfg = MujocoConfig { joint_damping: damping, ..self.cfg.clone() };
        cfg.validate()?;
        self.edit_model(|m| {
            m.dof_damping_mut()[3..].copy_from_slice(&damping);
        })?;
        self.cfg.joint_damping = damping;
        Ok(())
    }

    /// Change the joint Coulomb friction (N m) during a run.
    pub fn set_joint_frictionloss(&mut self, friction: [f64; NUM_JOINTS]) -> Result<(), MujocoError> {
        let cfg = MujocoConfig { joint_frictionloss: friction, ..self.cfg.clone() };
        cfg.validate()?;
        self.edit_model(|m| {
            m.dof_frictionloss_mut()[3..].copy_from_slice(&friction);
        })?;
        self.cfg.joint_frictionloss = friction;
        Ok(())
    }

    fn edit_model(&mut self, edit: impl FnOnce(&mut MjModel)) -> Result<(), MujocoError> {
        let mut m = self.data.model().clone();
        edit(&mut m);
        let m = Arc::new(m);
        let err = |e: mujoco_rs::error::MjDataError| MujocoError::Mujoco(e.to_string());
        self.data.try_swap_model(m.clone()).map_err(err)?;
        self.scratch.data.try_swap_model(m).map_err(err)?;
        Ok(())
    }
}

impl Robot for MujocoRobot {
    fn cycle_period(&self) -> f64 {
        self.dt
    }

    fn read_sample(&mut self) -> Result<SensorSample, RobotError> {
        self.sensors.delivered().ok_or_else(|| RobotError::Backend("no sample measured yet".into()))
    }

    fn write_torques(&mut self, tau: &[f64; NUM_JOINTS]) -> Result<(), RobotError> {
        match self.mode {
            RobotMode::Faulted => {
                let f = self.fault.clone().unwrap_or(Fault::Backend("faulted".into()));
                return Err(RobotError::Faulted(f));
            }
            RobotMode::Disabled => return Err(RobotError::NotEnabled),
            RobotMode::Enabled => {}
        }
        if let Some((joint, &value)) = tau.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NonFiniteTorque { joint, value });
        }
        for (j, &t) in tau.iter().enumerate() {
            // The actuators' own limit (ctrlrange), as a robot's drives clip: the hardware's
            // limit, not the controller's saturation (the safety layer's, before the write).
            let [lo, hi] = self.limits[j];
            let applied = t.clamp(lo, hi);
            if applied != t {
                self.stats.saturated_writes[j] += 1;
            }
            self.stats.peak_requested[j] = self.stats.peak_requested[j].max(t.abs());
            self.stats.peak_applied[j] = self.stats.peak_applied[j].max(applied.abs());
            self.command[j] = applied;
        }
        self.stats.writes += 1;
        self.cycles_since_command = 0;
        Ok(())
    }

    fn enable(&mut self) -> Result<(), RobotError> {
        if let Some(f) = &self.fault {
            return Err(RobotError::Faulted(f.clone()));
        }
        self.mode = RobotMode::Enabled;
        self.command = [0.0; NUM_JOINTS];
        self.cycles_since_command = 0;
        Ok(())
    }

    fn disable(&mut self) -> Result<(), RobotError> {
        self.command = [0.0; NUM_JOINTS];
        self.mode = if self.fault.is_some() { RobotMode::Faulted } else { RobotMode::Disabled };
        Ok(())
    }

    fn mode(&self) -> RobotMode {
        self.mode
    }

    fn fault(&self) -> Option<&Fault> {
        self.fault.as_ref()
    }

    fn clear_fault(&mut self) -> Result<(), RobotError> {
        if self.needs_state {
            return Err(RobotError::CannotClearFault(
                "the simulation diverged: set a state (set_state / reset) first".into(),
            ));
        }
        self.fault = None;
        self.mode = RobotMode::Disabled;
        self.command = [0.0; NUM_JOINTS];
        Ok(())
    }

    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        self.step()
    }
}
