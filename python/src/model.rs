//! `amber.Model`: the robot model and its rigid-body algorithms (`models`).

use models::{derivatives, dynamics, impact, kinematics, NQ, NU, NX};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::{array, matrix, nmatrix, vector, ModelError};

/// The planar biped model: coordinates q = (x, z, pitch, left_hip, left_knee, right_hip,
/// right_knee), state x = (q, qd) in R^14, MPC input u = (4 joint accelerations, contact forces
/// fx0, fz0, fx1, fz1) in R^8 (eq. 15). Immutable; `with_*` return changed copies.
#[pyclass(frozen, module = "amber._amber")]
#[derive(Clone)]
pub struct Model {
    pub(crate) inner: models::Model,
}

fn state(q: &[f64; NQ], qd: &[f64; NQ]) -> [f64; NX] {
    core::array::from_fn(|i| if i < NQ { q[i] } else { qd[i - NQ] })
}

fn foot(f: usize) -> PyResult<usize> {
    if f < 2 {
        Ok(f)
    } else {
        Err(pyo3::exceptions::PyValueError::new_err(format!("foot {f}: expected 0 (left) or 1 (right)")))
    }
}

#[pymethods]
impl Model {
    /// The shipped AMBER-3M model (models/amber3m.urdf, rotor inertia on).
    #[staticmethod]
    fn amber3m() -> Self {
        Model { inner: models::Model::amber3m() }
    }

    /// Load a URDF (with the project's `<transmission>` rotor inertia); raises ModelError
    /// naming the element that is wrong.
    #[staticmethod]
    fn from_urdf(path: std::path::PathBuf) -> PyResult<Self> {
        models::Model::from_urdf_file(&path)
            .map(|inner| Model { inner })
            .map_err(|e| ModelError::new_err(format!("{}: {e}", path.display())))
    }

    /// This model with the reflected rotor inertia switched on or off.
    fn with_rotor_inertia(&self, enabled: bool) -> Self {
        Model { inner: self.inner.with_rotor_inertia(enabled) }
    }

