//! Is the simulated robot the robot of the model? The MJCF given to the MuJoCo backend and the
//! `models::Model` the controller uses must agree on what the controller relies on: the
//! actuators can give the model's torque limits (ctrlrange covers +-the URDF effort) and gravity
//! is the same (the timestep must divide the control cycle: the backend checks it at load). An MJCF that
//! disagrees is refused before a run, naming the difference (a run on it would report, e.g.,
//! "peak written 100 N m" for actuators that give 0.001 N m).

use super::mujoco::{MujocoError, MujocoRobot};

/// Relative tolerance of the comparisons (the files are written by hand to a few digits).
pub const TOLERANCE: f64 = 1e-6;

/// Check `robot` (its MJCF) against `model`.
pub fn check_mjcf_against_model(robot: &MujocoRobot, model: &models::Model) -> Result<(), MujocoError> {
    let bad = |m: String| MujocoError::ModelStructure(format!("the MJCF disagrees with the model: {m}"));
    let limits = robot.torque_limits();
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
    let (g, gm) = (robot.gravity(), model.gravity);
    if !((g - gm).abs() <= TOLERANCE * gm.abs()) {
        return Err(bad(format!("gravity {g} m/s^2, the model's is {gm} m/s^2")));
    }
    Ok(())
}
