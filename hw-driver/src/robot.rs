//! The robot interface: what every backend (MuJoCo simulation, the real AMBER-3M) offers the
//! control loop.
//!
//! What the robot measures (shared/amber3m.md): the joint angles and velocities (encoders)
//! and the torso pitch and pitch rate (IMU), with a timestamp. The base position and linear
//! velocity are NOT measured; an estimator must supply them. What it takes: the joint torques
//! (open-loop torque-controlled BLDC motors behind harmonic drives).
//!
//! Every type here is generic over the number of actuated joints `NJ` (any planar point-foot
//! biped: `NJ = 2 n` for `n` joints per leg, leg 0's from the hip down, then leg 1's, the order of
//! `model.joints` and of `q[3..]`), with AMBER-3M's four as the default.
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
/// AMBER-3M's actuated joints, in the order of its `[f64; 4]` joint vectors (and of `q[3..7]`).
/// Another robot's joint names are its model's (`model.joints[j].name`).
pub const JOINT_NAMES: [&str; NUM_JOINTS] = ["left_hip", "left_knee", "right_hip", "right_knee"];

/// One sample of the robot's sensors, for a robot of `NJ` joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorSample<const NJ: usize = NUM_JOINTS> {
    /// Time at which the sample was measured, in seconds of the robot's clock (for the
    /// simulator: simulation time). With a latency of k cycles it is k cycles older than the
    /// time at which the sample is read.
    pub stamp: f64,
    /// Joint angles (rad), in the model's joint order ([`JOINT_NAMES`] for AMBER-3M), from the
    /// encoders.
    pub joint_pos: [f64; NJ],
    /// Joint velocities (rad/s), same order.
    pub joint_vel: [f64; NJ],
    /// Torso pitch (rad) about +y, from the IMU (`q[2]`).
    pub torso_pitch: f64,
    /// Torso pitch rate (rad/s), from the IMU (`qdot[2]`).
    pub torso_pitch_rate: f64,
}

impl<const NJ: usize> SensorSample<NJ> {
    /// Write the measured part of `q` and `qdot` into them: the pitch into entry 2, the joints
    /// into entries `3..` (`q = (x, z, pitch, joints)`); the base entries 0 and 1, which are not
    /// measured, are left as they are.
    #[inline]
    pub fn write_measured<const NQ: usize>(&self, q: &mut [f64; NQ], qdot: &mut [f64; NQ]) {
        const { assert!(NQ == 3 + NJ, "q is (x, z, pitch, joints)") };
        q[2] = self.torso_pitch;
        q[3..].copy_from_slice(&self.joint_pos);
        qdot[2] = self.torso_pitch_rate;
        qdot[3..].copy_from_slice(&self.joint_vel);
    }

