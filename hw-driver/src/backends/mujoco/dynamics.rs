//! MuJoCo's rigid-body dynamics at arbitrary states: the oracle the MJCF is checked with against
//! the model's `D(q)` and `h(q, qdot)` ([`crate::backends::consistency`]), and the simulated
//! robot's ground-truth mass matrix.

use std::path::Path;
use std::sync::Arc;

use models::model::MAX_NQ;
use mujoco_rs::prelude::{MjData, MjModel};

use super::{check_state, load_model, Layout, MujocoConfig, MujocoError};

/// MuJoCo's rigid-body dynamics of the model at arbitrary states: mass matrix (`mj_fullM`
/// after `mj_forward`, armature included) and bias forces `qfrc_bias` = Coriolis, centrifugal
/// and gravity terms, i.e. `h(q, qdot)` of `D(q) qddot + h(q, qdot) = B tau + J^T lambda`, in the
/// order of `q` whatever the MJCF's order of joints.
pub struct MujocoDynamics {
    pub(crate) data: MjData<Arc<MjModel>>,
    layout: Layout,
}

impl MujocoDynamics {
    /// Load `path` with the default configuration.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, MujocoError> {
        Self::from_config(&MujocoConfig::with_model_path(path.as_ref()))
    }

    /// Load with a configuration (armature, damping, names ... as the robot would have them).
    pub fn from_config(cfg: &MujocoConfig) -> Result<Self, MujocoError> {
        let (model, layout) = load_model(cfg)?;
        Self::from_model(model, layout)
    }

    pub(crate) fn from_model(model: Arc<MjModel>, layout: Layout) -> Result<Self, MujocoError> {
        let data = MjData::try_new(model).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        Ok(MujocoDynamics { data, layout })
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

    /// Coordinates of `q` of the loaded robot (3 + its actuated joints).
    pub fn nq(&self) -> usize {
        self.layout.nq()
    }

    /// Torque range (ctrlrange, N m) of each actuated joint's motor, in the order of `q`.
    pub fn torque_limits(&self) -> Vec<[f64; 2]> {
        self.layout.actuators().iter().map(|&a| self.model().actuator_ctrlrange()[a]).collect()
    }

    fn forward<const NQ: usize>(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<(), MujocoError> {
        if NQ != self.layout.nq() {
            return Err(MujocoError::InvalidState(format!(
                "a state of {NQ} coordinates for a robot of {}",
                self.layout.nq()
            )));
        }
        check_state(q, qdot)?;
        self.layout.set_q(q, self.data.qpos_mut());
        self.layout.set_qdot(qdot, self.data.qvel_mut());
        self.data.ctrl_mut().fill(0.0);
        self.data.forward();
        Ok(())
    }

    fn full_m<const NQ: usize>(&self) -> Result<[[f64; NQ]; NQ], MujocoError> {
        let mut buf = [0.0; MAX_NQ * MAX_NQ];
        let buf = &mut buf[..NQ * NQ];
        self.data.full_m(buf).map_err(|e| MujocoError::Mujoco(e.to_string()))?;
        Ok(self.layout.matrix(buf))
    }

    /// `D(q)` (`NQ x NQ`, row-major).
    pub fn mass_matrix<const NQ: usize>(&mut self, q: &[f64; NQ]) -> Result<[[f64; NQ]; NQ], MujocoError> {
        self.forward(q, &[0.0; NQ])?;
        self.full_m()
    }

    /// `h(q, qdot)` (MuJoCo's `qfrc_bias`).
    pub fn bias_forces<const NQ: usize>(&mut self, q: &[f64; NQ], qdot: &[f64; NQ]) -> Result<[f64; NQ], MujocoError> {
        self.forward(q, qdot)?;
        Ok(self.layout.qdot(self.data.qfrc_bias()))
    }

    /// `(D(q), h(q, qdot))` from one `mj_forward`.
    pub fn dynamics<const NQ: usize>(
        &mut self,
        q: &[f64; NQ],
        qdot: &[f64; NQ],
    ) -> Result<([[f64; NQ]; NQ], [f64; NQ]), MujocoError> {
        self.forward(q, qdot)?;
        let h = self.layout.qdot(self.data.qfrc_bias());
        Ok((self.full_m()?, h))
    }

    /// World (x, z) of the foot points (sites), foot 0 then foot 1.
    pub fn foot_positions<const NQ: usize>(&mut self, q: &[f64; NQ]) -> Result<[[f64; 2]; 2], MujocoError> {
        self.forward(q, &[0.0; NQ])?;
        let xs = self.data.site_xpos();
        Ok(self.layout.foot_sites.map(|s| [xs[s][0], xs[s][2]]))
    }
}
