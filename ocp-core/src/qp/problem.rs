//! The per-stage data of the structured QP (OCS2/acados style plain structs).
//!
//! Sizes `NX`, `NU` are compile-time constants; the number of stage equalities
//! is dynamic (`0..=NU`) and stored in fixed-size, row-padded blocks so that
//! the data never reallocate between SQP iterations.

use super::error::{QpError, QpField};
use nalgebra::{SMatrix, SVector};

/// Stage state-input equalities `C_k dx_k + D_k du_k + e_k = 0`.
///
/// Only the first `n_eq` rows of `C`, `D` and `e` are part of the problem; the
/// remaining rows are ignored (their content does not matter). The active rows
/// of `D` must have full row rank.
///
/// A row appended with [`push_row`](Self::push_row) that fixes one input, `alpha du_c + e = 0`
/// (the row of `C` zero, one non-zero entry of `D`: the MPC's swing-foot forces, eq. 21), is
/// recorded as such ([`unit_row`](Self::unit_row)); the Riccati recursion then takes the input
/// out of the projection instead of treating the row as dense. The record is made by
/// `push_row` only: a recorded row changed through the fields afterwards (except `e`, which
/// may change freely) must be pushed again ([`clear`](Self::clear) forgets all records; debug
/// builds check them in the recursion, [`unit_rows_hold`](Self::unit_rows_hold)).
#[allow(non_snake_case)]
#[derive(Clone, Debug, PartialEq)]
pub struct StageEqualities<const NX: usize, const NU: usize> {
    /// Number of active rows, `0..=NU`.
    pub n_eq: usize,
    /// `C_k` (rows `0..n_eq` active).
    pub C: SMatrix<f64, NU, NX>,
    /// `D_k` (rows `0..n_eq` active, full row rank).
    pub D: SMatrix<f64, NU, NU>,
    /// `e_k` (entries `0..n_eq` active).
    pub e: SVector<f64, NU>,
    /// Bit `i` set: row `i` was pushed as a unit row (rows below 64, `NU <= 64`).
    unit_rows: u64,
    /// The input a recorded unit row fixes.
    unit_col: [u8; NU],
}

impl<const NX: usize, const NU: usize> StageEqualities<NX, NU> {
    /// No equality at this stage.
    pub fn none() -> Self {
        Self { n_eq: 0, C: SMatrix::zeros(), D: SMatrix::zeros(), e: SVector::zeros(), unit_rows: 0, unit_col: [0; NU] }
    }

    /// Remove all rows (keeps the storage).
    pub fn clear(&mut self) {
        self.n_eq = 0;
        self.unit_rows = 0;
    }

    /// Append the row `c' dx + d' du + e = 0`; returns `false` (and changes
    /// nothing) when `NU` rows are already present. A row with `c = 0` and one non-zero, finite
    /// entry of `d` is recorded as a unit row (see the type's documentation). (Inlined: the
    /// callers' rows are often known in part, e.g. `c = 0`, and the check then folds.)
    #[inline(always)]
    pub fn push_row(&mut self, c: &SVector<f64, NX>, d: &SVector<f64, NU>, e: f64) -> bool {
        let i = self.n_eq;
        if i >= NU {
            return false;
        }
        self.C.set_row(i, &c.transpose());
        self.D.set_row(i, &d.transpose());
        self.e[i] = e;
        self.n_eq += 1;
        if NU <= 64 {
            self.unit_rows &= !(1u64 << i);
            // `d` first: a dense row costs its first two non-zero entries.
            let (cb, db) = (&c.data.0[0], &d.data.0[0]);
            let mut col = NU;
            for (j, v) in db.iter().enumerate() {
                if *v != 0.0 {
                    if col < NU {
                        return true;
                    }
                    col = j;
                }
            }
            if col < NU && db[col].is_finite() && cb.iter().all(|v| *v == 0.0) {
                self.unit_rows |= 1u64 << i;
                self.unit_col[i] = col as u8;
            }
        }
        true
    }

    /// The input that active row `i` fixes if it was pushed as a unit row
    /// ([`push_row`](Self::push_row)), else `None`.
    pub fn unit_row(&self, i: usize) -> Option<usize> {
        (i < self.n_eq.min(NU) && self.unit_mask() >> i & 1 == 1).then(|| self.unit_col[i] as usize)
    }

    /// The input of recorded unit row `i` (see [`unit_mask`](Self::unit_mask)).
    #[inline(always)]
    pub(crate) fn unit_col_of(&self, i: usize) -> usize {
        self.unit_col[i] as usize
    }

