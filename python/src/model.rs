//! `amber.Model`: the robot model and its rigid-body algorithms (`models`).

use models::{derivatives, dynamics, impact, kinematics, NQ, NU, NX};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

use crate::{array, dmatrix, matrix, nmatrix, vector, vector_n, ModelError};

/// The planar biped model: coordinates q = (x, z, pitch, leg 0's joints from the hip down, leg
/// 1's) in R^nq (AMBER-3M: left_hip, left_knee, right_hip, right_knee, nq = 7), state x = (q, qd),
/// MPC input u = (joint accelerations, contact forces fx0, fz0, fx1, fz1) (eq. 15). Any number of
/// joints per leg (1 to 4); the MPC's closed-form Jacobians of eq. 14 and the impact map are for
/// two. Immutable; `with_*` return changed copies.
#[pyclass(frozen, module = "amber._amber")]
#[derive(Clone)]
pub struct Model {
    pub(crate) inner: models::Model,
}

/// The state and input of eqs. 15-16 split into `(q, qd, qdd_j, lambda)` for `N` coordinates.
#[allow(clippy::type_complexity)]
fn split_xu<const N: usize, const NJ: usize>(
    x: Vec<f64>,
    u: Vec<f64>,
) -> PyResult<([f64; N], [f64; N], [f64; NJ], [f64; 4])> {
    let x = vector_n("x", x, 2 * N)?;
    let u = vector_n("u", u, NJ + 4)?;
    Ok((
        core::array::from_fn(|i| x[i]),
        core::array::from_fn(|i| x[N + i]),
        core::array::from_fn(|i| u[i]),
        core::array::from_fn(|i| u[NJ + i]),
    ))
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
    /// The coordinate count nq = 3 + 2 (joints per leg).
    #[getter]
    fn nq(&self) -> usize {
        self.inner.nq()
    }

    /// Joints per leg.
    #[getter]
    fn joints_per_leg(&self) -> usize {
        self.inner.joints_per_leg()
    }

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

    /// Joint names (the order of q[3:]).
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

    /// Mass matrix D(q) by CRBA (eq. 2), (nq, nq) (nq = 7 for AMBER-3M: 3 + 2 joints per leg).
    fn mass_matrix<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            matrix(py, &dynamics::mass_matrix(&self.inner, &q))
        })
    }

    /// Bias forces h(q, qd) (Coriolis, centrifugal, gravity) by RNEA (eq. 2), (nq,).
    fn bias_forces<'py>(&self, py: Python<'py>, q: Vec<f64>, qd: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let (q, qd): ([f64; N], [f64; N]) = (vector("q", q)?, vector("qd", qd)?);
            array(py, dynamics::bias_forces(&self.inner, &q, &qd).to_vec(), &[N])
        })
    }

    /// Gravity forces g(q), (nq,).
    fn gravity_forces<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            array(py, dynamics::gravity_forces(&self.inner, &q).to_vec(), &[N])
        })
    }

    /// World positions of the two feet (rows: left, right; columns: x, z), (2, 2).
    fn feet<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            matrix(py, &[kinematics::foot_position(&kin, 0), kinematics::foot_position(&kin, 1)])
        })
    }

    /// Contact Jacobian J_c(q) of both feet (rows x0, z0, x1, z1), (4, nq).
    fn contact_jacobian<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            matrix(py, &kinematics::contact_jacobian(&self.inner, &kin))
        })
    }

    /// dJ_c/dt qd, (4,).
    fn contact_jacobian_dot_times_v<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd: Vec<f64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let (q, qd): ([f64; N], [f64; N]) = (vector("q", q)?, vector("qd", qd)?);
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            array(py, kinematics::contact_jacobian_dot_times_v(&self.inner, &kin, &qd).to_vec(), &[4])
        })
    }

    /// Centre of mass (x, z), (2,).
    fn center_of_mass<'py>(&self, py: Python<'py>, q: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            array(py, kinematics::center_of_mass(&self.inner, &kin).to_vec(), &[2])
        })
    }

    /// Kinetic energy, J.
    fn kinetic_energy(&self, q: Vec<f64>, qd: Vec<f64>) -> PyResult<f64> {
        models::with_nq!(self.inner.nq(), N => {
            let (q, qd): ([f64; N], [f64; N]) = (vector("q", q)?, vector("qd", qd)?);
            Ok(dynamics::kinetic_energy(&self.inner, &q, &qd))
        })
    }

    /// Potential energy, J.
    fn potential_energy(&self, q: Vec<f64>) -> PyResult<f64> {
        models::with_nq!(self.inner.nq(), N => {
            let q: [f64; N] = vector("q", q)?;
            Ok(dynamics::potential_energy(&self.inner, &q))
        })
    }

    /// The MPC dynamics xdot = f(x, u) of eq. 16, (2 nq,); u = (joint accelerations, contact
    /// forces fx0, fz0, fx1, fz1), (nj + 4,).
    fn dynamics<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            const NJ: usize = N - models::NB;
            let (q, qd, qdd_j, lambda) = split_xu::<N, NJ>(x, u)?;
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            let qdd_b = dynamics::base_acceleration(&self.inner, &kin, &qd, &qdd_j, &lambda);
            let xdot: Vec<f64> = qd.iter().chain(&qdd_b).chain(&qdd_j).copied().collect();
            array(py, xdot, &[2 * N])
        })
    }

    /// Eq. 16 with its exact derivatives: (f (2 nq,), A = df/dx (2 nq, 2 nq), B = df/du (2 nq,
    /// nj + 4)): the MPC's closed form for two joints per leg, forward-mode dual numbers otherwise.
    fn dynamics_jacobians<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        models::with_nq!(self.inner.nq(), N => {
            const NJ: usize = N - models::NB;
            let (q, qd, qdd_j, lambda) = split_xu::<N, NJ>(x, u)?;
            let (f, a, b) = derivatives::linearize_eq16(&self.inner, &q, &qd, &qdd_j, &lambda);
            PyTuple::new(py, [array(py, f.as_slice().to_vec(), &[2 * N])?, dmatrix(py, &a)?, dmatrix(py, &b)?])
        })
    }

    /// The joint torques of eq. 14 for input u: (tau (nj,), qdd (nq,)).
    fn joint_torques<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        models::with_nq!(self.inner.nq(), N => {
            const NJ: usize = N - models::NB;
            let (q, qd, qdd_j, lambda) = split_xu::<N, NJ>(x, u)?;
            let kin = kinematics::forward_kinematics(&self.inner, &q);
            let vel = kinematics::forward_velocities(&self.inner, &kin, &qd);
            let (tau, qdd, _) = dynamics::joint_torques_of(&self.inner, &kin, &vel, &qd, &qdd_j, &lambda);
            PyTuple::new(py, [array(py, tau.to_vec(), &[NJ])?, array(py, qdd.to_vec(), &[N])?])
        })
    }

    /// Eq. 14 with its exact derivatives: (tau (4,), dtau/dx (4, 14), dtau/du (4, 8)); the MPC's
    /// closed form, for robots of two joints per leg.
    fn joint_torque_jacobians<'py>(&self, py: Python<'py>, x: Vec<f64>, u: Vec<f64>) -> PyResult<Bound<'py, PyTuple>> {
        self.two_joints_per_leg("joint_torque_jacobians")?;
        let (x, u): ([f64; NX], [f64; NU]) = (vector("x", x)?, vector("u", u)?);
        let (_, nk) = derivatives::linearize_node(&self.inner, &x, &u);
        PyTuple::new(py, [array(py, nk.tau.to_vec(), &[4])?, nmatrix(py, &nk.dtau_dx)?, nmatrix(py, &nk.dtau_du)?])
    }

    /// The impact map of eqs. 6-8 at a touchdown of `foot` (0 left, 1 right): (qd_plus (nq,),
    /// impulse (2,) in N s). Raises ModelError when the impact system is singular.
    fn impact_map<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd_minus: Vec<f64>,
        foot: usize,
    ) -> PyResult<Bound<'py, PyTuple>> {
        models::with_nq!(self.inner.nq(), N => {
            let (q, qd): ([f64; N], [f64; N]) = (vector("q", q)?, vector("qd_minus", qd_minus)?);
            let i = impact::impact_map(&self.inner, &q, &qd, self::foot(foot)?)
                .ok_or_else(|| ModelError::new_err("singular impact system"))?;
            PyTuple::new(py, [array(py, i.qd_plus.to_vec(), &[N])?, array(py, i.impulse.to_vec(), &[2])?])
        })
    }

    /// The impact map with its Jacobian: (qd_plus (7,), impulse (2,), d qd_plus / d(q, qd_minus)
    /// (7, 14)); the MPC's closed form, for robots of two joints per leg.
    fn impact_map_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: Vec<f64>,
        qd_minus: Vec<f64>,
        foot: usize,
    ) -> PyResult<Bound<'py, PyTuple>> {
        self.two_joints_per_leg("impact_map_jacobian")?;
        let (q, qd): ([f64; NQ], [f64; NQ]) = (vector("q", q)?, vector("qd_minus", qd_minus)?);
        let (i, jac) = derivatives::impact_map_jacobian(&self.inner, &q, &qd, self::foot(foot)?)
            .ok_or_else(|| ModelError::new_err("singular impact system"))?;
        PyTuple::new(
            py,
            [array(py, i.qd_plus.to_vec(), &[NQ])?, array(py, i.impulse.to_vec(), &[2])?, nmatrix(py, &jac)?],
        )
    }

    /// The reset map of a touchdown of `foot`: the impact map, then the legs relabelled (the
    /// new stance leg becomes leg 0), as the gait's periodicity uses it; x (2 nq,).
    fn reset_map<'py>(&self, py: Python<'py>, x: Vec<f64>, foot: usize) -> PyResult<Bound<'py, PyAny>> {
        models::with_nq!(self.inner.nq(), N => {
            const NX2: usize = 2 * N;
            let x: [f64; NX2] = vector("x", x)?;
            let (q, qd): ([f64; N], [f64; N]) = (core::array::from_fn(|i| x[i]), core::array::from_fn(|i| x[N + i]));
            let i = impact::impact_map(&self.inner, &q, &qd, self::foot(foot)?)
                .ok_or_else(|| ModelError::new_err("singular impact system"))?;
            let post: [f64; NX2] = core::array::from_fn(|k| if k < N { q[k] } else { i.qd_plus[k - N] });
            array(py, impact::relabel(&post).to_vec(), &[NX2])
        })
    }

    /// The state (2 nq,) of a configuration and a velocity.
    #[staticmethod]
    fn state<'py>(py: Python<'py>, q: Vec<f64>, qd: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
        if q.len() != qd.len() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("q has {} numbers, qd {}", q.len(), qd.len())));
        }
        let n = q.len();
        let (q, qd) = (vector_n("q", q, n)?, vector_n("qd", qd, n)?);
        array(py, q.into_iter().chain(qd).collect(), &[2 * n])
    }

    fn __repr__(&self) -> String {
        format!("Model({:?}, {:.5} kg, hash {})", self.inner.name, self.inner.total_mass(), self.inner.identity().hash)
    }
}

impl Model {
    /// ValueError for a method that is built for two joints per leg only.
    fn two_joints_per_leg(&self, method: &str) -> PyResult<()> {
        self.inner
            .require_nq(NQ, &format!("Model.{method}"))
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }
}
