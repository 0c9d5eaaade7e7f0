//! The controllers the evaluations run in MuJoCo trials, built in one place: the whole-body
//! MPC with the heuristic or the HZD reference (and the paper's variants: no terminal cost,
//! lumped-mass planning model), and HZD + PD. `amber eval push` and `amber eval robust` both
//! build their controllers here.

use std::sync::Mutex;

use models::gait::GaitLibrary;
use models::{Model, NJ, NQ};
use mpc_runtime::hzd::DEFAULT_BLEND_STEPS;
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::settings::{ModelVariant, TerminalCost};
use mpc_runtime::{Mpc, MpcSettings, MpcSetup, ReferenceSetup};

use crate::backends::mujoco::{MujocoConfig, MujocoRobot};

/// Hip height of the standing pose, m (as `amber run`).
pub const STANDING_HEIGHT: f64 = 0.82;
/// Half the foot split of the standing pose, m (as `amber run`'s default).
pub const STANDING_HALF_SPLIT: f64 = 0.1;
/// Step duration of the heuristic reference's walk, s (`amber eval push`'s default).
pub const HEURISTIC_STEP: f64 = 0.35;
/// Joint PD gains (kp N m/rad, kd N m s/rad) of HZD + PD: measured in `amber eval push`,
/// 1000 / 40 survives 21 N where gait-synth's Poincare gains 300 / 20 survive 5 N.
pub const HZD_PD_GAINS: (f64, f64) = (1000.0, 40.0);

/// Which MPC: its reference, terminal cost and planning model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MpcVariant {
    /// Heuristic reference, no terminal cost.
    NoTerminal,
    /// Heuristic reference, LQR terminal cost (rho = [`mpc_runtime::settings::HEURISTIC_RHO`]).
    Heuristic,
    /// HZD reference, running and terminal (rho = [`mpc_runtime::settings::HZD_RHO`]).
    Hzd,
    /// As `Heuristic`, with the lumped-mass planning model.
    Lumped,
}

/// How the MPC starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// Already walking at the build speed (schedule in walking from t = 0; the robot starts in
    /// the gait's post-impact state, stance leg 0).
    Walking,
    /// Standing in [`standing_q`]'s pose (the heuristic reference holds that posture); the
    /// driver's mode changes start the walk.
    Standing,
}

/// Everything an MPC build needs besides the model and the library.
#[derive(Clone, Debug)]
pub struct MpcBuild {
    /// Base settings (weights, solver); horizon, terminal cost and planning model are set here.
    pub settings: MpcSettings,
    /// Which MPC.
    pub variant: MpcVariant,
    /// Horizon, s.
    pub horizon: f64,
    /// Speed of the first walk (and of the HZD reference's first gait), m/s.
    pub speed: f64,
    /// SQP threads.
    pub threads: usize,
    /// Terminal weight rho of the LQR variants (`None`: the variant's default).
    pub rho: Option<f64>,
    /// Foothold speed-feedback gain of the HZD reference, s (`None`: the reference's).
    pub hzd_foothold_gain: Option<f64>,
    /// Step duration of the heuristic reference's walk, s.
    pub heuristic_step: f64,
    /// How it starts.
    pub start: Start,
}

impl MpcBuild {
    /// Defaults for `variant` at `horizon` and `speed`: default settings, one SQP thread,
    /// default rho and foothold gain, [`HEURISTIC_STEP`].
    pub fn new(variant: MpcVariant, horizon: f64, speed: f64, start: Start) -> Self {
        MpcBuild {
            settings: MpcSettings::default(),
            variant,
            horizon,
            speed,
            threads: 1,
            rho: None,
            hzd_foothold_gain: None,
            heuristic_step: HEURISTIC_STEP,
            start,
        }
    }

    /// The step duration the schedule walks with at `speed` (the library gait's for the HZD
    /// reference, [`MpcBuild::heuristic_step`] otherwise).
    pub fn step_duration(&self, library: &GaitLibrary, speed: f64) -> Result<f64, String> {
        match self.variant {
            MpcVariant::Hzd => Ok(library.gait_for_speed(speed).map_err(|e| e.to_string())?.step_duration),
            _ => Ok(self.heuristic_step),
        }
    }

