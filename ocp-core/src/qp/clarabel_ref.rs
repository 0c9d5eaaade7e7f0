//! The same QP as one sparse conic problem for Clarabel: the reference for the
//! Riccati solver and the MPC's "hard-constrained" solver option (stage
//! inequalities and friction cones enforced exactly).
//!
//! Variables are stacked as `z = [dx_0; du_0; dx_1; du_1; ...; dx_N]`. Rows, in
//! order: the initial condition and the dynamics and stage equalities
//! (`ZeroCone`), the inequalities `G_k dx + H_k du <= h_k` (`NonnegativeCone`),
//! then one `SecondOrderCone(2)` per friction cone.

use super::error::{QpError, QpField};
use super::problem::OcpQp;
use super::solution::QpSolution;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};

/// Friction cone on an input pair: `|u_t + du[i_t]| <= mu (u_n + du[i_n])`,
/// where `u_t`, `u_n` are the current (linearization-point) tangential and
/// normal forces.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrictionCone {
    /// Index of the tangential force in `du`.
    pub i_t: usize,
    /// Index of the normal force in `du`.
    pub i_n: usize,
    /// Friction coefficient `mu >= 0`.
    pub mu: f64,
    /// Nominal tangential force.
    pub u_t: f64,
    /// Nominal normal force.
    pub u_n: f64,
}

/// Hard constraints of one stage `k < N` (Clarabel path only).
#[allow(non_snake_case)]
#[derive(Clone, Debug, PartialEq)]
pub struct StageHardConstraints<const NX: usize, const NU: usize> {
    /// `G_k` (`n_in x NX`) of `G_k dx + H_k du <= h_k`.
    pub G: DMatrix<f64>,
    /// `H_k` (`n_in x NU`).
    pub H: DMatrix<f64>,
    /// `h_k` (`n_in`).
    pub h: DVector<f64>,
    /// Friction cones of this stage.
    pub cones: Vec<FrictionCone>,
}

impl<const NX: usize, const NU: usize> StageHardConstraints<NX, NU> {
    /// No constraint.
    pub fn none() -> Self {
        Self { G: DMatrix::zeros(0, NX), H: DMatrix::zeros(0, NU), h: DVector::zeros(0), cones: Vec::new() }
    }

    /// Number of inequality rows.
    pub fn n_ineq(&self) -> usize {
        self.h.len()
    }
}

/// Hard constraints of all stages `0..N`.
#[derive(Clone, Debug, PartialEq)]
pub struct HardConstraints<const NX: usize, const NU: usize> {
    /// One entry per stage.
    pub stages: Vec<StageHardConstraints<NX, NU>>,
}

impl<const NX: usize, const NU: usize> HardConstraints<NX, NU> {
    /// No constraint on any of `n` stages.
    pub fn none(n: usize) -> Self {
        Self { stages: (0..n).map(|_| StageHardConstraints::none()).collect() }
    }
}

/// Clarabel settings used by [`solve_clarabel`].
#[derive(Clone, Debug, PartialEq)]
pub struct ClarabelOptions {
    /// `tol_gap_abs = tol_gap_rel = tol_feas = tol_ktratio`.
    pub tol: f64,
    /// Iteration limit.
    pub max_iter: u32,
    /// Accept Clarabel's `AlmostSolved` (reduced accuracy) status.
    pub accept_almost_solved: bool,
    /// Print Clarabel's log.
    pub verbose: bool,
}

impl Default for ClarabelOptions {
    /// Clarabel's usual accuracy (`1e-8`), for the MPC's hard-constrained option.
    fn default() -> Self {
        Self { tol: 1e-8, max_iter: 200, accept_almost_solved: false, verbose: false }
    }
}

impl ClarabelOptions {
    /// Reference accuracy (`1e-12`), to check the Riccati solver against.
    pub fn tight() -> Self {
        Self { tol: 1e-12, ..Self::default() }
    }
}

/// Clarabel's solution in per-stage form, with the duals of the hard constraints.
#[derive(Clone, Debug)]
pub struct ClarabelSolution<const NX: usize, const NU: usize> {
    /// Primal-dual solution (same signs as the Riccati solver's).
    pub sol: QpSolution<NX, NU>,
    /// Multipliers `>= 0` of `G_k dx + H_k du <= h_k`, per stage.
    pub ineq_dual: Vec<DVector<f64>>,
    /// Dual of each friction cone `(z_n, z_t)` (in the second-order cone), per stage.
    pub cone_dual: Vec<Vec<[f64; 2]>>,
    /// Optimal objective value.
    pub objective: f64,
    /// Clarabel's termination status (`Solved`, or `AlmostSolved` if accepted).
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's solve time in seconds (setup excluded).
    pub solve_time: f64,
}

