//! One trial: a controller walks a drawn plant in MuJoCo, lock-step, and is scored.

use std::time::Instant;

use models::gait::GaitLibrary;
use models::{Model, NJ, NQ};
use mpc_runtime::Mode;

use super::controllers::{load_robot, standing_q, MpcBuild, MpcVariant, Start, HZD_PD_GAINS};
use super::spec::{CampaignSpec, Draw, CONTROL_PERIOD};
use super::watch::{FallCheck, TouchdownWatch};
use crate::backends::mujoco::{MujocoConfig, MujocoRobot, Push, DEFAULT_MODEL_PATH};
use crate::control::ControllerConfig;
use crate::driver::{Driver, DriverConfig, LockStepClock, Planner, SyncPlanner};
use crate::hzd_pd::{HzdPdConfig, HzdPdPlanner};

/// The controllers of the campaign.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Controller {
    /// Whole-body MPC, HZD reference, at a horizon (s).
    MpcHzd(f64),
    /// Whole-body MPC, heuristic reference and terminal cost, at a horizon (s).
    MpcHeuristic(f64),
    /// The gait's virtual constraints tracked by joint PD (no MPC).
    HzdPd,
}

impl Controller {
    /// Issue 11's four: MPC + HZD at 0.5 s and 0.2 s, MPC + heuristic at 1.0 s, HZD + PD.
    pub const DEFAULT: [Controller; 4] =
        [Controller::MpcHzd(0.5), Controller::MpcHzd(0.2), Controller::MpcHeuristic(1.0), Controller::HzdPd];

    /// Short name, as written and parsed: `mpc-hzd:0.5`, `mpc-heuristic:1`, `hzd-pd`.
    pub fn key(&self) -> String {
        match self {
            Controller::MpcHzd(h) => format!("mpc-hzd:{h}"),
            Controller::MpcHeuristic(h) => format!("mpc-heuristic:{h}"),
            Controller::HzdPd => "hzd-pd".into(),
        }
    }

    /// Parse a [`Controller::key`].
    pub fn parse(s: &str) -> Result<Self, String> {
        let s = s.trim();
        let bad = || format!("controller {s:?}: expected mpc-hzd:HORIZON, mpc-heuristic:HORIZON or hzd-pd");
        if s == "hzd-pd" {
            return Ok(Controller::HzdPd);
        }
        let (kind, h) = s.split_once(':').ok_or_else(bad)?;
        let h: f64 = h.parse().map_err(|_| bad())?;
        if !(h.is_finite() && h > 0.0 && h <= 5.0) {
            return Err(format!("controller {s:?}: the horizon must be in (0, 5] s"));
        }
        match kind {
            "mpc-hzd" => Ok(Controller::MpcHzd(h)),
            "mpc-heuristic" => Ok(Controller::MpcHeuristic(h)),
            _ => Err(bad()),
        }
    }
}

/// The outcome of one trial.
#[derive(Clone, Debug)]
pub struct TrialResult {
    /// The controller.
    pub controller: Controller,
    /// The draw (its seed included).
    pub draw: Draw,
    /// No fall and no fault to the end.
    pub survived: bool,
    /// Why it failed.
    pub failure: Option<String>,
    /// When it failed, s.
    pub failure_time: Option<f64>,
    /// Mean |measured - commanded speed| over the steady walking windows, m/s (`None`: no
    /// window long enough).
    pub speed_error: Option<f64>,
    /// The same relative to the command.
    pub speed_error_rel: Option<f64>,
    /// Mean |difference of consecutive step lengths| in the steady windows, m.
    pub step_asymmetry: Option<f64>,
    /// Touchdowns in the whole trial.
    pub steps: usize,
    /// Share of control cycles with at least one joint torque saturated.
    pub saturation_share: f64,
    /// Distance walked (ground truth), m.
    pub distance: f64,
    /// Robot time simulated, s.
    pub sim_time: f64,
    /// Wall time, s.
    pub wall: f64,
    /// Ground-truth `q` every 10 ms (time, q): for the failure gallery.
    pub trace: Vec<(f64, [f64; NQ])>,
}