    /// The recorded unit rows among the active ones, bit `i` for row `i`.
    #[inline(always)]
    pub(crate) fn unit_mask(&self) -> u64 {
        let m = self.n_eq.min(NU);
        if m >= 64 {
            self.unit_rows
        } else {
            self.unit_rows & ((1u64 << m) - 1)
        }
    }

    /// Whether every recorded active unit row still is one in `C`, `D` (the row of `C` zero,
    /// the row of `D` zero but for a non-zero entry in the recorded input).
    pub fn unit_rows_hold(&self) -> bool {
        (0..self.n_eq.min(NU)).all(|i| match self.unit_row(i) {
            None => true,
            Some(col) => {
                self.C.row(i).iter().all(|v| *v == 0.0)
                    && self.D.row(i).iter().enumerate().all(|(c, v)| (*v != 0.0) == (c == col))
            }
        })
    }
}

/// Data of one stage `k < N`: dynamics, quadratic cost and equalities.
///
/// `Q`, `R` must be symmetric (the solvers use their symmetric part).
#[allow(non_snake_case)]
#[derive(Clone, Debug, PartialEq)]
pub struct Stage<const NX: usize, const NU: usize> {
    /// `A_k` of `dx_{k+1} = A_k dx_k + B_k du_k + b_k`.
    pub A: SMatrix<f64, NX, NX>,
    /// `B_k` of the dynamics.
    pub B: SMatrix<f64, NX, NU>,
    /// `b_k`, the affine term (defect) of the dynamics.
    pub b: SVector<f64, NX>,
    /// `Q_k`, state Hessian.
    pub Q: SMatrix<f64, NX, NX>,
    /// `S_k`, input-state cross Hessian (`nu x nx`; the cost has `dx' S' du`).
    pub S: SMatrix<f64, NU, NX>,
    /// `R_k`, input Hessian.
    pub R: SMatrix<f64, NU, NU>,
    /// `q_k`, state gradient.
    pub q: SVector<f64, NX>,
    /// `r_k`, input gradient.
    pub r: SVector<f64, NU>,
    /// Stage equalities `C_k dx + D_k du + e_k = 0`.
    pub eq: StageEqualities<NX, NU>,
    /// `Some(dt)` when `A_k`, `B_k` have the structure of a semi-implicit Euler step of a
    /// second-order system over `dt` (the state is `(q, qd)`, `NX / 2` each):
    /// `A = [[I, 0], [0, 0]] + [dt I; I] A_v`, `B = [dt I; I] B_v`, where `A_v`, `B_v` are the
    /// velocity rows of `A`, `B` (the top rows are `[I, 0] + dt A_v` and `dt B_v`). The Riccati
    /// recursion then forms `A' P A`, `A' P B`, `B' P B` through `NX / 2`-dimensional products.
    /// `None`: dense `A`, `B` (always correct).
    pub semi_implicit: Option<f64>,
    /// The trailing velocity rows that are a velocity driven by one input, as the problem that
    /// wrote `A`, `B` declares them ([`declare_driven_rows`](Self::declare_driven_rows), which
    /// checks them exactly, off the recursion's chain); read only with
    /// [`semi_implicit`](Self::semi_implicit). The Riccati recursion then adds them as single
    /// columns instead of running its products over them, without searching for them again.
    driven_rows: Option<DrivenVelocityRows>,
}

/// Trailing velocity rows `r0..NX` of a semi-implicit stage (`NX / 2 <= r0 < NX`), each a velocity
/// driven by one input, `dqd_r+ = dqd_r + beta du_c` with `c = c0 + (r - r0)`: row `r` of `A` the
/// unit row `e_r`, row `r` of `B` the row `beta e_c` (the MPC's joints, `qdd_j = u_j`, with
/// `beta = dt`). The position rows follow from [`Stage::semi_implicit`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DrivenVelocityRows {
    /// `r0`, the first driven row.
    pub first_row: usize,
    /// `c0`, the input that drives row `r0` (row `r0 + i` is driven by input `c0 + i`).
    pub first_input: usize,
    /// `beta`, the rows' common input coefficient.
    pub beta: f64,
}

impl DrivenVelocityRows {
    /// Whether the rows hold in `st`'s `A`, `B` exactly (see [`Stage::declare_driven_rows`]).
    pub fn hold_in<const NX: usize, const NU: usize>(&self, st: &Stage<NX, NU>) -> bool {
        self.hold(&st.A.data.0, &st.B.data.0)
    }