/// Triplet lists of a sparse matrix under construction.
#[derive(Default)]
struct Triplets {
    i: Vec<usize>,
    j: Vec<usize>,
    v: Vec<f64>,
}

impl Triplets {
    fn push(&mut self, i: usize, j: usize, v: f64) {
        if v != 0.0 {
            self.i.push(i);
            self.j.push(j);
            self.v.push(v);
        }
    }
    fn into_csc(self, m: usize, n: usize) -> CscMatrix<f64> {
        CscMatrix::new_from_triplets(m, n, self.i, self.j, self.v)
    }
}

fn check_hard<const NX: usize, const NU: usize>(n: usize, hard: &HardConstraints<NX, NU>) -> Result<(), QpError> {
    let dim = |what, expected, found| {
        if expected == found {
            Ok(())
        } else {
            Err(QpError::DimensionMismatch { what, expected, found })
        }
    };
    dim("hard-constraint stages", n, hard.stages.len())?;
    for (k, hs) in hard.stages.iter().enumerate() {
        let m = hs.h.len();
        dim("rows of G_k", m, hs.G.nrows())?;
        dim("rows of H_k", m, hs.H.nrows())?;
        dim("columns of G_k", NX, hs.G.ncols())?;
        dim("columns of H_k", NU, hs.H.ncols())?;
        for c in &hs.cones {
            let top = c.i_t.max(c.i_n);
            if top >= NU || c.i_t == c.i_n {
                return Err(QpError::DimensionMismatch {
                    what: "friction-cone input indices (distinct, < nu): largest allowed",
                    expected: NU - 1,
                    found: top,
                });
            }
        }
        let fin = hs.G.iter().chain(hs.H.iter()).chain(hs.h.iter()).all(|v| v.is_finite())
            && hs.cones.iter().all(|c| c.mu.is_finite() && c.mu >= 0.0 && c.u_t.is_finite() && c.u_n.is_finite());
        if !fin {
            return Err(QpError::NonFinite { stage: k, field: QpField::HardConstraints });
        }
    }
    Ok(())
}

