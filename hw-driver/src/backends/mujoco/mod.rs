//! The simulated robot: MuJoCo 3.17 (through `mujoco-rs` 7.0) over its MJCF (`models/amber3m.xml`
//! by default). [`config`]: what is loaded and how; [`dynamics`]: MuJoCo's D and h at any state;
//! [`robot`]: the simulated robot.
//!
//! [`MujocoRobot`] implements [`Robot`]: one control cycle of [`MujocoConfig::control_period`]
//! (1 ms) = as many MuJoCo steps of the model's timestep as fit in it (one for the shipped MJCF;
//! an MJCF whose timestep does not divide the period is rejected at load). On top of the interface it offers what only a simulator can: setting the full
//! state, pushes (a force on the torso for a duration, through `xfrc_applied`), joint friction
//! and damping, sensor noise / quantization / latency (see [`crate::sensors`]) and ground truth
//! (full `q`, `qdot`, foot positions, foot contact forces, mass matrix, momentum) for tests and
//! logs. [`MujocoDynamics`] evaluates MuJoCo's mass matrix and bias forces at arbitrary states.
//!
//! What the MJCF must hold (checked at load, [`Layout`]): the planar root — a slide along x, a
//! slide along z and a hinge about y, in that order, at qpos / qvel addresses 0..3, on the root
//! body (the torso); the actuated hinges named by [`MjcfNames::joints`] (the URDF's joint names:
//! `left_hip`, `left_knee`, `right_hip`, `right_knee` for the shipped robots) at any addresses
//! (the backend maps MuJoCo's qpos / qvel to `q` / `qdot` and back); one gear-1 torque motor on
//! each of them, of any name, in any order; a foot sphere geom and a site named by
//! [`MjcfNames::feet`] (the URDF's foot frames); a plane geom (the floor). `amber model mjcf`
//! writes such a file from a URDF; a user-written one needs no particular names beyond the URDF's,
//! or a [`MjcfNames`] of its own.
//!
//! Timing of one [`MujocoRobot::step`] from time `t_k` to `t_{k+1} = t_k + dt`: the held torque
//! command (zero unless enabled) and the pushes active at step k act over the whole step;
//! MuJoCo integrates; the kinematics are refreshed at `q_{k+1}` (foot positions, COM); the
//! sensors measure `(q_{k+1}, qdot_{k+1})` stamped `t_{k+1}`. Contact forces are those the
//! constraint solver applied during the step just taken.

pub mod config;
pub mod dynamics;
pub mod robot;

use std::sync::Arc;

use mujoco_rs::mujoco_c::{mjVERSION_HEADER, mj_version};
use mujoco_rs::prelude::{MjModel, MjtObjBase};

use models::model::MAX_NQ;

use crate::robot::NUM_JOINTS;

pub use config::{Integrator, MjcfNames, MujocoConfig, MujocoError};
pub use dynamics::MujocoDynamics;
pub use robot::{ContactParams, MujocoRobot, Push, TorqueStats};

/// `models/amber3m.xml` of this workspace (absolute path fixed at compile time).
pub const DEFAULT_MODEL_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/amber3m.xml");

/// Largest |qpos| / |qvel| entry accepted as a state and before a step counts as diverged.
pub(crate) const STATE_BOUND: f64 = 1.0e6;

/// Where the robot's coordinates and parts are in the loaded MuJoCo model, for a robot of any
/// leg length (`nq` coordinates; the arrays have room for the largest, [`MAX_NQ`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    /// Coordinates of `q`: 3 + the actuated joints.
    nq: usize,
    /// qpos address of each coordinate of `q`.
    qpos: [usize; MAX_NQ],
    /// qvel (dof) address of each coordinate of `qdot`.
    dof: [usize; MAX_NQ],
    /// Actuator of each actuated joint.
    actuator: [usize; MAX_NQ],
    /// Bodies of the links in the model's order (torso, leg 0 from the hip down, leg 1).
    bodies: [usize; MAX_NQ],
    torso: usize,
    floor: usize,
    foot_geoms: [usize; 2],
    foot_sites: [usize; 2],
}

impl Layout {
    /// `q` (or `qdot` with `dof`) from MuJoCo's qpos (qvel).
    fn gather<const N: usize>(&self, adr: &[usize; MAX_NQ], v: &[f64]) -> [f64; N] {
        debug_assert_eq!(N, self.nq);
        core::array::from_fn(|i| v[adr[i]])
    }

    /// Write `q` (or `qdot`) into MuJoCo's qpos (qvel).
    fn scatter<const N: usize>(&self, adr: &[usize; MAX_NQ], q: &[f64; N], out: &mut [f64]) {
        debug_assert_eq!(N, self.nq);
        for (i, &v) in q.iter().enumerate() {
            out[adr[i]] = v;
        }
    }

