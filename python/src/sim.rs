//! `amber.run_mujoco`: the MPC walking the MuJoCo robot through the 1 kHz driver, lock-step.

use hw_driver::campaign::controllers::{load_robot, standing_q, MpcBuild, MpcVariant, Start};
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::{MujocoConfig, Push};
use models::NQ;
use mpc_runtime::Mode;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::gait::GaitLibrary;
use crate::{array, matrix, SimulationError};

/// What a run recorded every `trace_every` cycles (MuJoCo's ground truth).
#[derive(Default)]
struct Traces {
    t: Vec<f64>,
    q: Vec<[f64; NQ]>,
    qd: Vec<[f64; NQ]>,
    tau: Vec<[f64; 4]>,
}

/// Walk AMBER-3M in MuJoCo (models/amber3m.xml, or `mjcf`) with the whole-body MPC, in lock-step
/// (deterministic: the same arguments give the same run, bit for bit), as `amber run --robot
/// sim` does with its defaults: stand in the standing pose for `stand` s, then walk at `speed`
/// straight from standing, the MPC at 100 Hz, the 1 kHz driver (eq. 14 + PD, estimator,
/// safety). `reference`: "hzd" (needs `library`) or "heuristic". `pushes`: (force N, start s,
/// duration s) on the torso. Returns a dict: `summary` (distance_m, duration_s, peak_torque_nm,
/// mpc_rate_hz, mpc_mean_solve_ms, mpc_failures, lowest_hip_m, fell, faults, stopped) and
/// `traces` (t (K,), q (K, 7), qd (K, 7), tau (K, 4): the torques written). Raises
/// SimulationError when the run cannot be set up. Runs without the GIL.
#[pyfunction]
#[pyo3(signature = (library=None, speed=0.5, duration=10.0, horizon=0.5, reference="hzd", stand=1.0, pushes=vec![], mjcf=None, trace_every=10))]
#[allow(clippy::too_many_arguments)]
pub fn run_mujoco<'py>(
    py: Python<'py>,
    library: Option<&GaitLibrary>,
    speed: f64,
    duration: f64,
    horizon: f64,
    reference: &str,
    stand: f64,
    pushes: Vec<(f64, f64, f64)>,
    mjcf: Option<std::path::PathBuf>,
    trace_every: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let err = |e: String| SimulationError::new_err(e);
    if !(duration.is_finite() && duration > 0.0 && duration <= 86_400.0) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!("duration {duration}: must be in (0, 86400] s")));
    }
    if !(stand.is_finite() && (0.0..=duration).contains(&stand)) || trace_every == 0 {
        return Err(pyo3::exceptions::PyValueError::new_err("stand must be in [0, duration] s, trace_every >= 1"));
    }
    let variant = match reference {
        "hzd" => MpcVariant::Hzd,
        "heuristic" => MpcVariant::Heuristic,
        other => {
            return Err(SimulationError::new_err(format!("reference {other:?}: expected \"hzd\" or \"heuristic\"")))
        }
    };
    let library = match (variant, library) {
        (MpcVariant::Hzd, None) => return Err(SimulationError::new_err("the hzd reference needs a library")),
        (_, l) => l
            .map(|l| l.inner.clone())
            .unwrap_or_else(|| models::gait::GaitLibrary::new(&models::Model::amber3m(), "none")),
    };
    let (summary, traces) = py
        .detach(|| -> Result<_, String> {
            let model = models::Model::amber3m();
            let build = MpcBuild::new(variant, horizon, speed, Start::Standing);
            let mpc = build.build(&model, &library)?;
            let mut robot = load_robot(MujocoConfig::for_mjcf(mjcf.as_deref()))?;
            hw_driver::backends::consistency::check_mjcf_against_model(&robot, &model).map_err(|e| e.to_string())?;
            let q0 = standing_q(&model)?;
            robot.reset(&q0, &[0.0; NQ]).map_err(|e| e.to_string())?;
            for &(force, start, duration) in &pushes {
                robot
                    .schedule_push(Push { force: [force, 0.0], start, duration, point: None })
                    .map_err(|e| e.to_string())?;
            }
            let walk = Mode::Walk { speed, step_duration: build.step_duration(&library, speed)? };
            let cfg = DriverConfig { initial_x: q0[0], mode_changes: vec![(stand, walk)], ..Default::default() };
            let mut d = Driver::new(robot, LockStepClock::new(0.001), SyncPlanner::new(mpc, 0.01), &model, cfg)
                .map_err(|e| e.to_string())?;
            let mut tr = Traces::default();
            let mut lowest_hip = f64::INFINITY;
            // Distance from the first cycle's ground truth (as `amber run` measures it).
            let mut x_first = None;
            let s = d
                .run(duration, None, |d, rec| {
                    let q = d.robot.q();
                    lowest_hip = lowest_hip.min(q[1]);
                    x_first.get_or_insert(q[0]);
                    if rec.k.is_multiple_of(trace_every) {
                        tr.t.push(rec.t);
                        tr.q.push(q);
                        tr.qd.push(d.robot.qdot());
                        tr.tau.push(rec.output.torque);
                    }
                    true
                })
                .map_err(|e| e.to_string())?;
            let distance = d.robot.q()[0] - x_first.unwrap_or(q0[0]);
            Ok(((s, distance, lowest_hip), tr))
        })
        .map_err(err)?;
    let (s, distance, lowest_hip) = summary;
    let sum = PyDict::new(py);
    sum.set_item("distance_m", distance)?;
    sum.set_item("duration_s", s.t_end - s.t_start)?;
    sum.set_item("peak_torque_nm", s.max_torque())?;
    sum.set_item("mpc_rate_hz", s.mpc_rate())?;
    sum.set_item("mpc_mean_solve_ms", s.planner.mean_solve_time * 1e3)?;
    sum.set_item("mpc_failures", s.planner.failures)?;
    sum.set_item("lowest_hip_m", lowest_hip)?;
    sum.set_item("fell", lowest_hip < FELL_BELOW)?;
    let faults: Vec<String> = s.faults.iter().map(|(t, f)| format!("{} at {t:.3} s", f.name())).collect();
    sum.set_item("faults", faults)?;
    sum.set_item("stopped", s.stopped)?;
    let t = PyDict::new(py);
    t.set_item("t", array(py, traces.t.clone(), &[traces.t.len()])?)?;
    t.set_item("q", matrix(py, &traces.q)?)?;
    t.set_item("qd", matrix(py, &traces.qd)?)?;
    t.set_item("tau", matrix(py, &traces.tau)?)?;
    let out = PyDict::new(py);
    out.set_item("summary", sum)?;
    out.set_item("traces", t)?;
    Ok(out)
}

/// A fall, as `amber run` reports it: the hip below this height, m.
const FELL_BELOW: f64 = 0.5;
