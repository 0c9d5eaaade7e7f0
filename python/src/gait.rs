//! `amber.Gait`, `amber.GaitLibrary`, `amber.synthesize`, `amber.stability`: HZD gaits
//! (`models::gait`) and their synthesis and Poincare analysis (`gait-synth`).

use gait_synth::collocation::GaitOptions;
use gait_synth::library::{chain_order, default_settings, merge_gaits, sweep};
use gait_synth::poincare::analyse_gait;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::model::Model;
use crate::{array, from_json, matrix, GaitError, SynthesisError};

/// A numpy array of the library rows `r` (each of one length, that of the gait's robot).
fn rows<'py, const CAP: usize>(py: Python<'py>, r: &[models::gait::Row<CAP>]) -> PyResult<Bound<'py, PyAny>> {
    let width = r.first().map_or(0, |x| x.len());
    array(py, r.iter().flat_map(|x| x.iter()).copied().collect(), &[r.len(), width])
}

/// One periodic HZD gait of a library: one step in single support, its Bezier virtual
/// constraints in the normalised phase, the collocation samples, and (when analysed) its
/// Poincare stability.
#[pyclass(frozen, module = "amber._amber")]
#[derive(Clone)]
pub struct Gait {
    pub(crate) inner: models::gait::Gait,
}

fn model_or_default(model: Option<&Model>) -> models::Model {
    model.map(|m| m.inner.clone()).unwrap_or_else(models::Model::amber3m)
}

#[pymethods]
impl Gait {
    /// Mean forward speed, m/s.
    #[getter]
    fn speed(&self) -> f64 {
        self.inner.speed
    }

    /// Step length, m.
    #[getter]
    fn step_length(&self) -> f64 {
        self.inner.step_length
    }

    /// Step duration, s.
    #[getter]
    fn step_duration(&self) -> f64 {
        self.inner.step_duration
    }

    /// The stance leg of the stored step (0 left, 1 right).
    #[getter]
    fn stance_leg(&self) -> usize {
        self.inner.stance_leg
    }

    /// Largest |joint torque| over the step, N m.
    #[getter]
    fn peak_torque(&self) -> f64 {
        self.inner.peak_torque
    }

    /// Cost of transport.
    #[getter]
    fn cost_of_transport(&self) -> f64 {
        self.inner.cost_of_transport
    }

    /// The virtual constraints' output names (the joints).
    #[getter]
    fn outputs(&self) -> Vec<String> {
        self.inner.outputs.clone()
    }