/// The fixed parts of a campaign: spec, nominal model, gait library, nominal plant values.
pub struct Campaign {
    /// The spec.
    pub spec: CampaignSpec,
    /// The controller's (nominal) model.
    pub model: Model,
    /// The gait library.
    pub library: GaitLibrary,
    /// Base MPC settings.
    pub mpc: mpc_runtime::MpcSettings,
    /// The driver's contact detection ([`DriverConfig::contact`]): `None` = the plan's contact.
    pub contact: Option<crate::contact::ContactDetectorConfig>,
    /// The plant's MJCF (`models/amber3m.xml` by default).
    pub mjcf: std::path::PathBuf,
    speeds: Vec<f64>,
    nominal_armature: [f64; NJ],
}

/// A steady window: `[t0, t1)` at commanded speed `v`.
#[derive(Clone, Copy, Debug)]
struct Window {
    t0: f64,
    t1: f64,
    v: f64,
}

impl Campaign {
    /// A campaign over `library` with the nominal model; errors on an invalid spec or MJCF.
    pub fn new(spec: CampaignSpec, library: GaitLibrary, mjcf: Option<std::path::PathBuf>) -> Result<Self, String> {
        spec.validate()?;
        let mjcf = mjcf.unwrap_or_else(|| DEFAULT_MODEL_PATH.into());
        let nominal = load_robot(MujocoConfig::with_model_path(&mjcf))?;
        let dof = nominal.mj_model().dof_armature();
        let nominal_armature = [dof[3], dof[4], dof[5], dof[6]];
        let speeds = library.speeds();
        if let Some(v) = spec.commands.speeds.iter().find(|v| library.gait_for_speed(**v).is_err()) {
            return Err(format!("commands.speeds: {v} m/s is not a speed of the gait library ({speeds:?})"));
        }
        Ok(Campaign {
            spec,
            model: Model::amber3m(),
            library,
            mpc: mpc_runtime::MpcSettings::default(),
            contact: <DriverConfig>::default().contact,
            mjcf,
            speeds,
            nominal_armature,
        })
    }

    /// Trial `seed`'s draw.
    pub fn draw(&self, seed: u64) -> Result<Draw, String> {
        self.spec.draw(seed, &self.speeds)
    }

    /// The MuJoCo configuration of a draw.
    pub fn mujoco_config(&self, d: &Draw) -> MujocoConfig {
        let mut armature = self.nominal_armature;
        for (a, r) in armature.iter_mut().zip(d.armature) {
            *a *= 1.0 + r;
        }
        MujocoConfig {
            joint_damping: d.joint_viscous,
            joint_frictionloss: d.joint_coulomb,
            armature: Some(armature),
            contact_solref: Some(d.solref),
            friction: Some(d.ground_friction),
            sensors: d.sensor_config(),
            plant: d.plant_edit(),
            ..MujocoConfig::with_model_path(&self.mjcf)
        }
    }

    /// The header of this campaign's trials.csv ([`super::report::header`]).
    pub fn csv_header(&self) -> Result<String, String> {
        let columns: Vec<String> = self.draw(0)?.columns().into_iter().map(|(k, _)| k).collect();
        Ok(super::report::header(&columns))
    }

    /// Trial `i` of the campaign seeded `campaign_seed` with `controller`, as its trials.csv row:
    /// the row `amber eval robust --seed campaign_seed` writes for it, whichever process or
    /// machine runs it.
    pub fn csv_row(&self, campaign_seed: u64, i: u64, controller: Controller) -> Result<String, String> {
        let r = self.run_trial(super::spec::trial_seed(campaign_seed, i), controller)?;
        Ok(super::report::row(i, &r))
    }

