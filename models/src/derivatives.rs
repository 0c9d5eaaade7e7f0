//! Exact first derivatives for the MPC and the gait optimiser, by forward-mode AD ([`Dual`]) over
//! the same generic code that computes the values, plus the structure of the problem:
//! - the dynamics are invariant to the base position (x, z) and, by Galilean invariance, to the
//!   base linear velocity, so those 4 directions are not seeded (their columns are zero, or the
//!   identity for world positions) — tests check this against finite differences of all columns;
//! - eq. 16 is affine in u, so its input Jacobian B comes in closed form from D and J_c.
//!
//! A shooting node of the MPC needs both eq. 16's linearization and the [`NodeKinematics`] at the
//! same `(x, u)`; both start from the dual forward kinematics and the mass matrix of `q`. That
//! shared work is a [`NodeData`] (Pinocchio's `Data`, for one node), computed once by
//! [`NodeData::new`] and passed to [`linearize_mpc_dynamics_with`] and [`node_kinematics_with`];
//! [`linearize_node`] does all three, and [`linearize_node_into`] (the MPC's hot path) the same
//! into caller-provided storage, with no large value moved. [`linearize_mpc_dynamics`] and
//! [`node_kinematics`] are the stand-alone forms (each computes its own `NodeData`).

use nalgebra::{SMatrix, SVector};

use crate::dual::Dual;
use crate::dynamics::{self, crba, split_input, split_state, Composite};
use crate::impact::Impact;
use crate::kinematics::{self, forward_kinematics, forward_velocities, Kinematics};
use crate::model::{Model, IPITCH, IX, IZ, NB, NFEET, NJ, NQ, NU, NX};

/// State indices seeded by the structured derivatives (pitch, joints, and their rates).
pub const SEEDED_STATES: [usize; 10] = [2, 3, 4, 5, 6, 9, 10, 11, 12, 13];
/// Number of seeded directions: the dual numbers of the structured derivatives are `Dual<NS>`.
pub const NS: usize = SEEDED_STATES.len();

/// The linearization of eq. 16 about `(x, u)`: `xdot ~ f + A dx + B du`.
#[derive(Clone, Debug)]
pub struct DynamicsLinearization {
    /// f(x, u).
    pub f: SVector<f64, NX>,
    /// A = df/dx.
    pub a: SMatrix<f64, NX, NX>,
    /// B = df/du.
    pub b: SMatrix<f64, NX, NU>,
}

/// The per-node work shared by [`linearize_mpc_dynamics_with`] and [`node_kinematics_with`]: the
/// forward kinematics of `q` over duals seeded along [`SEEDED_STATES`] (only the configuration
/// directions carry derivatives here), its value part, and the mass matrix D(q) by CRBA. It
/// depends on the configuration only.
#[derive(Clone, Debug)]
pub struct NodeData {
    /// The configuration it was computed at.
    pub q: [f64; NQ],
    /// Forward kinematics with derivatives along the seeded states.
    pub kin: Kinematics<Dual<NS>>,
    /// The values of `kin`.
    pub kin_re: Kinematics<f64>,
    /// D(q), by CRBA on `kin_re`.
    pub mass_matrix: [[f64; NQ]; NQ],
}

impl NodeData {
    /// Forward kinematics (dual and values) and D at the configuration of `x`.
    #[inline(always)]
    pub fn new(model: &Model, x: &[f64; NX]) -> Self {
        let xd = seed_state(x);
        let (q, _) = split_state(&xd);
        let kin = forward_kinematics(model, &q);
        let kin_re = kin.map(|v| v.re);
        let mass_matrix = crba(model, &kin_re);
        NodeData { q: core::array::from_fn(|i| x[i]), kin, kin_re, mass_matrix }
    }

    /// Whether this data was computed at the configuration of `x`.
    #[inline]
    pub fn is_at(&self, x: &[f64; NX]) -> bool {
        self.q[..] == x[..NQ]
    }
}

#[inline(always)]
fn seed_state(x: &[f64; NX]) -> [Dual<NS>; NX] {
    let mut xd: [Dual<NS>; NX] = core::array::from_fn(|i| Dual::constant(x[i]));
    for (dir, &i) in SEEDED_STATES.iter().enumerate() {
        xd[i] = Dual::variable(x[i], dir);
    }
    xd
}

