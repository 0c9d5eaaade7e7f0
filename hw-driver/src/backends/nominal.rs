//! The nominal robot: the controller's own model as the plant, driven by the same
//! [`crate::driver::Driver`] as MuJoCo and the UDP robot (every closed loop of the project runs
//! through the driver). [`NominalSim`] integrates the model's rigid-body dynamics (eqs. 2-3) with
//! the stance feet held by the contact constraint, semi-implicit Euler at the control rate. Its
//! contacts are physical, not the controller's schedule: a stance foot lifts off when the ground
//! would have to pull on it, a swing foot touches down when it reaches the ground moving down,
//! and the impact map (eqs. 6-8) keeps only the feet its impulse pushes on (the old stance foot
//! of a walking step leaves the ground at the impact, as the gait's and the MPC's impact map
//! assume). No sensor noise or latency: the sample is the state. Its actuators clip at the
//! model's torque limits (the hardware's limit; the driver's safety layer saturates first).
//! [`NominalRobot::lock_step`] makes the lock-step driver of the nominal closed loop.

use std::collections::VecDeque;

use models::contact::{constrained_forward_dynamics, impact, ContactSet};
use models::kinematics::{foot_position, foot_velocity, forward_kinematics, forward_velocities};
use models::{Model, NB, NJ, NLAMBDA, NQ, NX};
use mpc_runtime::Mpc;

use crate::driver::{Driver, DriverConfig, DriverError, LockStepClock, SyncPlanner};
use crate::error::RobotError;
use crate::robot::{Fault, Motors, Robot, RobotMode, SensorSample, NUM_JOINTS};

/// The nominal simulator's state.
#[derive(Clone, Debug)]
pub struct NominalSim {
    model: Model,
    /// Time, s.
    pub t: f64,
    /// Configuration.
    pub q: [f64; NQ],
    /// Velocity.
    pub qd: [f64; NQ],
    /// Feet on the ground.
    pub contact: ContactSet,
    anchors: [[f64; 2]; 2],
    /// Contact forces of the last step.
    pub lambda: [f64; NLAMBDA],
    /// The joint torques the actuators applied in the last step (the command within their limits).
    pub applied: [f64; NJ],
    /// Touchdowns so far.
    pub touchdowns: usize,
    /// The last [`TOUCHDOWNS_KEPT`] touchdowns: time, foot, world x.
    pub footholds: VecDeque<(f64, usize, f64)>,
    /// Smallest normal force seen on a stance foot (a negative value means the ground pulled).
    pub min_normal_force: f64,
    /// Largest |f_x| / f_z seen on a loaded stance foot (f_z above 10 % of the weight).
    pub max_friction_ratio: f64,
    /// Stance feet released between impacts because the ground would have had to pull
    /// (unilateral contact).
    pub early_liftoffs: usize,
    /// Stance feet released at a touchdown because the impact's impulse would have pulled them
    /// (the old stance foot of a walking step, as the impact map of eqs. 6-8 assumes).
    pub impact_liftoffs: usize,
    /// The state just after each of the last [`TOUCHDOWNS_KEPT`] touchdowns onto one foot, with
    /// the new stance leg and its world x.
    pub section_states: VecDeque<([f64; NX], usize, f64)>,
    /// Foot-steps (per foot and control step) with a loaded stance foot.
    pub loaded_steps: usize,
    /// Of those, the ones where |f_x| exceeded 0.6 f_z (a real foot would slip).
    pub friction_violations: usize,
    liftoff_time: [f64; 2],
    /// When and on which foot the smallest normal force occurred.
    pub min_normal_force_at: (f64, usize),
}

/// A swing foot below the ground within this time after lift-off is taken as still leaving it
/// (a plan lifts a foot with zero initial vertical speed), not as a touchdown.
const LIFTOFF_GRACE: f64 = 0.03;

/// Touchdowns kept in [`NominalSim::footholds`] and [`NominalSim::section_states`] (the last
/// ones: bounded memory, no allocation after the start, however long the walk).
pub const TOUCHDOWNS_KEPT: usize = 256;