    /// [`hold_in`](Self::hold_in) on column-major `a`, `b`: the bits of every entry of the rows
    /// against those expected (so a `-0.0` counts as a mismatch).
    #[inline(always)]
    pub(crate) fn hold<const NX: usize, const NU: usize>(&self, a: &[[f64; NX]; NX], b: &[[f64; NX]; NU]) -> bool {
        let (r0, c0) = (self.first_row, self.first_input);
        if !(NX / 2 <= r0 && r0 < NX && c0 + (NX - r0) <= NU) {
            return false;
        }
        let (one, beta) = (1.0f64.to_bits(), self.beta.to_bits());
        let mut diff = 0u64;
        for r in r0..NX {
            // Row r: A's unit entry, and B's (c0 + r - r0) entry, first.
            diff |= (a[r][r].to_bits() ^ one) | (b[c0 + r - r0][r].to_bits() ^ beta);
            for c in 0..NX {
                diff |= a[c][r].to_bits() & !(((c == r) as u64).wrapping_neg());
            }
            for c in 0..NU {
                diff |= b[c][r].to_bits() & !(((c + r0 == r + c0) as u64).wrapping_neg());
            }
        }
        diff == 0
    }
}

impl<const NX: usize, const NU: usize> Stage<NX, NU> {
    /// All-zero stage (`A = 0`, no cost, no equality).
    pub fn zeros() -> Self {
        Self {
            A: SMatrix::zeros(),
            B: SMatrix::zeros(),
            b: SVector::zeros(),
            Q: SMatrix::zeros(),
            S: SMatrix::zeros(),
            R: SMatrix::zeros(),
            q: SVector::zeros(),
            r: SVector::zeros(),
            eq: StageEqualities::none(),
            semi_implicit: None,
            driven_rows: None,
        }
    }

    /// Number of trailing velocity rows `r` (`NX - n..NX`, at most `NX / 2`) of a semi-implicit
    /// stage that are a velocity driven by one input, `dqd_r+ = dqd_r + beta du_c` (row `r` of `A`
    /// the unit row `e_r`, row `r` of `B` one non-zero entry, checked exactly; the MPC's joints,
    /// `qdd_j = u_j`). The Riccati recursion adds them as single columns instead of running its
    /// products over them when the problem declares them
    /// ([`declare_driven_rows`](Self::declare_driven_rows)):
    /// this search is the check of such declarations in tests. 0 for a dense stage.
    pub fn driven_velocity_rows(&self) -> usize {
        match self.semi_implicit {
            Some(_) => NX - driven_rows_from(&self.A.data.0, &self.B.data.0, &mut [(0, 0.0); NX]),
            None => 0,
        }
    }

    /// Declare the trailing velocity rows that are driven by one input (see
    /// [`DrivenVelocityRows`]), once `A` and `B` are written: the declaration is kept only if it
    /// holds exactly in `A`, `B` (otherwise, or with `None`, the recursion treats no row as
    /// driven, which is always correct). Returns whether it was kept. A later change to the rows
    /// must be declared again (debug builds check every declaration in the recursion, so tests
    /// catch a stale one; a release build would use it).
    pub fn declare_driven_rows(&mut self, rows: Option<DrivenVelocityRows>) -> bool {
        self.driven_rows = rows.filter(|d| d.hold_in(self));
        self.driven_rows.is_some()
    }

    /// The declared driven velocity rows ([`declare_driven_rows`](Self::declare_driven_rows)).
    pub fn driven_rows(&self) -> Option<DrivenVelocityRows> {
        self.driven_rows
    }

    /// First non-finite field of this stage, if any (active equality rows only).
    pub fn non_finite_field(&self) -> Option<QpField> {
        let fin = |s: &[f64]| s.iter().all(|v| v.is_finite());
        if !(fin(self.A.as_slice()) && fin(self.B.as_slice()) && fin(self.b.as_slice())) {
            return Some(QpField::Dynamics);
        }
        if !(fin(self.Q.as_slice())
            && fin(self.S.as_slice())
            && fin(self.R.as_slice())
            && fin(self.q.as_slice())
            && fin(self.r.as_slice()))
        {
            return Some(QpField::Cost);
        }
        let m = self.eq.n_eq.min(NU);
        let rows_ok = (0..m).all(|i| {
            self.eq.e[i].is_finite()
                && self.eq.C.row(i).iter().all(|v| v.is_finite())
                && self.eq.D.row(i).iter().all(|v| v.is_finite())
        });
        if !rows_ok {
            return Some(QpField::Equalities);
        }
        None
    }
}

