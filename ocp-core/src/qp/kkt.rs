//! KKT residual of a candidate primal-dual solution of an [`OcpQp`] (equality
//! part only), used to certify solver output in tests and debug builds.

use super::problem::OcpQp;
use super::solution::QpSolution;
use nalgebra::SVector;

/// Infinity norms of the KKT residual blocks (signs as in [`crate::qp`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct KktResidual {
    /// Stationarity w.r.t. `dx_k` (incl. the terminal stage) and `du_k`.
    pub stationarity: f64,
    /// Initial condition and dynamics `dx_{k+1} - A_k dx_k - B_k du_k - b_k`.
    pub dynamics: f64,
    /// Stage equalities `C_k dx_k + D_k du_k + e_k`.
    pub equalities: f64,
}

impl KktResidual {
    /// Largest of the three blocks.
    pub fn max(&self) -> f64 {
        self.stationarity.max(self.dynamics).max(self.equalities)
    }
}

/// KKT residual of `sol` for `qp` (inequalities and cones are not included).
pub fn kkt_residual<const NX: usize, const NU: usize>(qp: &OcpQp<NX, NU>, sol: &QpSolution<NX, NU>) -> KktResidual {
    let n = qp.horizon();
    let mut res = KktResidual { dynamics: (sol.dx[0] - qp.dx0).amax(), ..Default::default() };
    for (k, st) in qp.stages.iter().enumerate() {
        let (x, u, l, l1) = (&sol.dx[k], &sol.du[k], &sol.lambda[k], &sol.lambda[k + 1]);
        let m = st.eq.n_eq.min(NU);
        let mut nu = SVector::<f64, NU>::zeros();
        nu.rows_mut(0, m).copy_from(&sol.nu[k].rows(0, m));
        let c = st.eq.C.rows(0, m);
        let d = st.eq.D.rows(0, m);
        let rx = st.Q * x + st.S.transpose() * u + st.q + st.A.transpose() * l1 - l + c.transpose() * nu.rows(0, m);
        let ru = st.S * x + st.R * u + st.r + st.B.transpose() * l1 + d.transpose() * nu.rows(0, m);
        let rd = sol.dx[k + 1] - st.A * x - st.B * u - st.b;
        res.stationarity = res.stationarity.max(rx.amax()).max(ru.amax());
        res.dynamics = res.dynamics.max(rd.amax());
        if m > 0 {
            let re = c * x + d * u + st.eq.e.rows(0, m);
            res.equalities = res.equalities.max(re.amax());
        }
    }
    let rn = qp.Q_N * sol.dx[n] + qp.q_N - sol.lambda[n];
    res.stationarity = res.stationarity.max(rn.amax());
    res
}