/// Append `v` to `q`, dropping the oldest entry when `q` holds [`TOUCHDOWNS_KEPT`].
fn keep_last<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == TOUCHDOWNS_KEPT {
        q.pop_front();
    }
    q.push_back(v);
}

/// A stance foot counts as loaded above this normal force, N (about 10 % of the weight).
const LOADED: f64 = 20.0;

/// Why the simulation cannot go on.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError {
    /// The contact dynamics were singular or not finite.
    Singular,
    /// The robot fell (torso below a height or tilted past an angle).
    Fell {
        /// When.
        t: f64,
    },
}

impl NominalSim {
    /// Start at state `x` with the feet in `contact` (their current positions become the anchors).
    pub fn new(model: &Model, x: &[f64; NX], contact: ContactSet) -> Self {
        let q = core::array::from_fn(|i| x[i]);
        let kin = forward_kinematics(model, &q);
        let anchors = [foot_position(&kin, 0), foot_position(&kin, 1)];
        NominalSim {
            model: model.clone(),
            t: 0.0,
            q,
            qd: core::array::from_fn(|i| x[NQ + i]),
            contact,
            anchors,
            lambda: [0.0; 4],
            applied: [0.0; NJ],
            touchdowns: 0,
            footholds: VecDeque::with_capacity(TOUCHDOWNS_KEPT),
            min_normal_force: f64::INFINITY,
            max_friction_ratio: 0.0,
            early_liftoffs: 0,
            impact_liftoffs: 0,
            section_states: VecDeque::with_capacity(TOUCHDOWNS_KEPT),
            loaded_steps: 0,
            friction_violations: 0,
            liftoff_time: [f64::NEG_INFINITY; 2],
            min_normal_force_at: (0.0, 0),
        }
    }

    /// The impact map (eqs. 6-8) with unilateral contact: the feet in `contact` take the impulse,
    /// except a foot that was on the ground before (`before`) whose impulse would pull it down:
    /// that foot leaves the ground at the impact (as the gait's impact map assumes of the old
    /// stance foot), if it then moves up. Otherwise every foot in `contact` stays.
    fn unilateral_impact(
        &mut self,
        contact: ContactSet,
        before: ContactSet,
    ) -> Result<([f64; NQ], ContactSet), SimError> {
        let (qd_plus, impulse) = impact(&self.model, &self.q, &self.qd, contact).ok_or(SimError::Singular)?;
        let mut kept = contact;
        for f in 0..2 {
            if contact[f] && before[f] && impulse[2 * f + 1] < 0.0 {
                kept[f] = false;
            }
        }
        if kept == contact || kept == [false, false] {
            return Ok((qd_plus, contact));
        }
        let (qd_released, _) = impact(&self.model, &self.q, &self.qd, kept).ok_or(SimError::Singular)?;
        let kin = forward_kinematics(&self.model, &self.q);
        let vel = forward_velocities(&self.model, &kin, &qd_released);
        let leaves =
            (0..2).filter(|&f| contact[f] && !kept[f]).all(|f| foot_velocity(&self.model, &kin, &vel, f)[1] >= 0.0);
        if !leaves {
            return Ok((qd_plus, contact));
        }
        for f in 0..2 {
            if contact[f] && !kept[f] {
                self.liftoff_time[f] = self.t;
                self.impact_liftoffs += 1;
            }
        }
        Ok((qd_released, kept))
    }

    /// The state x = (q, qd).
    pub fn state(&self) -> [f64; NX] {
        core::array::from_fn(|i| if i < NQ { self.q[i] } else { self.qd[i - NQ] })
    }

