//! The residual functions of the gait NLP, each written once, generic over [`Real`], on the small
//! local vector of the decision variables it depends on (gathered by [`crate::nlp`]). Values come
//! from the `f64` instance, exact Jacobian blocks from [`models::Dual`].
//!
//! Conventions: in the optimised step leg [`STANCE`] (0) is in stance, its foot pinned near the
//! origin, and leg [`SWING`] (1) swings; the step ends when the swing foot touches the ground. The
//! phase variable is `theta(q) = x_hip - x_stance_foot` (the base point is the hip axis), normalised
//! `s = (theta - theta_minus) / (theta_plus - theta_minus)`.

use models::dynamics::rnea_with;
use models::impact::impact_map;
use models::kinematics::{
    foot_acceleration, foot_jacobian, foot_velocity, forward_accelerations, forward_kinematics, forward_velocities,
};
use models::{bezier, Model, Real, NB, NJ, NQ};

/// The stance leg of the optimised step.
pub const STANCE: usize = 0;
/// The swing leg of the optimised step.
pub const SWING: usize = 1;

/// Per-point variable block: `q (7), qd (7), qdd (7), tau (4), lambda (2)` (stance-foot force, world
/// x and z).
pub const NZ: usize = 27;
/// Offset of `q` in a point block.
pub const OQ: usize = 0;
/// Offset of `qd`.
pub const OQD: usize = 7;
/// Offset of `qdd`.
pub const OQDD: usize = 14;
/// Offset of the torques.
pub const OTAU: usize = 21;
/// Offset of the stance-foot contact force.
pub const OLAM: usize = 25;

/// Rows of [`point_residual`].
pub const POINT_ROWS: usize = 12;
/// Rows of [`boundary_residual`].
pub const BOUNDARY_ROWS: usize = 23;

#[inline]
fn arr<T: Real>(z: &[T], off: usize) -> [T; NQ] {
    core::array::from_fn(|i| z[off + i])
}

/// The phase variable `theta(q) = x_hip - x_stance_foot` (depends on pitch and the stance leg only).
#[inline]
pub fn theta<T: Real>(model: &Model, q: &[T; NQ]) -> T {
    let kin = forward_kinematics(model, q);
    -kin.feet[STANCE][0]
}

/// Local point residual on `z = [q, qd, qdd, tau, lambda]` (27):
/// rows 0..7 eq. 2 `D qdd + h - B tau - J_st^T lambda`; 7..9 stance-foot acceleration (eq. 3);
/// 9 swing-foot height (world z); 10, 11 the friction cone `mu f_z -+ f_x >= 0`.
pub fn point_residual<T: Real>(model: &Model, mu: f64, z: &[T]) -> [T; POINT_ROWS] {
    let q = arr(z, OQ);
    let qd = arr(z, OQD);
    let qdd = arr(z, OQDD);
    let (lx, lz) = (z[OLAM], z[OLAM + 1]);
    let kin = forward_kinematics(model, &q);
    let id = rnea_with(model, &kin, &qd, &qdd, true);
    let j = foot_jacobian(model, &kin, STANCE);
    let mut r = [T::zero(); POINT_ROWS];
    for k in 0..NQ {
        let mut v = id[k] - j[0][k] * lx - j[1][k] * lz;
        if k >= NB {
            v -= z[OTAU + k - NB];
        }
        r[k] = v;
    }
    let vel = forward_velocities(model, &kin, &qd);
    let acc = forward_accelerations(model, &kin, &vel, &qd, &qdd, [T::zero(); 3]);
    let a = foot_acceleration(model, &kin, &vel, &acc, STANCE);
    r[7] = a[0];
    r[8] = a[1];
    r[9] = kin.feet[SWING][1] + q[1];
    r[10] = lz * mu - lx;
    r[11] = lz * mu + lx;
    r
}

/// Virtual constraints `y = q_j - B_j(s(q))` at one point, on `v = [q (7), theta_minus, theta_plus,
/// alpha (4 (M + 1))]`, coefficients joint-major.
pub fn virtual_residual<T: Real>(model: &Model, degree: usize, v: &[T]) -> [T; NJ] {
    let q = arr(v, 0);
    let (tm, tp) = (v[7], v[8]);
    let s = (theta(model, &q) - tm) / (tp - tm);
    let m1 = degree + 1;
    core::array::from_fn(|j| q[NB + j] - bezier::value(&v[9 + j * m1..9 + (j + 1) * m1], s))
}

/// Output rates `dy/dt = qd_j - B_j'(s) theta_dot / (theta_plus - theta_minus)` at one point, on
/// `v = [q (7), qd (7), theta_minus, theta_plus, alpha]`.
pub fn output_rate_residual<T: Real>(model: &Model, degree: usize, v: &[T]) -> [T; NJ] {
    let q = arr(v, 0);
    let qd = arr(v, 7);
    let (tm, tp) = (v[14], v[15]);
    let kin = forward_kinematics(model, &q);
    let vel = forward_velocities(model, &kin, &qd);
    let vf = foot_velocity(model, &kin, &vel, STANCE);
    let th = -kin.feet[STANCE][0];
    let dth = tp - tm;
    let s = (th - tm) / dth;
    let sd = (qd[0] - vf[0]) / dth;
    let m1 = degree + 1;
    core::array::from_fn(|j| qd[NB + j] - bezier::derivative(&v[16 + j * m1..16 + (j + 1) * m1], s) * sd)
}