    /// Coordinates of `q`.
    pub(crate) fn nq(&self) -> usize {
        self.nq
    }

    pub(crate) fn q<const N: usize>(&self, qpos: &[f64]) -> [f64; N] {
        self.gather(&self.qpos, qpos)
    }

    pub(crate) fn qdot<const N: usize>(&self, qvel: &[f64]) -> [f64; N] {
        self.gather(&self.dof, qvel)
    }

    pub(crate) fn set_q<const N: usize>(&self, q: &[f64; N], qpos: &mut [f64]) {
        self.scatter(&self.qpos, q, qpos)
    }

    pub(crate) fn set_qdot<const N: usize>(&self, qdot: &[f64; N], qvel: &mut [f64]) {
        self.scatter(&self.dof, qdot, qvel)
    }

    /// A dof-ordered nv x nv row-major matrix in the order of `q`.
    pub(crate) fn matrix<const N: usize>(&self, m: &[f64]) -> [[f64; N]; N] {
        debug_assert_eq!(N, self.nq);
        core::array::from_fn(|r| core::array::from_fn(|c| m[self.dof[r] * N + self.dof[c]]))
    }

    /// The dof address of actuated joint `j`.
    pub(crate) fn joint_dof(&self, j: usize) -> usize {
        self.dof[3 + j]
    }

    /// The actuator of each actuated joint, in the order of `q`.
    pub(crate) fn actuators(&self) -> &[usize] {
        &self.actuator[..self.nq - 3]
    }

