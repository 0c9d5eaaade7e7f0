//! A nominal-model simulator for closed-loop tests without MuJoCo: the model's own rigid-body
//! dynamics (eqs. 2-3) with the stance feet held by the contact constraint, touchdown when a
//! swing foot reaches the ground moving down (then the impact map, eqs. 6-8), lift-off when the
//! controller's schedule releases a foot. Semi-implicit Euler at the control rate.

use models::contact::{constrained_forward_dynamics, impact, ContactSet};
use models::kinematics::{foot_position, foot_velocity, forward_kinematics, forward_velocities};
use models::{Model, NJ, NQ, NX};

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
    pub lambda: [f64; 4],
    /// The joint torques the actuators applied in the last step (the command within their limits).
    pub applied: [f64; NJ],
    /// Touchdowns so far.
    pub touchdowns: usize,
    /// World x of every touchdown, per foot.
    pub footholds: Vec<(f64, usize, f64)>,
    /// Smallest normal force seen on a stance foot (a negative value means the ground pulled).
    pub min_normal_force: f64,
    /// Largest |f_x| / f_z seen on a loaded stance foot (f_z above 10 % of the weight).
    pub max_friction_ratio: f64,
    /// Stance feet released because the ground would have had to pull (unilateral contact).
    pub early_liftoffs: usize,
    /// The state just after every touchdown, with the new stance leg and its world x.
    pub section_states: Vec<([f64; NX], usize, f64)>,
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
            footholds: Vec::new(),
            min_normal_force: f64::INFINITY,
            max_friction_ratio: 0.0,
            early_liftoffs: 0,
            section_states: Vec::new(),
            loaded_steps: 0,
            friction_violations: 0,
            liftoff_time: [f64::NEG_INFINITY; 2],
            min_normal_force_at: (0.0, 0),
        }
    }

    /// The state x = (q, qd).
    pub fn state(&self) -> [f64; NX] {
        core::array::from_fn(|i| if i < NQ { self.q[i] } else { self.qd[i - NQ] })
    }

    /// Advance by `dt` under joint torques `tau`, following the controller's contact schedule:
    /// a foot not in `now` (the schedule at the start of the step) lifts off before the step; a
    /// foot in `after` (the schedule at its end) touches down when it reaches the ground moving
    /// down, with the impact map for the feet in contact after the step. A nominal test checks
    /// the MPC against its own contact schedule: a swing foot that dips below the ground earlier
    /// passes through.
    pub fn step(&mut self, tau: &[f64; NJ], dt: f64, now: ContactSet, after: ContactSet) -> Result<(), SimError> {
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
        for f in 0..2 {
            if self.contact[f] && !now[f] {
                self.contact[f] = false;
                self.liftoff_time[f] = self.t;
            }
        }
        let mut cd =
            constrained_forward_dynamics(&self.model, &self.q, &self.qd, tau, self.contact, &self.anchors, 400.0, 40.0)
                .ok_or(SimError::Singular)?;
        // Unilateral contact: a foot the ground would have to pull on lifts off.
        let pulled: Vec<usize> = (0..2).filter(|&f| self.contact[f] && cd.lambda[2 * f + 1] < 0.0).collect();
        if !pulled.is_empty() {
            for &f in &pulled {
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
        // Lift-off at the end of the step, then touchdown of a swing foot.
        for f in 0..2 {
            if self.contact[f] && !after[f] {
                self.contact[f] = false;
                self.liftoff_time[f] = self.t;
            }
        }
        let kin = forward_kinematics(&self.model, &self.q);
        let vel = forward_velocities(&self.model, &kin, &self.qd);
        let mut new_contact = self.contact;
        for f in 0..2 {
            if !self.contact[f] && after[f] {
                let p = foot_position(&kin, f);
                let v = foot_velocity(&self.model, &kin, &vel, f);
                if p[1] <= 0.0 && v[1] < 0.0 && self.t - self.liftoff_time[f] > LIFTOFF_GRACE {
                    new_contact[f] = true;
                    self.anchors[f] = [p[0], 0.0];
                    self.touchdowns += 1;
                    self.footholds.push((self.t, f, p[0]));
                }
            }
        }
        if new_contact != self.contact {
            let (qd_plus, _) = impact(&self.model, &self.q, &self.qd, new_contact).ok_or(SimError::Singular)?;
            self.qd = qd_plus;
            self.contact = new_contact;
            if new_contact[0] != new_contact[1] {
                let leg = if new_contact[0] { 0 } else { 1 };
                self.section_states.push((self.state(), leg, self.anchors[leg][0]));
            }
        }
        let com_height = self.q[1];
        if com_height < 0.4 || self.q[2].abs() > 1.0 {
            return Err(SimError::Fell { t: self.t });
        }
        Ok(())
    }
}