/// Boundary conditions of the step on `b = [q0, qd0, qN, qdN, theta_minus, theta_plus, T]` (31):
/// rows 0..7 `q0 = relabel(qN)` shifted back by the step length (swing foot x at touchdown);
/// 7..14 `qd0 = relabel(impact(qN, qdN))` (eqs. 6-8); 14 impulse normal component; 15, 16 the
/// impulse friction cone; 17, 18 `theta(q0) = theta_minus`, `theta(qN) = theta_plus`; 19 step
/// length `- v T`; 20 swing-foot height at touchdown; 21 its vertical velocity; 22 the vertical
/// velocity of the trailing foot just after impact (lift-off).
pub fn boundary_residual<T: Real>(model: &Model, mu: f64, speed: f64, b: &[T]) -> Option<[T; BOUNDARY_ROWS]> {
    let q0 = arr(b, 0);
    let qd0 = arr(b, 7);
    let qn = arr(b, 14);
    let qdn = arr(b, 21);
    let (tm, tp, t) = (b[28], b[29], b[30]);
    let kin_n = forward_kinematics(model, &qn);
    let vel_n = forward_velocities(model, &kin_n, &qdn);
    let sw_x = kin_n.feet[SWING][0] + qn[0];
    let imp = impact_map(model, &qn, &qdn, SWING)?;
    let mut r = [T::zero(); BOUNDARY_ROWS];
    // Relabelling swaps joint pairs (hip, knee) of the two legs.
    let swap = |v: &[T; NQ], k: usize| -> T {
        match k {
            0..=2 => v[k],
            3 | 4 => v[k + 2],
            _ => v[k - 2],
        }
    };
    for k in 0..NQ {
        let target = if k == 0 { qn[0] - sw_x } else { swap(&qn, k) };
        r[k] = q0[k] - target;
        r[NQ + k] = qd0[k] - swap(&imp.qd_plus, k);
    }
    let (fx, fz) = (imp.impulse[0], imp.impulse[1]);
    r[14] = fz;
    r[15] = fz * mu - fx;
    r[16] = fz * mu + fx;
    let kin_0 = forward_kinematics(model, &q0);
    r[17] = -kin_0.feet[STANCE][0] - tm;
    r[18] = -kin_n.feet[STANCE][0] - tp;
    r[19] = sw_x - t * speed;
    r[20] = kin_n.feet[SWING][1] + qn[1];
    r[21] = foot_velocity(model, &kin_n, &vel_n, SWING)[1];
    let vel_0 = forward_velocities(model, &kin_0, &qd0);
    r[22] = foot_velocity(model, &kin_0, &vel_0, SWING)[1];
    Some(r)
}

/// Hermite-Simpson collocation of one interval on `c = [a, m, b, T]`, each point `(q, qd, qdd)`
/// (21): rows 0..7 Simpson on q, 7..14 Hermite midpoint on q, 14..21 Simpson on qd, 21..28 Hermite
/// midpoint on qd.
pub fn hermite_simpson<T: Real>(intervals: usize, c: &[T]) -> [T; 28] {
    let h = c[63] * (1.0 / intervals as f64);
    let mut r = [T::zero(); 28];
    for k in 0..NQ {
        let (qa, qda, qdda) = (c[k], c[7 + k], c[14 + k]);
        let (qm, qdm, qddm) = (c[21 + k], c[28 + k], c[35 + k]);
        let (qb, qdb, qddb) = (c[42 + k], c[49 + k], c[56 + k]);
        r[k] = qb - qa - h * (qda + qdm * 4.0 + qdb) * (1.0 / 6.0);
        r[7 + k] = qm - (qa + qb) * 0.5 - h * (qda - qdb) * 0.125;
        r[14 + k] = qdb - qda - h * (qdda + qddm * 4.0 + qddb) * (1.0 / 6.0);
        r[21 + k] = qdm - (qda + qdb) * 0.5 - h * (qdda - qddb) * 0.125;
    }
    r
}

/// Trapezoidal collocation of one interval on `c = [a, b, T]` (each `(q, qd, qdd)`): rows 0..7 on
/// q, 7..14 on qd.
pub fn trapezoidal<T: Real>(intervals: usize, c: &[T]) -> [T; 14] {
    let h = c[42] * (1.0 / intervals as f64);
    let mut r = [T::zero(); 14];
    for k in 0..NQ {
        r[k] = c[21 + k] - c[k] - h * (c[7 + k] + c[28 + k]) * 0.5;
        r[7 + k] = c[28 + k] - c[7 + k] - h * (c[14 + k] + c[35 + k]) * 0.5;
    }
    r
}
