//! Errors of the robot interface. Backends have their own error types for set-up (loading a
//! model, invalid configuration); see [`crate::backends`].

use crate::robot::Fault;

/// Why a [`crate::Robot`] call failed.
#[derive(Clone, Debug, PartialEq)]
pub enum RobotError {
    /// A torque command while the motors are off; call `enable` first.
    NotEnabled,
    /// The robot is faulted; the fault is attached.
    Faulted(Fault),
    /// A commanded torque is NaN or infinite (joint index in `JOINT_NAMES` order).
    NonFiniteTorque {
        /// Joint index, in the model's joint order.
        joint: usize,
        /// The offending value.
        value: f64,
    },
    /// `clear_fault` refused: the cause is still there.
    CannotClearFault(String),
    /// Any other backend failure (bus, simulator).
    Backend(String),
    /// Communication loss: the freshest state from a networked robot is older than `timeout`
    /// (s), or none arrived (`age: None`). The sample must not be used; the safety layer acts.
    StaleState {
        /// Age of the freshest state (s), by the driver's clock since it arrived.
        age: Option<f64>,
        /// The state timeout (s).
        timeout: f64,
    },
}

impl std::fmt::Display for RobotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RobotError::NotEnabled => write!(f, "robot is not enabled"),
            RobotError::Faulted(fault) => write!(f, "robot is faulted: {fault}"),
            RobotError::NonFiniteTorque { joint, value } => {
                // The index in the model's joint order (the error does not know the robot's names).
                write!(f, "non-finite torque {value} for joint {joint} (in the model's joint order)")
            }
            RobotError::CannotClearFault(why) => write!(f, "cannot clear the fault: {why}"),
            RobotError::Backend(s) => write!(f, "backend error: {s}"),
            RobotError::StaleState { age: Some(a), timeout } => write!(
                f,
                "communication loss: freshest state is {:.2} ms old (timeout {:.2} ms)",
                a * 1e3,
                timeout * 1e3
            ),
            RobotError::StaleState { age: None, timeout } => {
                write!(f, "communication loss: no state received (timeout {:.2} ms)", timeout * 1e3)
            }
        }
    }
}

impl std::error::Error for RobotError {}
