//! Whole-body dynamics (eq. 2): mass matrix by the composite rigid body algorithm, inverse
//! dynamics by recursive Newton-Euler, energies, and the base/joint split of eqs. 12-16.
//!
//! Generic over the coordinate count `NQ` (and the joint count `NJ = NQ - 3` where joint arrays
//! appear, checked at compile time); the MPC's eq. 15-16 form (`x`, `u`) is written for the
//! two-joint-per-leg dimensions the MPC is built for.

use crate::kinematics::{
    self, forward_accelerations, forward_kinematics, forward_velocities, link_count, Kinematics, Velocities,
};
use crate::linalg;
use crate::model::{Model, IPITCH, IX, IZ, NB, NFEET, NJ, NQ, NU, NX};
use crate::real::Real;
use crate::spatial::{cross_force, dot, Force, Inertia, Motion};

/// Spatial inertias of every link about the base point.
#[inline(always)]
pub fn link_inertias<T: Real, const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>) -> [Inertia<T>; NQ] {
    let links = &model.links[..link_count(NQ)];
    // Entries past the last link (the arrays have NQ) stay zero, with no arithmetic.
    core::array::from_fn(|i| {
        if i < link_count(NQ) {
            Inertia::new(links[i].mass, links[i].inertia, &kin.com[i])
        } else {
            Inertia::zero()
        }
    })
}

/// Recursive Newton-Euler inverse dynamics: `D(q) qdd + h(q, qd)` (eq. 2's left side), with
/// gravity when `with_gravity`. Includes the reflected rotor inertia when the model enables it.
pub fn rnea<T: Real, const NQ: usize>(
    model: &Model,
    q: &[T; NQ],
    qd: &[T; NQ],
    qdd: &[T; NQ],
    with_gravity: bool,
) -> [T; NQ] {
    let kin = forward_kinematics(model, q);
    rnea_with(model, &kin, qd, qdd, with_gravity)
}

/// RNEA on precomputed kinematics.
pub fn rnea_with<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    qd: &[T; NQ],
    qdd: &[T; NQ],
    with_gravity: bool,
) -> [T; NQ] {
    let vel = forward_velocities(model, kin, qd);
    let g = if with_gravity { model.gravity } else { 0.0 };
    let acc = forward_accelerations(model, kin, &vel, qd, qdd, [T::zero(), T::zero(), T::cst(g)]);
    rnea_with_accelerations(model, kin, &vel, &acc, qdd)
}

/// The backward pass of RNEA given the link accelerations `acc` (from
/// [`forward_accelerations`] at `(qd, qdd)`, gravity folded in as a root acceleration
/// `(0, 0, g)` when wanted: it adds to every link's acceleration alike), for callers that need the
/// accelerations themselves too.
#[inline(always)]
pub fn rnea_with_accelerations<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    acc: &[Motion<T>; NQ],
    qdd: &[T; NQ],
) -> [T; NQ] {
    let links = &model.links[..link_count(NQ)];
    let inertia = link_inertias(model, kin);
    // Forward: link forces f_i = I_i a_i + v_i x* I_i v_i.
    let mut f: [Force<T>; NQ] = core::array::from_fn(|i| {
        if i >= link_count(NQ) {
            return [T::zero(); 3];
        }
        let ia = inertia[i].apply(&acc[i]);
        let iv = inertia[i].apply(&vel.v[i]);
        let c = cross_force(&vel.v[i], &iv);
        [ia[0] + c[0], ia[1] + c[1], ia[2] + c[2]]
    });
    // Backward: accumulate into parents and project on the joint axes.
    let mut tau = [T::zero(); NQ];
    for i in (1..link_count(NQ)).rev() {
        let qi = NB + i - 1;
        tau[qi] = dot(&kin.s[qi], &f[i]) + qdd[qi] * model.armature(i - 1);
        let p = links[i].parent.expect("non-root link has a parent");
        let fi = f[i];
        f[p] = [f[p][0] + fi[0], f[p][1] + fi[1], f[p][2] + fi[2]];
    }
    for k in [IX, IZ, IPITCH] {
        tau[k] = dot(&kin.s[k], &f[0]);
    }
    tau
}

/// Bias forces h(q, qd): Coriolis, centrifugal and gravity (eq. 2).
pub fn bias_forces<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ], qd: &[T; NQ]) -> [T; NQ] {
    rnea(model, q, qd, &[T::zero(); NQ], true)
}

/// Generalized gravity forces G(q) = h(q, 0).
pub fn gravity_forces<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ]) -> [T; NQ] {
    rnea(model, q, &[T::zero(); NQ], &[T::zero(); NQ], true)
}