    /// Bezier coefficients of the four outputs, (4, degree + 1).
    #[getter]
    fn alpha<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.inner.alpha.first().map_or(0, Vec::len);
        array(py, self.inner.alpha.iter().flatten().copied().collect(), &[self.inner.alpha.len(), n])
    }

    /// The collocation samples: dict of t (N,), x (N, 14), qdd (N, 7), tau (N, 4), lambda (N, 2).
    #[getter]
    fn samples<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = &self.inner.samples;
        let d = PyDict::new(py);
        d.set_item("t", array(py, s.t.clone(), &[s.t.len()])?)?;
        d.set_item("x", rows(py, &s.x)?)?;
        d.set_item("qdd", rows(py, &s.qdd)?)?;
        d.set_item("tau", rows(py, &s.tau)?)?;
        d.set_item("lambda", matrix(py, &s.lambda)?)?;
        Ok(d)
    }

    /// The stored Poincare stability (as in the library file), or None.
    #[getter]
    fn stability<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_json(py, &self.inner.stability)
    }

    /// The virtual constraints at phase `s` in [0, 1]: (y, dy/ds, d2y/ds2), one entry per joint
    /// (AMBER-3M: 4).
    fn outputs_at<'py>(&self, py: Python<'py>, s: f64) -> PyResult<Bound<'py, PyTuple>> {
        if !s.is_finite() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("phase {s} is not finite")));
        }
        let nj = self.inner.joints();
        let (y, dy, ddy) = models::with_nq!(self.inner.coordinates(), N => {
            const NJ: usize = N - models::NB;
            let (y, dy, ddy) = self.inner.outputs_at_n::<NJ>(s);
            (y.to_vec(), dy.to_vec(), ddy.to_vec())
        });
        PyTuple::new(py, [array(py, y, &[nj])?, array(py, dy, &[nj])?, array(py, ddy, &[nj])?])
    }

    /// The gait's reference at time `t` (s) over consecutive steps (step k = floor(t / T) has
    /// `first_stance_leg` in stance when k is even, its stance foot at x_offset + k L): dict of
    /// x (2 nq,), u (nj + 4,), qdd (nq,), tau (nj,), feet_pos, feet_vel, feet_acc (2, 2),
    /// stance_leg, phase (in [0, 1]) and step (AMBER-3M: nq 7, nj 4). `model` must be the gait's
    /// robot (default AMBER-3M).
    #[pyo3(signature = (t, model=None, first_stance_leg=None, x_offset=0.0))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        t: f64,
        model: Option<&Model>,
        first_stance_leg: Option<usize>,
        x_offset: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        if !(t.is_finite() && x_offset.is_finite()) {
            return Err(pyo3::exceptions::PyValueError::new_err("t and x_offset must be finite"));
        }
        let leg = first_stance_leg.unwrap_or(self.inner.stance_leg);
        if leg > 1 {
            return Err(pyo3::exceptions::PyValueError::new_err("first_stance_leg: 0 or 1"));
        }
        let model = model_or_default(model);
        if model.nq() != self.inner.coordinates() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "a gait of {} coordinates evaluated on {} ({} coordinates): pass the gait's model",
                self.inner.coordinates(),
                model.name,
                model.nq()
            )));
        }
        let d = PyDict::new(py);
        models::with_nq!(model.nq(), N => {
            const NJ: usize = N - models::NB;
            const NX2: usize = 2 * N;
            const NU2: usize = NJ + 4;
            let r = self.inner.reference_with_n::<N, NJ, NX2, NU2>(&model, t, leg, x_offset);
            d.set_item("x", array(py, r.x.to_vec(), &[NX2])?)?;
            d.set_item("u", array(py, r.u.to_vec(), &[NU2])?)?;
            d.set_item("qdd", array(py, r.qdd.to_vec(), &[N])?)?;
            d.set_item("tau", array(py, r.tau.to_vec(), &[NJ])?)?;
            d.set_item("feet_pos", matrix(py, &r.feet_pos)?)?;
            d.set_item("feet_vel", matrix(py, &r.feet_vel)?)?;
            d.set_item("feet_acc", matrix(py, &r.feet_acc)?)?;
            d.set_item("stance_leg", r.stance_leg)?;
            d.set_item("phase", r.phase)?;
            d.set_item("step", r.step)?;
        });
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let g = &self.inner;
        format!("Gait({} m/s, step {:.3} m in {:.3} s)", g.speed, g.step_length, g.step_duration)
    }
}

/// A gait library (the JSON file of `amber synth`): gaits by speed, checked against a model.
#[pyclass(frozen, module = "amber._amber")]
#[derive(Clone)]
pub struct GaitLibrary {
    pub(crate) inner: models::gait::GaitLibrary,
}

#[pymethods]
impl GaitLibrary {
    /// Read and validate a library written for `model` (default: AMBER-3M); raises GaitError.
    #[staticmethod]
    #[pyo3(signature = (path, model=None))]
    fn load(path: std::path::PathBuf, model: Option<&Model>) -> PyResult<Self> {
        models::gait::GaitLibrary::load(&path, &model_or_default(model))
            .map(|inner| GaitLibrary { inner })
            .map_err(|e| GaitError::new_err(format!("{}: {e}", path.display())))
    }

    /// Write the library (validated, atomically); raises GaitError.
    #[pyo3(signature = (path, model=None))]
    fn save(&self, path: std::path::PathBuf, model: Option<&Model>) -> PyResult<()> {
        self.inner
            .save(&path, &model_or_default(model))
            .map_err(|e| GaitError::new_err(format!("{}: {e}", path.display())))
    }

    /// The speeds, ascending, m/s.
    #[getter]
    fn speeds(&self) -> Vec<f64> {
        self.inner.speeds()
    }

    /// The gaits, in file order.
    #[getter]
    fn gaits(&self) -> Vec<Gait> {
        self.inner.gaits.iter().map(|g| Gait { inner: g.clone() }).collect()
    }

    /// What wrote the library.
    #[getter]
    fn generator(&self) -> String {
        self.inner.generator.clone()
    }

