//! Contact dynamics of the point feet: eqs. 2-3 solved together (constrained forward dynamics)
//! for any set of feet on the ground, with Baumgarte stabilization of the contact constraint, and
//! the impact map of eqs. 6-8 for any set of feet that are (or come) in contact.

use crate::dynamics::{crba, rnea_with};
use crate::kinematics::{contact_jacobian, contact_jacobian_dot_times_v, forward_kinematics};
use crate::linalg;
use crate::model::{Model, MAX_NQ, NB};
use crate::real::Real;

/// Feet in contact.
pub type ContactSet = [bool; 2];

/// Result of the constrained forward dynamics.
#[derive(Clone, Copy, Debug)]
pub struct ContactDynamics<const NQ: usize = 7> {
    /// Generalized acceleration.
    pub qdd: [f64; NQ],
    /// Contact forces (fx0, fz0, fx1, fz1), zero for feet not in contact.
    pub lambda: [f64; 4],
}

/// Size of the KKT systems: the coordinates and the four contact force components.
pub(crate) const KKT_CAPACITY: usize = MAX_NQ + 4;

/// The leading `N x N` block of a KKT matrix (for code of one fixed size that keeps its own
/// factorization, `N = kkt_size(NQ)`).
#[inline(always)]
pub(crate) fn kkt_leading<T: Copy, const N: usize>(a: &[[T; KKT_CAPACITY]; KKT_CAPACITY]) -> [[T; N]; N] {
    core::array::from_fn(|r| core::array::from_fn(|c| a[r][c]))
}

/// Rows of the contact KKT system for `nq` coordinates.
#[inline(always)]
pub(crate) const fn kkt_size(nq: usize) -> usize {
    nq + 4
}

/// The KKT matrix `[D -J^T; J 0]` over the feet in `contact`; the rows of the feet not in
/// contact are replaced by `lambda = 0`.
pub(crate) fn kkt_matrix<T: Real, const NQ: usize>(
    d: &[[T; NQ]; NQ],
    jc: &[[T; NQ]; 4],
    contact: ContactSet,
) -> [[T; KKT_CAPACITY]; KKT_CAPACITY] {
    let mut a = [[T::zero(); KKT_CAPACITY]; KKT_CAPACITY];
    for r in 0..NQ {
        a[r][..NQ].copy_from_slice(&d[r]);
    }
    for (row, jrow) in jc.iter().enumerate() {
        let k = NQ + row;
        if contact[row / 2] {
            for col in 0..NQ {
                a[col][k] = -jrow[col];
                a[k][col] = jrow[col];
            }
        } else {
            a[k][k] = T::cst(1.0);
        }
    }
    a
}

/// The KKT system `[D -J^T; J 0] [y; lambda] = [rhs; c]` over the feet in `contact` (see
/// [`kkt_matrix`]; `c` is not read for the feet not in contact).
fn solve_kkt<T: Real, const NQ: usize>(
    d: &[[T; NQ]; NQ],
    jc: &[[T; NQ]; 4],
    rhs: &[T; NQ],
    c: &[T; 4],
    contact: ContactSet,
) -> Option<([T; NQ], [T; 4])> {
    let s = linalg::solve_leading(kkt_matrix(d, jc, contact), kkt_rhs(rhs, c, contact), kkt_size(NQ))?;
    Some((core::array::from_fn(|i| s[i]), core::array::from_fn(|i| s[NQ + i])))
}

/// The right-hand side `[rhs; c]` of a KKT system, zero in the rows of the feet not in contact.
#[inline]
pub(crate) fn kkt_rhs<T: Real, const NQ: usize>(rhs: &[T; NQ], c: &[T; 4], contact: ContactSet) -> [T; KKT_CAPACITY] {
    let mut b = [T::zero(); KKT_CAPACITY];
    b[..NQ].copy_from_slice(rhs);
    for row in 0..4 {
        if contact[row / 2] {
            b[NQ + row] = c[row];
        }
    }
    b
}

