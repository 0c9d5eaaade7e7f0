//! One way to build an MPC from settings, for every command (`amber run`, `eval`, `push`, the
//! Table I benchmark): the reference (heuristic or HZD), the terminal cost (eq. 18) that goes
//! with it, and the contact schedule it starts in.

use models::gait::GaitLibrary;
use models::robot_settings::RobotSettings;
use models::{Model, NJ};

use crate::hzd::HzdReference;
use crate::reference::{HeuristicReference, HoldReference, Reference};
use crate::schedule::{ContactSchedule, Mode};
use crate::settings::{MpcSettings, TerminalCost, HEURISTIC_RHO, HZD_RHO};
use crate::Mpc;

/// The reference the MPC tracks.
#[derive(Clone, Debug)]
pub enum ReferenceSetup {
    /// The heuristic reference (Sec. III-C b).
    Heuristic,
    /// The HZD gait of `library` at the speed (the heuristic reference for standing and stepping
    /// in place), blended in over `blend_steps` steps when walking begins; an optional foothold
    /// gain.
    Hzd { library: GaitLibrary, blend_steps: f64, foothold_gain: Option<f64> },
}

/// What an MPC is built from.
#[derive(Clone, Debug)]
pub struct MpcSetup {
    /// Solver, horizon, weights; `terminal` is replaced by [`MpcSetup::terminal`]'s choice.
    pub settings: MpcSettings,
    /// The reference.
    pub reference: ReferenceSetup,
    /// Walking speed of the reference (m/s).
    pub speed: f64,
    /// The heuristic reference's standing posture (joint angles, hip height), if not its own.
    pub posture: Option<([f64; NJ], f64)>,
    /// The terminal cost; `None`: the LQR cost with the reference's rho (`HZD_RHO` or
    /// `HEURISTIC_RHO`), or `rho` when given.
    pub terminal: Option<TerminalCost>,
    /// rho of the LQR terminal cost when `terminal` is `None`.
    pub rho: Option<f64>,
    /// Start walking at `speed` (true) or standing (false).
    pub start_walking: bool,
    /// Step duration of the heuristic gait (s).
    pub heuristic_step: f64,
}

impl MpcSetup {
    /// The heuristic reference, standing start, the default settings with `horizon`.
    pub fn heuristic(horizon: f64) -> Self {
        MpcSetup {
            settings: MpcSettings { horizon, ..Default::default() },
            reference: ReferenceSetup::Heuristic,
            speed: 0.0,
            posture: None,
            terminal: None,
            rho: None,
            start_walking: false,
            heuristic_step: 0.35,
        }
    }

    /// The MPC, and the step duration of the HZD gait (`None` for the heuristic reference), with
    /// the robot's settings scaled from AMBER-3M's ([`RobotSettings::for_model`]).
    pub fn build(&self, model: &Model) -> Result<(Mpc, Option<f64>), String> {
        self.build_with(model, &RobotSettings::for_model(model))
    }

    /// [`MpcSetup::build`] with the heuristic reference's knee and swing height of `robot`.
    pub fn build_with(&self, model: &Model, robot: &RobotSettings) -> Result<(Mpc, Option<f64>), String> {
        self.build_n(model, robot)
    }

    /// [`MpcSetup::build_with`] for a robot of `NQ` coordinates (any leg length; the other sizes
    /// follow from it). The heuristic reference is for two joints per leg: for other leg lengths
    /// only the HZD reference is built, with [`HoldReference`] for the modes without a gait.
    pub fn build_n<
        const NQ: usize,
        const NJ: usize,
        const NX: usize,
        const NU: usize,
        const NA: usize,
        const NS: usize,
    >(
        &self,
        model: &Model,
        robot: &RobotSettings,
    ) -> Result<(Mpc<NQ, NJ, NX, NU, NA, NS>, Option<f64>), String> {
        let heuristic = if NQ == models::NQ {
            let mut h = HeuristicReference::for_robot(model, if self.start_walking { self.speed } else { 0.0 }, robot);
            if let Some((joints, height)) = self.posture {
                h = h.with_posture(joints, height);
            }
            h.boxed_as::<NX, NU>()
        } else {
            None
        };
        let (reference, default_rho, gait_step): (Box<dyn Reference<NX, NU>>, f64, Option<f64>) = match &self.reference
        {
            ReferenceSetup::Heuristic => {
                let h = heuristic.ok_or_else(|| {
                    format!(
                        "the heuristic reference is built for two joints per leg ({} has {}): use the HZD \
                         reference (a gait library synthesized for the robot)",
                        model.name,
                        model.joints_per_leg()
                    )
                })?;
                (h, HEURISTIC_RHO, None)
            }
            ReferenceSetup::Hzd { library, blend_steps, foothold_gain } => {
                let fallback = heuristic.unwrap_or_else(|| Box::new(HoldReference::<NQ, NJ, NX, NU>::new(model)));
                let mut r = HzdReference::<NQ, NJ, NX, NU>::new(model, library.clone(), self.speed, fallback)?
                    .with_blend_steps(*blend_steps);
                r = r.with_foothold_gain(foothold_gain.unwrap_or(robot.foothold_gain));
                let step = r.gait().step_duration;
                (Box::new(r), HZD_RHO, Some(step))
            }
        };
        let mut settings = self.settings.clone();
        settings.terminal = self.terminal.unwrap_or(TerminalCost::Lqr { rho: self.rho.unwrap_or(default_rho) });
        let start = if self.start_walking {
            Mode::Walk { speed: self.speed, step_duration: gait_step.unwrap_or(self.heuristic_step) }
        } else {
            Mode::Stand
        };
        let schedule = ContactSchedule::new(start, 0.0, 0, 0.0);
        let mpc =
            Mpc::<NQ, NJ, NX, NU, NA, NS>::new(model, settings, reference, schedule).map_err(|e| e.to_string())?;
        Ok((mpc, gait_step))
    }
}