    /// Advance by `dt` under joint torques `tau` with physical contacts: a stance foot lifts off
    /// when the ground would have to pull on it, a swing foot touches down when it reaches the
    /// ground moving down (the impact map, eqs. 6-8, releasing the feet its impulse would pull).
    pub fn step(&mut self, tau: &[f64; NJ], dt: f64) -> Result<(), SimError> {
        // The actuators' limit (as MuJoCo's ctrlrange, a robot's drives): the hardware's, not a
        // controller's; a non-finite command drives nothing.
        let tau: [f64; NJ] = core::array::from_fn(|j| {
            let l = self.model.joints[j].torque_limit;
            if tau[j].is_finite() {
                tau[j].clamp(-l, l)
            } else {
                0.0
            }
        });
        self.applied = tau;
        let tau = &tau;
        let mut cd =
            constrained_forward_dynamics(&self.model, &self.q, &self.qd, tau, self.contact, &self.anchors, 400.0, 40.0)
                .ok_or(SimError::Singular)?;
        // Unilateral contact: a foot the ground would have to pull on lifts off.
        let pulled = [0, 1].map(|f| self.contact[f] && cd.lambda[2 * f + 1] < 0.0);
        if pulled.contains(&true) {
            for f in (0..2).filter(|&f| pulled[f]) {
                self.contact[f] = false;
                self.liftoff_time[f] = self.t;
                self.early_liftoffs += 1;
            }
            cd = constrained_forward_dynamics(
                &self.model,
                &self.q,
                &self.qd,
                tau,
                self.contact,
                &self.anchors,
                400.0,
                40.0,
            )
            .ok_or(SimError::Singular)?;
        }
        self.lambda = cd.lambda;
        for f in 0..2 {
            if self.contact[f] {
                let (fx, fz) = (cd.lambda[2 * f], cd.lambda[2 * f + 1]);
                if fz < self.min_normal_force {
                    self.min_normal_force = fz;
                    self.min_normal_force_at = (self.t, f);
                }
                if fz > LOADED {
                    self.loaded_steps += 1;
                    if fx.abs() > 0.6 * fz {
                        self.friction_violations += 1;
                    }
                }
                if fz > LOADED {
                    self.max_friction_ratio = self.max_friction_ratio.max(fx.abs() / fz);
                }
            }
        }
        for i in 0..NQ {
            self.qd[i] += dt * cd.qdd[i];
            self.q[i] += dt * self.qd[i];
        }
        self.t += dt;
        if !self.q.iter().chain(&self.qd).all(|v| v.is_finite()) {
            return Err(SimError::Singular);
        }
        // Touchdown of a swing foot.
        let kin = forward_kinematics(&self.model, &self.q);
        let vel = forward_velocities(&self.model, &kin, &self.qd);
        let mut new_contact = self.contact;
        for f in 0..2 {
            if !self.contact[f] {
                let p = foot_position(&kin, f);
                let v = foot_velocity(&self.model, &kin, &vel, f);
                if p[1] <= 0.0 && v[1] < 0.0 && self.t - self.liftoff_time[f] > LIFTOFF_GRACE {
                    new_contact[f] = true;
                    self.anchors[f] = [p[0], 0.0];
                    self.touchdowns += 1;
                    keep_last(&mut self.footholds, (self.t, f, p[0]));
                }
            }
        }
        if new_contact != self.contact {
            let (qd_plus, contact) = self.unilateral_impact(new_contact, self.contact)?;
            self.qd = qd_plus;
            self.contact = contact;
            let new_contact = contact;
            if new_contact[0] != new_contact[1] {
                let leg = if new_contact[0] { 0 } else { 1 };
                let section = (self.state(), leg, self.anchors[leg][0]);
                keep_last(&mut self.section_states, section);
            }
        }
        let com_height = self.q[1];
        if com_height < 0.4 || self.q[2].abs() > 1.0 {
            return Err(SimError::Fell { t: self.t });
        }
        Ok(())
    }
}

/// The nominal robot.
pub struct NominalRobot {
    sim: NominalSim,
    dt: f64,
    motors: Motors,
    /// When the torso fell (hip below 0.4 m or pitch past 1 rad), if it did.
    fell_at: Option<f64>,
}