    /// Run trial `seed` with `controller`: a pure function of (spec, seed, controller) given the
    /// library (lock-step; the MPC solves with one SQP thread). Err only when the trial could
    /// not be set up (the spec or library is unusable); a fall or fault is a result.
    pub fn run_trial(&self, seed: u64, controller: Controller) -> Result<TrialResult, String> {
        let wall0 = Instant::now();
        let draw = self.draw(seed)?;
        let mut robot = load_robot(self.mujoco_config(&draw))?;
        let model = &self.model;
        let c = &self.spec.commands;
        let dur = self.spec.duration;
        let gait = self.library.gait_for_speed(draw.speed).map_err(|e| e.to_string())?;
        // After the reset (which clears pushes).
        let schedule = |robot: &mut MujocoRobot| -> Result<(), String> {
            for dist in [draw.push, draw.kick] {
                if dist.force != 0.0 && dist.start < dur {
                    let push =
                        Push { force: [dist.force, 0.0], start: dist.start, duration: dist.duration, point: None };
                    robot.schedule_push(push).map_err(|e| e.to_string())?;
                }
            }
            Ok(())
        };
        let clock = LockStepClock::new(CONTROL_PERIOD);
        let (variant, horizon) = match controller {
            Controller::MpcHzd(h) => (MpcVariant::Hzd, h),
            Controller::MpcHeuristic(h) => (MpcVariant::Heuristic, h),
            Controller::HzdPd => {
                // The gait from its post-impact state, walking from t = 0, one speed throughout.
                let start = gait.reference_with(model, 0.0, 0, 0.0);
                let q0: [f64; NQ] = core::array::from_fn(|i| start.x[i]);
                let qd0: [f64; NQ] = core::array::from_fn(|i| start.x[NQ + i]);
                robot.reset(&q0, &qd0).map_err(|e| e.to_string())?;
                schedule(&mut robot)?;
                let (kp, kd) = HZD_PD_GAINS;
                let dcfg = DriverConfig {
                    initial_x: q0[0],
                    controller: ControllerConfig { kp, kd, ..Default::default() },
                    contact: self.contact,
                    ..Default::default()
                };
                let planner = HzdPdPlanner::new(model, gait.clone(), start.stance_leg, HzdPdConfig::default());
                let d = Driver::new(robot, clock, planner, model, dcfg).map_err(|e| e.to_string())?;
                let windows = self.windows(&draw, 0.0, true);
                return Ok(self.simulate(d, controller, draw, &windows, wall0));
            }
        };
        let q0 = standing_q(model)?;
        robot.reset(&q0, &[0.0; NQ]).map_err(|e| e.to_string())?;
        schedule(&mut robot)?;
        let build =
            MpcBuild { settings: self.mpc.clone(), ..MpcBuild::new(variant, horizon, draw.speed, Start::Standing) };
        let mpc = build.build(model, &self.library)?;
        let walk_at = c.stand + c.step_in_place;
        let walk = |v: f64| -> Result<Mode, String> {
            Ok(Mode::Walk { speed: v, step_duration: build.step_duration(&self.library, v)? })
        };
        let mut modes = Vec::new();
        if c.step_in_place > 0.0 {
            modes.push((c.stand, Mode::StepInPlace { step_duration: build.step_duration(&self.library, draw.speed)? }));
        }
        modes.push((walk_at, walk(draw.speed)?));
        if let (Some(t), Some(v)) = (draw.change_at, draw.speed2) {
            modes.push((t.max(walk_at), walk(v)?));
        }
        if let Some(t) = draw.stop_at {
            modes.push((t.max(walk_at), Mode::Stand));
        }
        modes.sort_by(|a, b| a.0.total_cmp(&b.0));
        let dcfg = DriverConfig { initial_x: q0[0], mode_changes: modes, contact: self.contact, ..Default::default() };
        let d = Driver::new(robot, clock, SyncPlanner::new(mpc, 0.01), model, dcfg).map_err(|e| e.to_string())?;
        let windows = self.windows(&draw, walk_at, false);
        Ok(self.simulate(d, controller, draw, &windows, wall0))
    }

    /// The steady windows: from `settle` after each walking command to the next command, less
    /// every disturbance and `settle` after it. `fixed_speed`: one speed from `walk_at` to the
    /// end (HZD + PD).
    fn windows(&self, d: &Draw, walk_at: f64, fixed_speed: bool) -> Vec<Window> {
        let settle = self.spec.commands.settle;
        let end = self.spec.duration;
        let mut segments = Vec::new();
        if fixed_speed {
            segments.push(Window { t0: walk_at + settle, t1: end, v: d.speed });
        } else {
            let stop = d.stop_at.unwrap_or(end).min(end);
            match (d.change_at, d.speed2) {
                (Some(tc), Some(v2)) if tc < stop => {
                    segments.push(Window { t0: walk_at + settle, t1: tc, v: d.speed });
                    segments.push(Window { t0: tc.max(walk_at) + settle, t1: stop, v: v2 });
                }
                _ => segments.push(Window { t0: walk_at + settle, t1: stop, v: d.speed }),
            }
        }
        let mut out = Vec::new();
        for s in segments {
            let mut pieces = vec![(s.t0, s.t1)];
            for dist in [d.push, d.kick] {
                if dist.force == 0.0 {
                    continue;
                }
                let (a, b) = (dist.start, dist.start + dist.duration + settle);
                pieces = pieces
                    .into_iter()
                    .flat_map(|(p0, p1)| [(p0, p1.min(a)), (p0.max(b), p1)])
                    .filter(|(p0, p1)| p1 > p0)
                    .collect();
            }
            out.extend(pieces.into_iter().filter(|(p0, p1)| p1 - p0 >= 1.0).map(|(t0, t1)| Window { t0, t1, v: s.v }));
        }
        out
    }