/// First row `vd` (`NX / 2 <= vd <= NX`) of the trailing driven velocity rows of column-major
/// `a`, `b` (see [`Stage::driven_velocity_rows`]); `drive[r] = (c, beta)` for the rows `vd..`.
#[inline(always)]
pub(crate) fn driven_rows_from<const NX: usize, const NU: usize>(
    a: &[[f64; NX]; NX],
    b: &[[f64; NX]; NU],
    drive: &mut [(usize, f64); NX],
) -> usize {
    let mut vd = NX;
    while vd > NX / 2 {
        let r = vd - 1;
        if (0..NX).any(|c| a[c][r] != if c == r { 1.0 } else { 0.0 }) {
            break;
        }
        let Some(c) = (0..NU).find(|&c| b[c][r] != 0.0) else { break };
        if ((c + 1)..NU).any(|c2| b[c2][r] != 0.0) {
            break;
        }
        drive[r] = (c, b[c][r]);
        vd = r;
    }
    vd
}

/// One SQP iteration's QP over the horizon `N = stages.len()`.
#[allow(non_snake_case)]
#[derive(Clone, Debug, PartialEq)]
pub struct OcpQp<const NX: usize, const NU: usize> {
    /// Given initial state deviation `dx_0`.
    pub dx0: SVector<f64, NX>,
    /// Stages `k = 0..N-1`.
    pub stages: Vec<Stage<NX, NU>>,
    /// Terminal Hessian `Q_N` (symmetric).
    pub Q_N: SMatrix<f64, NX, NX>,
    /// Terminal gradient `q_N`.
    pub q_N: SVector<f64, NX>,
}

impl<const NX: usize, const NU: usize> OcpQp<NX, NU> {
    /// All-zero QP of horizon `n` (allocates once; refill the fields in place).
    pub fn zeros(n: usize) -> Self {
        Self {
            dx0: SVector::zeros(),
            stages: (0..n).map(|_| Stage::zeros()).collect(),
            Q_N: SMatrix::zeros(),
            q_N: SVector::zeros(),
        }
    }

    /// Horizon length `N` (number of stages with an input).
    pub fn horizon(&self) -> usize {
        self.stages.len()
    }

    /// Structural checks that are cheap (`n_eq <= NU` at every stage).
    pub fn check_dimensions(&self) -> Result<(), QpError> {
        for (k, st) in self.stages.iter().enumerate() {
            if st.eq.n_eq > NU {
                return Err(QpError::TooManyEqualities { stage: k, n_eq: st.eq.n_eq, nu: NU });
            }
        }
        Ok(())
    }

    /// Scan all data for NaN/infinity and report the first occurrence.
    ///
    /// This reads every number of the QP (about 1 MB at `N = 134`); the Riccati
    /// solver calls it only after a failure, to tell bad data from an indefinite
    /// Hessian.
    pub fn check_finite(&self) -> Result<(), QpError> {
        if !self.dx0.iter().all(|v| v.is_finite()) {
            return Err(QpError::NonFinite { stage: 0, field: QpField::InitialState });
        }
        check_finite_stages(0, &self.stages, Some((&self.Q_N, &self.q_N)), self.horizon())
    }

    /// Objective value `J(dx, du)` of a candidate trajectory (no constraint check).
    pub fn objective(&self, dx: &[SVector<f64, NX>], du: &[SVector<f64, NU>]) -> f64 {
        let mut j = 0.0;
        for (k, st) in self.stages.iter().enumerate() {
            let (x, u) = (&dx[k], &du[k]);
            j += 0.5 * x.dot(&(st.Q * x)) + u.dot(&(st.S * x)) + 0.5 * u.dot(&(st.R * u)) + st.q.dot(x) + st.r.dot(u);
        }
        let x = &dx[self.horizon()];
        j + 0.5 * x.dot(&(self.Q_N * x)) + self.q_N.dot(x)
    }
}

/// The first non-finite datum of stages `lo..lo + stages.len()` and, when given, of the terminal
/// cost (reported at stage `n`), as [`OcpQp::check_finite`] reports it for a whole QP.
#[allow(non_snake_case)]
pub(crate) fn check_finite_stages<const NX: usize, const NU: usize>(
    lo: usize,
    stages: &[Stage<NX, NU>],
    terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
    n: usize,
) -> Result<(), QpError> {
    for (i, st) in stages.iter().enumerate() {
        if let Some(field) = st.non_finite_field() {
            return Err(QpError::NonFinite { stage: lo + i, field });
        }
    }
    if let Some((Q_N, q_N)) = terminal {
        if !(Q_N.iter().all(|v| v.is_finite()) && q_N.iter().all(|v| v.is_finite())) {
            return Err(QpError::NonFinite { stage: n, field: QpField::Cost });
        }
    }
    Ok(())
}
