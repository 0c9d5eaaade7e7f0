//! The MPC: the biped's problem, the SQP, the contact schedule and the reference, solved in a
//! receding horizon from measured states (eq. 9b), warm-started by shifting the last solution.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::SVector;

use models::kinematics::{foot_position, forward_kinematics};
use models::Model;

use crate::error::MpcError;
use crate::plan::Plan;
use crate::problem::{BipedOcp, NodeSetup, TerminalQuadratic};
use crate::reference::{standing_stance, weight_split, Reference};
use crate::schedule::{ContactEvent, ContactSchedule, Mode, SWITCH_TIE};
use crate::settings::{ModelVariant, MpcSettings, TerminalCost};
use crate::sqp::SqpSolver;
use crate::stats::{SolveHistory, SolveStats};
use crate::terminal::lqr_terminal_matrix;
use crate::terms::standard_terms;

/// Shortest shooting interval the event-aligned grid makes, s.
const MIN_INTERVAL: f64 = 1e-3;

/// The event-aligned grid's node after `t`: `t + dt`, or the contact switch `switch` when it
/// comes first by more than [`MIN_INTERVAL`] or meets `t + dt` up to rounding
/// ([`SWITCH_TIE`]: else the node may land an ulp before the switch, with the old contact, and
/// an interval of one ulp follow it).
fn next_node_time(t: f64, dt: f64, switch: f64) -> f64 {
    let next = t + dt;
    if switch < next - MIN_INTERVAL || (switch - next).abs() <= SWITCH_TIE {
        switch
    } else {
        next
    }
}

/// Nominal knee angle of the stance used for the LQR terminal cost and the lumped-mass model.
pub const NOMINAL_KNEE: f64 = 0.5;

/// The outer speed loop of [`MpcSettings::speed_loop_gain`]: per step, the speed asked of the
/// reference moves towards what makes the measured speed the command.
///
/// A step's length is measured twice, with opposite biases, and the mean taken: the estimated
/// base displacement since the step before (the estimator dead-reckons through each landing's
/// skid at the speed before the impact: it over-counts, most on stiff ground) and the distance
/// between the feet at the step's first solve (forward kinematics of the measured joints, the
/// base cancels: it misses the skid and the creep of a stance foot on soft ground). Measured on
/// the shipped MJCF and on MuJoCo's default soft contact at 0.5 m/s: the estimate alone walked
/// 0.472 / 0.463 m/s, the feet alone 0.508 / 0.528, their mean 0.487 / 0.496.
#[derive(Clone, Copy, Debug, Default)]
struct SpeedLoop {
    /// The commanded walking speed (m/s).
    commanded: f64,
    /// Added to the command for the reference (m/s).
    correction: f64,
    /// Start time of the single-support phase under way, the time and estimated base x of the
    /// first solve in it, and how many steps have been measured since walking began.
    step: Option<(f64, f64, f64)>,
    steps: u32,
}

impl SpeedLoop {
    /// Steps after walking begins that are not measured (the robot accelerates).
    const SETTLE_STEPS: u32 = 2;

    /// A new step began at `phase_start`; `t`, `x`: now and the estimated base x; `length`: the
    /// step that ended, the new stance foot's x less the other's. Returns the new correction when
    /// it changed.
    fn new_step(&mut self, gain: f64, phase_start: f64, t: f64, length: f64, x: f64) -> Option<f64> {
        let prev = self.step.replace((phase_start, t, x));
        let (_, t0, x0) = prev?;
        self.steps += 1;
        let v = 0.5 * (length + (x - x0)) / (t - t0).max(1e-3);
        let e = self.commanded - v;
        let scale = self.commanded.abs().max(0.2);
        // Transients (the walk start, a push) are not the plant's bias: left out.
        if self.steps <= Self::SETTLE_STEPS || e.abs() > 0.25 * scale || !e.is_finite() {
            return None;
        }
        let limit = 0.25 * scale;
        self.correction = (self.correction + gain * e).clamp(-limit, limit);
        Some(self.correction)
    }
}

/// A failed solve: the error and the last good plan (flagged by its age).
#[derive(Clone, Debug)]
pub struct SolveFailure<const NX: usize = { models::NX }, const NU: usize = { models::NU }> {
    /// What went wrong.
    pub error: MpcError,
    /// The last plan that was solved successfully.
    pub last_plan: Option<Arc<Plan<NX, NU>>>,
    /// How old that plan is at the failed solve's time, s.
    pub age: Option<f64>,
}