/// Composite rigid body algorithm: the mass matrix D(q) (eq. 2), including the reflected rotor
/// inertia on the joint diagonal when the model enables it.
#[inline(always)]
pub fn crba<T: Real, const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>) -> [[T; NQ]; NQ] {
    let links = &model.links[..link_count(NQ)];
    let mut ic = link_inertias(model, kin);
    for i in (1..link_count(NQ)).rev() {
        let p = links[i].parent.expect("non-root link has a parent");
        ic[p] = ic[p].add(&ic[i]);
    }
    let mut d = [[T::zero(); NQ]; NQ];
    for i in (1..link_count(NQ)).rev() {
        let qi = NB + i - 1;
        let f = ic[i].apply(&kin.s[qi]);
        d[qi][qi] = dot(&kin.s[qi], &f) + model.armature(i - 1);
        let mut l = links[i].parent;
        while let Some(j) = l {
            if j == 0 {
                break;
            }
            let qj = NB + j - 1;
            d[qi][qj] = dot(&kin.s[qj], &f);
            d[qj][qi] = d[qi][qj];
            l = links[j].parent;
        }
        for k in [IX, IZ, IPITCH] {
            d[qi][k] = dot(&kin.s[k], &f);
            d[k][qi] = d[qi][k];
        }
    }
    for a in [IX, IZ, IPITCH] {
        let f = ic[0].apply(&kin.s[a]);
        for b in [IX, IZ, IPITCH] {
            d[b][a] = dot(&kin.s[b], &f);
        }
    }
    d
}

/// Mass matrix D(q).
pub fn mass_matrix<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ]) -> [[T; NQ]; NQ] {
    crba(model, &forward_kinematics(model, q))
}

/// Kinetic energy 1/2 qd^T D(q) qd (with the rotor inertia when enabled).
pub fn kinetic_energy<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ], qd: &[T; NQ]) -> T {
    let d = mass_matrix(model, q);
    let mut e = T::zero();
    for i in 0..NQ {
        for j in 0..NQ {
            e += qd[i] * d[i][j] * qd[j];
        }
    }
    e * 0.5
}

/// Potential energy of gravity, zero at z = 0.
pub fn potential_energy<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ]) -> T {
    let kin = forward_kinematics(model, q);
    let mut e = T::zero();
    for (i, l) in model.links[..link_count(NQ)].iter().enumerate() {
        e += (kin.com[i][1] + kin.base[1]) * (l.mass * model.gravity);
    }
    e
}

/// Forward dynamics of eq. 5 with given torques and contact forces: qdd = D^-1 (B tau + J_c^T lambda - h).
/// Returns `None` if D is singular.
pub fn forward_dynamics<T: Real, const NQ: usize, const NJ: usize>(
    model: &Model,
    q: &[T; NQ],
    qd: &[T; NQ],
    tau: &[T; NJ],
    lambda: &[T; 4],
) -> Option<[T; NQ]> {
    const { assert!(NQ == NB + NJ) };
    let kin = forward_kinematics(model, q);
    let d = crba(model, &kin);
    let h = rnea_with(model, &kin, qd, &[T::zero(); NQ], true);
    let jc = kinematics::contact_jacobian(model, &kin);
    let mut rhs = [T::zero(); NQ];
    for k in 0..NQ {
        rhs[k] = -h[k];
        for r in 0..4 {
            rhs[k] += jc[r][k] * lambda[r];
        }
        if k >= NB {
            rhs[k] += tau[k - NB];
        }
    }
    linalg::solve(d, rhs)
}

/// The whole body as one composite rigid body about the base point: the base block D_bb of eq. 12,
/// `[[M, 0, M c_z], [0, M, -M c_x], [M c_z, -M c_x, I_O]]` in (x, z, pitch) order.
#[derive(Clone, Copy, Debug)]
pub struct Composite<T> {
    /// Total mass M.
    pub mass: f64,
    /// First moment M c (c = COM relative to the base point).
    pub mc: [T; 2],
    /// Rotational inertia about the base point.
    pub i_o: T,
}

impl<T: Real> Composite<T> {
    /// The composite of all links.
    #[inline(always)]
    pub fn of<const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>) -> Self {
        let mut c = Composite { mass: 0.0, mc: [T::zero(); 2], i_o: T::zero() };
        for (i, l) in model.links[..link_count(NQ)].iter().enumerate() {
            let p = kin.com[i];
            c.mass += l.mass;
            c.mc[0] += p[0] * l.mass;
            c.mc[1] += p[1] * l.mass;
            c.i_o += (p[0] * p[0] + p[1] * p[1]) * l.mass + l.inertia;
        }
        c
    }

    /// D_bb as a matrix.
    pub fn dbb(&self) -> [[T; NB]; NB] {
        let (m, z) = (T::cst(self.mass), T::zero());
        [[m, z, self.mc[1]], [z, m, -self.mc[0]], [self.mc[1], -self.mc[0], self.i_o]]
    }

    /// Solve `D_bb y = b` in closed form: the pitch row reduces to the whole-body inertia about the
    /// COM, `I_O - M |c|^2`, which is positive for any body of positive mass (centroidal dynamics).
    #[inline(always)]
    pub fn solve(&self, b: &[T; NB]) -> [T; NB] {
        let inv_m = 1.0 / self.mass;
        let (mcx, mcz) = (self.mc[0], self.mc[1]);
        let i_com = self.i_o - (mcx * mcx + mcz * mcz) * inv_m;
        let y_th = (b[IPITCH] - (mcz * b[IX] - mcx * b[IZ]) * inv_m) / i_com;
        [(b[IX] - mcz * y_th) * inv_m, (b[IZ] + mcx * y_th) * inv_m, y_th]
    }
}

