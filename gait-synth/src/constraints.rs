//! The residual functions of the gait NLP, each written once, generic over [`Real`], on the small
//! local vector of the decision variables it depends on (gathered by [`crate::nlp`]). Values come
//! from the `f64` instance, exact Jacobian blocks from [`models::Dual`].
//!
//! Conventions: in the optimised step leg [`STANCE`] (0) is in stance, its foot pinned near the
//! origin, and leg [`SWING`] (1) swings; the step ends when the swing foot touches the ground. The
//! phase variable is `theta(q) = x_hip - x_stance_foot` (the base point is the hip axis), normalised
//! `s = (theta - theta_minus) / (theta_plus - theta_minus)`.
//!
//! Every residual is generic over the coordinate count `NQ = 3 + 2 n` (n joints per leg) and, where
//! its size depends on it, its row count (checked at compile time); the local vectors' offsets are
//! the functions below of `NQ` (the constants are those of the two-joint class, `NQ` = 7).

use models::dynamics::rnea_with;
use models::impact::impact_map;
use models::kinematics::{
    foot_acceleration, foot_jacobian, foot_velocity, forward_accelerations, forward_kinematics, forward_velocities,
};
use models::{bezier, Model, Real, NB, NQ};

/// The stance leg of the optimised step.
pub const STANCE: usize = 0;
/// The swing leg of the optimised step.
pub const SWING: usize = 1;

/// Per-point variable block of `nq` coordinates: `q (nq), qd (nq), qdd (nq), tau (nq - 3),
/// lambda (2)` (stance-foot force, world x and z).
pub const fn nz(nq: usize) -> usize {
    3 * nq + (nq - NB) + 2
}
/// Offset of `qd` in a point block of `nq` coordinates.
pub const fn oqd(nq: usize) -> usize {
    nq
}
/// Offset of `qdd`.
pub const fn oqdd(nq: usize) -> usize {
    2 * nq
}
/// Offset of the torques.
pub const fn otau(nq: usize) -> usize {
    3 * nq
}
/// Offset of the stance-foot contact force.
pub const fn olam(nq: usize) -> usize {
    3 * nq + (nq - NB)
}
/// Rows of [`point_residual`]: eq. 2 (nq), stance-foot acceleration (2), swing height, friction (2).
pub const fn point_rows(nq: usize) -> usize {
    nq + 5
}
/// Rows of [`boundary_residual`].
pub const fn boundary_rows(nq: usize) -> usize {
    2 * nq + 9
}
/// Width of the local vector of [`boundary_residual`]: `[q0, qd0, qN, qdN, theta_minus, theta_plus, T]`.
pub const fn boundary_width(nq: usize) -> usize {
    4 * nq + 3
}

/// [`nz`] of the two-joint class: 27.
pub const NZ: usize = nz(NQ);
/// Offset of `q` in a point block.
pub const OQ: usize = 0;
/// [`oqd`] of the two-joint class.
pub const OQD: usize = oqd(NQ);
/// [`oqdd`] of the two-joint class.
pub const OQDD: usize = oqdd(NQ);
/// [`otau`] of the two-joint class.
pub const OTAU: usize = otau(NQ);
/// [`olam`] of the two-joint class.
pub const OLAM: usize = olam(NQ);
/// [`point_rows`] of the two-joint class: 12.
pub const POINT_ROWS: usize = point_rows(NQ);
/// [`boundary_rows`] of the two-joint class: 23.
pub const BOUNDARY_ROWS: usize = boundary_rows(NQ);

#[inline]
fn arr<T: Real, const N: usize>(z: &[T], off: usize) -> [T; N] {
    core::array::from_fn(|i| z[off + i])
}

/// The phase variable `theta(q) = x_hip - x_stance_foot` (depends on pitch and the stance leg only).
#[inline]
pub fn theta<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ]) -> T {
    let kin = forward_kinematics(model, q);
    -kin.feet[STANCE][0]
}

