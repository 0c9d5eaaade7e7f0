//! The primal-dual solution of the QP in per-stage form (shared by both solvers).

use nalgebra::SVector;

/// Primal-dual solution of an [`OcpQp`](super::OcpQp) of horizon `N`.
///
/// Multiplier signs follow the Lagrangian documented in [`crate::qp`]; in
/// particular `lambda_k = P_k dx_k + p_k`.
#[derive(Clone, Debug, PartialEq)]
pub struct QpSolution<const NX: usize, const NU: usize> {
    /// State deviations `dx_0..dx_N` (`N + 1` entries).
    pub dx: Vec<SVector<f64, NX>>,
    /// Input deviations `du_0..du_{N-1}` (`N` entries).
    pub du: Vec<SVector<f64, NU>>,
    /// Costates `lambda_0..lambda_N` (`N + 1` entries): `lambda_0` belongs to the
    /// initial-state constraint, `lambda_{k+1}` to the dynamics of stage `k`.
    pub lambda: Vec<SVector<f64, NX>>,
    /// Stage equality multipliers `nu_k` (`N` entries; the first `n_eq,k`
    /// components are meaningful, the rest are zero).
    pub nu: Vec<SVector<f64, NU>>,
}

impl<const NX: usize, const NU: usize> QpSolution<NX, NU> {
    /// Zero solution for horizon `n` (allocates once).
    pub fn zeros(n: usize) -> Self {
        Self {
            dx: vec![SVector::zeros(); n + 1],
            du: vec![SVector::zeros(); n],
            lambda: vec![SVector::zeros(); n + 1],
            nu: vec![SVector::zeros(); n],
        }
    }

    /// Horizon length `N`.
    pub fn horizon(&self) -> usize {
        self.du.len()
    }

    /// Largest relative difference to another solution, per block
    /// `(primal, costates, equality multipliers)`, each as
    /// `max_k |a_k - b_k|_inf / max(1, max_k |b_k|_inf)`.
    pub fn rel_diff(&self, other: &Self) -> (f64, f64, f64) {
        fn block<const M: usize>(a: &[SVector<f64, M>], b: &[SVector<f64, M>]) -> (f64, f64) {
            let mut d: f64 = 0.0;
            let mut s: f64 = 0.0;
            for (x, y) in a.iter().zip(b) {
                d = d.max((x - y).amax());
                s = s.max(y.amax());
            }
            (d, s)
        }
        let (dx, sx) = block(&self.dx, &other.dx);
        let (du, su) = block(&self.du, &other.du);
        let (dl, sl) = block(&self.lambda, &other.lambda);
        let (dn, sn) = block(&self.nu, &other.nu);
        (dx.max(du) / sx.max(su).max(1.0), dl / sl.max(1.0), dn / sn.max(1.0))
    }
}
