//! Is the simulated robot the robot of the model? The MJCF given to the MuJoCo backend and the
//! `models::Model` the controller uses must agree on what the controller relies on: the
//! actuators can give the model's torque limits (ctrlrange covers +-the URDF effort), gravity
//! is the same (the timestep must divide the control cycle: the backend checks it at load), and
//! MuJoCo's mass matrix `D(q)` (armature included) and bias forces `h(q, qdot)` are the model's
//! on [`DYNAMICS_STATES`] random states within the joint limits, to a relative error of
//! [`DYNAMICS_TOLERANCE`] (the check `hw-driver/tests/mujoco_model.rs` makes of the shipped
//! `models/amber3m.xml`, made for every MJCF a run is given: the generated ones of `amber model
//! mjcf` and a user's own). An MJCF that disagrees is refused before a run, naming the difference
//! (a run on it would report, e.g., "peak written 100 N m" for actuators that give 0.001 N m, or
//! track a robot of other masses).

use super::mujoco::{MujocoConfig, MujocoDynamics, MujocoError, MujocoRobot};

/// Relative tolerance of the torque-limit and gravity comparisons (the files are written by
/// hand to a few digits).
pub const TOLERANCE: f64 = 1e-6;
/// Random states of the dynamics comparison.
pub const DYNAMICS_STATES: usize = 50;
/// Relative tolerance of the dynamics comparison (largest entry error over the largest entry):
/// a hand-written file of 6 significant digits passes, a wrong mass, length or armature does not.
pub const DYNAMICS_TOLERANCE: f64 = 1e-5;

/// Check `robot` (its MJCF) against `model`; on success, the worst relative errors of D and h.
pub fn check_mjcf_against_model(robot: &MujocoRobot, model: &models::Model) -> Result<String, MujocoError> {
    check_mjcf(robot.config(), model)
}

/// Check the MJCF of `cfg` against `model`, for a robot of any leg length (the simulated robot
/// itself is built for two joints per leg, [`MujocoRobot`]); on success, the worst relative
/// errors of D and h.
pub fn check_mjcf(cfg: &MujocoConfig, model: &models::Model) -> Result<String, MujocoError> {
    let bad = |m: String| MujocoError::ModelStructure(format!("the MJCF disagrees with the model: {m}"));
    // The plant as the MJCF and the configuration's armature give it (a deliberately perturbed
    // plant, PlantEdit, is not the model by design).
    let cfg = MujocoConfig { plant: Default::default(), ..cfg.clone() };
    let mut dynamics = MujocoDynamics::from_config(&cfg)?;
    if dynamics.nq() != model.nq() {
        return Err(bad(format!("{} coordinates, the model has {}", dynamics.nq(), model.nq())));
    }
    let limits = dynamics.torque_limits();
    for (j, joint) in model.joints.iter().enumerate() {
        let need = joint.torque_limit * (1.0 - TOLERANCE);
        let [lo, hi] = limits[j];
        if !(-lo >= need && hi >= need) {
            return Err(bad(format!(
                "actuator of {} has ctrlrange [{lo}, {hi}] N m, the model's torque limit is +-{} N m",
                joint.name, joint.torque_limit
            )));
        }
    }
    let (g, gm) = (dynamics.gravity(), model.gravity);
    if !((g - gm).abs() <= TOLERANCE * gm.abs()) {
        return Err(bad(format!("gravity {g} m/s^2, the model's is {gm} m/s^2")));
    }
    let (ed, eh) = dynamics_error(&mut dynamics, model)?;
    if !(ed <= DYNAMICS_TOLERANCE && eh <= DYNAMICS_TOLERANCE) {
        return Err(bad(format!(
            "MuJoCo's D(q) / h(q, qdot) differ from the model's by {ed:.1e} / {eh:.1e} (relative, worst of {DYNAMICS_STATES} \
             random states; the limit is {DYNAMICS_TOLERANCE:.0e}): masses, COMs, inertias, lengths or armature differ"
        )));
    }
    Ok(format!("MJCF D(q) / h(q, qdot) agree with the model to {ed:.1e} / {eh:.1e} on {DYNAMICS_STATES} random states"))
}

/// Worst relative errors (largest entry error over the largest entry) of MuJoCo's D and h
/// against the model's, over [`DYNAMICS_STATES`] seeded random states within the joint limits.
pub fn dynamics_error(dynamics: &mut MujocoDynamics, model: &models::Model) -> Result<(f64, f64), MujocoError> {
    models::with_nq!(model.nq(), N => dynamics_error_of::<N>(dynamics, model))
}

fn dynamics_error_of<const N: usize>(
    dynamics: &mut MujocoDynamics,
    model: &models::Model,
) -> Result<(f64, f64), MujocoError> {
    let rel = |a: &[f64], b: &[f64]| {
        let scale = b.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-12);
        a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
    };
    let mut rng = models::sampling::Rng::new(2026);
    let (mut ed, mut eh) = (0.0f64, 0.0f64);
    for _ in 0..DYNAMICS_STATES {
        let (q, qd) = models::sampling::random_coordinates::<N>(model, &mut rng);
        let (d_mj, h_mj) = dynamics.dynamics(&q, &qd)?;
        let kin = models::kinematics::forward_kinematics(model, &q);
        let d = models::dynamics::crba(model, &kin);
        let h = models::dynamics::bias_forces(model, &q, &qd);
        ed = ed.max(rel(d_mj.as_flattened(), d.as_flattened()));
        eh = eh.max(rel(&h_mj, &h));
    }
    Ok((ed, eh))
}