/// Linearize the MPC dynamics (eq. 16). Stand-alone form of [`linearize_mpc_dynamics_with`];
/// allocation-free.
pub fn linearize_mpc_dynamics(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> DynamicsLinearization {
    linearize_mpc_dynamics_with(model, &NodeData::new(model, x), x, u)
}

impl DynamicsLinearization {
    /// All zero (storage for the `_into` functions, which overwrite every entry).
    pub fn zeros() -> Self {
        DynamicsLinearization { f: SVector::zeros(), a: SMatrix::zeros(), b: SMatrix::zeros() }
    }
}

/// Linearize the MPC dynamics (eq. 16) given the node's [`NodeData`] (at the configuration of
/// `x`); allocation-free. The MPC's hot path is [`linearize_node_into`].
pub fn linearize_mpc_dynamics_with(
    model: &Model,
    data: &NodeData,
    x: &[f64; NX],
    u: &[f64; NU],
) -> DynamicsLinearization {
    debug_assert!(data.is_at(x), "NodeData computed at another configuration");
    let mut out = DynamicsLinearization::zeros();
    let xd = seed_state(x);
    let (_, qd) = split_state(&xd);
    dynamics_into(model, data, &qd, x, u, &mut out);
    out
}

/// Eq. 16's linearization from a [`NodeData`] and the seeded velocities `qd`; every entry of
/// `out` is written.
#[inline(always)]
fn dynamics_into(
    model: &Model,
    data: &NodeData,
    qd: &[Dual<NS>; NQ],
    x: &[f64; NX],
    u: &[f64; NU],
    out: &mut DynamicsLinearization,
) {
    let (qdd_j, lambda) = split_input(u);
    let qdd_jd: [Dual<NS>; NJ] = core::array::from_fn(|i| Dual::constant(qdd_j[i]));
    let lambdad: [Dual<NS>; 4] = core::array::from_fn(|i| Dual::constant(lambda[i]));
    let (kin_re, d) = (&data.kin_re, &data.mass_matrix);
    let (comp, r) = dynamics::base_rows(model, &data.kin, qd, &qdd_jd, &lambdad);
    let qdd_b = comp.solve(&[-r[0], -r[1], -r[2]]);

    // Only the base rows of A and B are dense; the rest is the kinematic identity of eq. 16.
    // (Filled as slices: nalgebra's `fill` walks a generic strided iterator, many times slower.)
    out.a.as_mut_slice().fill(0.0);
    out.b.as_mut_slice().fill(0.0);
    for i in 0..NQ {
        out.f[i] = x[NQ + i];
        out.a[(i, NQ + i)] = 1.0;
    }
    for k in 0..NB {
        out.f[NQ + k] = qdd_b[k].re;
        for (dir, &col) in SEEDED_STATES.iter().enumerate() {
            out.a[(NQ + k, col)] = qdd_b[k].eps[dir];
        }
    }
    for j in 0..NJ {
        out.f[NQ + NB + j] = qdd_j[j];
        out.b[(NQ + NB + j, j)] = 1.0;
    }
    // B of the base rows, closed form: D_bb^-1 [-D_bj, J_cb^T] (eq. 16 is affine in u).
    let comp_re = Composite::of(model, kin_re);
    for c in 0..NU {
        let rhs = if c < NJ {
            [-d[IX][NB + c], -d[IZ][NB + c], -d[IPITCH][NB + c]]
        } else {
            let f = (c - NJ) / 2;
            let p = kin_re.feet[f];
            if (c - NJ).is_multiple_of(2) {
                [1.0, 0.0, p[1]]
            } else {
                [0.0, 1.0, -p[0]]
            }
        };
        let y = comp_re.solve(&rhs);
        for k in 0..NB {
            out.b[(NQ + k, c)] = y[k];
        }
    }
}

/// Everything a shooting node of the MPC needs beyond eq. 16, with Jacobians w.r.t. (x, u):
/// joint torques (eq. 14) and the world position, velocity and acceleration of both feet.
#[derive(Clone, Debug)]
pub struct NodeKinematics {
    /// Joint torques of eq. 14.
    pub tau: [f64; NJ],
    /// d tau / d x.
    pub dtau_dx: SMatrix<f64, NJ, NX>,
    /// d tau / d u.
    pub dtau_du: SMatrix<f64, NJ, NU>,
    /// Foot positions (x, z), per foot.
    pub foot_pos: [[f64; 2]; NFEET],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; NFEET],
    /// Foot accelerations (under eq. 16).
    pub foot_acc: [[f64; 2]; NFEET],
    /// d foot_pos / d x (rows x0, z0, x1, z1); it does not depend on u.
    pub dpos_dx: SMatrix<f64, 4, NX>,
    /// d foot_vel / d x; it does not depend on u.
    pub dvel_dx: SMatrix<f64, 4, NX>,
    /// d foot_acc / d x.
    pub dacc_dx: SMatrix<f64, 4, NX>,
    /// d foot_acc / d u.
    pub dacc_du: SMatrix<f64, 4, NU>,
}