/// Eqs. 2-3 with the feet in `contact` held: `D qdd + h = B tau + J^T lambda`,
/// `J qdd + Jdot qd = -kd J qd - kp (p - anchor)` (Baumgarte; `kp = kd = 0` gives eq. 3 exactly).
/// `None` if the system is singular or the data are not finite.
#[allow(clippy::too_many_arguments)]
pub fn constrained_forward_dynamics<const NQ: usize, const NJ: usize>(
    model: &Model,
    q: &[f64; NQ],
    qd: &[f64; NQ],
    tau: &[f64; NJ],
    contact: ContactSet,
    anchors: &[[f64; 2]; 2],
    kp: f64,
    kd: f64,
) -> Option<ContactDynamics<NQ>> {
    const { assert!(NQ == NB + NJ) };
    let kin = forward_kinematics(model, q);
    let d = crba(model, &kin);
    let h = rnea_with(model, &kin, qd, &[0.0; NQ], true);
    let jc = contact_jacobian(model, &kin);
    let jdqd = contact_jacobian_dot_times_v(model, &kin, qd);
    let mut rhs = [0.0; NQ];
    for k in 0..NQ {
        rhs[k] = -h[k] + if k >= NB { tau[k - NB] } else { 0.0 };
    }
    let mut c = [0.0; 4];
    for r in 0..4 {
        let (f, ax) = (r / 2, r % 2);
        let v: f64 = (0..NQ).map(|k| jc[r][k] * qd[k]).sum();
        let p = kin.feet[f][ax] + kin.base[ax];
        c[r] = -jdqd[r] - kd * v - kp * (p - anchors[f][ax]);
    }
    let (qdd, lambda) = solve_kkt(&d, &jc, &rhs, &c, contact)?;
    Some(ContactDynamics { qdd, lambda })
}

/// Eqs. 6-8 for the feet in `contact` after the impact (plastic, no slip): `D (qd+ - qd-) = J^T F`,
/// `J qd+ = 0`. Returns `(qd+, F)` with `F = (F_x0, F_z0, F_x1, F_z1)`, zero for feet not in
/// `contact`. Generic, so that derivatives come from the same code.
pub fn impact<T: Real, const NQ: usize>(
    model: &Model,
    q: &[T; NQ],
    qd_minus: &[T; NQ],
    contact: ContactSet,
) -> Option<([T; NQ], [T; 4])> {
    let kin = forward_kinematics(model, q);
    let d = crba(model, &kin);
    let jc = contact_jacobian(model, &kin);
    let mut rhs = [T::zero(); NQ];
    for r in 0..NQ {
        for c in 0..NQ {
            rhs[r] += d[r][c] * qd_minus[c];
        }
    }
    solve_kkt(&d, &jc, &rhs, &[T::zero(); 4], contact)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::joint_torques;
    use crate::impact::impact_map;
    use crate::model::{NJ, NQ};
    use crate::sampling::{random_state, Rng};

    #[test]
    fn contact_dynamics_invert_eq14_and_impact_matches_the_single_foot_map() {
        let m = Model::amber3m();
        let mut rng = Rng::new(4);
        for _ in 0..50 {
            let x = random_state(&m, &mut rng);
            let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
            let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
            let tau = [10.0, -5.0, 3.0, 8.0];
            let anchors = [[0.0; 2]; 2];
            let cd = constrained_forward_dynamics(&m, &q, &qd, &tau, [true, false], &anchors, 0.0, 0.0).unwrap();
            assert_eq!(cd.lambda[2], 0.0);
            // eq. 14 with the resulting (qdd_j, lambda) gives back tau.
            let mut u = [0.0; 8];
            u[..4].copy_from_slice(&cd.qdd[NB..]);
            u[4..].copy_from_slice(&cd.lambda);
            let (t, qdd) = joint_torques(&m, &x, &u);
            for j in 0..NJ {
                assert!((t[j] - tau[j]).abs() < 1e-8, "{t:?}");
            }
            for i in 0..NQ {
                assert!((qdd[i] - cd.qdd[i]).abs() < 1e-8);
            }
            let (qp, f) = impact(&m, &q, &qd, [false, true]).unwrap();
            let single = impact_map(&m, &q, &qd, 1).unwrap();
            for i in 0..NQ {
                assert!((qp[i] - single.qd_plus[i]).abs() < 1e-10);
            }
            assert!((f[2] - single.impulse[0]).abs() < 1e-8 && f[0] == 0.0);
        }
    }
}