/// Acceleration of a point at `r` from a pivot, relative to the pivot, in a body turning at rate
/// `w` with angular acceleration `a` about +y.
#[inline(always)]
fn relative_acceleration<T: Real>(w: T, a: T, r: &[T; 2]) -> [T; 2] {
    let w2 = w * w;
    [a * r[1] - w2 * r[0], -(a * r[0]) - w2 * r[1]]
}

/// The base rows of eq. 12 for `(q, qd, qdd_j, lambda)` by Newton-Euler on the whole body: returns
/// the composite (D_bb) and `r = h_b + D_bj qdd_j - J_cb^T lambda` (the rate of change of the total
/// momentum, and of the angular momentum about the base point, with zero base acceleration, minus
/// gravity and contact), so that eq. 13 reads `qdd_b = -D_bb^-1 r`. Independent of the base
/// position and linear velocity by construction.
#[inline(always)]
pub fn base_rows<T: Real, const NQ: usize, const NJ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    qd: &[T; NQ],
    qdd_j: &[T; NJ],
    lambda: &[T; 4],
) -> (Composite<T>, [T; NB]) {
    const { assert!(NQ == NB + NJ) };
    let links = &model.links[..link_count(NQ)];
    let z = T::zero();
    let mut omega = [z; NQ];
    let mut alpha = [z; NQ];
    let mut a_joint = [[z; 2]; NQ];
    omega[0] = qd[IPITCH];
    for i in 1..link_count(NQ) {
        let p = links[i].parent.expect("non-root link has a parent");
        let (qi, sg) = (NB + i - 1, links[i].axis_sign);
        omega[i] = omega[p] + qd[qi] * sg;
        alpha[i] = alpha[p] + qdd_j[qi - NB] * sg;
        let r = [kin.joint_pos[i][0] - kin.joint_pos[p][0], kin.joint_pos[i][1] - kin.joint_pos[p][1]];
        let ar = relative_acceleration(omega[p], alpha[p], &r);
        a_joint[i] = [a_joint[p][0] + ar[0], a_joint[p][1] + ar[1]];
    }
    let mut r = [z; NB];
    for (i, l) in links.iter().enumerate() {
        let c = kin.com[i];
        let d = [c[0] - kin.joint_pos[i][0], c[1] - kin.joint_pos[i][1]];
        let ad = relative_acceleration(omega[i], alpha[i], &d);
        let f = [(a_joint[i][0] + ad[0]) * l.mass, (a_joint[i][1] + ad[1] + model.gravity) * l.mass];
        r[IX] += f[0];
        r[IZ] += f[1];
        r[IPITCH] += alpha[i] * l.inertia + c[1] * f[0] - c[0] * f[1];
    }
    // J_cb^T lambda: the resultant contact force and its moment about the base point.
    for ft in 0..NFEET {
        let (lx, lz) = (lambda[2 * ft], lambda[2 * ft + 1]);
        let p = kin.feet[ft];
        r[IX] -= lx;
        r[IZ] -= lz;
        r[IPITCH] -= p[1] * lx - p[0] * lz;
    }
    (Composite::of(model, kin), r)
}

/// Eq. 13: the base acceleration implied by joint accelerations and contact forces.
pub fn base_acceleration<T: Real, const NQ: usize, const NJ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    qd: &[T; NQ],
    qdd_j: &[T; NJ],
    lambda: &[T; 4],
) -> [T; NB] {
    let (comp, r) = base_rows(model, kin, qd, qdd_j, lambda);
    comp.solve(&[-r[0], -r[1], -r[2]])
}

/// Split a state `x = (q, qd)` (eq. 4).
#[inline(always)]
pub fn split_state<T: Real>(x: &[T; NX]) -> ([T; NQ], [T; NQ]) {
    (core::array::from_fn(|i| x[i]), core::array::from_fn(|i| x[NQ + i]))
}