    fn simulate<P: Planner>(
        &self,
        mut d: Driver<MujocoRobot, LockStepClock, P>,
        controller: Controller,
        draw: Draw,
        windows: &[Window],
        wall0: Instant,
    ) -> TrialResult {
        let f = &self.spec.failure;
        let fall = FallCheck { height: f.fall_height, tilt: f.fall_tilt };
        let mut touchdowns = TouchdownWatch::default();
        let mut trace = Vec::with_capacity((self.spec.duration / 0.01) as usize + 2);
        let mut fell: Option<(f64, String)> = None;
        let (mut cycles, mut saturated) = (0u64, 0u64);
        let x0 = d.robot.q()[0];
        let mut x_end = x0;
        let run = d.run(self.spec.duration, None, |d, rec| {
            let q = d.robot.q();
            x_end = q[0];
            cycles += 1;
            if rec.output.saturated.iter().any(|&s| s) {
                saturated += 1;
            }
            if rec.k.is_multiple_of(10) {
                trace.push((rec.t, q));
            }
            touchdowns.update(rec.t, &d.robot);
            if let Some(why) = fall.check(rec.t, &q) {
                trace.push((rec.t, q));
                fell = Some((rec.t, why));
                return false;
            }
            true
        });
        let (summary_failure, t_end) = match run {
            Ok(s) => {
                let fault = s.faults.first().map(|(t, _)| {
                    let names: Vec<&str> = s.faults.iter().map(|(_, f)| f.name()).collect();
                    (*t, format!("safety fault {} at t = {t:.2} s", names.join(",")))
                });
                let stopped = s.stopped.clone().filter(|w| !w.contains("hook")).map(|w| (s.t_end, w));
                (fault.or(stopped), s.t_end)
            }
            Err(e) => (Some((0.0, e.to_string())), 0.0),
        };
        let failure = fell.or(summary_failure);
        // Steady-state scores from the ground truth.
        let x_at = |t: f64| -> Option<f64> {
            let i = trace.partition_point(|(ti, _)| *ti < t);
            trace.get(i).filter(|(ti, _)| (ti - t).abs() < 0.02).map(|(_, q)| q[0])
        };
        let (mut err_sum, mut rel_sum, mut time_sum) = (0.0, 0.0, 0.0);
        for w in windows {
            if let (Some(a), Some(b)) = (x_at(w.t0), x_at(w.t1 - 0.011)) {
                let dt = w.t1 - 0.011 - w.t0;
                let e = ((b - a) / dt - w.v).abs();
                err_sum += e * dt;
                rel_sum += e / w.v * dt;
                time_sum += dt;
            }
        }
        let survived = failure.is_none();
        let steady = |t: f64| windows.iter().position(|w| t >= w.t0 && t < w.t1);
        let steps = &touchdowns.steps;
        let diffs: Vec<f64> = steps
            .windows(2)
            .filter(|p| steady(p[0].t).is_some() && steady(p[0].t) == steady(p[1].t))
            .map(|p| (p[1].length - p[0].length).abs())
            .collect();
        TrialResult {
            controller,
            draw,
            survived,
            failure_time: failure.as_ref().map(|(t, _)| *t),
            failure: failure.map(|(_, w)| w),
            speed_error: (survived && time_sum > 0.0).then(|| err_sum / time_sum),
            speed_error_rel: (survived && time_sum > 0.0).then(|| rel_sum / time_sum),
            step_asymmetry: (survived && !diffs.is_empty()).then(|| diffs.iter().sum::<f64>() / diffs.len() as f64),
            steps: steps.len(),
            saturation_share: if cycles > 0 { saturated as f64 / cycles as f64 } else { 0.0 },
            distance: x_end - x0,
            sim_time: t_end,
            wall: wall0.elapsed().as_secs_f64(),
            trace,
        }
    }
}
