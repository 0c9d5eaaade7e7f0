//! The MPC's typed errors: bad input, failed factorization or line search. None of them panics;
//! the MPC keeps its last good plan and reports its age.

use std::fmt;

use crate::qp::QpError;

/// Why an MPC solve failed.
#[derive(Clone, Debug, PartialEq)]
pub enum MpcError {
    /// The measured state has a NaN or infinite entry.
    NonFiniteState {
        /// Index of the first bad entry.
        index: usize,
    },
    /// The QP solver failed (e.g. the reduced Hessian is not positive definite).
    Qp(QpError),
    /// The line search found no acceptable step in the first iteration.
    LineSearchFailed,
    /// The problem and the solver disagree on the horizon.
    HorizonMismatch {
        /// Problem's N.
        problem: usize,
        /// Solver's N.
        solver: usize,
    },
    /// The settings cannot work.
    InvalidSettings(String),
    /// The problem is not one this build of the MPC is made for (e.g. a robot of another size).
    UnsupportedProblem(String),
}

impl fmt::Display for MpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MpcError::NonFiniteState { index } => write!(f, "measured state entry {index} is not finite"),
            MpcError::Qp(e) => write!(f, "QP failed: {e:?}"),
            MpcError::LineSearchFailed => write!(f, "the line search found no acceptable step"),
            MpcError::HorizonMismatch { problem, solver } => {
                write!(f, "horizon mismatch: problem {problem}, solver {solver}")
            }
            MpcError::InvalidSettings(s) => write!(f, "invalid settings: {s}"),
            MpcError::UnsupportedProblem(s) => write!(f, "unsupported problem: {s}"),
        }
    }
}

impl std::error::Error for MpcError {}