impl NodeKinematics {
    /// All zero (storage for the `_into` functions, which overwrite every entry).
    pub fn zeros() -> Self {
        NodeKinematics {
            tau: [0.0; NJ],
            dtau_dx: SMatrix::zeros(),
            dtau_du: SMatrix::zeros(),
            foot_pos: [[0.0; 2]; NFEET],
            foot_vel: [[0.0; 2]; NFEET],
            foot_acc: [[0.0; 2]; NFEET],
            dpos_dx: SMatrix::zeros(),
            dvel_dx: SMatrix::zeros(),
            dacc_dx: SMatrix::zeros(),
            dacc_du: SMatrix::zeros(),
        }
    }
}

/// Torques and foot kinematics with exact Jacobians. Stand-alone form of
/// [`node_kinematics_with`] (it recomputes the [`NodeData`] that the linearization used; the MPC
/// shares one through [`linearize_node_into`]).
pub fn node_kinematics(model: &Model, x: &[f64; NX], u: &[f64; NU], lin: &DynamicsLinearization) -> NodeKinematics {
    node_kinematics_with(model, &NodeData::new(model, x), x, u, lin)
}

/// Torques and foot kinematics with exact Jacobians (the per-node pre-computation of the MPC),
/// given the node's [`NodeData`] and its dynamics linearization `lin` (both at the same
/// `(x, u)`). One forward-mode pass at fixed generalized acceleration gives the explicit
/// dependence on x; the chain rule through `lin` adds the dependence through the base
/// acceleration of eq. 13, and the input columns come in closed form from D and J_c.
pub fn node_kinematics_with(
    model: &Model,
    data: &NodeData,
    x: &[f64; NX],
    u: &[f64; NU],
    lin: &DynamicsLinearization,
) -> NodeKinematics {
    debug_assert!(data.is_at(x), "NodeData computed at another configuration");
    let mut out = NodeKinematics::zeros();
    let xd = seed_state(x);
    let (_, qd) = split_state(&xd);
    node_kinematics_into(model, data, &qd, u, lin, &mut out);
    out
}

/// [`node_kinematics_with`] from a [`NodeData`] and the seeded velocities `qd`; every entry of
/// `out` is written.
#[inline(always)]
fn node_kinematics_into(
    model: &Model,
    data: &NodeData,
    qd: &[Dual<NS>; NQ],
    u: &[f64; NU],
    lin: &DynamicsLinearization,
    out: &mut NodeKinematics,
) {
    let qdd: [Dual<NS>; NQ] = core::array::from_fn(|i| Dual::constant(lin.f[NQ + i]));
    let lambda: [Dual<NS>; 4] = core::array::from_fn(|i| Dual::constant(u[NJ + i]));
    let (kin, d) = (&data.kin, &data.mass_matrix);
    // The link velocities and true accelerations serve both the inverse dynamics and the feet.
    let vel = forward_velocities(model, kin, qd);
    let (id, acc) = dynamics::inverse_dynamics_with_accelerations(model, kin, &vel, qd, &qdd);
    let jc = kinematics::contact_jacobian(model, kin);
    let jc_re: [[f64; NQ]; 4] = jc.map(|row| row.map(|v| v.re));

    let explicit = |v: &Dual<NS>| -> SMatrix<f64, 1, NX> {
        let mut row = SMatrix::<f64, 1, NX>::zeros();
        for (dir, &col) in SEEDED_STATES.iter().enumerate() {
            row[col] = v.eps[dir];
        }
        row
    };
    // Rows of d qdd_b / d(x, u) from eq. 16's linearization.
    let a_b = lin.a.fixed_rows::<NB>(NQ);
    let b_b = lin.b.fixed_rows::<NB>(NQ);
    // eq. 14: tau = ID_j(q, qd, qdd) - J_cj^T lambda.
    let tau = dynamics::torques_from_inverse_dynamics(&id, &jc, &lambda);
    for (j, t) in tau.iter().enumerate() {
        out.tau[j] = t.re;
        let d_jb = SMatrix::<f64, 1, NB>::from_fn(|_, k| d[NB + j][k]);
        out.dtau_dx.set_row(j, &(explicit(t) + d_jb * a_b));
        let mut du = d_jb * b_b;
        for k in 0..NJ {
            du[k] += d[NB + j][NB + k];
        }
        for r in 0..4 {
            du[NJ + r] -= jc_re[r][NB + j];
        }
        out.dtau_du.set_row(j, &du);
    }
    for f in 0..NFEET {
        let p = kinematics::foot_position(kin, f);
        let v = kinematics::foot_velocity(model, kin, &vel, f);
        let a = kinematics::foot_acceleration(model, kin, &vel, &acc, f);
        for c in 0..2 {
            let row = 2 * f + c;
            out.foot_pos[f][c] = p[c].re;
            out.foot_vel[f][c] = v[c].re;
            out.foot_acc[f][c] = a[c].re;
            let mut dp = explicit(&p[c]);
            dp[c] = 1.0; // world position = base + relative position
            out.dpos_dx.set_row(row, &dp);
            let mut dv = explicit(&v[c]);
            dv[NQ + c] = 1.0; // and likewise for the velocity
            out.dvel_dx.set_row(row, &dv);
            // a = J qdd + Jdot qd: chain rule through qdd_b, and J_j for the joint accelerations.
            let j_b = SMatrix::<f64, 1, NB>::from_fn(|_, k| jc_re[row][k]);
            out.dacc_dx.set_row(row, &(explicit(&a[c]) + j_b * a_b));
            let mut du = j_b * b_b;
            for k in 0..NJ {
                du[k] += jc_re[row][NB + k];
            }
            out.dacc_du.set_row(row, &du);
        }
    }
}