    /// This model with every joint's torque limit set to `limit` (N m).
    fn with_torque_limit(&self, limit: f64) -> PyResult<Self> {
        if !(limit.is_finite() && limit > 0.0) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("torque limit {limit}: must be > 0")));
        }
        Ok(Model { inner: self.inner.with_torque_limit(limit) })
    }

    /// The robot's name.
    #[getter]
    fn name(&self) -> String {
        self.inner.name.clone()
    }

    /// The model's identity hash (as `amber model info` prints it and gait libraries record).
    #[getter]
    fn hash(&self) -> String {
        self.inner.identity().hash
    }

    /// Total mass, kg.
    #[getter]
    fn total_mass(&self) -> f64 {
        self.inner.total_mass()
    }

    /// Mass of the legs, kg.
    #[getter]
    fn leg_mass(&self) -> f64 {
        self.inner.leg_mass()
    }

    /// Joint names (the order of q[3:7]).
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// Joint torque limits, N m (one per joint).
    #[getter]
    fn torque_limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let limits: Vec<f64> = self.inner.joints.iter().map(|j| j.torque_limit).collect();
        let n = limits.len();
        array(py, limits, &[n])
    }

    /// Mass matrix D(q) by CRBA (eq. 2), (7, 7).
    fn mass_matrix<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let q: [f64; NQ] = vector("q", q)?;
        matrix(py, &dynamics::mass_matrix(&self.inner, &q))
    }

    /// Bias forces h(q, qd) (Coriolis, centrifugal, gravity) by RNEA (eq. 2), (7,).
    fn bias_forces<'py>(&self, py: Python<'py>, q: Vec<f64>, qd: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd", qd)?);
        array(py, dynamics::bias_forces(&self.inner, &q, &qd).to_vec(), &[NQ])
    }

    /// Gravity forces g(q), (7,).
    fn gravity_forces<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let q: [f64; NQ] = vector("q", q)?;
        array(py, dynamics::gravity_forces(&self.inner, &q).to_vec(), &[NQ])
    }

    /// World positions of the two feet (rows: left, right; columns: x, z), (2, 2).
    fn feet<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let q: [f64; NQ] = vector("q", q)?;
        let kin = kinematics::forward_kinematics(&self.inner, &q);
        matrix(py, &[kinematics::foot_position(&kin, 0), kinematics::foot_position(&kin, 1)])
    }

    /// Contact Jacobian J_c(q) of both feet (rows x0, z0, x1, z1), (4, 7).
    fn contact_jacobian<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let q: [f64; NQ] = vector("q", q)?;
        let kin = kinematics::forward_kinematics(&self.inner, &q);
        matrix(py, &kinematics::contact_jacobian(&self.inner, &kin))
    }

    /// dJ_c/dt qd, (4,).
    fn contact_jacobian_dot_times_v<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd: Vec<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd", qd)?);
        let kin = kinematics::forward_kinematics(&self.inner, &q);
        array(py, kinematics::contact_jacobian_dot_times_v(&self.inner, &kin, &qd).to_vec(), &[4])
    }

    /// Centre of mass (x, z), (2,).
    fn center_of_mass<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let q: [f64; NQ] = vector("q", q)?;
        let kin = kinematics::forward_kinematics(&self.inner, &q);
        array(py, kinematics::center_of_mass(&self.inner, &kin).to_vec(), &[2])
    }

    /// Kinetic energy, J.
    fn kinetic_energy(&self, q: Vec<f64>, qd: Vec<f64>) -> PyResult<f64> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd", qd)?);
        Ok(dynamics::kinetic_energy(&self.inner, &q, &qd))
    }

    /// Potential energy, J.
    fn potential_energy(&self, q: Vec<f64>) -> PyResult<f64> {
        let q: [f64; NQ] = vector("q", q)?;
        Ok(dynamics::potential_energy(&self.inner, &q))
    }

    /// The MPC dynamics xdot = f(x, u) of eq. 16, (14,).
    fn dynamics<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let (x, u): ([f64; NX], [f64; NU]) = (vector("x", x)?, vector("u", u)?);
        array(py, dynamics::mpc_dynamics(&self.inner, &x, &u).to_vec(), &[NX])
    }

    /// Eq. 16 with its exact derivatives: (f (14,), A = df/dx (14, 14), B = df/du (14, 8)).
    fn dynamics_jacobians<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        let (x, u): ([f64; NX], [f64; NU]) = (vector("x", x)?, vector("u", u)?);
        let lin = derivatives::linearize_mpc_dynamics(&self.inner, &x, &u);
        PyTuple::new(py, [array(py, lin.f.as_slice().to_vec(), &[NX])?, nmatrix(py, &lin.a)?, nmatrix(py, &lin.b)?])
    }

    /// The joint torques of eq. 14 for input u: (tau (4,), qdd (7,)).
    fn joint_torques<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        let (x, u): ([f64; NX], [f64; NU]) = (vector("x", x)?, vector("u", u)?);
        let (tau, qdd) = dynamics::joint_torques(&self.inner, &x, &u);
        PyTuple::new(py, [array(py, tau.to_vec(), &[4])?, array(py, qdd.to_vec(), &[NQ])?])
    }

    /// Eq. 14 with its exact derivatives: (tau (4,), dtau/dx (4, 14), dtau/du (4, 8)).
    fn joint_torque_jacobians<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        let (x, u): ([f64; NX], [f64; NU]) = (vector("x", x)?, vector("u", u)?);
        let (_, nk) = derivatives::linearize_node(&self.inner, &x, &u);
        PyTuple::new(py, [array(py, nk.tau.to_vec(), &[4])?, nmatrix(py, &nk.dtau_dx)?, nmatrix(py, &nk.dtau_du)?])
    }

    /// The impact map of eqs. 6-8 at a touchdown of `foot` (0 left, 1 right): (qd_plus (7,),
    /// impulse (2,) in N s). Raises ModelError when the impact system is singular.
    fn impact_map<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd_minus: Vec<f64>,
        foot: usize,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd_minus", qd_minus)?);
        let i = impact::impact_map(&self.inner, &q, &qd, self::foot(foot)?)
            .ok_or_else(|| ModelError::new_err("singular impact system"))?;
        PyTuple::new(py, [array(py, i.qd_plus.to_vec(), &[NQ])?, array(py, i.impulse.to_vec(), &[2])?])
    }

    /// The impact map with its Jacobian: (qd_plus (7,), impulse (2,), d qd_plus / d(q, qd_minus)
    /// (7, 14)).
    fn impact_map_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd_minus: Vec<f64>,
        foot: usize,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd_minus", qd_minus)?);
        let (i, jac) = derivatives::impact_map_jacobian(&self.inner, &q, &qd, self::foot(foot)?)
            .ok_or_else(|| ModelError::new_err("singular impact system"))?;
        PyTuple::new(
            py,
            [array(py, i.qd_plus.to_vec(), &[NQ])?, array(py, i.impulse.to_vec(), &[2])?, nmatrix(py, &jac)?],
        )
    }

    /// The reset map of a touchdown of `foot`: the impact map, then the legs relabelled (the
    /// new stance leg becomes leg 0), as the gait's periodicity uses it; x (14,).
    fn reset_map<'py>(&self, py: Python<'py>, x: Vec<f64>, foot: usize) -> PyResult<Bound<'py, PyAny>> {
        let x: [f64; NX] = vector("x", x)?;
        let r = impact::reset_map(&self.inner, &x, self::foot(foot)?)
            .ok_or_else(|| ModelError::new_err("singular impact system"))?;
        array(py, r.to_vec(), &[NX])
    }

    /// The state (14,) of a configuration and a velocity.
    #[staticmethod]
    fn state<'py>(py: Python<'py>, q: Vec<f64>, qd: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd", qd)?);
        array(py, state(&q, &qd).to_vec(), &[NX])
    }

    fn __repr__(&self) -> String {
        format!("Model({:?}, {:.5} kg, hash {})", self.inner.name, self.inner.total_mass(), self.inner.identity().hash)
    }
}
