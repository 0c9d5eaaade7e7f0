//! `amber.Mpc` and `amber.Plan`: the whole-body NMPC, built by `mpc_runtime::MpcSetup::build`.

use std::sync::Arc;

use models::robot_settings::RobotSettings;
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
/// `settings`: MpcSettings as a dict or JSON text (any subset of its fields, over the settings
/// scaled for the robot, `MpcSettings::for_robot`; `horizon` overrides its horizon).
/// `reference`: "heuristic" or "hzd" (then `library` is required; the heuristic reference is
/// built for two joints per leg). Two or three joints per leg (n): states have 2 (3 + 2 n)
/// entries and inputs 2 n + 4 (the Rust API, `MpcSetup::build_n`, takes every leg length the
/// loader makes; each size compiled here costs the package's build about a minute). Not
/// thread-safe: use one per thread.
#[pyclass(unsendable, module = "amber._amber")]
pub struct Mpc {
    inner: SizedMpc,
    gait_step: Option<f64>,
    heuristic_step: f64,
}

/// One solved plan: the predicted states and inputs on the horizon's grid, the Riccati gains,
/// the contact schedule and the solve's statistics.
#[pyclass(frozen, module = "amber._amber")]
pub struct Plan {
    inner: SizedPlan,
}

/// The MPC at the sizes of two and three joints per leg (AMBER-3M and RABBIT; the heron of
/// `models/tests`), chosen once at construction (boxed: the MPC holds its workspace).
enum SizedMpc {
    J2(Box<mpc_runtime::Mpc>),
    J3(Box<mpc_runtime::Mpc<9, 6, 18, 10, 7, 14>>),
}

/// A plan of [`SizedMpc`]'s sizes.
enum SizedPlan {
    J2(Arc<mpc_runtime::Plan>),
    J3(Arc<mpc_runtime::Plan<18, 10>>),
}

/// `$body` with `$m` the MPC (or plan) of whichever size `$e` holds.
macro_rules! each_size {
    ($ty:ident, $e:expr, $m:ident => $body:expr) => {
        match $e {
            $ty::J2($m) => $body,
            $ty::J3($m) => $body,
        }
    };
}

/// The plan of `$m`'s result wrapped in `$variant`.
macro_rules! each_size_map {
    ($ty:ident, $e:expr, $m:ident => $body:expr, $out:ident) => {
        match $e {
            $ty::J2($m) => $body.map($out::J2),
            $ty::J3($m) => $body.map($out::J3),
        }
    };
}