/// Eq. 16's linearization and the node kinematics at `(x, u)`, sharing one [`NodeData`]: the
/// whole per-node linearization of the MPC. By value; see [`linearize_node_into`].
pub fn linearize_node(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> (DynamicsLinearization, NodeKinematics) {
    let (mut lin, mut kin) = (DynamicsLinearization::zeros(), NodeKinematics::zeros());
    linearize_node_into(model, x, u, &mut lin, &mut kin);
    (lin, kin)
}

/// [`linearize_node`] into caller-provided storage (every entry is overwritten): the MPC's hot
/// path, one call per shooting node and SQP iteration; allocation-free. Its [`NodeData`] stays on
/// this function's stack.
pub fn linearize_node_into(
    model: &Model,
    x: &[f64; NX],
    u: &[f64; NU],
    lin: &mut DynamicsLinearization,
    nk: &mut NodeKinematics,
) {
    // The dual arithmetic is lane-parallel over the seeded directions: compiled for AVX2 it runs
    // on 4-wide vectors instead of SSE2's 2-wide ones. The instruction set is picked at run time
    // (once, cached by std); mul and add are never fused (no `mul_add` here, and Rust does not
    // contract), so every target gives the same bits. The generic kinematics and dynamics it calls
    // are `#[inline(always)]` so that they are compiled into the AVX2 variant too.
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { linearize_node_avx2(model, x, u, lin, nk) };
        return;
    }
    linearize_node_body(model, x, u, lin, nk);
}

/// [`linearize_node_body`] compiled with AVX2 enabled (everything it calls is inlined into it).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn linearize_node_avx2(
    model: &Model,
    x: &[f64; NX],
    u: &[f64; NU],
    lin: &mut DynamicsLinearization,
    nk: &mut NodeKinematics,
) {
    linearize_node_body(model, x, u, lin, nk);
}

/// The body of [`linearize_node_into`], inlined into each instruction-set variant.
#[inline(always)]
fn linearize_node_body(
    model: &Model,
    x: &[f64; NX],
    u: &[f64; NU],
    lin: &mut DynamicsLinearization,
    nk: &mut NodeKinematics,
) {
    let data = NodeData::new(model, x);
    let xd = seed_state(x);
    let (_, qd) = split_state(&xd);
    dynamics_into(model, &data, &qd, x, u, lin);
    node_kinematics_into(model, &data, &qd, u, lin, nk);
}

/// The Jacobian of the impact map (eqs. 6-8) of `foot`: d qd^+ / d (q, qd^-), with the values.
pub fn impact_map_jacobian(
    model: &Model,
    q: &[f64; NQ],
    qd_minus: &[f64; NQ],
    foot: usize,
) -> Option<(Impact<f64>, SMatrix<f64, NQ, NX>)> {
    let (qd_plus, f, jac) = impact_jacobian(model, q, qd_minus, [foot == 0, foot == 1])?;
    Some((Impact { qd_plus, impulse: [f[2 * foot], f[2 * foot + 1]] }, jac))
}

