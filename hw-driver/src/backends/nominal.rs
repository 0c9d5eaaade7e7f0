//! The nominal robot: the controller's own model as the plant ([`mpc_runtime::nominal::NominalSim`]:
//! rigid-body dynamics, eqs. 2-3, stance feet held by the contact constraint, the impact map,
//! eqs. 6-8, at touchdown), driven by the same [`crate::driver::Driver`] as MuJoCo and the UDP
//! robot. Its contacts are physical, not the controller's schedule: a stance foot lifts off when
//! the ground would have to pull on it, a swing foot touches down when it reaches the ground
//! moving down. No sensor noise or latency: the sample is the state. Its actuators clip at the
//! model's torque limits (the hardware's limit; the driver's safety layer saturates first).

use models::{Model, NB, NX};
use mpc_runtime::nominal::{NominalSim, SimError};

use crate::error::RobotError;
use crate::robot::{Fault, Motors, Robot, RobotMode, SensorSample, NUM_JOINTS};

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
}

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
        // Physical contact: no foot is released by a schedule (`now` = the feet on the ground);
        // any swing foot may touch down (`after` = both).
        let now = self.sim.contact;
        match self.sim.step(&tau, self.dt, now, [true, true]) {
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
