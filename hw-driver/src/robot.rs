//! The robot interface: what every backend (MuJoCo simulation, the real AMBER-3M) offers the
//! control loop.
//!
//! What the robot measures (shared/amber3m.md): the four joint angles and velocities (encoders)
//! and the torso pitch and pitch rate (IMU), with a timestamp. The base position and linear
//! velocity are NOT measured; an estimator must supply them. What it takes: four joint torques
//! (open-loop torque-controlled BLDC motors behind harmonic drives).
//!
//! A control loop looks the same on every backend:
//! ```text
//! robot.enable()?;
//! loop {
//!     let s = robot.read_sample()?;   // newest sample the robot has delivered
//!     let tau = controller(&s);
//!     robot.write_torques(&tau)?;     // held until the next write
//!     robot.wait_next_cycle()?;       // sim: advance physics one cycle; hw: wait for the tick
//! }
//! ```

use crate::error::RobotError;

/// Number of actuated joints: the model's.
pub use models::NJ as NUM_JOINTS;
/// Number of generalized coordinates (x, z, pitch and the joints): the model's.
pub use models::NQ;
/// The actuated joints, in the order of every `[f64; 4]` of this crate (and of `q[3..7]`).
pub const JOINT_NAMES: [&str; NUM_JOINTS] = ["left_hip", "left_knee", "right_hip", "right_knee"];

/// One sample of the robot's sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSample {
    /// Time at which the sample was measured, in seconds of the robot's clock (for the
    /// simulator: simulation time). With a latency of k cycles it is k cycles older than the
    /// time at which the sample is read.
    pub stamp: f64,
    /// Joint angles (rad), in [`JOINT_NAMES`] order, from the encoders.
    pub joint_pos: [f64; NUM_JOINTS],
    /// Joint velocities (rad/s), in [`JOINT_NAMES`] order.
    pub joint_vel: [f64; NUM_JOINTS],
    /// Torso pitch (rad) about +y, from the IMU (`q[2]`).
    pub torso_pitch: f64,
    /// Torso pitch rate (rad/s), from the IMU (`qdot[2]`).
    pub torso_pitch_rate: f64,
}

impl SensorSample {
    /// The measured part of `q`: `(pitch, left_hip, left_knee, right_hip, right_knee)`.
    pub fn measured_q(&self) -> [f64; 1 + NUM_JOINTS] {
        core::array::from_fn(|i| if i == 0 { self.torso_pitch } else { self.joint_pos[i - 1] })
    }

    /// The measured part of `qdot`, same order as [`SensorSample::measured_q`].
    pub fn measured_qdot(&self) -> [f64; 1 + NUM_JOINTS] {
        core::array::from_fn(|i| if i == 0 { self.torso_pitch_rate } else { self.joint_vel[i - 1] })
    }

    /// True when every field is finite.
    pub fn is_finite(&self) -> bool {
        self.stamp.is_finite()
            && self.torso_pitch.is_finite()
            && self.torso_pitch_rate.is_finite()
            && self.joint_pos.iter().chain(&self.joint_vel).all(|v| v.is_finite())
    }
}

/// The power state of the robot's motors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotMode {
    /// Motors off: the joints carry no torque whatever was written.
    Disabled,
    /// Motors on: the last written torques act.
    Enabled,
    /// A fault switched the motors off; see [`Robot::fault`]. Only
    /// [`Robot::clear_fault`] leaves this state (to `Disabled`).
    Faulted,
}

/// The motors of a simulated robot as the [`Robot`] contract has them (one implementation for
/// every simulated backend): the mode, the latched fault and the torque command; a write is
/// refused unless enabled and with finite torques, enabling is refused while faulted, disabling
/// and enabling zero the command, only clearing the fault leaves `Faulted`.
#[derive(Clone, Debug, PartialEq)]
pub struct Motors {
    /// The power state.
    pub mode: RobotMode,
    /// The latched fault.
    pub fault: Option<Fault>,
    /// The torques in force while enabled (N m).
    pub command: [f64; NUM_JOINTS],
}

impl Default for Motors {
    fn default() -> Self {
        Motors { mode: RobotMode::Disabled, fault: None, command: [0.0; NUM_JOINTS] }
    }
}