/// `settings` (JSON text of any subset of the fields) over `base`: objects merged key by key,
/// anything else replaced.
fn overlay(base: &mut serde_json::Value, given: serde_json::Value) {
    match (base, given) {
        (serde_json::Value::Object(b), serde_json::Value::Object(g)) => {
            for (k, v) in g {
                match b.get_mut(&k) {
                    Some(slot) => overlay(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, g) => *b = g,
    }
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
        let robot = RobotSettings::for_model(&model);
        let given: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| MpcError::new_err(format!("settings: {e}")))?;
        let mut merged = serde_json::to_value(MpcSettings::for_robot(&model, &robot))
            .map_err(|e| MpcError::new_err(format!("settings: {e}")))?;
        overlay(&mut merged, given);
        let mut settings: MpcSettings =
            serde_json::from_value(merged).map_err(|e| MpcError::new_err(format!("settings: {e}")))?;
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
        let (inner, gait_step) = match model.joints_per_leg() {
            2 => setup.build_n(&model, &robot).map(|(m, s)| (SizedMpc::J2(Box::new(m)), s)),
            3 => setup.build_n(&model, &robot).map(|(m, s)| (SizedMpc::J3(Box::new(m)), s)),
            n => Err(format!(
                "amber.Mpc is built for two or three joints per leg; {} has {n} (the Rust API, \
                 mpc_runtime::MpcSetup::build_n, takes it)",
                model.name
            )),
        }
        .map_err(MpcError::new_err)?;
        Ok(Mpc { inner, gait_step, heuristic_step })
    }

    /// One receding-horizon solve from state `x` (2 nq,) measured at time `t` (s); raises
    /// MpcError (the plan of the last good solve stays in `last_plan`).
    fn solve(&mut self, t: f64, x: Vec<f64>) -> PyResult<Plan> {
        let inner = each_size_map!(SizedMpc, &mut self.inner, m => {
            let x = vector("x", x)?;
            m.solve(t, &x).map_err(|f| MpcError::new_err(f.error.to_string()))
        }, SizedPlan)?;
        Ok(Plan { inner })
    }

    /// The plan of the last successful solve, or None.
    #[getter]
    fn last_plan(&self) -> Option<Plan> {
        let inner = each_size_map!(SizedMpc, &self.inner, m => m.last_plan().cloned().ok_or(()), SizedPlan).ok()?;
        Some(Plan { inner })
    }

    /// The sizes of the robot: (states, inputs).
    #[getter]
    fn sizes(&self) -> (usize, usize) {
        each_size!(SizedMpc, &self.inner, m => {
            let p = m.planning_model();
            (2 * p.nq(), p.nj() + 4)
        })
    }

    /// Walk at `speed` from time `t` (the step duration: the gait's with the HZD reference,
    /// else `step_duration` or the heuristic step).
    #[pyo3(signature = (speed, t, step_duration=None))]
    fn walk(&mut self, speed: f64, t: f64, step_duration: Option<f64>) {
        let step_duration = step_duration.or(self.gait_step).unwrap_or(self.heuristic_step);
        each_size!(SizedMpc, &mut self.inner, m => m.set_mode(Mode::Walk { speed, step_duration }, t));
    }

    /// Step in place from time `t`.
    #[pyo3(signature = (t, step_duration=None))]
    fn step_in_place(&mut self, t: f64, step_duration: Option<f64>) {
        let step_duration = step_duration.unwrap_or(self.heuristic_step);
        each_size!(SizedMpc, &mut self.inner, m => m.set_mode(Mode::StepInPlace { step_duration }, t));
    }

    /// Stand from time `t` (from walking: slowing down step by step first).
    fn stand(&mut self, t: f64) {
        each_size!(SizedMpc, &mut self.inner, m => m.set_mode(Mode::Stand, t));
    }

    /// The settings in force (dict).
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each_size!(SizedMpc, &self.inner, m => from_json(py, m.settings()))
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
        each_size!(SizedPlan, &self.inner, p => array(py, p.times.clone(), &[p.times.len()]))
    }

    /// Predicted states, (N + 1, 2 nq) (AMBER-3M: 14).
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each_size!(SizedPlan, &self.inner, p => matrix(py, &p.x))
    }

    /// Planned inputs (eq. 15), (N, 2 n + 4) (AMBER-3M: 8).
    #[getter]
    fn u<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each_size!(SizedPlan, &self.inner, p => matrix(py, &p.u))
    }

    /// Riccati feedback gains, (N, inputs, states).
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each_size!(SizedPlan, &self.inner, p => {
            let g = &p.gains;
            let (nu, nx) = (p.u.first().map_or(0, |u| u.len()), p.x.first().map_or(0, |x| x.len()));
            let data: Vec<f64> =
                g.iter().flat_map(|k| (0..nu).flat_map(move |r| (0..nx).map(move |c| k[(r, c)]))).collect();
            array(py, data, &[g.len(), nu, nx])
        })
    }

    /// Feet in contact at each node, N + 1 pairs (left, right) of bool.
    #[getter]
    fn contact(&self) -> Vec<(bool, bool)> {
        each_size!(SizedPlan, &self.inner, p => p.phase.iter().map(|c| (c[0], c[1])).collect())
    }

    /// The solve's statistics (iterations, times in s, cost, violations, ...), dict.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each_size!(SizedPlan, &self.inner, p => from_json(py, &p.stats))
    }

    /// The plan's sequence number.
    #[getter]
    fn seq(&self) -> u64 {
        each_size!(SizedPlan, &self.inner, p => p.seq)
    }

    /// The plan interpolated at time `t` (as the 1 kHz controller reads it): (x (2 nq,), u).
    fn sample<'py>(&self, py: Python<'py>, t: f64) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        each_size!(SizedPlan, &self.inner, p => {
            let s = p.sample(t);
            Ok((array(py, s.x.to_vec(), &[s.x.len()])?, array(py, s.u.to_vec(), &[s.u.len()])?))
        })
    }

    fn __repr__(&self) -> String {
        each_size!(SizedPlan, &self.inner, p => format!(
            "Plan(seq {}, {} intervals from t = {:.3} s)",
            p.seq,
            p.u.len(),
            p.t0
        ))
    }
}