impl<const NX: usize, const NU: usize> std::fmt::Display for SolveFailure<NX, NU> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

/// The receding-horizon MPC, for a robot of `NQ` coordinates (AMBER-3M's by default; the other
/// sizes follow from it, checked by [`models::derivatives::sizes_agree`]).
pub struct Mpc<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> {
    settings: MpcSettings,
    ocp: BipedOcp<NQ, NJ, NX, NU, NA, NS>,
    sqp: SqpSolver<NX, NU>,
    schedule: ContactSchedule,
    reference: Box<dyn Reference<NX, NU>>,
    last_plan: Option<Arc<Plan<NX, NU>>>,
    /// The plans handed out, refilled in place once nobody else holds them ([`PLAN_POOL`]).
    plans: Vec<Arc<Plan<NX, NU>>>,
    seq: u64,
    /// Statistics of the solves (aggregates of all, the last few in full: bounded memory).
    pub history: SolveHistory,
    initialized: bool,
    speed_loop: SpeedLoop,
    /// A stop from walking under way: the speed of the step under way and that step's start.
    stopping: Option<(f64, f64)>,
}

/// Plans the MPC keeps for reuse: a steady-state solve refills one that nobody else holds any
/// more (the MPC's last plan, the plan slot's, a controller's and a log writer's are held at
/// once), so it allocates nothing. When all are held, a solve allocates a plan outside the pool.
pub const PLAN_POOL: usize = 8;

/// A walking robot stops by slowing down this much per step (m/s), then stands from at most
/// [`STOP_STAND_SPEED`]. Measured on `amber eval robust`'s plants (the 40 trials of 200 that fell
/// with 0.2 m/s per step and standing from 0.3 m/s, 36 of them after the stop, and 40 that
/// survived): 0.1 m/s per step saved 29 of the 40 and lost 4 of the others; 0.2 saved 23.
pub const STOP_DECELERATION_PER_STEP: f64 = 0.1;