/// Local point residual on `z = [q, qd, qdd, tau, lambda]` ([`nz`]): rows 0..NQ eq. 2 `D qdd + h -
/// B tau - J_st^T lambda`; NQ, NQ + 1 stance-foot acceleration (eq. 3); NQ + 2 swing-foot height
/// (world z); NQ + 3, NQ + 4 the friction cone `mu f_z -+ f_x >= 0`.
pub fn point_residual<T: Real, const NQ: usize, const R: usize>(model: &Model, mu: f64, z: &[T]) -> [T; R] {
    const { assert!(R == point_rows(NQ)) };
    let q = arr::<T, NQ>(z, OQ);
    let qd = arr::<T, NQ>(z, oqd(NQ));
    let qdd = arr::<T, NQ>(z, oqdd(NQ));
    let (lx, lz) = (z[olam(NQ)], z[olam(NQ) + 1]);
    let kin = forward_kinematics(model, &q);
    let id = rnea_with(model, &kin, &qd, &qdd, true);
    let j = foot_jacobian(model, &kin, STANCE);
    let mut r = [T::zero(); R];
    for k in 0..NQ {
        let mut v = id[k] - j[0][k] * lx - j[1][k] * lz;
        if k >= NB {
            v -= z[otau(NQ) + k - NB];
        }
        r[k] = v;
    }
    let vel = forward_velocities(model, &kin, &qd);
    let acc = forward_accelerations(model, &kin, &vel, &qd, &qdd, [T::zero(); 3]);
    let a = foot_acceleration(model, &kin, &vel, &acc, STANCE);
    r[NQ] = a[0];
    r[NQ + 1] = a[1];
    r[NQ + 2] = kin.feet[SWING][1] + q[1];
    r[NQ + 3] = lz * mu - lx;
    r[NQ + 4] = lz * mu + lx;
    r
}

/// Virtual constraints `y = q_j - B_j(s(q))` at one point, on `v = [q (NQ), theta_minus,
/// theta_plus, alpha (NJ (M + 1))]`, coefficients joint-major.
pub fn virtual_residual<T: Real, const NQ: usize, const NJ: usize>(model: &Model, degree: usize, v: &[T]) -> [T; NJ] {
    const { assert!(NQ == NB + NJ) };
    let q = arr::<T, NQ>(v, 0);
    let (tm, tp) = (v[NQ], v[NQ + 1]);
    let s = (theta(model, &q) - tm) / (tp - tm);
    let m1 = degree + 1;
    let a0 = NQ + 2;
    core::array::from_fn(|j| q[NB + j] - bezier::value(&v[a0 + j * m1..a0 + (j + 1) * m1], s))
}

/// Output rates `dy/dt = qd_j - B_j'(s) theta_dot / (theta_plus - theta_minus)` at one point, on
/// `v = [q (NQ), qd (NQ), theta_minus, theta_plus, alpha]`.
pub fn output_rate_residual<T: Real, const NQ: usize, const NJ: usize>(
    model: &Model,
    degree: usize,
    v: &[T],
) -> [T; NJ] {
    const { assert!(NQ == NB + NJ) };
    let q = arr::<T, NQ>(v, 0);
    let qd = arr::<T, NQ>(v, NQ);
    let (tm, tp) = (v[2 * NQ], v[2 * NQ + 1]);
    let kin = forward_kinematics(model, &q);
    let vel = forward_velocities(model, &kin, &qd);
    let vf = foot_velocity(model, &kin, &vel, STANCE);
    let th = -kin.feet[STANCE][0];
    let dth = tp - tm;
    let s = (th - tm) / dth;
    let sd = (qd[0] - vf[0]) / dth;
    let m1 = degree + 1;
    let a0 = 2 * NQ + 2;
    core::array::from_fn(|j| qd[NB + j] - bezier::derivative(&v[a0 + j * m1..a0 + (j + 1) * m1], s) * sd)
}

/// The coordinate that relabelling (swapping the legs) puts at coordinate `k` of `NQ`.
#[inline]
pub fn relabelled<const NQ: usize>(k: usize) -> usize {
    let n = (NQ - NB) / 2;
    if k < NB {
        k
    } else if k < NB + n {
        k + n
    } else {
        k - n
    }
}