/// Split an MPC input `u = (qdd_j, lambda)` (eq. 15).
#[inline(always)]
pub fn split_input<T: Real>(u: &[T; NU]) -> ([T; NJ], [T; 4]) {
    (core::array::from_fn(|i| u[i]), core::array::from_fn(|i| u[NJ + i]))
}

/// Eq. 16: the MPC dynamics `xdot = f(x, u)` with `u = (qdd_j, lambda)`.
pub fn mpc_dynamics<T: Real>(model: &Model, x: &[T; NX], u: &[T; NU]) -> [T; NX] {
    let (q, qd) = split_state(x);
    let (qdd_j, lambda) = split_input(u);
    let kin = forward_kinematics(model, &q);
    let qdd_b = base_acceleration(model, &kin, &qd, &qdd_j, &lambda);
    let mut xd = [T::zero(); NX];
    xd[..NQ].copy_from_slice(&qd);
    xd[NQ..NQ + NB].copy_from_slice(&qdd_b);
    xd[NQ + NB..].copy_from_slice(&qdd_j);
    xd
}

/// Eq. 14: the joint torques that realise `u = (qdd_j, lambda)` at state `x` (B_j = I), together
/// with the full generalized acceleration (base part from eq. 13).
pub fn joint_torques<T: Real>(model: &Model, x: &[T; NX], u: &[T; NU]) -> ([T; NJ], [T; NQ]) {
    let (q, qd) = split_state(x);
    let kin = forward_kinematics(model, &q);
    let vel = forward_velocities(model, &kin, &qd);
    let (tau, qdd, _) = joint_torques_with(model, &kin, &vel, &qd, u);
    (tau, qdd)
}

/// [`joint_torques`] on precomputed kinematics and link velocities (of the state's `q`, `qd`),
/// also returning the true link accelerations (for the feet's accelerations, see
/// [`inverse_dynamics_with_accelerations`]).
pub fn joint_torques_with<T: Real>(
    model: &Model,
    kin: &Kinematics<T>,
    vel: &Velocities<T>,
    qd: &[T; NQ],
    u: &[T; NU],
) -> ([T; NJ], [T; NQ], [Motion<T>; NQ]) {
    let (qdd_j, lambda) = split_input(u);
    joint_torques_of(model, kin, vel, qd, &qdd_j, &lambda)
}

/// Eq. 14 for any leg length: the joint torques that realise the joint accelerations `qdd_j` and
/// contact forces `lambda` on precomputed kinematics and link velocities, with the full
/// generalized acceleration (base part from eq. 13) and the true link accelerations.
#[inline(always)]
pub fn joint_torques_of<T: Real, const NQ: usize, const NJ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    qd: &[T; NQ],
    qdd_j: &[T; NJ],
    lambda: &[T; 4],
) -> ([T; NJ], [T; NQ], [Motion<T>; NQ]) {
    let qdd_b = base_acceleration(model, kin, qd, qdd_j, lambda);
    let mut qdd = [T::zero(); NQ];
    qdd[..NB].copy_from_slice(&qdd_b);
    qdd[NB..].copy_from_slice(qdd_j);
    let (id, acc) = inverse_dynamics_with_accelerations(model, kin, vel, qd, &qdd);
    let jc = kinematics::contact_jacobian(model, kin);
    (torques_from_inverse_dynamics(&id, &jc, lambda), qdd, acc)
}

/// The inverse dynamics `D qdd + h` (gravity included) on precomputed kinematics and link
/// velocities, and the true link accelerations it passes through (without gravity), which the
/// feet's accelerations need too: one acceleration pass for both. Gravity enters the inverse
/// dynamics as the same upward acceleration of every link.
#[inline(always)]
pub fn inverse_dynamics_with_accelerations<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    qd: &[T; NQ],
    qdd: &[T; NQ],
) -> ([T; NQ], [Motion<T>; NQ]) {
    let acc = forward_accelerations(model, kin, vel, qd, qdd, [T::zero(); 3]);
    let acc_g = acc.map(|a| [a[0], a[1], a[2] + T::cst(model.gravity)]);
    (rnea_with_accelerations(model, kin, vel, &acc_g, qdd), acc)
}

/// The joint rows of eq. 14 given the inverse dynamics `id = D qdd + h` at the full generalized
/// acceleration and the contact Jacobian: `tau = ID_j - J_cj^T lambda`.
#[inline(always)]
pub fn torques_from_inverse_dynamics<T: Real, const NQ: usize, const NJ: usize>(
    id: &[T; NQ],
    jc: &[[T; NQ]; 4],
    lambda: &[T; 4],
) -> [T; NJ] {
    const { assert!(NQ == NB + NJ) };
    core::array::from_fn(|j| {
        let mut t = id[NB + j];
        for (r, row) in jc.iter().enumerate() {
            t -= row[NB + j] * lambda[r];
        }
        t
    })
}