/// The speed from which a stopping robot stands (m/s): the last step, planned by the standing
/// reference ([`crate::reference::HeuristicReference`]), opens the stance to the standing split
/// ahead of the stance foot and the robot comes to rest with its centre of mass over the middle.
/// Measured on `amber eval robust` (200 trials of seed 1, MPC + HZD 0.5 s): standing from 0.2 m/s
/// 193 survived (4 falls after the stop), from 0.1 m/s 31 of the 35 trials tried against 33 of
/// 35 (the robot barely vaults over the stance foot at 0.1 m/s and the step's direction is a guess).
pub const STOP_STAND_SPEED: f64 = 0.2;

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    Mpc<NQ, NJ, NX, NU, NA, NS>
{
    /// An MPC for `model` with `settings`, a reference and a contact schedule.
    pub fn new(
        model: &Model,
        settings: MpcSettings,
        reference: Box<dyn Reference<NX, NU>>,
        schedule: ContactSchedule,
    ) -> Result<Self, MpcError> {
        const { assert!(models::derivatives::sizes_agree(NQ, NJ, NX, NU, NA, NS), "the sizes of one robot") };
        model.require_nq(NQ, "the MPC").map_err(|e| MpcError::UnsupportedProblem(e.to_string()))?;
        settings.validate().map_err(MpcError::InvalidSettings)?;
        settings.weights.check_sizes(NX, NU).map_err(MpcError::InvalidSettings)?;
        let stance = standing_stance::<NQ, NX>(model, NOMINAL_KNEE);
        let planning = match settings.model_variant {
            ModelVariant::WholeBody => model.clone(),
            ModelVariant::LumpedMass => model.lumped_mass::<NQ>(&core::array::from_fn(|i| stance[i])),
        };
        let (costs, equalities) =
            standard_terms::<NQ, NJ, NX, NU, NA, NS>(&planning, &settings.weights, &settings.constraints);
        let terminal = match settings.terminal {
            TerminalCost::None => None,
            TerminalCost::Lqr { rho } => {
                let s =
                    lqr_terminal_matrix::<NQ, NJ, NX, NU, NA, NS>(&planning, &settings.weights, &stance, settings.dt)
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
            plans: Vec::with_capacity(PLAN_POOL),
            seq: 0,
            history: SolveHistory::default(),
            initialized: false,
            speed_loop: SpeedLoop::default(),
            stopping: None,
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
    pub fn problem(&self) -> &BipedOcp<NQ, NJ, NX, NU, NA, NS> {
        &self.ocp
    }

    /// The contact schedule.
    pub fn schedule(&self) -> &ContactSchedule {
        &self.schedule
    }

    /// The reference.
    pub fn reference(&self) -> &dyn Reference<NX, NU> {
        self.reference.as_ref()
    }

    /// Change the locomotion mode at time `t` (takes effect at the end of the current phase).
    pub fn set_mode(&mut self, mode: Mode, t: f64) {
        let commanded = mode.speed();
        if (commanded - self.speed_loop.commanded).abs() > 1e-9 || !matches!(mode, Mode::Walk { .. }) {
            self.speed_loop = SpeedLoop { commanded, ..Default::default() };
        }
        self.stopping = None;
        let mode = match (mode, self.schedule.mode()) {
            (Mode::Walk { speed, step_duration }, _) => {
                Mode::Walk { speed: speed + self.speed_loop.correction, step_duration }
            }
            (Mode::Stand, Mode::Walk { speed, .. }) if speed.abs() > STOP_STAND_SPEED => {
                // Slow down step by step first (`update_stop`).
                self.stopping = Some((speed, self.schedule.phase_at(t).start));
                return;
            }
            (m, _) => m,
        };
        self.apply_mode(mode, t);
    }

    /// A stop under way: at each new step, the next slower speed, and standing from a slow one.
    fn update_stop(&mut self, t0: f64) {
        let Some((speed, start)) = self.stopping else { return };
        let Mode::Walk { step_duration, .. } = self.schedule.mode() else {
            self.stopping = None;
            return;
        };
        let phase = self.schedule.phase_at(t0);
        if (phase.start - start).abs() < 1e-9 {
            return;
        }
        if speed.abs() <= STOP_STAND_SPEED + 1e-9 {
            self.stopping = None;
            self.apply_mode(Mode::Stand, t0);
        } else {
            let slower = speed.signum() * (speed.abs() - STOP_DECELERATION_PER_STEP).max(STOP_STAND_SPEED);
            self.stopping = Some((slower, phase.start));
            self.apply_mode(Mode::Walk { speed: slower, step_duration }, t0);
        }
    }

    /// [`Mpc::set_mode`] with the speed for the reference as given.
    fn apply_mode(&mut self, mode: Mode, t: f64) {
        let mut mode = mode;
        if let Mode::Walk { speed, .. } = mode {
            self.reference.set_speed(speed);
            if let Some(d) = self.reference.step_duration(&mode) {
                mode = Mode::Walk { speed, step_duration: d };
            }
        } else {
            self.reference.set_speed(0.0);
        }
        let stance = self.first_stance(&mode);
        self.schedule.set_mode_with_stance(mode, t, stance);
    }

    /// The stance leg of the first step when stepping begins from double support: the rear foot
    /// in the direction of travel, so that the robot tips forward over it and the front foot
    /// steps out. Standing on the front foot first (the robot's weight behind it) made every walk
    /// start tip backwards: the first step landed behind, and on randomized plants the robot
    /// kept the limp that followed (`amber eval robust`).
    fn first_stance(&self, mode: &Mode) -> usize {
        let Mode::Walk { speed, .. } = *mode else { return 0 };
        if !self.initialized || speed == 0.0 || self.schedule.mode() != Mode::Stand {
            return 0;
        }
        let x = self.sqp.xs[0];
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let fk = forward_kinematics(&self.ocp.model, &q);
        let (f0, f1) = (foot_position(&fk, 0)[0], foot_position(&fk, 1)[0]);
        if (f0 - f1) * speed.signum() <= 0.0 {
            0
        } else {
            1
        }
    }

    /// Change the commanded speed (while walking, the step duration follows the reference's).
    pub fn set_speed(&mut self, speed: f64, t: f64) {
        if let Mode::Walk { step_duration, .. } = self.schedule.mode() {
            self.set_mode(Mode::Walk { speed, step_duration }, t);
        } else {
            self.reference.set_speed(speed);
        }
    }

    /// The speed the reference is asked for: the command plus the outer speed loop's
    /// correction ([`MpcSettings::speed_loop_gain`]).
    pub fn reference_speed(&self) -> f64 {
        match self.schedule.mode() {
            Mode::Walk { speed, .. } => speed,
            _ => 0.0,
        }
    }

    /// The outer speed loop, once per solve: at the first solve of each step, the last step's
    /// mean speed corrects the speed asked of the reference (from the next step on).
    fn update_speed_loop(&mut self, t0: f64, x0: &[f64; NX]) {
        let gain = self.settings.speed_loop_gain;
        let Mode::Walk { step_duration, .. } = self.schedule.mode() else { return };
        let phase = self.schedule.phase_at(t0);
        if gain <= 0.0 || phase.contact[0] == phase.contact[1] || phase.start > t0 {
            return;
        }
        if self.speed_loop.step.is_some_and(|(start, _, _)| (start - phase.start).abs() < 1e-9) {
            return;
        }
        let stance = if phase.contact[0] { 0 } else { 1 };
        let q: [f64; NQ] = core::array::from_fn(|i| x0[i]);
        let fk = forward_kinematics(&self.ocp.model, &q);
        let length = foot_position(&fk, stance)[0] - foot_position(&fk, 1 - stance)[0];
        if let Some(c) = self.speed_loop.new_step(gain, phase.start, t0, length, x0[0]) {
            let speed = self.speed_loop.commanded + c;
            self.apply_mode(Mode::Walk { speed, step_duration }, t0);
        }
    }

    /// A contact event of the robot: the schedule (and with it the references' phase, which
    /// both reference kinds take from the schedule's phases) follows an early touchdown, or
    /// extends a swing whose touchdown has not come ([`crate::settings::ContactTiming`]).
    /// Returns the shift of the schedule (s), if any.
    ///
    /// While the robot slows down to stop (and in the stop's last step) an early touchdown does
    /// not re-time the schedule: it means the robot is ahead of the slower gait, and following
    /// it kept the robot at its walking cadence and speed until it ran over the standing step
    /// (`amber eval robust`, 200 trials: 30 of 34 falls came after the stop command that way;
    /// with the clock kept through the stop, 4).
    pub fn contact_event(&mut self, event: ContactEvent) -> Option<f64> {
        let ct = self.settings.contact_timing;
        if !ct.follow_robot {
            return None;
        }
        let braking = self.stopping.is_some() || self.schedule.mode() == Mode::Stand;
        match event {
            ContactEvent::Touchdown { .. } if braking => None,
            ContactEvent::Touchdown { leg, t } => self.schedule.touchdown(leg, t),
            ContactEvent::Late { leg, t } => self.schedule.extend_swing(leg, t, ct.late_lead, ct.max_extension),
        }
    }

    /// The last successful plan.
    pub fn last_plan(&self) -> Option<&Arc<Plan<NX, NU>>> {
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
                        u[NJ..].copy_from_slice(&weight_split(&self.ocp.model, c));
                        self.sqp.us[k] = SVector::from_column_slice(&u);
                    }
                }
                self.initialized = true;
            }
        }
        self.sqp.xs[0] = SVector::from_column_slice(x0);
    }

    /// One receding-horizon solve from the state `x0` measured at `t0`.
    pub fn solve(&mut self, t0: f64, x0: &[f64; NX]) -> Result<Arc<Plan<NX, NU>>, SolveFailure<NX, NU>> {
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
        self.update_stop(t0);
        if self.stopping.is_none() {
            self.update_speed_loop(t0, x0);
        }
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
                t = next_node_time(t, dt, self.schedule.next_switch_after(t));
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
        let plan = self.publish_plan(t0, stats);
        self.history.record(&stats);
        self.last_plan = Some(plan.clone());
        Ok(plan)
    }

    /// The solution as a plan, in a pooled plan nobody else holds ([`PLAN_POOL`]): its buffers
    /// have the horizon's size already, so that filling them allocates nothing.
    fn publish_plan(&mut self, t0: f64, stats: SolveStats) -> Arc<Plan<NX, NU>> {
        let n = self.sqp.horizon();
        let free = self.plans.iter().position(|p| Arc::strong_count(p) == 1 && Arc::weak_count(p) == 0);
        let i = match free {
            Some(i) => i,
            None if self.plans.len() < PLAN_POOL => {
                self.plans.push(Arc::new(Plan::with_capacity(n)));
                self.plans.len() - 1
            }
            None => {
                let mut p = Plan::with_capacity(n);
                p.fill(
                    (t0, self.settings.dt),
                    self.ocp.nodes.iter().map(|n| (n.t, n.contact)),
                    &self.sqp,
                    stats,
                    self.seq,
                );
                return Arc::new(p);
            }
        };
        let p = Arc::get_mut(&mut self.plans[i]).expect("a free plan is held by the pool alone");
        p.fill((t0, self.settings.dt), self.ocp.nodes.iter().map(|n| (n.t, n.contact)), &self.sqp, stats, self.seq);
        self.plans[i].clone()
    }

    /// The reference at time `t` (for logs and plots).
    pub fn reference_at(&self, t: f64) -> crate::reference::NodeReference<NX, NU> {
        self.reference.evaluate(t, &self.schedule)
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    Mpc<NQ, NJ, NX, NU, NA, NS>
{
    /// The SQP iterations of the last solve.
    pub fn iteration_log(&self) -> &[crate::sqp::IterationLog] {
        &self.sqp.log
    }
}

#[cfg(test)]
mod tests {
    use super::{next_node_time, SpeedLoop};
    use crate::schedule::{ContactSchedule, Mode};

    #[test]
    fn the_grid_has_no_interval_of_rounding_length_however_long_the_walk() {
        // Solves every 10 ms, a 15 ms grid and 0.35 s steps: the grid meets a switch exactly
        // at every third solve of a step or so, so ties are frequent; over 200 s (past 128 s,
        // where the time's exponent changes the rounding) no interval may be an ulp long, and
        // a tie puts the node exactly on the switch.
        let mut schedule = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.35 }, 0.0, 0, 0.0);
        let (dt, n) = (0.015, 33);
        let (mut shortest, mut ties) = (f64::INFINITY, 0);
        for i in 0..20_000 {
            let t0 = i as f64 * 0.01;
            schedule.extend(t0 + (n as f64 + 2.0) * dt);
            schedule.forget_before(t0 - 1.0);
            let mut t = t0;
            for _ in 0..n {
                let switch = schedule.next_switch_after(t);
                let next = next_node_time(t, dt, switch);
                if next == switch && (t + dt - switch).abs() < 1e-9 {
                    ties += 1;
                }
                shortest = shortest.min(next - t);
                t = next;
            }
        }
        assert!(ties > 1000, "{ties} ties: the test must meet them");
        // The shortest interval is a switch just after a grid point (it may be below
        // MIN_INTERVAL there), never a rounding error.
        assert!(shortest > 1e-6, "{shortest}");
    }

    #[test]
    fn the_speed_loop_measures_a_step_by_the_mean_of_the_feet_and_the_estimate() {
        let mut l = SpeedLoop { commanded: 0.5, ..Default::default() };
        // Steps of 0.5 s: the feet say 0.22 m, the estimate 0.26 m: 0.48 m/s measured.
        let mut corrections = Vec::new();
        for k in 0..6 {
            let t = 0.5 * k as f64;
            corrections.push(l.new_step(0.3, t, t + 0.005, 0.22, 0.26 * k as f64));
        }
        // The first call has no step before it; two settling steps are not measured.
        assert_eq!(&corrections[..3], &[None, None, None]);
        for (i, c) in corrections[3..].iter().enumerate() {
            let expect = 0.3 * 0.02 * (i + 1) as f64;
            assert!((c.unwrap() - expect).abs() < 1e-12, "{c:?} vs {expect}");
        }
        // A transient (a push: 0.9 m/s measured) is left out, and the correction is bounded.
        assert_eq!(l.new_step(0.3, 3.0, 3.005, 0.45, 1.56 + 0.45), None);
        let mut slow = SpeedLoop { commanded: 0.5, steps: 10, ..Default::default() };
        slow.new_step(1.0, 0.0, 0.0, 0.0, 0.0);
        for k in 1..20 {
            slow.new_step(1.0, k as f64 * 0.5, k as f64 * 0.5, 0.2, 0.2 * k as f64);
        }
        assert!((slow.correction - 0.125).abs() < 1e-12, "{}", slow.correction);
    }
}
