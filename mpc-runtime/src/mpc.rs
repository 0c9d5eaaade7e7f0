//! The MPC: the biped's problem, the SQP, the contact schedule and the reference, solved in a
//! receding horizon from measured states (eq. 9b), warm-started by shifting the last solution.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::SVector;

use models::{Model, NU, NX};

use crate::error::MpcError;
use crate::plan::Plan;
use crate::problem::{BipedOcp, NodeSetup, TerminalQuadratic};
use crate::reference::{weight_split, Reference};
use crate::schedule::{ContactSchedule, Mode};
use crate::settings::{ModelVariant, MpcSettings, TerminalCost};
use crate::sqp::SqpSolver;
use crate::stats::SolveHistory;
use crate::terminal::lqr_terminal_matrix;
use crate::terms::standard_terms;

/// Shortest shooting interval the event-aligned grid makes, s.
const MIN_INTERVAL: f64 = 1e-3;

/// Nominal knee angle of the stance used for the LQR terminal cost and the lumped-mass model.
pub const NOMINAL_KNEE: f64 = 0.5;

/// A failed solve: the error and the last good plan (flagged by its age).
#[derive(Clone, Debug)]
pub struct SolveFailure {
    /// What went wrong.
    pub error: MpcError,
    /// The last plan that was solved successfully.
    pub last_plan: Option<Arc<Plan>>,
    /// How old that plan is at the failed solve's time, s.
    pub age: Option<f64>,
}

/// The receding-horizon MPC.
pub struct Mpc {
    settings: MpcSettings,
    ocp: BipedOcp,
    sqp: SqpSolver<NX, NU>,
    schedule: ContactSchedule,
    reference: Box<dyn Reference>,
    last_plan: Option<Arc<Plan>>,
    seq: u64,
    /// Statistics of the solves (aggregates of all, the last few in full: bounded memory).
    pub history: SolveHistory,
    initialized: bool,
}

impl Mpc {
    /// An MPC for `model` with `settings`, a reference and a contact schedule.
    pub fn new(
        model: &Model,
        settings: MpcSettings,
        reference: Box<dyn Reference>,
        schedule: ContactSchedule,
    ) -> Result<Self, MpcError> {
        settings.validate().map_err(MpcError::InvalidSettings)?;
        let planning = match settings.model_variant {
            ModelVariant::WholeBody => model.clone(),
            ModelVariant::LumpedMass => {
                let x = crate::reference::nominal_stance(model, NOMINAL_KNEE, 0.0);
                model.lumped_mass(&core::array::from_fn(|i| x[i]))
            }
        };
        let (costs, equalities) = standard_terms(&planning, &settings.weights, &settings.constraints);
        let terminal = match settings.terminal {
            TerminalCost::None => None,
            TerminalCost::Lqr { rho } => {
                let s = lqr_terminal_matrix(&planning, &settings.weights, NOMINAL_KNEE, settings.dt)
                    .map_err(|e| MpcError::InvalidSettings(format!("LQR terminal cost: {e:?}")))?;
                Some(TerminalQuadratic { weight: s * rho })
            }
        };
        let n = settings.intervals();
        let ocp = BipedOcp {
            model: planning,
            dt: settings.dt,
            costs,
            equalities,
            terminal,
            nodes: Vec::with_capacity(n + 1),
            impacts: settings.impact_map,
        };
        let sqp = SqpSolver::new(n, settings.sqp.clone(), settings.qp_solver);
        Ok(Mpc {
            settings,
            ocp,
            sqp,
            schedule,
            reference,
            last_plan: None,
            seq: 0,
            history: SolveHistory::default(),
            initialized: false,
        })
    }

    /// The settings.
    pub fn settings(&self) -> &MpcSettings {
        &self.settings
    }

    /// The planning model (whole-body or lumped-mass).
    pub fn planning_model(&self) -> &Model {
        &self.ocp.model
    }

    /// The optimal control problem of the last solve (its nodes, costs and constraints; for
    /// benchmarks and diagnostics of the stage functions).
    pub fn problem(&self) -> &BipedOcp {
        &self.ocp
    }

    /// The contact schedule.
    pub fn schedule(&self) -> &ContactSchedule {
        &self.schedule
    }

    /// The reference.
    pub fn reference(&self) -> &dyn Reference {
        self.reference.as_ref()
    }

    /// Change the locomotion mode at time `t` (takes effect at the end of the current phase).
    pub fn set_mode(&mut self, mode: Mode, t: f64) {
        let mut mode = mode;
        if let Mode::Walk { speed, .. } = mode {
            self.reference.set_speed(speed);
            if let Some(d) = self.reference.step_duration(&mode) {
                mode = Mode::Walk { speed, step_duration: d };
            }
        } else {
            self.reference.set_speed(0.0);
        }
        self.schedule.set_mode(mode, t);
    }