impl NominalRobot {
    /// The robot at state `x` with the feet in `contact` (their positions become the contact
    /// points), stepped every `dt` seconds (the control period).
    pub fn new(model: &Model, x: &[f64; NX], contact: [bool; 2], dt: f64) -> Result<Self, String> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!("nominal robot: the period {dt} s must be > 0"));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(format!("nominal robot: the start state's entry {i} is not finite"));
        }
        Ok(NominalRobot { sim: NominalSim::new(model, x, contact), dt, motors: Motors::default(), fell_at: None })
    }

    /// The simulator: the true state, contact forces, touchdowns (ground truth for tests).
    pub fn sim(&self) -> &NominalSim {
        &self.sim
    }

    /// When the robot fell, if it did.
    pub fn fell_at(&self) -> Option<f64> {
        self.fell_at
    }

    /// The driver configuration of the nominal closed loop, the base starting at `initial_x`: the
    /// plan's contact clock. The nominal robot is the model, so the plan's clock is its own, and
    /// contact detection would only add its thresholds' timing (step-in-place drift 18-21 mm with
    /// it, 3-7 mm without).
    pub fn driver_config(initial_x: f64) -> DriverConfig {
        DriverConfig { initial_x, contact: None, ..Default::default() }
    }

    /// The lock-step driver of `mpc` on this robot (the MPC solved every [`MPC_PERIOD`] of robot
    /// time, in the loop): the nominal closed loop.
    pub fn lock_step(self, model: &Model, mpc: Mpc, cfg: DriverConfig) -> Result<NominalDriver, DriverError> {
        let dt = self.dt;
        Driver::new(self, LockStepClock::new(dt), SyncPlanner::new(mpc, MPC_PERIOD), model, cfg)
    }
}

/// The nominal closed loop: the driver, lock-step, on the nominal robot.
pub type NominalDriver = Driver<NominalRobot, LockStepClock, SyncPlanner>;

/// The MPC period of the nominal closed loop, s (the paper's 100 Hz).
pub const MPC_PERIOD: f64 = 0.01;

impl Robot for NominalRobot {
    fn cycle_period(&self) -> f64 {
        self.dt
    }

    fn read_sample(&mut self) -> Result<SensorSample, RobotError> {
        let (q, qd) = (&self.sim.q, &self.sim.qd);
        Ok(SensorSample {
            stamp: self.sim.t,
            joint_pos: core::array::from_fn(|j| q[NB + j]),
            joint_vel: core::array::from_fn(|j| qd[NB + j]),
            torso_pitch: q[2],
            torso_pitch_rate: qd[2],
        })
    }

    fn write_torques(&mut self, tau: &[f64; NUM_JOINTS]) -> Result<(), RobotError> {
        self.motors.check_write(tau)?;
        self.motors.command = *tau;
        Ok(())
    }

    fn enable(&mut self) -> Result<(), RobotError> {
        self.motors.enable()
    }

    fn disable(&mut self) -> Result<(), RobotError> {
        self.motors.disable();
        Ok(())
    }

    fn mode(&self) -> RobotMode {
        self.motors.mode
    }

    fn fault(&self) -> Option<&Fault> {
        self.motors.fault.as_ref()
    }

    fn clear_fault(&mut self) -> Result<(), RobotError> {
        if matches!(self.motors.fault, Some(Fault::SimulationDiverged { .. })) {
            return Err(RobotError::CannotClearFault("the nominal simulation diverged".into()));
        }
        self.motors.clear_fault();
        Ok(())
    }

    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        if matches!(self.motors.fault, Some(Fault::SimulationDiverged { .. })) {
            return Err(RobotError::Faulted(self.motors.fault.clone().expect("a fault")));
        }
        let tau = self.motors.acting();
        match self.sim.step(&tau, self.dt) {
            Ok(()) => Ok(()),
            Err(SimError::Fell { t }) => {
                self.fell_at.get_or_insert(t);
                Ok(())
            }
            Err(SimError::Singular) => {
                let f = Fault::SimulationDiverged {
                    time: self.sim.t,
                    detail: "the contact dynamics were singular or not finite".into(),
                };
                self.motors.fault = Some(f.clone());
                self.motors.mode = RobotMode::Faulted;
                Err(RobotError::Faulted(f))
            }
        }
    }
}