/// The impact of eqs. 6-8 for the feet in `contact` after it ([`crate::contact::impact`]) with
/// its Jacobian d qd^+ / d (q, qd^-): returns `(qd+, F, jacobian)`.
pub fn impact_jacobian(
    model: &Model,
    q: &[f64; NQ],
    qd_minus: &[f64; NQ],
    contact: crate::contact::ContactSet,
) -> Option<([f64; NQ], [f64; 4], SMatrix<f64, NQ, NX>)> {
    let qd_: [Dual<NX>; NQ] = core::array::from_fn(|i| Dual::variable(q[i], i));
    let vd: [Dual<NX>; NQ] = core::array::from_fn(|i| Dual::variable(qd_minus[i], NQ + i));
    let (qd_plus, f) = crate::contact::impact(model, &qd_, &vd, contact)?;
    let mut jac = SMatrix::<f64, NQ, NX>::zeros();
    for r in 0..NQ {
        for c in 0..NX {
            jac[(r, c)] = qd_plus[r].eps[c];
        }
    }
    Some((qd_plus.map(|v| v.re), f.map(|v| v.re), jac))
}

/// Jacobian of any generic map `R^NX x R^NU -> R^M` by full forward-mode AD (all 22 directions).
/// Slower than the structured routines above; meant for offline use (gait synthesis) and tests.
pub fn jacobian_xu<const M: usize>(
    x: &[f64; NX],
    u: &[f64; NU],
    f: impl Fn(&[Dual<{ NX + NU }>; NX], &[Dual<{ NX + NU }>; NU]) -> [Dual<{ NX + NU }>; M],
) -> ([f64; M], SMatrix<f64, M, NX>, SMatrix<f64, M, NU>) {
    let xd = core::array::from_fn(|i| Dual::variable(x[i], i));
    let ud = core::array::from_fn(|i| Dual::variable(u[i], NX + i));
    let y = f(&xd, &ud);
    let mut jx = SMatrix::<f64, M, NX>::zeros();
    let mut ju = SMatrix::<f64, M, NU>::zeros();
    for r in 0..M {
        for c in 0..NX {
            jx[(r, c)] = y[r].eps[c];
        }
        for c in 0..NU {
            ju[(r, c)] = y[r].eps[NX + c];
        }
    }
    (core::array::from_fn(|r| y[r].re), jx, ju)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::{random_input, random_state, Rng};

    /// The MPC's shared path gives bit for bit what the stand-alone functions give (those are the
    /// ones checked against num-dual and finite differences in `tests/derivatives.rs`).
    #[test]
    fn shared_node_data_gives_the_stand_alone_results_exactly() {
        let m = Model::amber3m();
        let mut rng = Rng::new(19);
        let bits = |s: &[f64]| s.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        for _ in 0..200 {
            let x = random_state(&m, &mut rng);
            let u = random_input(&mut rng);
            let (lin, nk) = linearize_node(&m, &x, &u);
            let lin_alone = linearize_mpc_dynamics(&m, &x, &u);
            let nk_alone = node_kinematics(&m, &x, &u, &lin_alone);
            for (a, b) in [
                (lin.f.as_slice(), lin_alone.f.as_slice()),
                (lin.a.as_slice(), lin_alone.a.as_slice()),
                (lin.b.as_slice(), lin_alone.b.as_slice()),
                (&nk.tau[..], &nk_alone.tau[..]),
                (nk.dtau_dx.as_slice(), nk_alone.dtau_dx.as_slice()),
                (nk.dtau_du.as_slice(), nk_alone.dtau_du.as_slice()),
                (nk.foot_pos.as_flattened(), nk_alone.foot_pos.as_flattened()),
                (nk.foot_vel.as_flattened(), nk_alone.foot_vel.as_flattened()),
                (nk.foot_acc.as_flattened(), nk_alone.foot_acc.as_flattened()),
                (nk.dpos_dx.as_slice(), nk_alone.dpos_dx.as_slice()),
                (nk.dvel_dx.as_slice(), nk_alone.dvel_dx.as_slice()),
                (nk.dacc_dx.as_slice(), nk_alone.dacc_dx.as_slice()),
                (nk.dacc_du.as_slice(), nk_alone.dacc_du.as_slice()),
            ] {
                assert_eq!(bits(a), bits(b));
            }
            // eq. 14 on shared kinematics and velocities is the stand-alone eq. 14.
            let (q, qd) = split_state(&x);
            let kin = forward_kinematics(&m, &q);
            let vel = forward_velocities(&m, &kin, &qd);
            let (tau, qdd, _) = dynamics::joint_torques_with(&m, &kin, &vel, &qd, &u);
            let (tau_alone, qdd_alone) = dynamics::joint_torques(&m, &x, &u);
            assert_eq!(bits(&tau), bits(&tau_alone));
            assert_eq!(bits(&qdd), bits(&qdd_alone));
        }
    }
}