    /// Build the MPC: this build as an [`MpcSetup`], the one place MPCs are built.
    pub fn build(&self, model: &Model, library: &GaitLibrary) -> Result<Mpc, String> {
        let mut settings = MpcSettings { horizon: self.horizon, ..self.settings.clone() };
        settings.sqp.threads = self.threads;
        if self.variant == MpcVariant::Lumped {
            settings.model_variant = ModelVariant::LumpedMass;
        }
        let reference = match self.variant {
            MpcVariant::Hzd => ReferenceSetup::Hzd {
                library: library.clone(),
                blend_steps: DEFAULT_BLEND_STEPS,
                foothold_gain: self.hzd_foothold_gain,
            },
            _ => ReferenceSetup::Heuristic,
        };
        let posture = match self.start {
            Start::Walking => None,
            // Standing: the heuristic reference holds still until a walking mode gives it a speed.
            Start::Standing => Some((standing_joints(model)?, STANDING_HEIGHT)),
        };
        let setup = MpcSetup {
            settings,
            reference,
            speed: self.speed,
            posture,
            terminal: (self.variant == MpcVariant::NoTerminal).then_some(TerminalCost::None),
            rho: self.rho,
            start_walking: self.start == Start::Walking,
            heuristic_step: self.heuristic_step,
        };
        setup.build(model).map(|(mpc, _)| mpc)
    }
}

fn standing_joints(model: &Model) -> Result<[f64; NJ], String> {
    split_stance(model, STANDING_HALF_SPLIT, STANDING_HEIGHT).ok_or_else(|| "the standing pose is out of reach".into())
}

/// The standing pose `amber run` starts from: feet `2 * half_split` apart, hip at `height`.
pub fn standing_pose(model: &Model, half_split: f64, height: f64) -> Result<[f64; NQ], String> {
    let joints = split_stance(model, half_split, height).ok_or("the standing pose is out of reach")?;
    let x0 = nominal_stance(model, 0.5, 0.0);
    let mut q = [0.0; NQ];
    q.copy_from_slice(&x0[..NQ]);
    q[1] = height;
    q[3..7].copy_from_slice(&joints);
    Ok(q)
}

/// [`standing_pose`] for a robot of any leg length (`NQ` coordinates): feet `2 * half_split`
/// apart (the left one ahead), hip at `height`, torso upright, both feet on the ground. Two
/// joints per leg: [`standing_pose`] (its closed-form leg IK). Otherwise, from
/// [`mpc_runtime::reference::bent_posture`] (each leg's second joint bent by `knee`), Newton's
/// method on each leg's first two joints places its foot; a leg of one joint (a rigid leg) places only
/// the foot's x, and the hip height is what the legs give.
pub fn standing_pose_n<const NQ: usize>(
    model: &Model,
    half_split: f64,
    height: f64,
    knee: f64,
) -> Result<[f64; NQ], String> {
    if NQ == models::NQ {
        let q = standing_pose(model, half_split, height)?;
        return Ok(core::array::from_fn(|i| q[i]));
    }
    let out_of_reach = || format!("the standing pose (feet +-{half_split} m, hip at {height} m) is out of reach");
    let n = model.joints_per_leg();
    let mut q = mpc_runtime::reference::bent_posture::<NQ>(model, knee);
    let rigid = n < 2;
    if !rigid {
        q[1] = height;
    }
    for leg in 0..2 {
        let first = models::NB + leg * n;
        let sign = if leg == 0 { 1.0 } else { -1.0 };
        // The foot relative to the base (the hip): target (+-half_split, -height).
        let residual = |q: &[f64; NQ]| {
            let f = models::kinematics::forward_kinematics(model, q).feet[leg];
            [f[0] - sign * half_split, f[1] + q[1]]
        };
        let mut converged = false;
        for _ in 0..50 {
            let r = residual(&q);
            if r[0].abs() < 1e-12 && (rigid || r[1].abs() < 1e-12) {
                converged = true;
                break;
            }
            const H: f64 = 1e-7;
            let column = |j: usize| {
                let mut qh = q;
                qh[j] += H;
                let rh = residual(&qh);
                [(rh[0] - r[0]) / H, (rh[1] - r[1]) / H]
            };
            if rigid {
                let a = column(first)[0];
                if a.abs() < 1e-9 {
                    break;
                }
                q[first] -= r[0] / a;
            } else {
                let (a, b) = (column(first), column(first + 1));
                let det = a[0] * b[1] - b[0] * a[1];
                if det.abs() < 1e-12 {
                    break;
                }
                q[first] -= (b[1] * r[0] - b[0] * r[1]) / det;
                q[first + 1] -= (a[0] * r[1] - a[1] * r[0]) / det;
            }
        }
        let within = (first..first + n).all(|j| {
            let jt = &model.joints[j - models::NB];
            (jt.lower..=jt.upper).contains(&q[j])
        });
        if !(converged && within) {
            return Err(out_of_reach());
        }
    }
    if rigid {
        let kin = models::kinematics::forward_kinematics(model, &q);
        q[1] = -kin.feet[0][1].min(kin.feet[1][1]);
    }
    Ok(q)
}