    /// The links' bodies (torso, leg 0 from the hip down, leg 1).
    pub(crate) fn bodies(&self) -> &[usize] {
        &self.bodies[..self.nq - 2]
    }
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
pub(crate) fn load_model(cfg: &MujocoConfig) -> Result<(Arc<MjModel>, Layout), MujocoError> {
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
    let ids = check_structure(&model, &cfg.names)?;

    let nj = ids.nq - 3;
    if nj == NUM_JOINTS {
        for j in 0..NUM_JOINTS {
            let d = ids.joint_dof(j);
            model.dof_damping_mut()[d] = cfg.joint_damping[j];
            model.dof_frictionloss_mut()[d] = cfg.joint_frictionloss[j];
            if let Some(a) = &cfg.armature {
                model.dof_armature_mut()[d] = a[j];
            }
        }
    } else if cfg.joint_damping.iter().chain(&cfg.joint_frictionloss).any(|&v| v != 0.0) || cfg.armature.is_some() {
        return Err(MujocoError::InvalidConfig(format!(
            "per-joint damping, friction and armature settings are for robots of {NUM_JOINTS} actuated joints; \
             this MJCF has {nj} (its own values are used)"
        )));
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
    cfg.plant.apply(&mut model, ids.bodies(), ids.floor, ids.foot_geoms).map_err(MujocoError::InvalidConfig)?;
    let dt = model.opt().timestep;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(MujocoError::ModelStructure(format!("timestep {dt} is not positive")));
    }
    Ok((Arc::new(model), ids))
}

/// The control period and the MuJoCo steps per cycle for an MJCF `timestep`: the timestep must
/// divide the period (a robot stepped once per cycle with a 0.5 ms timestep ran at half time).
pub(crate) fn substeps(timestep: f64, period: f64) -> Result<(f64, u32), MujocoError> {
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

fn check_structure(m: &MjModel, names: &MjcfNames) -> Result<Layout, MujocoError> {
    use mujoco_rs::prelude::{MjtGeomBase, MjtJoint, MjtTrn};
    let s = |msg: String| MujocoError::ModelStructure(msg);
    let f = m.ffi();
    let nj = names.joints.len();
    let nq = 3 + nj;
    if !(2..=MAX_NQ - 3).contains(&nj) || !nj.is_multiple_of(2) {
        return Err(s(format!("{nj} actuated joints named; a biped has 2 to {} (the same on each leg)", MAX_NQ - 3)));
    }
    if f.nq != nq as i64 || f.nv != nq as i64 || f.nu != nj as i64 {
        return Err(s(format!(
            "need nq = nv = {nq}, nu = {nj} (the planar root and {nj} actuated joints); got nq = {}, nv = {}, nu = {}",
            f.nq, f.nv, f.nu
        )));
    }
    let mut qpos = [0usize; MAX_NQ];
    let mut dof = [0usize; MAX_NQ];
    let mut joint_ids = [0usize; MAX_NQ];
    // The planar root: the joints at qpos 0, 1, 2 must be slide x, slide z, hinge y.
    let root = [
        ("slide along x", MjtJoint::mjJNT_SLIDE, 0usize),
        ("slide along z", MjtJoint::mjJNT_SLIDE, 2),
        ("hinge about y", MjtJoint::mjJNT_HINGE, 1),
    ];
    for (i, (what, kind, axis)) in root.iter().enumerate() {
        let id = (0..f.njnt as usize)
            .find(|&j| m.jnt_qposadr()[j] == i as i32)
            .ok_or_else(|| s(format!("no joint at qpos address {i}")))?;
        let a = m.jnt_axis()[id];
        let name = m.id_to_name(MjtObjBase::mjOBJ_JOINT, id).unwrap_or("(unnamed)");
        if m.jnt_type()[id] != *kind || (a[*axis].abs() - 1.0).abs() > 1e-9 || m.jnt_dofadr()[id] != i as i32 {
            return Err(s(format!("the joint at qpos address {i} ('{name}') must be the planar root's {what}")));
        }
        if a[*axis] < 0.0 {
            return Err(s(format!("root joint '{name}' points along -axis; the root's axes are +x, +z, +y")));
        }
        (qpos[i], dof[i], joint_ids[i]) = (i, i, id);
    }
    for (j, name) in names.joints.iter().enumerate() {
        let id = m.name_to_id(MjtObjBase::mjOBJ_JOINT, name).ok_or_else(|| s(format!("no joint {name}")))?;
        if m.jnt_type()[id] != MjtJoint::mjJNT_HINGE {
            return Err(s(format!("joint {name} must be a hinge")));
        }
        let (qa, da) = (m.jnt_qposadr()[id], m.jnt_dofadr()[id]);
        if !(3..nq as i32).contains(&qa) || !(3..nq as i32).contains(&da) {
            return Err(s(format!("joint {name} is at qpos/qvel address {qa}/{da}, not after the planar root")));
        }
        (qpos[3 + j], dof[3 + j], joint_ids[3 + j]) = (qa as usize, da as usize, id);
    }
    let mut actuator = [usize::MAX; MAX_NQ];
    for a in 0..nj {
        let name = m.id_to_name(MjtObjBase::mjOBJ_ACTUATOR, a).unwrap_or("(unnamed)").to_string();
        let trn = m.actuator_trnid()[a][0];
        let Some(j) = (0..nj).find(|&j| trn == joint_ids[3 + j] as i32) else {
            return Err(s(format!("actuator {name} drives none of the joints {:?}", names.joints)));
        };
        if m.actuator_trntype()[a] != MjtTrn::mjTRN_JOINT {
            return Err(s(format!("actuator {name} must act on a joint")));
        }
        if actuator[j] != usize::MAX {
            return Err(s(format!("joint {} has two actuators", names.joints[j])));
        }
        let gear = m.actuator_gear()[a][0];
        if gear != 1.0 {
            return Err(s(format!("actuator {name} must have gear 1 (has {gear})")));
        }
        let [lo, hi] = m.actuator_ctrlrange()[a];
        if !(lo.is_finite() && hi.is_finite() && lo < 0.0 && hi > 0.0) {
            return Err(s(format!("actuator {name} needs a finite ctrlrange around 0 (has [{lo}, {hi}])")));
        }
        actuator[j] = a;
    }
    let torso = m.jnt_bodyid()[joint_ids[0]] as usize;
    if joint_ids[..3].iter().any(|&id| m.jnt_bodyid()[id] as usize != torso) {
        return Err(s("the three root joints must be on one body (the torso)".into()));
    }
    let mut bodies = [torso; MAX_NQ];
    for j in 0..nj {
        bodies[1 + j] = m.jnt_bodyid()[joint_ids[3 + j]] as usize;
    }
    let planes: Vec<usize> = (0..f.ngeom as usize).filter(|&g| m.geom_type()[g] == MjtGeomBase::mjGEOM_PLANE).collect();
    let floor = match planes.as_slice() {
        [g] => *g,
        _ => m.name_to_id(MjtObjBase::mjOBJ_GEOM, "floor").ok_or_else(|| {
            s(format!("need one plane geom (the floor) or a geom named floor; found {} planes", planes.len()))
        })?,
    };
    let mut foot_geoms = [0usize; 2];
    let mut foot_sites = [0usize; 2];
    for (k, name) in names.feet.iter().enumerate() {
        foot_geoms[k] =
            m.name_to_id(MjtObjBase::mjOBJ_GEOM, name).ok_or_else(|| s(format!("no geom {name} (a foot)")))?;
        foot_sites[k] =
            m.name_to_id(MjtObjBase::mjOBJ_SITE, name).ok_or_else(|| s(format!("no site {name} (a foot)")))?;
    }
    Ok(Layout { nq, qpos, dof, actuator, bodies, torso, floor, foot_geoms, foot_sites })
}

pub(crate) fn check_state<const N: usize>(q: &[f64; N], qdot: &[f64; N]) -> Result<(), MujocoError> {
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