/// Solve `qp` (plus `hard`, if given) with Clarabel and return the solution in
/// per-stage form. Allocates; meant as reference and for the hard-constrained
/// MPC option, not for the fast loop.
///
/// Errors: [`QpError::NonFinite`] / [`QpError::DimensionMismatch`] /
/// [`QpError::TooManyEqualities`] for bad input, [`QpError::Clarabel`] if the
/// status is not `Solved` (or `AlmostSolved` when accepted).
pub fn solve_clarabel<const NX: usize, const NU: usize>(
    qp: &OcpQp<NX, NU>,
    hard: Option<&HardConstraints<NX, NU>>,
    opts: &ClarabelOptions,
) -> Result<ClarabelSolution<NX, NU>, QpError> {
    let n = qp.horizon();
    qp.check_dimensions()?;
    qp.check_finite()?;
    if let Some(h) = hard {
        check_hard(n, h)?;
    }
    let ns = NX + NU;
    let nvar = n * ns + NX;
    let ix = |k: usize| k * ns;
    let iu = |k: usize| k * ns + NX;

    // Cost.
    let mut pt = Triplets::default();
    let mut q = vec![0.0; nvar];
    for (k, st) in qp.stages.iter().enumerate() {
        let (ox, ou) = (ix(k), iu(k));
        for j in 0..NX {
            for i in 0..=j {
                pt.push(ox + i, ox + j, 0.5 * (st.Q[(i, j)] + st.Q[(j, i)]));
            }
            q[ox + j] = st.q[j];
        }
        for j in 0..NU {
            for i in 0..NX {
                pt.push(ox + i, ou + j, st.S[(j, i)]);
            }
            for i in 0..=j {
                pt.push(ou + i, ou + j, 0.5 * (st.R[(i, j)] + st.R[(j, i)]));
            }
            q[ou + j] = st.r[j];
        }
    }
    let oxn = ix(n);
    for j in 0..NX {
        for i in 0..=j {
            pt.push(oxn + i, oxn + j, 0.5 * (qp.Q_N[(i, j)] + qp.Q_N[(j, i)]));
        }
        q[oxn + j] = qp.q_N[j];
    }

    // Constraints.
    let mut at = Triplets::default();
    let mut b = Vec::new();
    let mut row = 0usize;
    // Row offsets of lambda_0, lambda_{k+1}, nu_k.
    let mut dyn_rows = Vec::with_capacity(n + 1);
    let mut eq_rows = Vec::with_capacity(n);
    dyn_rows.push(row);
    for i in 0..NX {
        at.push(row + i, ix(0) + i, 1.0);
        b.push(qp.dx0[i]);
    }
    row += NX;
    for (k, st) in qp.stages.iter().enumerate() {
        dyn_rows.push(row);
        for i in 0..NX {
            at.push(row + i, ix(k + 1) + i, 1.0);
            for j in 0..NX {
                at.push(row + i, ix(k) + j, -st.A[(i, j)]);
            }
            for j in 0..NU {
                at.push(row + i, iu(k) + j, -st.B[(i, j)]);
            }
            b.push(st.b[i]);
        }
        row += NX;
        eq_rows.push(row);
        for i in 0..st.eq.n_eq {
            for j in 0..NX {
                at.push(row + i, ix(k) + j, st.eq.C[(i, j)]);
            }
            for j in 0..NU {
                at.push(row + i, iu(k) + j, st.eq.D[(i, j)]);
            }
            b.push(-st.eq.e[i]);
        }
        row += st.eq.n_eq;
    }
    let n_zero = row;
    let mut cones = vec![SupportedConeT::ZeroConeT(n_zero)];
    let mut ineq_rows = Vec::with_capacity(n);
    let mut cone_rows = Vec::with_capacity(n);
    if let Some(hard) = hard {
        for (k, hs) in hard.stages.iter().enumerate() {
            ineq_rows.push(row);
            for i in 0..hs.n_ineq() {
                for j in 0..NX {
                    at.push(row + i, ix(k) + j, hs.G[(i, j)]);
                }
                for j in 0..NU {
                    at.push(row + i, iu(k) + j, hs.H[(i, j)]);
                }
                b.push(hs.h[i]);
            }
            row += hs.n_ineq();
        }
        if row > n_zero {
            cones.push(SupportedConeT::NonnegativeConeT(row - n_zero));
        }
        for (k, hs) in hard.stages.iter().enumerate() {
            cone_rows.push(row);
            for c in &hs.cones {
                // s = (mu (u_n + du_n), u_t + du_t) = b - A z.
                at.push(row, iu(k) + c.i_n, -c.mu);
                b.push(c.mu * c.u_n);
                at.push(row + 1, iu(k) + c.i_t, -1.0);
                b.push(c.u_t);
                cones.push(SupportedConeT::SecondOrderConeT(2));
                row += 2;
            }
        }
    }
    let pm = pt.into_csc(nvar, nvar);
    let am = at.into_csc(row, nvar);

    let settings = DefaultSettingsBuilder::default()
        .verbose(opts.verbose)
        .max_iter(opts.max_iter)
        .tol_gap_abs(opts.tol)
        .tol_gap_rel(opts.tol)
        .tol_feas(opts.tol)
        .tol_ktratio(opts.tol.max(1e-12))
        .build()
        .map_err(|e| QpError::Clarabel { status: format!("settings: {e}") })?;
    let mut solver = DefaultSolver::new(&pm, &q, &am, &b, &cones, settings)
        .map_err(|e| QpError::Clarabel { status: format!("setup: {e}") })?;
    solver.solve();
    let res = &solver.solution;
    let ok =
        res.status == SolverStatus::Solved || (opts.accept_almost_solved && res.status == SolverStatus::AlmostSolved);
    if !ok {
        return Err(QpError::Clarabel { status: format!("{:?}", res.status) });
    }

    let (x, y) = (&res.x, &res.z);
    let mut sol = QpSolution::<NX, NU>::zeros(n);
    for k in 0..=n {
        for i in 0..NX {
            sol.dx[k][i] = x[ix(k) + i];
            sol.lambda[k][i] = -y[dyn_rows[k] + i];
        }
    }
    for (k, st) in qp.stages.iter().enumerate() {
        for i in 0..NU {
            sol.du[k][i] = x[iu(k) + i];
        }
        for i in 0..st.eq.n_eq {
            sol.nu[k][i] = y[eq_rows[k] + i];
        }
    }
    let mut ineq_dual = Vec::new();
    let mut cone_dual = Vec::new();
    if let Some(hard) = hard {
        for (k, hs) in hard.stages.iter().enumerate() {
            let r0 = ineq_rows[k];
            ineq_dual.push(DVector::from_fn(hs.n_ineq(), |i, _| y[r0 + i]));
            let c0 = cone_rows[k];
            cone_dual.push((0..hs.cones.len()).map(|c| [y[c0 + 2 * c], y[c0 + 2 * c + 1]]).collect());
        }
    }
    Ok(ClarabelSolution {
        sol,
        ineq_dual,
        cone_dual,
        objective: res.obj_val,
        status: res.status,
        iterations: res.iterations,
        solve_time: res.solve_time,
    })
}
