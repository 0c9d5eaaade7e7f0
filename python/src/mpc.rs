//! `amber.Mpc` and `amber.Plan`: the whole-body NMPC, built by `mpc_runtime::MpcSetup::build`.

use std::sync::Arc;

use models::{NU, NX};
use mpc_runtime::settings::TerminalCost;
use mpc_runtime::{Mode, MpcSettings, MpcSetup, ReferenceSetup};
use pyo3::prelude::*;

use crate::gait::GaitLibrary;
use crate::model::Model;
use crate::{array, from_json, matrix, to_json_text, vector, MpcError};

/// The receding-horizon whole-body MPC (multiple-shooting SQP, relaxed barriers, LQR terminal
/// cost), built from settings the one way every command builds it (`MpcSetup::build`).
///
/// Mpc(model=None, reference="heuristic", library=None, speed=0.0, horizon=0.5,
///     settings=None, start_walking=False, rho=None, no_terminal=False,
///     blend_steps=2.0, foothold_gain=None, heuristic_step=0.35)
///
/// `settings`: MpcSettings as a dict or JSON text (any subset of its fields; `horizon`
/// overrides its horizon). `reference`: "heuristic" or "hzd" (then `library` is required).
/// Not thread-safe: use one per thread.
#[pyclass(unsendable, module = "amber._amber")]
pub struct Mpc {
    inner: mpc_runtime::Mpc,
    gait_step: Option<f64>,
    heuristic_step: f64,
}

/// One solved plan: the predicted states and inputs on the horizon's grid, the Riccati gains,
/// the contact schedule and the solve's statistics.
#[pyclass(frozen, module = "amber._amber")]
pub struct Plan {
    inner: Arc<mpc_runtime::Plan>,
}

#[pymethods]
impl Mpc {
    #[new]
    #[pyo3(signature = (model=None, reference="heuristic", library=None, speed=0.0, horizon=0.5, settings=None, start_walking=false, rho=None, no_terminal=false, blend_steps=2.0, foothold_gain=None, heuristic_step=0.35))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: Option<&Model>,
        reference: &str,
        library: Option<&GaitLibrary>,
        speed: f64,
        horizon: f64,
        settings: Option<&Bound<'_, PyAny>>,
        start_walking: bool,
        rho: Option<f64>,
        no_terminal: bool,
        blend_steps: f64,
        foothold_gain: Option<f64>,
        heuristic_step: f64,
    ) -> PyResult<Self> {
        let model = model.map(|m| m.inner.clone()).unwrap_or_else(models::Model::amber3m);
        let text = to_json_text(py, settings)?;
        let mut settings: MpcSettings =
            serde_json::from_str(&text).map_err(|e| MpcError::new_err(format!("settings: {e}")))?;
        if !(horizon.is_finite() && (0.05..=5.0).contains(&horizon)) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("horizon {horizon}: must be in [0.05, 5] s")));
        }
        settings.horizon = horizon;
        let reference = match reference {
            "heuristic" => ReferenceSetup::Heuristic,
            "hzd" => ReferenceSetup::Hzd {
                library: library.ok_or_else(|| MpcError::new_err("the hzd reference needs a library"))?.inner.clone(),
                blend_steps,
                foothold_gain,
            },
            other => return Err(MpcError::new_err(format!("reference {other:?}: expected \"heuristic\" or \"hzd\""))),
        };
        let setup = MpcSetup {
            settings,
            reference,
            speed,
            posture: None,
            terminal: no_terminal.then_some(TerminalCost::None),
            rho,
            start_walking,
            heuristic_step,
        };
        let (inner, gait_step) = setup.build(&model).map_err(MpcError::new_err)?;
        Ok(Mpc { inner, gait_step, heuristic_step })
    }

    /// One receding-horizon solve from state `x` (14,) measured at time `t` (s); raises
    /// MpcError (the plan of the last good solve stays in `last_plan`).
    fn solve(&mut self, t: f64, x: Vec<f64>) -> PyResult<Plan> {
        let x: [f64; NX] = vector("x", x)?;
        self.inner.solve(t, &x).map(|inner| Plan { inner }).map_err(|f| MpcError::new_err(f.error.to_string()))
    }

    /// The plan of the last successful solve, or None.
    #[getter]
    fn last_plan(&self) -> Option<Plan> {
        self.inner.last_plan().map(|p| Plan { inner: p.clone() })
    }

    /// Walk at `speed` from time `t` (the step duration: the gait's with the HZD reference,
    /// else `step_duration` or the heuristic step).
    #[pyo3(signature = (speed, t, step_duration=None))]
    fn walk(&mut self, speed: f64, t: f64, step_duration: Option<f64>) {
        let step_duration = step_duration.or(self.gait_step).unwrap_or(self.heuristic_step);
        self.inner.set_mode(Mode::Walk { speed, step_duration }, t);
    }

    /// Step in place from time `t`.
    #[pyo3(signature = (t, step_duration=None))]
    fn step_in_place(&mut self, t: f64, step_duration: Option<f64>) {
        let step_duration = step_duration.unwrap_or(self.heuristic_step);
        self.inner.set_mode(Mode::StepInPlace { step_duration }, t);
    }

    /// Stand from time `t` (from walking: slowing down step by step first).
    fn stand(&mut self, t: f64) {
        self.inner.set_mode(Mode::Stand, t);
    }

    /// The settings in force (dict).
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_json(py, self.inner.settings())
    }

    /// The HZD gait's step duration (None with the heuristic reference), s.
    #[getter]
    fn gait_step_duration(&self) -> Option<f64> {
        self.gait_step
    }
}

#[pymethods]
impl Plan {
    /// Node times, s, (N + 1,).
    #[getter]
    fn times<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        array(py, self.inner.times.clone(), &[self.inner.times.len()])
    }

    /// Predicted states, (N + 1, 14).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        matrix(py, &self.inner.x)
    }

    /// Planned inputs (eq. 15), (N, 8).
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        matrix(py, &self.inner.u)
    }

    /// Riccati feedback gains, (N, 8, 14).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let g = &self.inner.gains;
        let data: Vec<f64> =
            g.iter().flat_map(|k| (0..NU).flat_map(move |r| (0..NX).map(move |c| k[(r, c)]))).collect();
        array(py, data, &[g.len(), NU, NX])
    }

    /// Feet in contact at each node, N + 1 pairs (left, right) of bool.
    #[getter]
    fn contact(&self) -> Vec<(bool, bool)> {
        self.inner.phase.iter().map(|c| (c[0], c[1])).collect()
    }

    /// The solve's statistics (iterations, times in s, cost, violations, ...), dict.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_json(py, &self.inner.stats)
    }

    /// The plan's sequence number.
    #[getter]
    fn seq(&self) -> u64 {
        self.inner.seq
    }

    /// The plan interpolated at time `t` (as the 1 kHz controller reads it): (x (14,), u (8,)).
    fn sample<'py>(&self, py: Python<'py>, t: f64) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let s = self.inner.sample(t);
        Ok((array(py, s.x.to_vec(), &[NX])?, array(py, s.u.to_vec(), &[NU])?))
    }

    fn __repr__(&self) -> String {
        format!("Plan(seq {}, {} intervals from t = {:.3} s)", self.inner.seq, self.inner.u.len(), self.inner.t0)
    }
}