impl Motors {
    /// Whether `tau` may be written now ([`Robot::write_torques`]'s refusals).
    pub fn check_write(&self, tau: &[f64; NUM_JOINTS]) -> Result<(), RobotError> {
        match self.mode {
            RobotMode::Faulted => {
                return Err(RobotError::Faulted(self.fault.clone().unwrap_or(Fault::Backend("faulted".into()))))
            }
            RobotMode::Disabled => return Err(RobotError::NotEnabled),
            RobotMode::Enabled => {}
        }
        match tau.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            Some((joint, &value)) => Err(RobotError::NonFiniteTorque { joint, value }),
            None => Ok(()),
        }
    }

    /// [`Robot::enable`].
    pub fn enable(&mut self) -> Result<(), RobotError> {
        if let Some(f) = &self.fault {
            return Err(RobotError::Faulted(f.clone()));
        }
        self.mode = RobotMode::Enabled;
        self.command = [0.0; NUM_JOINTS];
        Ok(())
    }

    /// [`Robot::disable`].
    pub fn disable(&mut self) {
        self.command = [0.0; NUM_JOINTS];
        self.mode = if self.fault.is_some() { RobotMode::Faulted } else { RobotMode::Disabled };
    }

    /// [`Robot::clear_fault`], once the backend allows it.
    pub fn clear_fault(&mut self) {
        *self = Motors::default();
    }

    /// The torques acting now: the command while enabled, none otherwise.
    pub fn acting(&self) -> [f64; NUM_JOINTS] {
        if self.mode == RobotMode::Enabled {
            self.command
        } else {
            [0.0; NUM_JOINTS]
        }
    }
}

/// Why a robot switched its motors off.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// No torque command arrived for `cycles` control cycles while enabled (the watchdog).
    CommandTimeout {
        /// Robot time at which the watchdog fired (s).
        time: f64,
        /// Cycles since the last accepted command.
        cycles: u64,
    },
    /// The simulation produced a non-finite or exploding state, or MuJoCo reported an
    /// unstable step (its warnings BADQACC / BADQPOS / BADQVEL). The simulated state is no
    /// longer meaningful: reset it with a new state before going on.
    SimulationDiverged {
        /// Simulation time of the failed step (s).
        time: f64,
        /// What was seen.
        detail: String,
    },
    /// A backend-specific fault (for the hardware: a motor driver or bus error).
    Backend(String),
}

impl std::fmt::Display for Fault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fault::CommandTimeout { time, cycles } => {
                write!(f, "command timeout at t = {time:.3} s ({cycles} cycles without a command)")
            }
            Fault::SimulationDiverged { time, detail } => {
                write!(f, "simulation diverged at t = {time:.3} s: {detail}")
            }
            Fault::Backend(s) => write!(f, "backend fault: {s}"),
        }
    }
}

/// A robot: the simulated AMBER-3M or the real one.
pub trait Robot {
    /// Duration of one control cycle (s): the period of [`Robot::wait_next_cycle`].
    fn cycle_period(&self) -> f64;

    /// The newest sensor sample the robot has delivered (with its latency, if any).
    fn read_sample(&mut self) -> Result<SensorSample, RobotError>;

    /// Command the four joint torques (N m, [`JOINT_NAMES`] order). They are saturated to the
    /// torque limits and held until the next write. Errors: the robot is not enabled
    /// ([`RobotError::NotEnabled`], [`RobotError::Faulted`]) or a value is not finite
    /// ([`RobotError::NonFiniteTorque`]); in every error case the previous command stays (zero
    /// when disabled).
    fn write_torques(&mut self, tau: &[f64; NUM_JOINTS]) -> Result<(), RobotError>;

    /// Switch the motors on, with a zero torque command. Fails while a fault is set.
    fn enable(&mut self) -> Result<(), RobotError>;

    /// Switch the motors off (zero torque). Always allowed, also while faulted (the fault stays).
    fn disable(&mut self) -> Result<(), RobotError>;

    /// The motor power state.
    fn mode(&self) -> RobotMode;

    /// The active fault, if any.
    fn fault(&self) -> Option<&Fault>;

    /// Clear the fault and go to `Disabled`. A backend may refuse
    /// ([`RobotError::CannotClearFault`]) while the cause persists.
    fn clear_fault(&mut self) -> Result<(), RobotError>;

    /// End the current control cycle: the simulator advances its physics by one cycle, the
    /// hardware waits for its next tick. Errors only when the robot can no longer run.
    fn wait_next_cycle(&mut self) -> Result<(), RobotError>;
}