    /// Change the commanded speed (while walking, the step duration follows the reference's).
    pub fn set_speed(&mut self, speed: f64, t: f64) {
        if let Mode::Walk { step_duration, .. } = self.schedule.mode() {
            self.set_mode(Mode::Walk { speed, step_duration }, t);
        } else {
            self.reference.set_speed(speed);
        }
    }

    /// The last successful plan.
    pub fn last_plan(&self) -> Option<&Arc<Plan>> {
        self.last_plan.as_ref()
    }

    fn warm_start(&mut self, x0: &[f64; NX]) {
        let n = self.sqp.horizon();
        match (&self.last_plan, self.initialized) {
            (Some(p), true) => {
                let p = p.clone();
                for k in 0..=n {
                    let s = p.sample(self.ocp.nodes[k].t);
                    self.sqp.xs[k] = SVector::from_column_slice(&s.x);
                    if k < n {
                        self.sqp.us[k] = SVector::from_column_slice(&s.u);
                    }
                }
            }
            _ => {
                for k in 0..=n {
                    self.sqp.xs[k] = SVector::from_column_slice(x0);
                    if k < n {
                        let c = self.ocp.nodes[k].contact;
                        let mut u = [0.0; NU];
                        u[4..].copy_from_slice(&weight_split(&self.ocp.model, c));
                        self.sqp.us[k] = SVector::from_column_slice(&u);
                    }
                }
                self.initialized = true;
            }
        }
        self.sqp.xs[0] = SVector::from_column_slice(x0);
    }

    /// One receding-horizon solve from the state `x0` measured at `t0`.
    pub fn solve(&mut self, t0: f64, x0: &[f64; NX]) -> Result<Arc<Plan>, SolveFailure> {
        let started = Instant::now();
        let fail = |s: &Self, error: MpcError| SolveFailure {
            error,
            last_plan: s.last_plan.clone(),
            age: s.last_plan.as_ref().map(|p| t0 - p.t0),
        };
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(fail(self, MpcError::NonFiniteState { index: i }));
        }
        let n = self.sqp.horizon();
        let dt = self.settings.dt;
        self.schedule.extend(t0 + (n as f64 + 2.0) * dt);
        self.schedule.forget_before(t0 - 1.0);
        self.reference.update(t0, x0, &self.schedule);
        // The time grid: steps of dt, cut at every contact switch so that touchdowns and
        // lift-offs fall exactly on nodes (N stays fixed; the horizon ends up to one dt early).
        self.ocp.nodes.clear();
        let mut t = t0;
        for k in 0..=n {
            self.ocp.nodes.push(NodeSetup {
                t,
                contact: self.schedule.contact_at(t),
                reference: self.reference.evaluate(t, &self.schedule),
            });
            if k < n {
                let next = t + dt;
                let switch = self.schedule.next_switch_after(t);
                t = if switch < next - MIN_INTERVAL { switch } else { next };
            }
        }
        self.warm_start(x0);
        let x0v = SVector::from_column_slice(x0);
        let mut stats = match self.sqp.solve(&self.ocp, &x0v) {
            Ok(s) => s,
            Err(e) => {
                // Start afresh next time: the trajectories may hold the failed iterate.
                self.initialized = false;
                return Err(fail(self, e));
            }
        };
        stats.total_time = started.elapsed().as_secs_f64();
        self.seq += 1;
        let plan = Arc::new(Plan {
            t0,
            dt,
            times: self.ocp.nodes.iter().map(|n| n.t).collect(),
            x: self.sqp.xs.iter().map(|v| core::array::from_fn(|i| v[i])).collect(),
            u: self.sqp.us.iter().map(|v| core::array::from_fn(|i| v[i])).collect(),
            gains: self.sqp.gains.clone(),
            contact: self.ocp.nodes.iter().map(|n| n.contact).collect(),
            stats,
            seq: self.seq,
        });
        self.history.record(&stats);
        self.last_plan = Some(plan.clone());
        Ok(plan)
    }

    /// The reference at time `t` (for logs and plots).
    pub fn reference_at(&self, t: f64) -> crate::reference::NodeReference {
        self.reference.evaluate(t, &self.schedule)
    }
}

impl Mpc {
    /// The SQP iterations of the last solve.
    pub fn iteration_log(&self) -> &[crate::sqp::IterationLog] {
        &self.sqp.log
    }
}
