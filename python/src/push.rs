//! `amber.PushExperiment`: one push trial of `amber eval push` (Table II) as a pure function of
//! (experiment, controller, horizon, force), giving the trials.csv row the CLI writes; the CLI's
//! force sweep is a loop over it (coarse steps to the first failure, then 1 N steps).

use hw_driver::campaign::push::{push_trial, PushController, PushSetup, PushSpec, PushTrial, TRIALS_CSV_HEADER};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::CampaignError;

/// The fixed parts of an `amber eval push` experiment: gait library, plant MJCF, MPC settings
/// and the options of the command (None: its defaults).
///
/// PushExperiment(gait="gaits/amber3m.json", mjcf=None, mpc_settings=None, speed=None,
/// push_at=None, push_duration=None, watch=None, fall_height=None, fall_tilt=None,
/// heuristic_step=None, rho=None, hzd_foothold_gain=None, pd_kp=None, pd_kd=None)
///
/// As `amber eval push`'s options of the same names (defaults 0.5 m/s, push at 4 s for 1 s,
/// watch 5 s, fall below 0.55 m or past 0.7 rad, heuristic step 0.35 s, the variants' rho and
/// the reference's foothold gain, the robot's PD gains); `mjcf` None is the shipped
/// models/amber3m.xml, `mpc_settings` a JSON file of `MpcSettings` (None: the robot's). The
/// controller's model is AMBER-3M's. Paths are relative to the working directory, as the CLI's.
#[pyclass(frozen, module = "amber._amber")]
pub struct PushExperiment {
    inner: PushSetup,
}

fn controller(c: &str) -> PyResult<PushController> {
    PushController::parse(c).map_err(CampaignError::new_err)
}

impl PushExperiment {
    fn run(
        &self,
        py: Python<'_>,
        controller: &str,
        horizon: Option<f64>,
        force: f64,
        threads: usize,
    ) -> PyResult<(PushController, PushTrial)> {
        let c = self::controller(controller)?;
        let t = py.detach(|| push_trial(&self.inner, c, horizon, force, threads.max(1), |_| {}));
        Ok((c, t.map_err(CampaignError::new_err)?))
    }
}

#[pymethods]
impl PushExperiment {
    #[new]
    #[pyo3(signature = (gait="gaits/amber3m.json".to_string(), mjcf=None, mpc_settings=None, speed=None, push_at=None,
        push_duration=None, watch=None, fall_height=None, fall_tilt=None, heuristic_step=None, rho=None,
        hzd_foothold_gain=None, pd_kp=None, pd_kd=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        gait: String,
        mjcf: Option<std::path::PathBuf>,
        mpc_settings: Option<std::path::PathBuf>,
        speed: Option<f64>,
        push_at: Option<f64>,
        push_duration: Option<f64>,
        watch: Option<f64>,
        fall_height: Option<f64>,
        fall_tilt: Option<f64>,
        heuristic_step: Option<f64>,
        rho: Option<f64>,
        hzd_foothold_gain: Option<f64>,
        pd_kp: Option<f64>,
        pd_kd: Option<f64>,
    ) -> PyResult<Self> {
        let d = PushSpec::DEFAULT;
        let model = models::Model::amber3m();
        let robot = models::robot_settings::RobotSettings::load(&model, None).map_err(CampaignError::new_err)?;
        let spec = PushSpec {
            speed: speed.unwrap_or(d.speed),
            push_at: push_at.unwrap_or(d.push_at),
            push_duration: push_duration.unwrap_or(d.push_duration),
            watch: watch.unwrap_or(d.watch),
            fall_height: fall_height.unwrap_or(d.fall_height),
            fall_tilt: fall_tilt.unwrap_or(d.fall_tilt),
            heuristic_step: heuristic_step.unwrap_or(d.heuristic_step),
            rho,
            hzd_foothold_gain,
            pd_gains: [pd_kp.unwrap_or(robot.hzd_pd[0]), pd_kd.unwrap_or(robot.hzd_pd[1])],
            mjcf,
        };
        let settings = match &mpc_settings {
            Some(p) => mpc_runtime::MpcSettings::from_json_file(p).map_err(CampaignError::new_err)?,
            None => mpc_runtime::MpcSettings::for_robot(&model, &robot),
        };
        let library = models::gait::GaitLibrary::load(&gait, &model)
            .map_err(|e| CampaignError::new_err(format!("{gait}: {e}")))?;
        let inner = PushSetup::new(model, settings, library, spec).map_err(CampaignError::new_err)?;
        Ok(PushExperiment { inner })
    }

    /// The header line of trials.csv (no newline).
    #[staticmethod]
    fn header() -> &'static str {
        TRIALS_CSV_HEADER
    }

    /// The trials.csv row (no newline) `amber eval push` writes for `controller` (no_terminal,
    /// heuristic, hzd, lumped or hzd_pd; or the CLI's no-terminal, hzd-pd) at `horizon` s (every
    /// MPC needs one; HZD + PD's is None) pushed with `force` N, the MPC's SQP on `threads`
    /// threads: bit for bit but its last column (wall_s, the trial's wall time). Runs without the
    /// GIL.
    #[pyo3(signature = (controller, horizon, force, threads=1))]
    fn row(
        &self,
        py: Python<'_>,
        controller: &str,
        horizon: Option<f64>,
        force: f64,
        threads: usize,
    ) -> PyResult<String> {
        let (c, t) = self.run(py, controller, horizon, force, threads)?;
        Ok(t.csv_row(c, horizon, self.inner.spec.push_at))
    }

    /// The same trial as a dict: controller, horizon, force, survived, reason (None when it
    /// survived), speed_before (m/s), steps (list of (t s, foot, length m)), step_min and
    /// step_max (m, from the push on; None without a step), peak_torque (N m), mpc_rate (Hz),
    /// wall (s) and row (the trials.csv row).
    #[pyo3(signature = (controller, horizon, force, threads=1))]
    fn trial<'py>(
        &self,
        py: Python<'py>,
        controller: &str,
        horizon: Option<f64>,
        force: f64,
        threads: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let (c, t) = self.run(py, controller, horizon, force, threads)?;
        let push_at = self.inner.spec.push_at;
        let e = t.step_extremes(push_at);
        let d = PyDict::new(py);
        d.set_item("controller", c.key())?;
        d.set_item("horizon", if c.mpc_variant().is_some() { horizon } else { None })?;
        d.set_item("force", t.force)?;
        d.set_item("survived", t.survived)?;
        d.set_item("reason", t.reason.clone())?;
        d.set_item("speed_before", t.speed_before)?;
        let steps: Vec<(f64, usize, f64)> = t.steps.iter().map(|s| (s.t, s.foot, s.length)).collect();
        d.set_item("steps", steps)?;
        d.set_item("step_min", e.map(|e| e.0))?;
        d.set_item("step_max", e.map(|e| e.1))?;
        d.set_item("peak_torque", t.peak_torque)?;
        d.set_item("mpc_rate", t.mpc_rate)?;
        d.set_item("wall", t.wall)?;
        d.set_item("row", t.csv_row(c, horizon, push_at))?;
        Ok(d)
    }

    /// The controllers of Table II (their trials.csv names), in its order.
    #[staticmethod]
    fn controllers() -> Vec<&'static str> {
        PushController::ALL.iter().map(|c| c.key()).collect()
    }
}