    /// The measured coordinates with the base at `(0, 0)` at rest: `q = (0, 0, pitch, joints)`
    /// and `qdot` alike.
    #[inline]
    pub fn measured_state<const NQ: usize>(&self) -> ([f64; NQ], [f64; NQ]) {
        let mut q = [0.0; NQ];
        let mut qdot = [0.0; NQ];
        self.write_measured(&mut q, &mut qdot);
        (q, qdot)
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
pub struct Motors<const NJ: usize = NUM_JOINTS> {
    /// The power state.
    pub mode: RobotMode,
    /// The latched fault.
    pub fault: Option<Fault>,
    /// The torques in force while enabled (N m).
    pub command: [f64; NJ],
}

impl<const NJ: usize> Default for Motors<NJ> {
    fn default() -> Self {
        Motors { mode: RobotMode::Disabled, fault: None, command: [0.0; NJ] }
    }
}

impl<const NJ: usize> Motors<NJ> {
    /// Whether `tau` may be written now ([`Robot::write_torques`]'s refusals).
    pub fn check_write(&self, tau: &[f64; NJ]) -> Result<(), RobotError> {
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
        self.command = [0.0; NJ];
        Ok(())
    }

    /// [`Robot::disable`].
    pub fn disable(&mut self) {
        self.command = [0.0; NJ];
        self.mode = if self.fault.is_some() { RobotMode::Faulted } else { RobotMode::Disabled };
    }

    /// [`Robot::clear_fault`], once the backend allows it.
    pub fn clear_fault(&mut self) {
        *self = Motors::default();
    }

    /// The torques acting now: the command while enabled, none otherwise.
    pub fn acting(&self) -> [f64; NJ] {
        if self.mode == RobotMode::Enabled {
            self.command
        } else {
            [0.0; NJ]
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

/// A robot of `NJ` actuated joints: the simulated AMBER-3M or the real one (the default, four
/// joints), or another planar biped.
pub trait Robot<const NJ: usize = NUM_JOINTS> {
    /// Duration of one control cycle (s): the period of [`Robot::wait_next_cycle`].
    fn cycle_period(&self) -> f64;

    /// The newest sensor sample the robot has delivered (with its latency, if any).
    fn read_sample(&mut self) -> Result<SensorSample<NJ>, RobotError>;

    /// Command the joint torques (N m, the model's joint order: [`JOINT_NAMES`] for AMBER-3M). They are saturated to the
    /// torque limits and held until the next write. Errors: the robot is not enabled
    /// ([`RobotError::NotEnabled`], [`RobotError::Faulted`]) or a value is not finite
    /// ([`RobotError::NonFiniteTorque`]); in every error case the previous command stays (zero
    /// when disabled).
    fn write_torques(&mut self, tau: &[f64; NJ]) -> Result<(), RobotError>;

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

#[cfg(test)]
mod tests {
    use super::*;

    /// The heron: three joints per leg (`models/tests/heron.urdf`).
    const HERON_NJ: usize = 6;
    const HERON_NQ: usize = 9;

    fn heron_sample() -> SensorSample<HERON_NJ> {
        SensorSample {
            stamp: 0.25,
            joint_pos: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6],
            joint_vel: [-1.0, -2.0, -3.0, -4.0, -5.0, -6.0],
            torso_pitch: 0.05,
            torso_pitch_rate: -0.5,
        }
    }

    #[test]
    fn a_heron_sample_writes_pitch_and_six_joints_and_leaves_the_base() {
        let s = heron_sample();
        let mut q = [7.0; HERON_NQ];
        let mut qd = [8.0; HERON_NQ];
        s.write_measured(&mut q, &mut qd);
        assert_eq!(q, [7.0, 7.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(qd, [8.0, 8.0, -0.5, -1.0, -2.0, -3.0, -4.0, -5.0, -6.0]);
        let (q0, qd0) = s.measured_state::<HERON_NQ>();
        assert_eq!(q0[..3], [0.0, 0.0, 0.05]);
        assert_eq!(qd0[..3], [0.0, 0.0, -0.5]);
        assert_eq!(q0[3..], s.joint_pos);
        assert!(s.is_finite());
        let bad = SensorSample { joint_vel: [0.0, 0.0, 0.0, 0.0, 0.0, f64::NAN], ..s };
        assert!(!bad.is_finite(), "the sixth joint is checked too");
    }

    #[test]
    fn heron_motors_refuse_a_non_finite_sixth_torque() {
        let mut m = Motors::<HERON_NJ>::default();
        assert_eq!(m.check_write(&[0.0; HERON_NJ]), Err(RobotError::NotEnabled));
        m.enable().unwrap();
        let mut tau = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(m.check_write(&tau), Ok(()));
        m.command = tau;
        assert_eq!(m.acting(), tau);
        tau[5] = f64::INFINITY;
        assert!(matches!(m.check_write(&tau), Err(RobotError::NonFiniteTorque { joint: 5, .. })));
        m.disable();
        assert_eq!(m.acting(), [0.0; HERON_NJ]);
    }

    /// A robot of six joints implements the same trait.
    struct Heron {
        motors: Motors<HERON_NJ>,
        sample: SensorSample<HERON_NJ>,
    }

    impl Robot<HERON_NJ> for Heron {
        fn cycle_period(&self) -> f64 {
            1e-3
        }
        fn read_sample(&mut self) -> Result<SensorSample<HERON_NJ>, RobotError> {
            Ok(self.sample)
        }
        fn write_torques(&mut self, tau: &[f64; HERON_NJ]) -> Result<(), RobotError> {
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
            self.motors.clear_fault();
            Ok(())
        }
        fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
            self.sample.stamp += 1e-3;
            Ok(())
        }
    }

    fn one_cycle<const NJ: usize, R: Robot<NJ>>(r: &mut R, tau: [f64; NJ]) -> Result<SensorSample<NJ>, RobotError> {
        let s = r.read_sample()?;
        r.write_torques(&tau)?;
        r.wait_next_cycle()?;
        Ok(s)
    }

    #[test]
    fn a_six_joint_robot_runs_a_cycle_through_the_trait() {
        let mut h = Heron { motors: Motors::default(), sample: heron_sample() };
        assert_eq!(one_cycle(&mut h, [1.0; HERON_NJ]), Err(RobotError::NotEnabled));
        h.enable().unwrap();
        let s = one_cycle(&mut h, [1.0; HERON_NJ]).unwrap();
        assert_eq!(s.stamp, 0.25);
        assert_eq!(h.motors.acting(), [1.0; HERON_NJ]);
        assert!((h.read_sample().unwrap().stamp - 0.251).abs() < 1e-15);
    }
}
