//! The typed error of the QP layer (no solver in this module panics on bad data).

use std::fmt;

/// Where a non-finite number was found in the QP data.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpField {
    /// The initial state deviation `dx0`.
    InitialState,
    /// `A_k`, `B_k` or `b_k` of the dynamics.
    Dynamics,
    /// `Q_k`, `S_k`, `R_k`, `q_k` or `r_k` (or `Q_N`, `q_N` at stage `N`).
    Cost,
    /// The active rows of `C_k`, `D_k` or `e_k`.
    Equalities,
    /// `G_k`, `H_k`, `h_k` or a friction cone's data (Clarabel path only).
    HardConstraints,
    /// The data are finite but the computed solution overflowed at this stage.
    Solution,
}

/// Failure of a QP solve.
#[derive(Clone, Debug, PartialEq)]
pub enum QpError {
    /// The reduced Hessian `Z_k' (R_k + B_k' P_{k+1} B_k) Z_k` is not positive
    /// definite at `stage` (its `L D L'` factorization met a pivot `<= 1e-13`
    /// times the diagonal entry, or a NaN).
    NotPositiveDefinite {
        /// Stage index `k` (0-based).
        stage: usize,
    },
    /// The QP data contain a NaN or an infinity.
    NonFinite {
        /// Stage index `k`; `N` denotes the terminal cost, 0 also the initial state.
        stage: usize,
        /// Which block of data.
        field: QpField,
    },
    /// `D_k` of the stage equalities is (numerically) row-rank deficient.
    RankDeficientEqualities {
        /// Stage index `k`.
        stage: usize,
    },
    /// More than `nu` equalities were requested at a stage.
    TooManyEqualities {
        /// Stage index `k`.
        stage: usize,
        /// The requested `n_eq`.
        n_eq: usize,
        /// The input dimension `nu` (the maximum).
        nu: usize,
    },
    /// Sizes do not match (horizon of the QP vs. solver workspace or solution,
    /// or malformed hard-constraint data).
    DimensionMismatch {
        /// Human-readable description.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Size found.
        found: usize,
    },
    /// Clarabel did not report `Solved`.
    Clarabel {
        /// Clarabel's termination status (or setup error), as text.
        status: String,
    },
}

impl fmt::Display for QpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QpError::NotPositiveDefinite { stage } => {
                write!(f, "reduced Hessian not positive definite at stage {stage}")
            }
            QpError::NonFinite { stage, field } => {
                write!(f, "non-finite QP data at stage {stage} ({field:?})")
            }
            QpError::RankDeficientEqualities { stage } => {
                write!(f, "D_k of the stage equalities is rank deficient at stage {stage}")
            }
            QpError::TooManyEqualities { stage, n_eq, nu } => {
                write!(f, "stage {stage} has {n_eq} equalities, at most nu = {nu} allowed")
            }
            QpError::DimensionMismatch { what, expected, found } => {
                write!(f, "dimension mismatch ({what}): expected {expected}, found {found}")
            }
            QpError::Clarabel { status } => write!(f, "Clarabel failed: {status}"),
        }
    }
}

impl std::error::Error for QpError {}