/// [`standing_pose`] at [`STANDING_HALF_SPLIT`] and [`STANDING_HEIGHT`].
pub fn standing_q(model: &Model) -> Result<[f64; NQ], String> {
    standing_pose(model, STANDING_HALF_SPLIT, STANDING_HEIGHT)
}

/// MuJoCo's XML loading is not documented as thread-safe: one model load at a time.
static LOAD: Mutex<()> = Mutex::new(());

/// Load a simulated robot (serialized with every other load of this function, so that worker
/// threads may call it).
pub fn load_robot(cfg: MujocoConfig) -> Result<MujocoRobot, String> {
    let _g = LOAD.lock().unwrap_or_else(|p| p.into_inner());
    MujocoRobot::new(cfg).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_robots::{heron, HERON_NQ};
    use models::kinematics::forward_kinematics;

    #[test]
    fn the_standing_pose_of_every_leg_length_splits_the_feet_on_the_ground() {
        let amber = Model::amber3m();
        assert_eq!(standing_pose_n::<7>(&amber, 0.1, 0.82, 0.5), standing_pose(&amber, 0.1, 0.82));
        let m = heron();
        let q = standing_pose_n::<HERON_NQ>(&m, 0.12, 0.65, 0.5).expect("reachable");
        let kin = forward_kinematics(&m, &q);
        assert_eq!((q[0], q[1], q[2]), (0.0, 0.65, 0.0), "base at the height, torso upright");
        for (leg, x) in [(0, 0.12), (1, -0.12)] {
            let f = kin.feet[leg];
            assert!((f[0] - x).abs() < 1e-10 && (f[1] + 0.65).abs() < 1e-10, "foot {leg} at {f:?}");
        }
        for (j, jt) in m.joints.iter().enumerate() {
            assert!((jt.lower..=jt.upper).contains(&q[models::NB + j]), "{} within its limits", jt.name);
        }
        assert!(standing_pose_n::<HERON_NQ>(&m, 0.12, 5.0, 0.5).is_err(), "a hip above the legs' reach");
        let compass = Model::from_urdf_str(include_str!("../../../models/tests/compass.urdf")).expect("valid");
        let q = standing_pose_n::<5>(&compass, 0.1, 0.0, 0.5).expect("reachable");
        let kin = forward_kinematics(&compass, &q);
        assert!((kin.feet[0][0] - 0.1).abs() < 1e-10 && (kin.feet[1][0] + 0.1).abs() < 1e-10);
        assert!((kin.feet[0][1] + q[1]).abs() < 1e-10 && (kin.feet[1][1] + q[1]).abs() < 1e-10, "both feet down");
    }
}