    /// The gait at `speed`: a stored one within 1e-6 m/s, else the blend of its two neighbours;
    /// raises GaitError outside the library's range.
    fn gait(&self, speed: f64) -> PyResult<Gait> {
        self.inner.gait_for_speed(speed).map(|inner| Gait { inner }).map_err(|e| GaitError::new_err(e.to_string()))
    }

    fn __len__(&self) -> usize {
        self.inner.gaits.len()
    }

    fn __repr__(&self) -> String {
        format!("GaitLibrary({} gaits at {:?} m/s)", self.inner.gaits.len(), self.inner.speeds())
    }
}

/// Synthesize HZD gaits at `speeds` (m/s) by direct collocation over Ipopt, as `amber synth
/// --jobs 1` does: one continuation chain from the middle speed outward, every converged gait
/// analysed for Poincare stability unless `stability` is False. Raises SynthesisError naming
/// the speeds that did not converge (like `amber synth`, which then writes nothing). Runs
/// without the GIL.
#[pyfunction]
#[pyo3(signature = (speeds, model=None, intervals=20, degree=5, clearance=0.05, torque_limit=None, max_step_duration=0.5, stability=true))]
#[allow(clippy::too_many_arguments)]
pub fn synthesize(
    py: Python<'_>,
    speeds: Vec<f64>,
    model: Option<&Model>,
    intervals: usize,
    degree: usize,
    clearance: f64,
    torque_limit: Option<f64>,
    max_step_duration: Option<f64>,
    stability: bool,
) -> PyResult<GaitLibrary> {
    let mut model = model_or_default(model);
    if let Some(t) = torque_limit {
        model = model.with_torque_limit(t);
    }
    let mut o = GaitOptions::new(0.0);
    o.intervals = intervals;
    o.degree = degree;
    o.clearance = clearance;
    o.torque_limit = torque_limit;
    o.max_step_duration = max_step_duration.filter(|d| *d > 0.0);
    if speeds.is_empty() {
        return Err(pyo3::exceptions::PyValueError::new_err("speeds: give at least one"));
    }
    for &v in &speeds {
        GaitOptions { speed: v, ..o.clone() }.validate().map_err(pyo3::exceptions::PyValueError::new_err)?;
    }
    let generator = format!(
        "amber python (gait-synth {}): {} N={} degree={} clearance={} m max step duration={:?} model={}",
        env!("CARGO_PKG_VERSION"),
        o.scheme.name(),
        o.intervals,
        o.degree,
        o.clearance,
        o.max_step_duration,
        model.identity().hash
    );
    let (gaits, failures) = py.detach(|| {
        let ordered: Vec<f64> = chain_order(&speeds).into_iter().map(|i| speeds[i]).collect();
        let mut gaits = Vec::new();
        let mut failures = Vec::new();
        for r in sweep(&model, &o, &ordered, &default_settings(), |_, _| {}) {
            match r {
                Ok(sol) => {
                    let mut g = sol.to_gait(&model);
                    if stability {
                        g.stability = analyse_gait(&model, &g).ok();
                    }
                    gaits.push(g);
                }
                Err(e) => failures.push(e.to_failure()),
            }
        }
        (merge_gaits(gaits), failures)
    });
    if !failures.is_empty() {
        let list: Vec<String> =
            failures.iter().map(|f| format!("{} m/s ({}: {})", f.speed, f.status, f.message)).collect();
        return Err(SynthesisError::new_err(format!("not synthesized: {}", list.join(", "))));
    }
    let mut inner = models::gait::GaitLibrary::new(&model, generator);
    inner.gaits = gaits;
    Ok(GaitLibrary { inner })
}

/// The Poincare stability of `gait` (as `amber stability` computes it): the closed loop under
/// the HZD controller and under joint PD, fixed point, eigenvalues, and the zero-dynamics
/// eigenvalue, as a dict. Raises GaitError when the hybrid simulation fails. Runs without the
/// GIL.
#[pyfunction]
#[pyo3(signature = (gait, model=None))]
pub fn stability<'py>(py: Python<'py>, gait: &Gait, model: Option<&Model>) -> PyResult<Bound<'py, PyAny>> {
    let model = model_or_default(model);
    let g = gait.inner.clone();
    let st = py.detach(|| analyse_gait(&model, &g)).map_err(|e| GaitError::new_err(e.to_string()))?;
    from_json(py, &st)
}