/// Boundary conditions of the step on `b = [q0, qd0, qN, qdN, theta_minus, theta_plus, T]`
/// ([`boundary_width`]; below `d` = NQ): rows 0..d `q0 = relabel(qN)` shifted back by the step
/// length (swing foot x at touchdown); d..2d `qd0 = relabel(impact(qN, qdN))` (eqs. 6-8); 2d
/// impulse normal component; 2d + 1, 2d + 2 the impulse friction cone; 2d + 3, 2d + 4 `theta(q0) =
/// theta_minus`, `theta(qN) = theta_plus`; 2d + 5 step length `- v T`; 2d + 6 swing-foot height at
/// touchdown; 2d + 7 its vertical velocity; 2d + 8 the vertical velocity of the trailing foot just
/// after impact (lift-off).
pub fn boundary_residual<T: Real, const NQ: usize, const R: usize>(
    model: &Model,
    mu: f64,
    speed: f64,
    b: &[T],
) -> Option<[T; R]> {
    const { assert!(R == boundary_rows(NQ)) };
    let q0 = arr::<T, NQ>(b, 0);
    let qd0 = arr::<T, NQ>(b, NQ);
    let qn = arr::<T, NQ>(b, 2 * NQ);
    let qdn = arr::<T, NQ>(b, 3 * NQ);
    let (tm, tp, t) = (b[4 * NQ], b[4 * NQ + 1], b[4 * NQ + 2]);
    let kin_n = forward_kinematics(model, &qn);
    let vel_n = forward_velocities(model, &kin_n, &qdn);
    let sw_x = kin_n.feet[SWING][0] + qn[0];
    let imp = impact_map(model, &qn, &qdn, SWING)?;
    let mut r = [T::zero(); R];
    // Relabelling swaps the joints of the two legs.
    for k in 0..NQ {
        let target = if k == 0 { qn[0] - sw_x } else { qn[relabelled::<NQ>(k)] };
        r[k] = q0[k] - target;
        r[NQ + k] = qd0[k] - imp.qd_plus[relabelled::<NQ>(k)];
    }
    let (fx, fz) = (imp.impulse[0], imp.impulse[1]);
    let o = 2 * NQ;
    r[o] = fz;
    r[o + 1] = fz * mu - fx;
    r[o + 2] = fz * mu + fx;
    let kin_0 = forward_kinematics(model, &q0);
    r[o + 3] = -kin_0.feet[STANCE][0] - tm;
    r[o + 4] = -kin_n.feet[STANCE][0] - tp;
    r[o + 5] = sw_x - t * speed;
    r[o + 6] = kin_n.feet[SWING][1] + qn[1];
    r[o + 7] = foot_velocity(model, &kin_n, &vel_n, SWING)[1];
    let vel_0 = forward_velocities(model, &kin_0, &qd0);
    r[o + 8] = foot_velocity(model, &kin_0, &vel_0, SWING)[1];
    Some(r)
}

/// Hermite-Simpson collocation of one interval on `c = [a, m, b, T]`, each point `(q, qd, qdd)`
/// (3 NQ): rows 0..NQ Simpson on q, NQ..2 NQ Hermite midpoint on q, 2 NQ..3 NQ Simpson on qd,
/// 3 NQ..4 NQ Hermite midpoint on qd.
pub fn hermite_simpson<T: Real, const NQ: usize, const R: usize>(intervals: usize, c: &[T]) -> [T; R] {
    const { assert!(R == 4 * NQ) };
    let h = c[9 * NQ] * (1.0 / intervals as f64);
    let mut r = [T::zero(); R];
    for k in 0..NQ {
        let (qa, qda, qdda) = (c[k], c[NQ + k], c[2 * NQ + k]);
        let (qm, qdm, qddm) = (c[3 * NQ + k], c[4 * NQ + k], c[5 * NQ + k]);
        let (qb, qdb, qddb) = (c[6 * NQ + k], c[7 * NQ + k], c[8 * NQ + k]);
        r[k] = qb - qa - h * (qda + qdm * 4.0 + qdb) * (1.0 / 6.0);
        r[NQ + k] = qm - (qa + qb) * 0.5 - h * (qda - qdb) * 0.125;
        r[2 * NQ + k] = qdb - qda - h * (qdda + qddm * 4.0 + qddb) * (1.0 / 6.0);
        r[3 * NQ + k] = qdm - (qda + qdb) * 0.5 - h * (qdda - qddb) * 0.125;
    }
    r
}

/// Trapezoidal collocation of one interval on `c = [a, b, T]` (each `(q, qd, qdd)`): rows 0..NQ
/// on q, NQ..2 NQ on qd.
pub fn trapezoidal<T: Real, const NQ: usize, const R: usize>(intervals: usize, c: &[T]) -> [T; R] {
    const { assert!(R == 2 * NQ) };
    let h = c[6 * NQ] * (1.0 / intervals as f64);
    let mut r = [T::zero(); R];
    for k in 0..NQ {
        r[k] = c[3 * NQ + k] - c[k] - h * (c[NQ + k] + c[4 * NQ + k]) * 0.5;
        r[NQ + k] = c[4 * NQ + k] - c[NQ + k] - h * (c[2 * NQ + k] + c[5 * NQ + k]) * 0.5;
    }
    r
}
