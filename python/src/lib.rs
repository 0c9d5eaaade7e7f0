//! # amber-python: the `amber` Python package's extension module (`amber._amber`)
//!
//! What it is for: the pipeline from Python, through the Rust crates and nothing else: the
//! robot model ([`model`]: D(q), h(q, qd), feet, eq. 14 torques and eq. 16 dynamics with their
//! derivatives, the impact map of eqs. 6-8), gait synthesis and libraries ([`gait`]), the MPC
//! built by `mpc_runtime::MpcSetup::build` ([`mpc`]), a lock-step MuJoCo closed-loop run
//! ([`sim`]), one trial of the robustness campaign as the row `amber eval robust` writes
//! ([`campaign`]) and one push trial as the row `amber eval push` writes ([`push`]). Arrays come back as numpy arrays; typed errors become Python exceptions
//! (`amber.AmberError` and its subclasses); long computations release the GIL.
//!
//! What it must not do: hold any mathematics of its own (every number comes from `models`,
//! `gait-synth`, `mpc-runtime` or `hw-driver`), or be linked by the Rust crates. It is built by
//! maturin (`pip install ./python`); the workspace's `cargo build` / `clippy` need no Python,
//! and it has no Rust tests (pytest's, in `python/tests`, check it against the CLI).

use pyo3::exceptions::PyException;
use pyo3::prelude::*;

mod campaign;
mod gait;
mod model;
mod mpc;
mod push;
mod sim;

pyo3::create_exception!(_amber, AmberError, PyException, "Any error of the amber package.");
pyo3::create_exception!(_amber, ModelError, AmberError, "A robot description (URDF) that cannot be loaded.");
pyo3::create_exception!(_amber, GaitError, AmberError, "A gait library that cannot be read, written or used.");
pyo3::create_exception!(_amber, SynthesisError, AmberError, "A gait synthesis that did not converge.");
pyo3::create_exception!(_amber, MpcError, AmberError, "An MPC that cannot be built, or a solve that failed.");
pyo3::create_exception!(_amber, SimulationError, AmberError, "A MuJoCo run that could not be set up or run.");
pyo3::create_exception!(_amber, CampaignError, AmberError, "A campaign spec or trial that cannot run.");

/// A numpy array of `shape` holding `data` (row-major).
pub(crate) fn array<'py>(py: Python<'py>, data: Vec<f64>, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    let numpy = py.import("numpy")?;
    numpy.call_method1("array", (data,))?.call_method1("reshape", (shape.to_vec(),))
}

/// A numpy array of the rows of `rows` (each of the same length `C`).
pub(crate) fn matrix<'py, const C: usize>(py: Python<'py>, rows: &[[f64; C]]) -> PyResult<Bound<'py, PyAny>> {
    array(py, rows.iter().flatten().copied().collect(), &[rows.len(), C])
}

/// A numpy array of an R x C nalgebra matrix.
pub(crate) fn nmatrix<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &nalgebra::SMatrix<f64, R, C>,
) -> PyResult<Bound<'py, PyAny>> {
    let rows: Vec<[f64; C]> = (0..R).map(|r| core::array::from_fn(|c| m[(r, c)])).collect();
    matrix(py, &rows)
}

/// A numpy array of a run-time sized nalgebra matrix.
pub(crate) fn dmatrix<'py>(py: Python<'py>, m: &nalgebra::DMatrix<f64>) -> PyResult<Bound<'py, PyAny>> {
    let rows: Vec<f64> = (0..m.nrows()).flat_map(|r| m.row(r).iter().copied().collect::<Vec<_>>()).collect();
    array(py, rows, &[m.nrows(), m.ncols()])
}

/// Exactly `N` finite numbers named `name`, or ValueError.
pub(crate) fn vector<const N: usize>(name: &str, v: Vec<f64>) -> PyResult<[f64; N]> {
    let v = vector_n(name, v, N)?;
    Ok(core::array::from_fn(|i| v[i]))
}

/// Exactly `n` finite numbers named `name`, or ValueError.
pub(crate) fn vector_n(name: &str, v: Vec<f64>, n: usize) -> PyResult<Vec<f64>> {
    if v.len() != n {
        return Err(pyo3::exceptions::PyValueError::new_err(format!("{name} needs {n} numbers, got {}", v.len())));
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!("{name}: {bad} is not finite")));
    }
    Ok(v)
}

/// A JSON value as the Python object `json.loads` makes of it.
pub(crate) fn from_json<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| AmberError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A Python object (dict, list, str of JSON, or None) as JSON text (`None`: `"{}"`).
pub(crate) fn to_json_text(py: Python<'_>, v: Option<&Bound<'_, PyAny>>) -> PyResult<String> {
    match v {
        None => Ok("{}".into()),
        Some(v) if v.is_none() => Ok("{}".into()),
        Some(v) => match v.extract::<String>() {
            Ok(s) => Ok(s),
            Err(_) => py.import("json")?.call_method1("dumps", (v,))?.extract(),
        },
    }
}

#[pymodule]
fn _amber(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("NQ", models::NQ)?;
    m.add("NX", models::NX)?;
    m.add("NU", models::NU)?;
    m.add("NJ", models::NJ)?;
    for (name, ty) in [
        ("AmberError", py.get_type::<AmberError>()),
        ("ModelError", py.get_type::<ModelError>()),
        ("GaitError", py.get_type::<GaitError>()),
        ("SynthesisError", py.get_type::<SynthesisError>()),
        ("MpcError", py.get_type::<MpcError>()),
        ("SimulationError", py.get_type::<SimulationError>()),
        ("CampaignError", py.get_type::<CampaignError>()),
    ] {
        m.add(name, ty)?;
    }
    m.add_class::<model::Model>()?;
    m.add_class::<gait::Gait>()?;
    m.add_class::<gait::GaitLibrary>()?;
    m.add_function(wrap_pyfunction!(gait::synthesize, m)?)?;
    m.add_function(wrap_pyfunction!(gait::stability, m)?)?;
    m.add_class::<mpc::Mpc>()?;
    m.add_class::<mpc::Plan>()?;
    m.add_function(wrap_pyfunction!(sim::run_mujoco, m)?)?;
    m.add_class::<campaign::RobustCampaign>()?;
    m.add_function(wrap_pyfunction!(campaign::trial_seed, m)?)?;
    m.add_class::<push::PushExperiment>()?;
    Ok(())
}
